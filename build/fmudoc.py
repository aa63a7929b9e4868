"""documentation/index.html of an FMU, generated from its declarative table."""
from __future__ import annotations

import html

__all__ = ["index_html"]

_STYLE = """
body { font-family: sans-serif; max-width: 60em; margin: 2em auto; line-height: 1.4; }
table { border-collapse: collapse; font-size: 90%; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.5em; text-align: left; vertical-align: top; }
th { background: #eee; }
pre { background: #f6f6f6; padding: 0.6em; }
"""


def _cell(value) -> str:
    return "" if value is None else html.escape(repr(value) if isinstance(value, float) else str(value))


def index_html(table, binary_note: str) -> str:
    """The page: description, equations, interface table, assumptions, experiment, reference, binary.

    table : linkdamp_fmi.variables.ModelTable
    binary_note : str  What binaries/linux64 holds and why
    """
    e = html.escape
    t0, t1, dt = table.default_experiment
    rows = []
    for v in table.variables:
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in (
            f"<code>{e(v.name)}</code>", e(v.causality), e(v.variability), e(v.type), e(v.unit or ""),
            _cell(v.start), _cell(v.min), _cell(v.max), e(v.description),
            e(" ".join(v.depends)) if v.causality == "output" else "")) + "</tr>")
    parts = [
        "<!DOCTYPE html>",
        f"<html lang='en'><head><meta charset='utf-8'><title>{e(table.model_name)}</title>",
        f"<style>{_STYLE}</style></head><body>",
        f"<h1>{e(table.model_name)}</h1>",
        f"<p>{e(table.description)}</p>",
        "<h2>Equations</h2>",
        "<pre>" + "\n".join(e(q) for q in table.equations) + "</pre>",
        "<h2>Interface</h2>",
        "<p>SI units. Parameters are fixed (set them before fmi2ExitInitializationMode); min/max are "
        "inclusive and checked: a parameter out of range is refused at fmi2ExitInitializationMode, "
        "a non-finite or out-of-range input and a non-positive communication step at fmi2DoStep, "
        "each with fmi2Error and a log message naming the variable, the range and the value. "
        "<i>Direct feedthrough</i> lists the inputs an output depends on at the same instant "
        "(empty: the output is a function of the state only).</p>",
        "<table><tr><th>name</th><th>causality</th><th>variability</th><th>type</th><th>unit</th>"
        "<th>start</th><th>min</th><th>max</th><th>description</th><th>direct feedthrough</th></tr>",
        *rows,
        "</table>",
        "<h2>Assumptions</h2>",
        "<ul>" + "".join(f"<li>{e(a)}</li>" for a in table.assumptions) + "</ul>",
    ]
    if table.notes:
        parts += ["<h2>Notes</h2>", *[f"<p>{e(n)}</p>" for n in table.notes]]
    parts += [
        "<h2>Default experiment and reference result</h2>",
        f"<p>Start {t0!r} s, stop {t1!r} s, communication step {dt!r} s. "
        f"<a href='{e(table.model_name)}_ref.csv'>{e(table.model_name)}_ref.csv</a> holds the outputs "
        "of this experiment with the default parameters and inputs (cross-check format: "
        "<code>time</code> first), computed at build time by the slave's Python code.</p>",
        "<h2>Running it</h2>",
        "<p>Co-simulation, FMI 2.0, Linux x86-64 (no win64 binary). The model is Python code "
        "(pythonfmu slave, in <code>resources/</code>); it needs Python &ge; 3.10 with the packages of "
        "<code>resources/requirements.txt</code> (numpy, scipy). In a host that runs Python itself "
        "(fmpy, libcosimpy) the FMU uses that interpreter. In any other FMI host (a C/C++/Java tool, the "
        "FMI Compliance Checker) the FMU's binary loads a libpython and starts an interpreter once per "
        "process: the Python named by the environment variable <code>LINKDAMP_FMU_PYTHON</code> (a "
        "python executable or a virtual environment folder) if it is set, else the Python the FMU was "
        "built with, recorded in <code>resources/linkdamp_python.txt</code> (libpython, version, "
        "site-packages; on another machine, set the variable). That Python must have a shared libpython "
        "(built with --enable-shared, as pyenv, Debian and most distributions do). Each FMU runs its own "
        "bundled Python code, whatever else the process has loaded. Every failure (no libpython, "
        "wrong version, numpy or scipy missing, wrong GUID) is a log message and NULL from "
        "fmi2Instantiate. "
        "Variable communication steps are accepted; a step longer than an internal step limit is "
        "split into equal internal steps. FMU state get/set and serialization are complete.</p>",
        f"<p>{e(binary_note)}</p>",
        "</body></html>",
    ]
    return "\n".join(parts) + "\n"
