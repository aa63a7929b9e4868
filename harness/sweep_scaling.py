"""Scaling of the sweep: wall time on 1 and 2 LocalCluster workers, cost per point, a grid on N workers.

``python -m harness.sweep_scaling [--grid-step 50] [--workers 1 2]`` runs one small grid per worker
count: wall times, speed-up, the cost of a point by class and what the coarse pass of ``--grid``
would cost on N workers (``--table``: those of a finished sweep). Only as good as the machine is quiet.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from . import sweep


def _classes(rows):
    cost = {}
    for r in rows:
        cls = ("linear" if r["damping_model"] in ("0", 0) else "nonlinear",
               "stable" if str(r["stable"]) == "True" else "unstable")
        cost.setdefault(cls, []).append(float(r["seconds"]))
    return {k: (len(v), sum(v) / len(v)) for k, v in cost.items()}


def _rows(path):
    return list(sweep.load_rows(path).values())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m harness.sweep_scaling", description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid-step", type=float, default=50.0, help="crank-speed step of the test grid [rpm]")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps-per-rev", type=int, default=360)
    ap.add_argument("--grid", choices=sorted(sweep.GRIDS), default="full",
                    help="the grid whose cost is estimated (default full: the default grid's is measured)")
    ap.add_argument("--table", default=None, help="a finished sweep_rows.csv: its cost per point and refinement")
    args = ap.parse_args(argv)
    grid = dict(rpm_min=100.0, rpm_max=600.0, rpm_step=args.grid_step, heights=(0.002,),
                models=((0, 0), (1, 0)), stiffening=(True,), continuous_heights=(), continuous_models=(),
                steps_per_rev=args.steps_per_rev, refine_rounds=0, boundary_resolution=1.0, peak_resolution=1.0)
    walls, rows = {}, None
    for w in args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = sweep.run_sweep(Path(tmp) / "s", grid, workers=w, figures=False, progress=False)
            walls[w] = time.perf_counter() - t0
            rows = _rows(Path(tmp) / "s" / "sweep_rows.csv")
        print(f"{w} worker(s): {res['rows']} points in {walls[w]:.1f} s wall "
              f"({walls[w] / res['rows']:.2f} s per point), cluster start-up included")
    base = walls[args.workers[0]]
    for w in args.workers[1:]:
        print(f"speed-up {args.workers[0]} -> {w} workers: {base / walls[w]:.2f}")
    print(f"load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    # CPU time against wall time of single points in this process: how loaded the machine is.
    for m, rpm in ((0, 300.0), (1, 300.0), (0, 500.0), (1, 500.0)):
        pt = dict(rpm=rpm, rocker_height=0.002, stiffening=True, damping_model=m, damping_reading=0,
                  steps_per_rev=args.steps_per_rev)
        c0, w0 = time.process_time(), time.perf_counter()
        row = sweep.compute_point(pt)
        c1, w1 = time.process_time(), time.perf_counter()
        print(f"one point in this process, {sweep.MODEL_NAMES[m]} {rpm:.0f} rpm "
              f"({'stable' if row['stable'] else 'unstable'}): {c1 - c0:.2f} s CPU, {w1 - w0:.2f} s wall")
    table = _rows(args.table) if args.table else rows
    cost = _classes(table)
    table_steps = int(table[0]["steps_per_rev"]) if table else args.steps_per_rev
    print(f"costs below: wall seconds inside a worker ({'--table' if args.table else 'this run'}, "
          f"{table_steps} steps per revolution)")
    for k, (n, c) in sorted(cost.items()):
        print(f"cost per point, {k[0]} {k[1]}: {c:.2f} s (n = {n}; wall time inside a worker)")
    g = sweep.GRIDS[args.grid]
    fams = sweep.family_points(g)
    n_rpm = len(sweep._coarse_rpms(g))
    n_lin = sum(1 for f in fams for m in f[2] if m[0] == 0) * n_rpm
    n_nl = sum(1 for f in fams for m in f[2] if m[0] != 0) * n_rpm
    def mean(cls):
        return sum(n * c for k, (n, c) in cost.items() if k[0] == cls) / max(
            1, sum(n for k, (n, _) in cost.items() if k[0] == cls))
    scale = g["steps_per_rev"] / table_steps
    total = (n_lin * mean("linear") + n_nl * mean("nonlinear")) * scale
    print(f"{args.grid} grid, coarse pass: {n_lin} linear + {n_nl} nonlinear points, ~{total / 3600:.2f} CPU-hours "
          f"(cost scaled by {scale:.2f} for {g['steps_per_rev']} steps per revolution)")
    for n in (1, 2, 8, 32, 128):
        print(f"  on {n:4d} workers: ~{total / n / 60:.1f} min (+ refinement rounds)")
    if args.table:
        r0 = sum(1 for r in table if r.get("round") in ("0", 0))
        print(f"refinement in {args.table}: {len(table)} rows, {r0} of them coarse: factor {len(table) / max(1, r0):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
