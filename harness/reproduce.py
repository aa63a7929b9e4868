"""Everything into one folder: Table 1, Table 3, Fig. 3, Fig. 5, and the co-simulation and SSP runs.

Each part runs with its own defaults (or the short forms with ``quick=True``)
and prints its progress; the report (``report.md``, ``report.html``) collects
every section. The motor–linkage co-simulation (``harness.cosim.run_cosim``)
and the SSP run (``harness.ssp_run.run_ssp``) are included when those
functions exist.
"""
from __future__ import annotations

import importlib
import inspect
import math
import os
import time
import traceback
from pathlib import Path

import numpy as np

from .fmi import display_path
from .report import Section, write_report

__all__ = ["PARTS", "OPTIONAL_PARTS", "QUICK", "find_optional", "call_optional", "run_reproduce"]

PARTS = ("table1", "pade", "cantilever", "fourbar")
#: Parts written by others: name -> (candidate modules, function name).
OPTIONAL_PARTS = {"cosim": (("harness.cosim",), "run_cosim"),
                  "ssp": (("harness.ssp_run", "harness.ssp_model"), "run_ssp")}
#: Short forms (``quick=True``): a few seconds to a minute each.
QUICK = {"cantilever": {"loads": (0.8,), "stop_time": 0.3, "identify": ((1, 0),)},
         "fourbar": {"heights": (0.002,), "revolutions": 2},
         "pade": {"crank_angles": (0.0, 180.0)}}


def find_optional(part):
    """(function, None) of an optional part, or (None, reason) if it does not exist (yet)."""
    modules, func = OPTIONAL_PARTS[part]
    reasons = []
    for mod in modules:
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise  # the module exists but one of its imports is missing: a real error
            reasons.append(f"{mod} does not exist")
            continue
        f = getattr(m, func, None)
        if callable(f):
            return f, None
        reasons.append(f"{mod} has no {func}()")
    return None, f"{func}() is not available ({'; '.join(reasons)})"


def call_optional(func, **kwargs):
    """Call func with those keyword arguments it accepts (all if it takes **kwargs).

    The callers offer synonyms (verbose/progress, quick/short) so that a part
    written elsewhere gets whichever it names.
    """
    sig = inspect.signature(func)
    if any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
        return func(**kwargs)
    return func(**{k: v for k, v in kwargs.items() if k in sig.parameters})


def _summary_section(title, result):
    """A report section from an optional part's result dict: its own section, or its scalar numbers."""
    sec = result.get("section") if isinstance(result, dict) else None
    if isinstance(sec, Section):
        return sec
    sec = Section(title)
    if isinstance(result, dict):
        rows, texts = [], []

        def cell(v):
            if isinstance(v, (bool, np.bool_)):
                return str(bool(v))
            if isinstance(v, (float, np.floating)):
                return f"{float(v):.6g}"
            return str(v)

        def walk(d, prefix, depth):
            for k, v in d.items():
                name = f"{prefix}{k}"
                if str(k).startswith("_") or k in ("files", "section"):
                    continue
                if isinstance(v, dict) and depth < 3:
                    walk(v, name + ".", depth + 1)
                elif isinstance(v, str) and len(v) > 80:
                    texts.append(v)
                elif isinstance(v, (str, Path)) and os.path.isabs(str(v)):
                    rows.append([name, display_path(v)])  # no machine paths in the report
                elif isinstance(v, (int, float, str, bool, np.number, np.bool_)):
                    rows.append([name, cell(v)])
                elif isinstance(v, (list, tuple, np.ndarray)) and 0 < np.size(v) <= 8 \
                        and all(isinstance(x, (int, float, np.number)) for x in np.ravel(v)):
                    rows.append([name, ", ".join(cell(x) for x in np.ravel(v))])

        walk(result, "", 0)
        for t in texts:
            sec.text(t)
        if rows:
            sec.table(["quantity", "value"], rows, "Key numbers returned")
        for f in result.get("files", []) or []:
            if str(f).endswith(".png") and Path(f).is_file():
                sec.figure(f, Path(f).stem)
    return sec


def run_reproduce(out_dir="results", quick=False, parts=PARTS + tuple(OPTIONAL_PARTS), fmu_dir=None,
                  options=None, show_plot=False, verbose=True):
    """Run every part into out_dir and write report.md and report.html there.

    quick : use the short forms (QUICK) for a fast check
    parts : names among PARTS and OPTIONAL_PARTS
    options : {part: {keyword: value}} overriding a part's defaults
    Returns a dict: {part: result dict}, plus ``skipped`` {part: reason}, ``failed``
    {part: message}, ``timings`` {part: s}, ``report`` (md, html) and ``elapsed_s``.
    """
    from .cantilever import run_cantilever
    from .fourbar import run_fourbar
    from .pade_study import run_pade
    from .table1 import run_table1

    funcs = {"table1": run_table1, "pade": run_pade, "cantilever": run_cantilever, "fourbar": run_fourbar}
    unknown = [p for p in parts if p not in funcs and p not in OPTIONAL_PARTS]
    if unknown:
        raise ValueError(f"parts must be among {PARTS + tuple(OPTIONAL_PARTS)}, got {unknown}")
    options = options or {}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    results = {"skipped": {}, "failed": {}, "timings": {}}
    sections = []
    for k, part in enumerate(parts, 1):
        kw = dict(QUICK.get(part, {})) if quick else {}
        kw.update(options.get(part, {}))
        if verbose:
            print(f"[reproduce] ({k}/{len(parts)}) {part} ...", flush=True)
        t0 = time.perf_counter()
        try:
            if part in funcs:
                if part in ("pade", "cantilever", "fourbar"):
                    kw.setdefault("fmu_dir", fmu_dir)
                res = funcs[part](out_dir, show_plot=show_plot, write_report_files=False, verbose=verbose, **kw)
                sections.append(res["section"])
            else:
                func, reason = find_optional(part)
                if func is None:
                    results["skipped"][part] = reason
                    if verbose:
                        print(f"[reproduce] {part} skipped: {reason}", flush=True)
                    continue
                base = {"out_dir": out_dir, "show_plot": show_plot, "write_report_files": False,
                        "verbose": verbose, "progress": verbose, "fmu_dir": fmu_dir}
                if quick:
                    base.update(short=True, quick=True)
                base.update(kw)
                res = call_optional(func, **base)
                sections.append(_summary_section(
                    {"cosim": "Motor–linkage co-simulation", "ssp": "SSP system"}[part], res))
            results[part] = res
        except FileNotFoundError:
            raise  # the FMUs are not built: nothing else would run either
        except Exception as exc:  # keep going, report it, and fail at the end
            results["failed"][part] = f"{type(exc).__name__}: {exc}"
            if verbose:
                traceback.print_exc()
        dt = results["timings"][part] = time.perf_counter() - t0
        if verbose:
            status = "FAILED" if part in results["failed"] else "done"
            print(f"[reproduce] {part} {status} in {dt:.1f} s (total {time.perf_counter() - t_all:.1f} s)",
                  flush=True)
    summary = Section("Run summary")
    summary.table(["part", "status", "time [s]"],
                  [[p, "failed: " + results["failed"][p] if p in results["failed"]
                    else ("skipped: " + results["skipped"][p] if p in results["skipped"] else "done"),
                    f"{results['timings'].get(p, math.nan):.1f}"] for p in parts],
                  "Parts of this run" + (" (short forms)" if quick else ""))
    results["elapsed_s"] = time.perf_counter() - t_all
    summary.text(f"Total {results['elapsed_s']:.1f} s.")
    results["report"] = write_report(out_dir, sections + [summary], title="Reproduction report",
                                     intro="Strain-dependent nonlinear damping and application to dynamic "
                                           "analysis of elastic linkage mechanism: the paper's experiments "
                                           "reproduced with the project's FMUs, run by fmpy.")
    if verbose:
        print(f"[reproduce] report: {results['report'][0].name}, {results['report'][1].name} in "
              f"{out_dir.as_posix()} ({results['elapsed_s']:.1f} s)", flush=True)
    return results
