"""The motor as specified (no flywheel) coupled iteratively to the linkage, against the monolithic reference.

:func:`iterative_cosimulate` runs DcMotor.fmu + ElasticLinkage.fmu with the
iterated macro step of :mod:`harness.coupling` (rollback through the FMU
states). :func:`implicit_study` is the iterative-coupling study:

- run-ups from rest to 200 rpm with ``flywheel_inertia = 0`` for each
  communication step, iterative coupling (default IQN-ILS): stable or not,
  evaluations per step (mean, max), wall time;
- the explicit schemes (Gauss–Seidel, Jacobi) with the flywheel they need
  (default 0.15 kg.m², and with J_f = 0 to show that they fail), same steps;
- errors against the monolithic reference (:mod:`harness.monolithic`, the same
  motor) in two windows: the run-up [0, ``runup_window``] and the steady
  running [``steady_from``, stop_time]: crank speed (RMS and max [rad/s]), crank
  torque (RMS and max [N.m], RMS relative to the reference's RMS), coupler and
  rocker mid strains (RMS relative), with the observed order (least-squares
  slope of log error against log step);
- the work done on the crank: the motor side of the co-simulation holds its
  load torque T̂_k over each step, so the work it delivers is exactly
  Σ T̂_k (θ_(k+1) − θ_k) (its own crank angle); the reference's is ∫ T ω dt
  (trapezoidal rule on its grid). Their relative difference bounds the energy
  the coupling creates or destroys (the monolithic T ω is, by the reference's
  equations, the rate of change of the linkage's kinetic and strain energy plus
  its damping loss).

Everything is returned in a dict; with ``out_dir`` CSV and PNG files are written.
"""
from __future__ import annotations

import math
import sys
import time as _time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .coupling import CouplingError, CouplingOptions, IterativeMaster
from .fmi import FmiError
from .master import CosimMaster

__all__ = ["iterative_cosimulate", "implicit_study", "window_errors", "crank_work", "STUDY_STEPS"]

STUDY_STEPS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3)
RPM = 30.0 / math.pi


def iterative_cosimulate(fmu_dir=None, step: float = 1e-3, stop_time: float = 1.0,
                         options: CouplingOptions | None = None, voltage: float | None = None,
                         parameters: dict | None = None, record=None, progress=None):
    """The motor–linkage co-simulation from rest with iterated steps.

    parameters : "component.variable" values (e.g. {"motor.flywheel_inertia": 0.0})
    Returns (record array, coupling summary dict, evaluations per step array).
    Raises CouplingError for a refused step (see CouplingOptions.on_failure), FmiError for an FMU error.
    """
    from .motor_linkage import CONNECTIONS, RECORD, fmu_paths

    values = dict(parameters or {})
    if voltage is not None:
        values["motor.voltage"] = float(voltage)
    with CosimMaster(fmu_paths(fmu_dir), CONNECTIONS, step, order=("motor", "linkage"), parameters=values,
                     stop_time=stop_time) as master:
        it = IterativeMaster(master, options)
        result = it.run(stop_time, record=record or RECORD, progress=progress)
        iterations = np.array([r.iterations for r in it.coupling.reports])
        return result, it.coupling.summary(), iterations


def _window(t, lo, hi):
    return (t >= lo - 1e-12) & (t <= hi + 1e-12)


def window_errors(run, ref, lo: float, hi: float) -> dict:
    """Errors of a co-simulation against the reference rows at the same times, over [lo, hi] [s]."""
    sel = _window(run["time"], lo, hi)
    out = {}
    ew = run["motor.speed"][sel] - ref["motor.speed"][sel]
    eT = run["linkage.crank_torque"][sel] - ref["motor.load_torque"][sel]
    Tr = ref["motor.load_torque"][sel]
    out.update({"speed_rms": float(np.sqrt(np.mean(ew ** 2))), "speed_max": float(np.max(np.abs(ew))),
                "torque_rms_Nm": float(np.sqrt(np.mean(eT ** 2))), "torque_max_Nm": float(np.max(np.abs(eT))),
                "torque_rms": float(np.sqrt(np.mean(eT ** 2)) / np.sqrt(np.mean(Tr ** 2)))})
    for name in ("coupler_mid_strain", "rocker_mid_strain"):
        e = run[f"linkage.{name}"][sel] - ref[f"linkage.{name}"][sel]
        out[f"{name.split('_')[0]}_strain_rms"] = float(np.sqrt(np.mean(e ** 2))
                                                         / np.sqrt(np.mean(ref[f"linkage.{name}"][sel] ** 2)))
    return out


def crank_work(run, held: str) -> np.ndarray:
    """Work [J] the co-simulated motor delivers to the crank up to each communication point.

    held: the load torque the motor held over step k: "mean" (T_k + T_(k+1))/2 (iterated
    steps), "start" T_k (explicit Gauss–Seidel and Jacobi: the torque read at t_k).
    """
    T = run["linkage.crank_torque"]
    dth = np.diff(run["motor.angle"])
    Th = 0.5 * (T[1:] + T[:-1]) if held == "mean" else T[:-1]
    return np.concatenate(([0.0], np.cumsum(Th * dth)))


def _reference_work(ref) -> np.ndarray:
    p = ref["motor.load_torque"] * ref["motor.speed"]
    t = ref["time"]
    return np.concatenate(([0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t))))


def _at(ref, h):
    t = ref["time"]
    idx = np.flatnonzero(np.isclose(np.rint(t / h) * h, t, rtol=0, atol=1e-12))
    return ref[idx]


def implicit_study(out_dir=None, fmu_dir=None, steps=STUDY_STEPS, stop_time: float = 0.6,
                   runup_window: float = 0.1, steady_from: float | None = None,
                   methods=("iqn-ils",), options: CouplingOptions | None = None,
                   explicit_flywheel: float | None = None, explicit_algorithms=("gauss-seidel", "jacobi"),
                   explicit_window: float | None = None, ref_rtol: float = 1e-8, ref_atol_scale: float = 1.0,
                   voltage: float | None = None, show_plot: bool = False, progress: bool = False) -> dict:
    """The study of the module docstring; returns {"rows", "orders", "references", "runs", ...}.

    steps : communication steps [s] (each a multiple of the smallest, dividing the windows)
    stop_time : run-up and steady running [s] (3.2 = run-up and 3 s steady; default 0.6)
    steady_from : start of the steady window [s] (default max(0.3, stop_time − 3))
    methods : iterative methods (harness.coupling.METHODS), each with J_f = 0
    explicit_flywheel : J_f of the explicit runs [kg.m2] (default: the DcMotor FMU's default);
        the explicit schemes also run with J_f = 0 (expected to fail: recorded, not raised)
    explicit_window : length of the explicit runs [s] (default runup_window)
    """
    from .motor_linkage import motor_parameters, motor_physics
    from .monolithic import simulate_monolithic

    say = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    steps = tuple(sorted(float(s) for s in steps))
    fine = steps[0]
    if steady_from is None:
        steady_from = max(0.3, stop_time - 3.0)
    explicit_window = runup_window if explicit_window is None else explicit_window
    motor = motor_parameters(fmu_dir)
    v = float(voltage) if voltage is not None else float(motor["voltage"])
    fly = float(motor["flywheel_inertia"]) if explicit_flywheel is None else float(explicit_flywheel)
    base = options or CouplingOptions()
    physics = motor_physics(fmu_dir)
    refs = {}
    n = int(round(stop_time / fine))
    t0 = _time.perf_counter()
    say(f"implicit study: monolithic reference J_f = 0 to {stop_time:g} s (Radau rtol {ref_rtol:g})")
    refs[0.0] = simulate_monolithic(stop_time, fine * np.arange(n + 1), voltage=v,
                                    motor=replace(physics, flywheel_inertia=0.0), rtol=ref_rtol,
                                    atol_scale=ref_atol_scale)
    ref_seconds = {0.0: _time.perf_counter() - t0}
    if explicit_algorithms:
        t0 = _time.perf_counter()
        ne = int(round(explicit_window / fine))
        say(f"implicit study: monolithic reference J_f = {fly:g} to {explicit_window:g} s")
        refs[fly] = simulate_monolithic(explicit_window, fine * np.arange(ne + 1), voltage=v,
                                        motor=replace(physics, flywheel_inertia=fly), rtol=ref_rtol,
                                        atol_scale=ref_atol_scale)
        ref_seconds[fly] = _time.perf_counter() - t0
    rows, runs = [], {}

    def evaluate(row, run, ref, held, stop):
        at = _at(ref, row["step"])[: len(run)]
        windows = {"runup": (0.0, min(runup_window, stop))}
        if stop > steady_from:
            windows["steady"] = (steady_from, stop)
        for w, (lo, hi) in windows.items():
            row.update({f"{w}.{k}": val for k, val in window_errors(run, at, lo, hi).items()})
        work = crank_work(run, held)
        wref = _reference_work(ref)
        wref_end = float(np.interp(run["time"][-1], ref["time"], wref))
        row.update({"work_J": float(work[-1]), "work_ref_J": wref_end,
                    "work_rel_error": float((work[-1] - wref_end) / wref_end)})

    for method in methods:
        opts = replace(base, method=method)
        for h in steps:
            say(f"implicit study: {method}, J_f = 0, h = {h:g} s, to {stop_time:g} s")
            row = {"scheme": method, "flywheel_inertia": 0.0, "step": h}
            t1 = _time.perf_counter()
            try:
                run, summary, its = iterative_cosimulate(fmu_dir, h, stop_time, opts, voltage=v,
                                                         parameters={"motor.flywheel_inertia": 0.0})
            except (CouplingError, FmiError) as e:
                row.update({"stable": False, "failed_at": getattr(e, "time", math.nan), "message": str(e)[:300],
                            "seconds": _time.perf_counter() - t1})
                rows.append(row)
                continue
            row.update({"stable": True, "seconds": _time.perf_counter() - t1,
                        "iterations_mean": summary["iterations_mean"], "iterations_max": summary["iterations_max"],
                        "unconverged_steps": summary["unconverged_steps"]})
            evaluate(row, run, refs[0.0], "mean", stop_time)
            rows.append(row)
            runs[(method, 0.0, h)] = (run, its)
    if explicit_algorithms:
        from .motor_linkage import cosimulate

        for alg in explicit_algorithms:
            for J in (fly, 0.0):
                for h in steps:
                    say(f"implicit study: explicit {alg}, J_f = {J:g}, h = {h:g} s, to {explicit_window:g} s")
                    row = {"scheme": alg, "flywheel_inertia": J, "step": h}
                    t1 = _time.perf_counter()
                    try:
                        run = cosimulate(fmu_dir, h, explicit_window, alg, voltage=v,
                                         parameters={"motor.flywheel_inertia": J})
                    except FmiError as e:
                        row.update({"stable": False, "failed_at": e.time, "message": str(e).splitlines()[0][:300],
                                    "seconds": _time.perf_counter() - t1})
                        rows.append(row)
                        continue
                    row.update({"stable": True, "seconds": _time.perf_counter() - t1,
                                "iterations_mean": 1.0, "iterations_max": 1})
                    if J in refs:
                        evaluate(row, run, refs[J], "start", explicit_window)
                    rows.append(row)
                    runs[(alg, J, h)] = (run, None)
    orders = {}
    for key in sorted({(r["scheme"], r["flywheel_inertia"]) for r in rows}):
        sel = [r for r in rows if (r["scheme"], r["flywheel_inertia"]) == key and r.get("stable")
               and "runup.speed_rms" in r]
        if len(sel) < 2:
            continue
        hs = np.log([r["step"] for r in sel])
        o = {}
        for metric in [k for k in sel[0] if k.startswith(("runup.", "steady."))]:
            vals = np.array([r.get(metric, math.nan) for r in sel])
            ok = np.isfinite(vals) & (vals > 0)
            if ok.sum() >= 2:
                o[metric] = float(np.polyfit(hs[ok], np.log(vals[ok]), 1)[0])
        orders[f"{key[0]} J_f={key[1]:g}"] = o
    result = {"steps": steps, "stop_time": stop_time, "runup_window": runup_window, "steady_from": steady_from,
              "explicit_window": explicit_window, "explicit_flywheel": fly, "rows": rows, "orders": orders,
              "reference_seconds": ref_seconds, "references": refs, "runs": runs, "voltage": v,
              "options": base}
    if out_dir is not None:
        result["files"] = _write(Path(out_dir), result, show_plot)
    return result


def _write(out_dir: Path, s: dict, show_plot: bool) -> list:
    from .plots import new_figure, save_figure
    from .results import structured, write_csv

    out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    keys = []
    for r in s["rows"]:
        for k in r:
            if k not in keys:
                keys.append(k)

    def cell(r, k):
        v = r.get(k, "" if k in ("scheme", "message") else math.nan)
        return v.replace(",", ";").replace("\n", " ") if isinstance(v, str) else v

    table = structured({k: [cell(r, k) for r in s["rows"]] for k in keys}, first="scheme")
    files.append(str(write_csv(out_dir / "cosim_iterative_study.csv", table)))
    runs, refs = s["runs"], s["references"]
    iterative = [k for k in runs if runs[k][1] is not None]
    if not iterative:
        return files
    h_show = 1e-3 if any(k[2] == 1e-3 for k in iterative) else iterative[0][2]
    method = iterative[0][0]
    run, its = runs[(method, 0.0, h_show)]
    ref = refs[0.0]
    # run-up: speed, torque, strains; first runup_window and all
    fig, ax = new_figure(3, 2, figsize=(13, 10), show=show_plot)
    for col, hi in enumerate((s["runup_window"], s["stop_time"])):
        sel, rsel = run["time"] <= hi + 1e-12, ref["time"] <= hi + 1e-12
        a = ax[0, col]
        a.plot(ref["time"][rsel], ref["motor.speed"][rsel] * RPM, "k-", lw=1.5, label="monolithic, J_f = 0")
        a.plot(run["time"][sel], run["motor.speed"][sel] * RPM, "C0.--", ms=3, lw=0.8,
               label=f"{method}, J_f = 0, h = {h_show:g} s")
        for alg, c in (("gauss-seidel", "C1"), ("jacobi", "C2")):
            key = (alg, s["explicit_flywheel"], h_show)
            if key in runs:
                e = runs[key][0]
                es = e["time"] <= hi + 1e-12
                a.plot(e["time"][es], e["motor.speed"][es] * RPM, c, lw=0.8,
                       label=f"{alg}, J_f = {s['explicit_flywheel']:g} (explicit)")
        a.set_ylabel("crank speed [rpm]")
        a.legend(fontsize=7)
        a = ax[1, col]
        a.plot(ref["time"][rsel], ref["motor.load_torque"][rsel], "k-", lw=1.5, label="monolithic")
        a.plot(run["time"][sel], run["linkage.crank_torque"][sel], "C0.--", ms=3, lw=0.8, label=method)
        a.set_ylabel("crank torque [N·m]")
        a.legend(fontsize=7)
        a = ax[2, col]
        for name, c in (("coupler_mid_strain", "C0"), ("rocker_mid_strain", "C3")):
            a.plot(ref["time"][rsel], ref[f"linkage.{name}"][rsel] * 1e6, "k-", lw=1.2)
            a.plot(run["time"][sel], run[f"linkage.{name}"][sel] * 1e6, c + ".--", ms=2, lw=0.6,
                   label=f"{name.split('_')[0]} ({method}); black: monolithic")
        a.set_ylabel("mid surface strain [µε]")
        a.set_xlabel("time [s]")
        a.legend(fontsize=7)
    fig.suptitle("Motor as specified (no flywheel), iterative coupling, against the monolithic reference")
    files.append(str(save_figure(fig, out_dir / "cosim_iterative_runup.png", show=show_plot)))
    # speed ripple over the last revolution, iterations per step
    fig, ax = new_figure(1, 2, figsize=(13, 4.5), show=show_plot)
    ax = ax.ravel()
    th = run["motor.angle"]
    last = th >= th[-1] - 2 * math.pi
    rth = ref["motor.angle"]
    rlast = (rth >= th[-1] - 2 * math.pi) & (ref["time"] <= run["time"][-1] + 1e-12)
    ax[0].plot(np.degrees(np.mod(rth[rlast], 2 * math.pi)), ref["motor.speed"][rlast] * RPM, "k.", ms=1,
               label="monolithic")
    ax[0].plot(np.degrees(np.mod(th[last], 2 * math.pi)), run["motor.speed"][last] * RPM, "C0.", ms=3,
               label=f"{method}, h = {h_show:g} s")
    ax[0].set_xlabel("crank angle [deg]")
    ax[0].set_ylabel("crank speed [rpm]")
    ax[0].set_title("speed ripple, last revolution, J_f = 0")
    ax[0].legend(fontsize=7)
    for key in sorted(iterative, key=lambda k: k[2]):
        r, it = runs[key]
        ax[1].plot(r["time"][1:], it, lw=0.8, label=f"{key[0]} h = {key[2]:g} s (mean {it.mean():.2f})")
    ax[1].set_xscale("symlog", linthresh=1e-2)
    ax[1].set_xlabel("time [s]")
    ax[1].set_ylabel("evaluations per macro step")
    ax[1].legend(fontsize=7)
    files.append(str(save_figure(fig, out_dir / "cosim_iterative_ripple_iterations.png", show=show_plot)))
    # error against step, every scheme
    fig, ax = new_figure(2, 3, figsize=(15, 9), show=show_plot)
    panels = (("speed_rms", "RMS crank speed error [rad/s]"), ("torque_rms", "RMS torque error / RMS torque"),
              ("coupler_strain_rms", "RMS coupler mid strain error / RMS"))
    groups = sorted({(r["scheme"], r["flywheel_inertia"]) for r in s["rows"]})
    for row_i, w in enumerate(("runup", "steady")):
        for col, (metric, label) in enumerate(panels):
            a = ax[row_i, col]
            for g in groups:
                sel = [r for r in s["rows"] if (r["scheme"], r["flywheel_inertia"]) == g and r.get("stable")
                       and f"{w}.{metric}" in r]
                if not sel:
                    continue
                o = s["orders"].get(f"{g[0]} J_f={g[1]:g}", {}).get(f"{w}.{metric}", math.nan)
                a.loglog([r["step"] for r in sel], [r[f"{w}.{metric}"] for r in sel],
                         "o-" if g[1] == 0 else "s--", label=f"{g[0]} J_f = {g[1]:g} (order {o:.2f})")
            a.set_title(f"{w} window")
            a.set_xlabel("communication step [s]")
            a.set_ylabel(label)
            a.grid(True, which="both", alpha=0.3)
            a.legend(fontsize=7)
            if metric != "speed_rms":
                a.axhline(1e-3, color="gray", ls=":", lw=0.8)
    fig.suptitle("Coupling error against the monolithic reference (dotted: the 0.1 % target)")
    files.append(str(save_figure(fig, out_dir / "cosim_iterative_error_vs_step.png", show=show_plot)))
    return files
