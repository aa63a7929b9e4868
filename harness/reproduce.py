"""Everything into one folder: every scenario of harness.scenarios.SCENARIOS, then the report.

Each scenario runs with its defaults (or its short form); one that fails is reported and the others
still run (exit status 1). With ``jobs`` > 1 they run in worker processes, the longest first; the
report is the same, in SCENARIOS order.
"""
from __future__ import annotations

import math
import time
import traceback

from .report import Result, Section, start, write_report
from .scenarios import SCENARIOS, by_name

__all__ = ["run_reproduce"]

_LONGEST_FIRST = ("sweep", "ssp", "cosim", "fourbar", "cantilever", "table1", "pade")  # order of the workers
INTRO = ("Strain-dependent nonlinear damping and application to dynamic analysis of elastic linkage "
         "mechanism: the paper's experiments reproduced with the project's FMUs.")


def _run_part(name, out_dir, quick, progress, show_plot, fmu_dir):
    """One scenario: (Result or None, failure text or None, seconds); FileNotFoundError (FMUs not built) propagates."""
    scenario = by_name(name)
    t0 = time.perf_counter()
    kw = {"fmu_dir": fmu_dir} if scenario.fmus else {}
    try:
        result = scenario.function()(out_dir, quick=quick, progress=progress, show_plot=show_plot, **kw)
    except FileNotFoundError:
        raise
    except Exception as exc:  # keep going, report it, and fail at the end
        if progress:
            traceback.print_exc()
        return None, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0
    return result, None, time.perf_counter() - t0


def run_reproduce(out_dir="results", *, quick=False, progress=True, show_plot=False, fmu_dir=None,
                  parts=None, jobs=1) -> Result:
    """Run the scenarios `parts` (default: all but sweep) into out_dir in `jobs` processes (1 with
    show_plot) and write the report; numbers: {scenario: its numbers}, ``failed``, ``timings``, ``report``."""
    names = [s.name for s in SCENARIOS]
    parts = list([n for n in names if n != "sweep"] if parts is None else parts)
    unknown = [p for p in parts if p not in names]
    if unknown:
        raise ValueError(f"parts must be among {names}, got {unknown}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    out_dir, t_all = start(out_dir)
    order = [n for n in names if n in parts]
    args = (out_dir, quick, progress, show_plot, fmu_dir)
    outcomes = {}

    def done(name, outcome):
        outcomes[name] = outcome
        if progress:
            print(f"[reproduce] {name} {'FAILED' if outcome[1] else 'done'} in {outcome[2]:.1f} s "
                  f"(total {time.perf_counter() - t_all:.1f} s)", flush=True)

    jobs = 1 if show_plot else min(jobs, len(order))
    if jobs == 1:
        for k, name in enumerate(order):
            if progress:
                print(f"[reproduce] ({k + 1}/{len(parts)}) {name} ...", flush=True)
            done(name, _run_part(name, *args))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        queue = sorted(order, key=lambda n: _LONGEST_FIRST.index(n) if n in _LONGEST_FIRST else -1)
        if progress:
            print(f"[reproduce] {len(order)} parts in {jobs} processes: {', '.join(queue)}", flush=True)
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(_run_part, name, *args): name for name in queue}
            for future in as_completed(futures):
                done(futures[future], future.result())
    ok = [n for n in order if not outcomes[n][1]]
    failed = {n: outcomes[n][1] for n in order if outcomes[n][1]}
    timings = {n: outcomes[n][2] for n in order}
    summary = Section("Run summary")
    summary.table(["part", "status", "time [s]"],
                  [[p, "failed: " + failed[p] if p in failed else "done", f"{timings.get(p, math.nan):.1f}"]
                   for p in parts], "Parts of this run" + (" (short forms)" if quick else ""))
    elapsed = time.perf_counter() - t_all
    summary.text(f"Total {elapsed:.1f} s" + (f", the parts in {jobs} processes." if jobs > 1 else "."))
    report = write_report(out_dir, [outcomes[n][0].section for n in ok] + [summary],
                          title="Reproduction report", intro=INTRO)
    if progress:
        print(f"[reproduce] report: {report[0].name}, {report[1].name} in {out_dir.as_posix()} "
              f"({elapsed:.1f} s)", flush=True)
    numbers = {n: outcomes[n][0].numbers for n in ok}
    numbers.update(failed=failed, timings=timings, report=report)
    return Result(summary, numbers, [f for n in ok for f in outcomes[n][0].files] + list(report), elapsed)
