"""Speed and design sweep of the elastic four-bar on Dask: periodic steady state, stability, where damping matters.

Every point (crank speed, rocker height, damping model and reading, geometric stiffness on/off) gets
its steady state and Floquet multipliers by shooting (:func:`linkdamp.periodic.fourbar_steady_state`),
or with engine ``fmu`` from a march of the ElasticLinkage FMU; an unstable point is a finding (its
multiplier, kind and mode, no strains). The coarse grid is refined in rounds at stability boundaries
and strain peaks, each new speed for every model of its family. ``sweep_rows.csv`` grows row by row
(an interrupted sweep resumes and makes the same choices); ``sweep.csv`` is the sorted table with the
linear-nonlinear differences, then the figures and ``sweep_findings.md``.
"""
from __future__ import annotations

import csv
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from linkdamp.damping import DAMPING_MODELS as MODEL_NAMES

__all__ = ["GRIDS", "DEFAULT_GRID", "FULL_GRID", "QUICK_GRID", "MODEL_NAMES", "KEY", "COLUMNS", "family_points",
           "compute_point", "grid_of", "refine", "run_sweep", "run_sweep_scenario", "load_rows", "differences"]

KEY = ("rpm", "rocker_height", "stiffening", "damping_model", "damping_reading")
RESULT_COLUMNS = ("stable", "max_multiplier", "kind", "mode_link", "mode_index", "mode_share_coupler",
                  "floquet_fraction", "p2p_coupler", "p2p_rocker", "torque_min", "torque_max",
                  "max_compression_coupler", "max_compression_rocker", "euler_coupler", "euler_rocker",
                  "max_strain_amplitude_rocker", "table1", "max_strain_coupler", "max_strain_rocker",
                  "elastic_limit_coupler", "elastic_limit_rocker", "iterations", "converged")
COLUMNS = KEY + ("engine", "steps_per_rev", "round") + RESULT_COLUMNS + ("seconds",)

#: ``python -m harness sweep``, the README's findings: the classic KED (stiffening off) with linear and
#: parabolic damping only, and a continuous range of heights for the maps.
DEFAULT_GRID = dict(
    rpm_min=50.0, rpm_max=1000.0, rpm_step=25.0,
    heights=(0.0015, 0.002, 0.0025),
    models=((0, 0), (1, 0), (2, 0), (3, 0), (1, 1)),
    stiffening=(True, False),
    classic_models=((0, 0), (1, 0)),
    continuous_heights=tuple(np.round(np.linspace(0.0015, 0.0025, 11), 6)),
    continuous_models=((0, 0), (1, 0)),
    steps_per_rev=180, refine_rounds=5, boundary_resolution=2.0, peak_resolution=5.0,
)
#: ``--grid full``: every model and reading with and without the geometric stiffness, finer.
FULL_GRID = dict(DEFAULT_GRID, models=((0, 0), (1, 0), (2, 0), (3, 0), (1, 1), (2, 1), (3, 1)),
                 classic_models=None, steps_per_rev=360, refine_rounds=6, boundary_resolution=1.0,
                 peak_resolution=0.5)
QUICK_GRID = dict(
    rpm_min=100.0, rpm_max=500.0, rpm_step=100.0,
    heights=(0.002,), models=((0, 0), (1, 0)), stiffening=(True,), classic_models=None,
    continuous_heights=(), continuous_models=(),
    steps_per_rev=120, refine_rounds=1, boundary_resolution=50.0, peak_resolution=50.0,
)
GRIDS = {"default": DEFAULT_GRID, "full": FULL_GRID, "quick": QUICK_GRID}


def _key(row) -> tuple:
    return (round(float(row["rpm"]), 6), round(float(row["rocker_height"]), 7), _bool(row["stiffening"]),
            int(row["damping_model"]), int(row["damping_reading"]))


def _bool(v) -> bool:
    return v.strip().lower() in ("true", "1") if isinstance(v, str) else bool(v)


def compute_point(point: dict, engine: str = "core", fmu_dir=None, fmu_revolutions: int = 12) -> dict:
    """One row: point = {rpm, rocker_height, stiffening, damping_model, damping_reading, steps_per_rev, ...}."""
    t0 = time.perf_counter()
    if engine == "core":
        row = _core_point(point)
    elif engine == "fmu":
        row = _fmu_point(point, fmu_dir, fmu_revolutions)
    else:
        raise ValueError(f"engine must be 'core' or 'fmu', got {engine!r}")
    row.update({k: point[k] for k in KEY}, engine=engine, steps_per_rev=int(point["steps_per_rev"]),
               round=int(point.get("round", 0)), seconds=time.perf_counter() - t0)
    return {c: row.get(c, math.nan) for c in COLUMNS}


def _params(point):
    from linkdamp.fourbar import FourBarParameters
    return FourBarParameters(rocker_height=float(point["rocker_height"]), damping_model=int(point["damping_model"]),
                             damping_reading=int(point["damping_reading"]),
                             axial_force_stiffening=bool(point["stiffening"]), **(point.get("extra") or {}))


def _core_point(point):
    from linkdamp.fourbar import FourBarModel
    from linkdamp.periodic import fourbar_steady_state
    return fourbar_steady_state(FourBarModel(_params(point)), float(point["rpm"]), int(point["steps_per_rev"])).row()


_FMU_NAMES = {"linear_loss_factor", "coupler_loss_factor", "elements_per_link"}


def _fmu_point(point, fmu_dir, revolutions):
    """Time marching through the ElasticLinkage FMU: |mu| from the decay of the change per revolution."""
    from linkdamp.periodic import FourBarSteadyState, link_limits

    from .master import simulate
    p = _params(point)
    rpm = float(point["rpm"])
    period = 60.0 / rpm
    n = int(point["steps_per_rev"])
    sv = {"rocker_height": p.rocker_height, "damping_model": p.damping_model,
          "damping_reading": p.damping_reading, "axial_force_stiffening": bool(p.axial_force_stiffening),
          "crank_speed": rpm * 2.0 * math.pi / 60.0, "internal_step": period / n,
          # the core engine's equations: not condensed (the FMU's default is another model)
          "condensation_frequency": 0.0}
    sv.update({k: v for k, v in (point.get("extra") or {}).items() if k in _FMU_NAMES})
    base = FourBarSteadyState(rpm=rpm, stable=False, max_multiplier=math.nan, kind="", mode_link="",
                              mode_index=0, mode_share_coupler=math.nan, floquet_fraction=math.nan,
                              **link_limits(p))
    try:
        res = simulate("ElasticLinkage", stop_time=revolutions * period, output_interval=period / n,
                       start_values=sv, fmu_dir=fmu_dir)
    except RuntimeError as exc:
        base.kind = f"FMU refused: {str(exc)[:200]}"
        return base.row()
    revs = [np.column_stack([res[name][k * n:(k + 1) * n] for name in ("coupler_mid_strain", "rocker_mid_strain")])
            for k in range(revolutions)]
    d = [float(np.max(np.abs(revs[k] - revs[k - 1]))) for k in range(1, revolutions)]
    # geometric mean over an even number of revolutions (a complex pair alternates), the first skipped
    m = 2 * ((len(d) - 2) // 2)
    mu = (d[-1] / d[-1 - m]) ** (1.0 / m) if m >= 2 and d[-1 - m] > 0 else math.nan
    last = revs[-1]
    base.max_multiplier = mu
    base.stable = bool(np.isfinite(mu) and mu < 1.0 and np.all(np.isfinite(last)))
    if base.stable:
        base.p2p_coupler, base.p2p_rocker = (float(x) for x in np.ptp(last, axis=0))
        tq = np.asarray(res["crank_torque"][(revolutions - 1) * n:revolutions * n])
        base.torque_min, base.torque_max = float(tq.min()), float(tq.max())
        base.max_strain_coupler, base.max_strain_rocker = (float(x) for x in np.max(np.abs(last), axis=0))
    base.converged = True
    return base.row()


def family_points(grid: dict) -> list[tuple[float, bool, tuple]]:
    """Families (rocker height [m], stiffening, models ((model, reading), ...)) of a grid."""
    fams = {}
    classic = grid.get("classic_models") or grid["models"]
    for h in grid["heights"]:
        for s in grid["stiffening"]:
            fams[(round(float(h), 7), bool(s))] = list(grid["models"] if s else classic)
    for h in grid.get("continuous_heights", ()):
        key = (round(float(h), 7), True)
        ms = fams.setdefault(key, [])
        for m in grid.get("continuous_models", ()):
            if tuple(m) not in [tuple(x) for x in ms]:
                ms.append(tuple(m))
    return [(h, s, tuple(tuple(m) for m in ms)) for (h, s), ms in sorted(fams.items())]


def _coarse_rpms(grid):
    n = int(round((grid["rpm_max"] - grid["rpm_min"]) / grid["rpm_step"]))
    return [round(grid["rpm_min"] + k * grid["rpm_step"], 6) for k in range(n + 1)]


def refine(rows_by_key: dict, family, grid, before_round: int) -> list[float]:
    """New crank speeds for a family: stability boundaries and strain peaks (scipy.signal.find_peaks)
    of its rows of rounds < before_round, so that a resumed sweep makes the same choices."""
    from scipy.signal import find_peaks

    h, s, models = family
    rows_by_key = {k: v for k, v in rows_by_key.items() if int(v.get("round", 0)) < before_round}
    rpms = sorted({k[0] for k in rows_by_key if k[1] == h and k[2] == s})
    new = set()
    for m, r in models:
        rows = [rows_by_key.get((x, h, s, m, r)) for x in rpms]
        if any(row is None for row in rows):
            continue
        stable = [_bool(row["stable"]) for row in rows]
        for i in range(len(rpms) - 1):
            if stable[i] != stable[i + 1] and rpms[i + 1] - rpms[i] > grid["boundary_resolution"]:
                new.add(round(0.5 * (rpms[i] + rpms[i + 1]), 6))
        for col in ("p2p_coupler", "p2p_rocker"):  # a NaN (unstable) neighbour is never below a peak
            for i in find_peaks([float(row[col]) if st else math.nan for st, row in zip(stable, rows)])[0]:
                for j in (i - 1, i + 1):
                    if abs(rpms[j] - rpms[i]) > grid["peak_resolution"]:
                        new.add(round(0.5 * (rpms[i] + rpms[j]), 6))
    return sorted(new - set(rpms))


def _points_of(family, rpms, grid, rnd):
    h, s, models = family
    return [dict(rpm=x, rocker_height=h, stiffening=s, damping_model=m, damping_reading=r,
                 steps_per_rev=int(grid["steps_per_rev"]), extra=grid.get("extra"), round=rnd)
            for x in rpms for (m, r) in models]


def load_rows(path) -> dict:
    """Rows of a sweep_rows.csv by key (empty if the file does not exist)."""
    if not Path(path).exists():
        return {}
    with Path(path).open(newline="") as f:
        return {_key(row): row for row in csv.DictReader(f) if row.get("rpm")}


def _fmt(v):
    if isinstance(v, (bool, np.bool_)):
        return "True" if v else "False"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)


def _append(f, writer, row):
    """Write a row to sweep_rows.csv at once (an interrupted sweep keeps it); the row as text."""
    text = {c: _fmt(row[c]) for c in COLUMNS}
    writer.writerow(text)
    f.flush()
    os.fsync(f.fileno())
    return text


def grid_of(base="default", overrides=None) -> dict:
    """A grid: GRIDS[base] with the entries of overrides replaced (a KeyError names an unknown entry)."""
    if base not in GRIDS:
        raise KeyError(f"no grid {base!r}; grids: {sorted(GRIDS)}")
    g = dict(GRIDS[base])
    unknown = sorted(set(overrides or {}) - set(g) - {"extra"})
    if unknown:
        raise KeyError(f"not grid entries: {unknown}; entries: {sorted(g)}")
    g.update(overrides or {})
    return g


def run_sweep(out="sweep", grid=None, quick=False, engine="core", scheduler=None, workers=None,
              fmu_dir=None, fmu_revolutions=12, max_points=None, figures=True, progress=True,
              base="default") -> dict:
    """Run (or resume) a sweep into the folder out: {"table": path, "rows": n, "computed": n, ...}.
    grid overrides GRIDS[base] ("quick" with quick); scheduler: an existing Dask scheduler's address
    (default a LocalCluster of `workers`); max_points: stop after that many new points."""
    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    g = grid_of("quick" if quick else base, grid)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows_path = out / "sweep_rows.csv"
    rows = load_rows(rows_path)
    fams = family_points(g)
    workers = workers or os.cpu_count() or 1
    cluster = None if scheduler else LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                                  dashboard_address=None)
    client = Client(scheduler or cluster)
    new_file = not rows_path.exists() or rows_path.stat().st_size == 0
    rows_file = rows_path.open("a", newline="")
    writer = csv.DictWriter(rows_file, COLUMNS)
    if new_file:
        writer.writeheader()
        rows_file.flush()
    computed, stopped = 0, False
    t_start = time.perf_counter()
    try:
        rpms_by_family = {f: _coarse_rpms(g) for f in fams}
        for rnd in range(int(g["refine_rounds"]) + 1):
            if rnd:
                rpms_by_family = {f: refine(rows, f, g, rnd) for f in fams}
            todo = [p for f in fams for p in _points_of(f, rpms_by_family[f], g, rnd) if _key(p) not in rows]
            if not todo:
                if rnd and not any(rpms_by_family.values()):
                    break
                continue
            if max_points is not None:
                todo = todo[:max(0, int(max_points) - computed)]
                if not todo:
                    stopped = True
                    break
            futs = client.map(compute_point, todo, engine=engine, fmu_dir=fmu_dir,
                              fmu_revolutions=fmu_revolutions, pure=False)
            with tqdm(total=len(todo), desc=f"sweep round {rnd}", unit="pt", file=sys.stderr, leave=False,
                      disable=not progress) as bar:
                for fut in as_completed(futs):
                    row = _append(rows_file, writer, fut.result())
                    rows[_key(row)] = row
                    computed += 1
                    bar.update(1)
            if max_points is not None and computed >= max_points:
                stopped = True
                break
    finally:
        rows_file.close()
        client.close()
        if cluster is not None:
            cluster.close()
    elapsed = time.perf_counter() - t_start
    table = out / "sweep.csv"
    diffs = differences(rows)
    _write_table(table, rows, diffs)
    res = {"table": table, "rows": len(rows), "computed": computed, "interrupted": stopped,
           "seconds": elapsed, "workers": None if scheduler else workers}
    if figures and not stopped:
        from .sweep_figures import write_figures_and_report
        res.update(write_figures_and_report(out, rows, diffs, g, res))
    return res


def differences(rows: dict) -> dict:
    """Linear-nonlinear relative differences (p2p_nl / p2p_lin - 1) by key of every stable nonlinear row."""
    out = {}
    for k, row in rows.items():
        rpm, h, s, m, r = k
        if m == 0 or not _bool(row["stable"]):
            continue
        lin = rows.get((rpm, h, s, 0, 0))
        if lin is None or not _bool(lin["stable"]):
            continue
        out[k] = {f"diff_{c}": float(row[f"p2p_{c}"]) / float(lin[f"p2p_{c}"]) - 1.0
                  for c in ("coupler", "rocker")}
    return out


def _write_table(path, rows, diffs):
    cols = COLUMNS + ("diff_coupler", "diff_rocker")
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for k in sorted(rows):
            d = diffs.get(k, {})
            w.writerow([rows[k][c] for c in COLUMNS] + [_fmt(d.get("diff_coupler", math.nan)),
                                                          _fmt(d.get("diff_rocker", math.nan))])


def run_sweep_scenario(out_dir, *, quick=False, progress=True, show_plot=False, fmu_dir=None, engine="core",
                       scheduler=None, workers=None, grid="default", start_values=None, **grid_entries):
    """The harness scenario: run_sweep on GRIDS[grid] with grid_entries replaced, start_values set at
    every point (FourBarParameters fields, and the FMU's of those names); its section as a Result."""
    from .report import Result, Section
    t0 = time.perf_counter()
    entries = dict(grid_entries, **({"extra": dict(start_values)} if start_values else {}))
    res = run_sweep(out_dir, entries, quick, engine, scheduler, workers, fmu_dir, progress=progress, base=grid)
    sec = res.get("section") or Section("Speed and design sweep").text(
        f"{res['rows']} rows in {Path(res['table']).name} ({res['computed']} computed in this run); "
        "no figures" + (" (interrupted)" if res["interrupted"] else ""))
    files = [Path(res["table"]), Path(out_dir) / "sweep_rows.csv"] + [Path(f) for f in res.get("figures", [])]
    numbers = {k: v for k, v in res.items() if k in ("rows", "computed", "seconds", "interrupted")}
    return Result(sec, numbers, files, time.perf_counter() - t0)
