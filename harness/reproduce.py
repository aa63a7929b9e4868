"""Everything into one folder: every scenario of harness.scenarios.SCENARIOS, then the report.

Each scenario runs with its own defaults (or its short form with ``quick=True``)
and prints its progress; the report (``report.md``, ``report.html``) collects
every section and a summary of the run. A scenario that fails is reported and
the others still run; the command then exits with status 1.
"""
from __future__ import annotations

import math
import time
import traceback
from pathlib import Path

from .report import Result, Section, write_report
from .scenarios import SCENARIOS

__all__ = ["run_reproduce"]

INTRO = ("Strain-dependent nonlinear damping and application to dynamic analysis of elastic linkage "
         "mechanism: the paper's experiments reproduced with the project's FMUs.")


def run_reproduce(out_dir="results", *, quick=False, progress=True, show_plot=False, fmu_dir=None,
                  parts=None) -> Result:
    """Run the scenarios `parts` (default: all, in SCENARIOS order) into out_dir; write the report.

    numbers: {scenario: its numbers}, ``failed`` {scenario: message}, ``timings`` {scenario: s},
    ``report`` (md, html).
    """
    names = [s.name for s in SCENARIOS]
    # The speed and design sweep runs only when named (--parts sweep, or python -m harness sweep):
    # its default grid takes minutes, not seconds.
    parts = list([n for n in names if n != "sweep"] if parts is None else parts)
    unknown = [p for p in parts if p not in names]
    if unknown:
        raise ValueError(f"parts must be among {names}, got {unknown}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    numbers, failed, timings, sections, files = {}, {}, {}, [], []
    for k, scenario in enumerate(s for s in SCENARIOS if s.name in parts):
        if progress:
            print(f"[reproduce] ({k + 1}/{len(parts)}) {scenario.name} ...", flush=True)
        t0 = time.perf_counter()
        kw = {"fmu_dir": fmu_dir} if scenario.fmus else {}
        try:
            result = scenario.function()(out_dir, quick=quick, progress=progress, show_plot=show_plot, **kw)
        except FileNotFoundError:
            raise  # the FMUs are not built: nothing else would run either
        except Exception as exc:  # keep going, report it, and fail at the end
            failed[scenario.name] = f"{type(exc).__name__}: {exc}"
            if progress:
                traceback.print_exc()
        else:
            numbers[scenario.name] = result.numbers
            sections.append(result.section)
            files += result.files
        timings[scenario.name] = time.perf_counter() - t0
        if progress:
            print(f"[reproduce] {scenario.name} {'FAILED' if scenario.name in failed else 'done'} in "
                  f"{timings[scenario.name]:.1f} s (total {time.perf_counter() - t_all:.1f} s)", flush=True)
    summary = Section("Run summary")
    summary.table(["part", "status", "time [s]"],
                  [[p, "failed: " + failed[p] if p in failed else "done", f"{timings.get(p, math.nan):.1f}"]
                   for p in parts], "Parts of this run" + (" (short forms)" if quick else ""))
    elapsed = time.perf_counter() - t_all
    summary.text(f"Total {elapsed:.1f} s.")
    report = write_report(out_dir, sections + [summary], title="Reproduction report", intro=INTRO)
    if progress:
        print(f"[reproduce] report: {report[0].name}, {report[1].name} in {out_dir.as_posix()} "
              f"({elapsed:.1f} s)", flush=True)
    numbers.update(failed=failed, timings=timings, report=report)
    return Result(summary, numbers, files + list(report), elapsed)
