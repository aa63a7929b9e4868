"""Studies of the motor–linkage co-simulation against the monolithic reference (:mod:`harness.monolithic`):
:func:`coupling_study` (error and observed order per scheme and step), :func:`flywheel_stability`
(explicit coupling against the crank-shaft flywheel), :func:`step_study` (``cosim --study``).
"""
from __future__ import annotations

import itertools
import json
import math
import time as _time
from dataclasses import replace
from pathlib import Path

import numpy as np
from matplotlib.ticker import NullFormatter

from linkdamp.fourbar import FourBarModel
from linkdamp.kinematics import CrankMotion, PolynomialCrankMotion
from linkdamp.motor import EXPLICIT_COUPLING_FLYWHEEL_INERTIA

from .coupling import CouplingError, CouplingMaster, CouplingOptions
from .fmi import FmiError
from .master import CosimMaster, Progress
from .monolithic import simulate_monolithic
from .motor_linkage import RPM, cosimulate, inertia_margin, motor_parameters, motor_physics
from .plots import label_axes, new_figure, save_figure
from .results import rows_table, structured, write_csv
from .signals import observed_order

__all__ = ["ALGORITHMS", "DEFAULT_STEPS", "REFERENCES", "STUDY_STEPS", "coupling_study", "merge_studies",
           "flywheel_stability", "predicted_drift", "coupling_error_figure", "iterations_figure", "step_study",
           "window_errors", "interface_work", "interface_floor", "linkage_floor", "internal_step_dissipation",
           "internal_step_figure", "CRANK_HOLDS", "crank_hold_study"]

ALGORITHMS = ("gauss-seidel", "jacobi")
DEFAULT_STEPS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3)
STUDY_STEPS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3)
REFERENCES = ("physical", "zero_order_hold")
METRICS = ("speed_end", "speed_rms", "torque_rms", "strain_rms")
#: The crank motions of :func:`crank_hold_study`.
CRANK_HOLDS = ("linear", "hermite", "hermite_motor", "quintic", "exact")


#: The step's forcing in :func:`crank_hold_study`'s experiment ``loads``: the linkage step's load held at its
#: midpoint value (Eq. (14), the FMU's step), linear in time within the step (the midpoint value and the
#: secant of the loads at both ends), or quadratic (through the loads at the start, midpoint and end).
LOAD_HOLDS = ("midpoint", "linear", "quadratic")


class _PolynomialLoadStep:
    """A stand-in for a ReducedIntegrator in :func:`crank_hold_study` whose step holds the load polynomial in
    time within the step, an experiment beside the FMU's step (Eq. (14): the load at the midpoint): each
    pass freezes M, C, K at the midpoint as the integrator does (its _matrices, _state_matrix, the condensed
    directions from the end's crank state) and takes the load p at the start, midpoint and end of the step;
    with f(s) = c0 + c1 s + c2 s² the step y(h) = e^(F h) y0 + sum_k (int_0^h e^(F (h - s)) s^k ds) [0; M^-1 c_k]
    is exact (Van Loan 1978: the augmented system y' = F y + sum_k b_k τ_k, τ0 = 1, τ1 = s, τ2 = s²,
    scipy.linalg.expm). "midpoint" here (c1 = c2 = 0) is the integrator's step to its tolerance, the
    like-for-like baseline. Its passes are the integrator's (linkdamp.integrator.iterate_passes)."""

    def __init__(self, integrator, load: str):
        if load not in LOAD_HOLDS:
            raise ValueError(f"load must be one of {LOAD_HOLDS}, got {load!r}")
        self.integrator, self.load = integrator, load

    def step(self, z0, t0: float, dt: float, motion):
        from scipy.linalg import expm

        from linkdamp.integrator import iterate_passes

        ig = self.integrator
        n, nc = ig.n_dof, ig._nc
        ns = n - nc
        z0 = np.asarray(z0, dtype=float)
        if nc:
            G_end, h_end = ig.system.static_part(t0 + dt, motion)
            y0 = np.concatenate((z0[:ns], z0[n:n + ns]))
        else:
            y0 = z0

        def matrices(k, t_mid, z_est):
            M, C, K, pm = ig._matrices(t_mid, z_est, motion)
            if self.load == "midpoint":
                return M, C, K, (pm,)
            p0, p1 = ig._matrices(t0, z_est, motion)[3], ig._matrices(t0 + dt, z_est, motion)[3]
            if self.load == "linear":   # pm + (p1 - p0) (s - h/2) / h
                return M, C, K, (pm - 0.5 * (p1 - p0), (p1 - p0) / dt)
            return M, C, K, (p0, (4.0 * pm - 3.0 * p0 - p1) / dt, 2.0 * (p0 - 2.0 * pm + p1) / (dt * dt))

        def advance(k, mats, z_est):
            M, C, K, coeffs = mats
            F, _ = ig._state_matrix(M, C, K)
            m, q = F.shape[0], len(coeffs)
            A = np.zeros((m + q, m + q))
            A[:m, :m] = F
            for j, c in enumerate(coeffs):
                A[m // 2:m, m + j] = np.linalg.solve(M, c)     # b_j = [0; M^-1 c_j]
                if j:
                    A[m + j, m + j - 1] = float(j)               # τ_j' = j τ_(j-1)
            w0 = np.concatenate((y0, [1.0], np.zeros(q - 1)))
            y = (expm(A * dt) @ w0)[:m]
            if not nc:
                return y
            s, sd = y[:ns], y[ns:]
            return np.concatenate((s, G_end @ s + h_end, sd, G_end @ sd))

        return iterate_passes(matrices, advance, z0, t0, dt, float(np.max(np.abs(z0))), ig.tol, ig.max_passes,
                              not ig.system.state_dependent)

    def step_with_torque(self, z0, t0: float, dt: float, motion, t_out=None):
        """(StepResult, step-mean crank torque or None, None), as ReducedIntegrator.step_with_torque."""
        from linkdamp.fourbar.outputs import step_mean_crank_torque

        step = self.step(z0, t0, dt, motion)
        if not step.converged:
            return step, None, None
        return step, step_mean_crank_torque(self.integrator.system, t0, dt, z0, step.z, motion), None


def _on_step(reference, h: float) -> np.ndarray:
    """Indices of the rows of a reference (on the grid of the finest step) at the multiples of h."""
    t = reference["time"]
    idx = np.flatnonzero(np.isclose(np.rint(t / h) * h, t, rtol=0, atol=1e-12))
    if idx.size < 2 or not math.isclose(t[idx[-1]], t[-1], abs_tol=1e-12):
        raise ValueError(f"the step {h!r} s is not on the reference grid")
    return idx


def _at_step(reference, h: float) -> np.ndarray:
    """Rows of a reference (on the grid of the finest step) at the multiples of h."""
    return reference[_on_step(reference, h)]


def _errors(g, ref, torque="linkage.crank_torque") -> dict:
    """METRICS of a run g against a reference on the same times (g's crank torque: `torque`)."""
    w = window_errors(g, ref, -math.inf, math.inf, torque)
    return {"speed_end": float(abs(g["motor.speed"][-1] - ref["motor.speed"][-1])), "speed_rms": w["speed_rms"],
            "torque_rms": w["torque_rms"], "strain_rms": w["coupler_strain_rms"]}


def predicted_drift(result: np.ndarray, algorithm: str, h: float) -> float:
    """motor.angle − linkage.crank_angle at the end of a run from rest, from the recorded speeds ω_k.

    The linkage integrates Σ (u_k h + α_k h²/2) with α_k = (u_k − u_(k−1))/h; the exact integral is
    the trapezoidal sum − h²/12 α(t_n). Gauss–Seidel hands it u_k = ω_(k+1): drift =
    −h (ω_n − (ω_0 + ω_1)/2) − h Δω_n/12 (first order); Jacobi u_k = ω_k: the sums telescope to
    (5/12) h Δω_n (second order); an iterated step the converged slope: −h Δω_n/12.
    """
    w = result["motor.speed"]
    last = w[-1] - w[-2]
    if algorithm not in ALGORITHMS:  # iterated: the linear interpolant of the converged speeds
        return float(-h * last / 12.0)
    if algorithm == "gauss-seidel":
        return float(-h * (w[-1] - 0.5 * (w[0] + w[1])) - h * last / 12.0)
    return float(5.0 / 12.0 * h * last)


def coupling_study(fmu_dir=None, steps=DEFAULT_STEPS, algorithms=ALGORITHMS, window: float = 0.1,
                   voltage: float | None = None, references=("physical",), ref_rtol: float = 1e-7,
                   ref_atol_scale: float = 10.0, check_rtol: float | None = 1e-6,
                   check_atol_scale: float = 100.0, parameters: dict | None = None,
                   progress: bool = False, master=CosimMaster) -> dict:
    """Coupling error against communication step, per ordering, over [0, window] [s].

    references: "physical" (harness.monolithic: α in the inertia loads, the loop resolved exactly; the
    co-simulation converges to it as h → 0) and/or "zero_order_hold" (diagnostic: α left out). Their
    motor is the DcMotor FMU's with any "motor.<parameter>" of `parameters` (which also go to every
    run). Each row holds "<reference>.<metric>" of METRICS (speed [rad/s]; torque and strain RMS
    relative to the reference's RMS), drift_end / drift_max [rad] and drift_predicted; orders are
    the log-log slopes per ordering. reference_check: each reference against itself at check_rtol.
    """
    steps = tuple(sorted(float(s) for s in steps))
    fine = steps[0]
    n_grid = int(round(window / fine))
    if not math.isclose(n_grid * fine, window, rel_tol=1e-9):
        raise ValueError(f"window must be a whole number of the smallest step {fine!r} s, got {window!r}")
    for s in steps:
        if not math.isclose(round(s / fine) * fine, s, rel_tol=1e-9) or \
                not math.isclose(round(window / s) * s, window, rel_tol=1e-9):
            raise ValueError(f"every step must be a multiple of the smallest one ({fine!r} s) and divide the "
                             f"window ({window!r} s), got {s!r}")
    unknown = [r for r in references if r not in REFERENCES]
    if unknown:
        raise ValueError(f"references must be among {REFERENCES}, got {unknown}")
    times = fine * np.arange(n_grid + 1)
    motor = motor_parameters(fmu_dir)
    v = float(voltage) if voltage is not None else float(motor["voltage"])
    parameters = dict(parameters or {})
    overrides = {k.partition(".")[2]: float(val) for k, val in parameters.items() if k.startswith("motor.")}
    physics = replace(motor_physics(fmu_dir), **overrides)
    refs, ref_info, checks = {}, {}, {}
    for name in references:
        loads = name == "physical"
        t0 = _time.perf_counter()
        refs[name] = simulate_monolithic(window, times, voltage=v, motor=physics, rtol=ref_rtol,
                                         atol_scale=ref_atol_scale, acceleration_loads=loads)
        ref_info[name] = {**simulate_monolithic.last_info, "atol_scale": ref_atol_scale,
                          "seconds": _time.perf_counter() - t0}
        if check_rtol is not None:
            other = simulate_monolithic(window, times, voltage=v, motor=physics, rtol=check_rtol,
                                        atol_scale=check_atol_scale, acceleration_loads=loads)
            checks[name] = {"rtol": (ref_rtol, check_rtol), "atol_scale": (ref_atol_scale, check_atol_scale),
                            **_errors(other, refs[name], torque="motor.load_torque")}
    rows, runs = [], {}
    for alg in algorithms:
        for h in steps:
            t1 = _time.perf_counter()
            r = cosimulate(fmu_dir, h, window, alg, voltage=v, parameters=parameters,
                           progress=Progress(f"coupling {alg} h={h:g} s", progress), master=master)
            seconds = _time.perf_counter() - t1
            drift = r["motor.angle"] - r["linkage.crank_angle"]
            row = {"algorithm": alg, "step": h}
            for name, ref in refs.items():
                at = _at_step(ref, h)
                if len(at) != len(r) or not np.allclose(at["time"], r["time"], rtol=0, atol=1e-12):
                    raise ValueError(f"the run with h = {h!r} s is not on the reference grid")
                row.update({f"{name}.{k}": val for k, val in _errors(r, at).items()})
            row.update({"drift_end": float(drift[-1]), "drift_max": float(np.max(np.abs(drift))),
                        "drift_predicted": predicted_drift(r, alg, h), "seconds": seconds})
            rows.append(row)
            runs[(alg, h)] = r
    orders = {}
    for alg in algorithms:
        sel = [row for row in rows if row["algorithm"] == alg]
        hs = [row["step"] for row in sel]
        orders[alg] = {f"{name}.{m}": observed_order(hs, [row[f"{name}.{m}"] for row in sel])
                       for name in refs for m in METRICS}
        orders[alg]["drift_max"] = observed_order(hs, [row["drift_max"] for row in sel])
    return {"window": window, "steps": steps, "times": times, "references": refs,
            "reference_info": ref_info, "reference_check": checks, "rows": rows, "orders": orders,
            "runs": runs, "motor": physics}


def merge_studies(study: dict, other: dict, label: str) -> dict:
    """One coupling study of two with the same window and steps (each row with its flywheel_inertia;
    the other's references under "<name>_<label>")."""
    if study["steps"] != other["steps"] or study["window"] != other["window"]:
        raise ValueError("the studies to merge must have the same steps and window")
    out = dict(study)
    for s in (study, other):
        for row in s["rows"]:
            row.setdefault("flywheel_inertia", s["motor"].flywheel_inertia)
    out["rows"] = study["rows"] + other["rows"]
    out["orders"] = {**study["orders"], **other["orders"]}
    out["runs"] = {**study["runs"], **other["runs"]}
    for key in ("references", "reference_info", "reference_check"):
        out[key] = {**study[key], **{f"{k}_{label}": v for k, v in other[key].items()}}
    out["row_reference"] = {**{alg: list(study["references"]) for alg in study["orders"]},
                            **{alg: list(other["references"]) for alg in other["orders"]}}
    return out


def flywheel_stability(fmu_dir=None, flywheel_inertias=(0.0,), steps=DEFAULT_STEPS, algorithms=ALGORITHMS,
                       stop_time: float = 1.0, voltage: float | None = None, progress: bool = False,
                       master=CosimMaster) -> list:
    """Run-ups from rest to stop_time [s] per flywheel inertia [kg.m2], ordering and step [s]: does the
    explicit coupling stay stable? A row per run: failed_at / component / message (the FMU refused a
    step), or max_torque_Nm, oscillation_Nm (largest |T_(k+1) − 2 T_k + T_(k−1)| / 4 after 0.1 s) and
    ripple_percent (last 0.3 s); stable: reached stop_time with oscillation_Nm below 2 % of the rigid
    linkage's torque swing at 200 rpm (oscillation_bound_Nm).
    """
    motor = motor_parameters(fmu_dir)
    th = np.radians(np.arange(0.0, 360.0, 0.5))
    rigid = FourBarModel().rigid_inverse_dynamics_torque(th, np.full_like(th, 200.0 / RPM), np.zeros_like(th))
    bound = 0.02 * float(np.max(rigid) - np.min(rigid))
    i_max = inertia_margin(motor)["rigid_inertia_max_kgm2"]
    rows = []
    for fly in flywheel_inertias:
        for alg in algorithms:
            for h in steps:
                t0 = _time.perf_counter()
                drive = motor["rotor_inertia"] * motor["gear_ratio"] ** 2 + float(fly)
                row = {"flywheel_inertia": float(fly), "algorithm": alg, "step": float(h),
                       "drive_over_max_rigid_inertia": drive / i_max}
                try:
                    r = cosimulate(fmu_dir, h, stop_time, alg, voltage=voltage,
                                   parameters={"motor.flywheel_inertia": float(fly)},
                                   progress=Progress(f"stability J_f={fly:g} {alg} h={h:g} s", progress),
                                   master=master)
                except FmiError as e:
                    text = e.messages[-1] if e.messages else str(e)
                    row.update({"stable": False, "failed_at": e.time, "component": e.component,
                                "message": text[text.find("SlaveError"):] if "SlaveError" in text else text})
                else:
                    t, T, w = r["time"], r["linkage.crank_torque"], r["motor.speed"]
                    after = t > 0.1
                    osc = float(np.max(np.abs(T[2:] - 2.0 * T[1:-1] + T[:-2])[after[1:-1]]) / 4.0)
                    late = t > stop_time - 0.3
                    row.update({"stable": osc < bound, "max_torque_Nm": float(np.max(np.abs(T[after]))),
                                "oscillation_Nm": osc, "oscillation_bound_Nm": bound,
                                "ripple_percent": float(100.0 * (w[late].max() - w[late].min()) / np.mean(w[late]))})
                row["seconds"] = _time.perf_counter() - t0
                rows.append(row)
    return rows


def iterations_figure(out_dir, runup, iterations, algorithm, show=False):
    """Evaluations per macro step of an iterated run-up against time; [PNG path] ([] if none)."""
    if not iterations:
        return []
    fig, ax = new_figure(1, 1, figsize=(9, 3.5), show=show)
    a = ax[0, 0]
    its = np.asarray(iterations)
    a.step(runup["time"][1:], its, where="pre", lw=0.8, label=f"{algorithm} (mean {its.mean():.2f}, max {its.max()})")
    a.set_xscale("symlog", linthresh=1e-2)
    label_axes(a, "time [s]", "evaluations per macro step", legend=8)
    fig.suptitle("Iterated coupling of the run-up: evaluations (rollbacks + 1) per communication step")
    return [save_figure(fig, Path(out_dir) / "cosim_runup_iterations.png", show)]


def coupling_error_figure(out_dir, study, show=False):
    """Coupling error against the communication step for every scheme and reference; [PNG path]."""
    fig, ax = new_figure(2, 2, figsize=(12, 9), show=show)
    ax = ax.ravel()
    panels = (("speed_rms", "RMS crank speed error [rad/s]"),
              ("torque_rms", "RMS crank torque error / RMS torque [1]"),
              ("strain_rms", "RMS coupler mid strain error / RMS strain [1]"))
    markers = {"gauss-seidel": "o", "jacobi": "s"}
    for alg, names in study["row_reference"].items():
        rows = [r for r in study["rows"] if r["algorithm"] == alg]
        h = np.array([r["step"] for r in rows])
        o = study["orders"][alg]
        fly = rows[0]["flywheel_inertia"]
        for name in names:
            style = markers.get(alg, "^") + ("-" if name == "physical" else ":")
            for a, (metric, _) in zip(ax, panels):
                a.loglog(h, [r[f"{name}.{metric}"] for r in rows], style,
                         label=f"{alg}, J_f = {fly:g}, vs {name} (order {o[f'{name}.{metric}']:.2f})")
        ax[3].loglog(h, [max(r["drift_max"], 1e-18) for r in rows], markers.get(alg, "^") + "-",
                     label=f"{alg}, J_f = {fly:g} (order {o['drift_max']:.2f})")
    for chk in study["reference_check"].values():
        for a, (metric, _) in zip(ax, panels):
            a.axhline(chk[metric], color="gray", lw=0.8, ls="--")
    for a, label in zip(ax, [p[1] for p in panels] + ["max |motor.angle − linkage.crank_angle| [rad]"]):
        label_axes(a, "communication step [s]", label, legend=7, grid="both")
        a.xaxis.set_minor_formatter(NullFormatter())
    fig.suptitle(f"Coupling error against the monolithic reference of the same motor, first {study['window']:g} s "
                 "of the run-up (dashed grey: change of the references under tolerance refinement)")
    return [save_figure(fig, Path(out_dir) / "cosim_coupling_error.png", show)]


# --------------------------------------------------------------------------- (d) the long study

def window_errors(run, ref, lo: float, hi: float, torque="linkage.crank_torque") -> dict:
    """Errors of a run against the reference rows at the same times over [lo, hi] [s]: speed [rad/s],
    torque [N.m] and strains (``_rms`` relative to the reference's RMS); the run's torque: `torque`."""
    sel = (run["time"] >= lo - 1e-12) & (run["time"] <= hi + 1e-12)
    ew = run["motor.speed"][sel] - ref["motor.speed"][sel]
    eT = run[torque][sel] - ref["motor.load_torque"][sel]
    rms = lambda x: float(np.sqrt(np.mean(x ** 2)))  # noqa: E731
    out = {"speed_rms": rms(ew), "speed_max": float(np.max(np.abs(ew))), "torque_rms_Nm": rms(eT),
           "torque_max_Nm": float(np.max(np.abs(eT))), "torque_rms": rms(eT) / rms(ref["motor.load_torque"][sel]),
           "torque_mean_Nm": float(np.mean(eT))}
    for name in ("coupler_mid_strain", "rocker_mid_strain"):
        e = run[f"linkage.{name}"][sel] - ref[f"linkage.{name}"][sel]
        out[f"{name.split('_')[0]}_strain_rms"] = rms(e) / rms(ref[f"linkage.{name}"][sel])
    return out


def interface_work(run, hold: str, torque: str = "linkage.crank_torque_mean") -> np.ndarray:
    """Work [J] done by the motor on the crank up to each communication point, from the samples of the
    torque it was loaded with: hold "step" (a step-mean torque held over its step) T_(k+1) Δθ; "linear"
    (torque and speed linear over the step) h/6 (2 T_k ω_k + T_k ω_(k+1) + T_(k+1) ω_k + 2 T_(k+1) ω_(k+1));
    "start" (explicit: the torque read at t_k held) T_k Δθ."""
    T, w, t = run[torque], run["motor.speed"], run["time"]
    if hold == "linear":
        dW = np.diff(t) / 6.0 * (2 * T[:-1] * w[:-1] + T[:-1] * w[1:] + T[1:] * w[:-1] + 2 * T[1:] * w[1:])
    elif hold == "step":
        dW = T[1:] * np.diff(run["motor.angle"])
    else:
        dW = T[:-1] * np.diff(run["motor.angle"])
    return np.concatenate(([0.0], np.cumsum(dW)))


def interface_floor(ref, h: float, lo: float, hi: float) -> dict:
    """What an exchange linear over each step can carry at all: the reference's torque and speed
    sampled every h [s], linear in between, RMS against themselves over [lo, hi] [s]."""
    t = ref["time"]
    at = _at_step(ref, h)
    sel = (t >= lo - 1e-12) & (t <= hi + 1e-12)
    out = {}
    for key, name in (("torque_rms", "motor.load_torque"), ("speed_rms", "motor.speed")):
        x = ref[name][sel]
        e = float(np.sqrt(np.mean((x - np.interp(t[sel], at["time"], at[name])) ** 2)))
        out[key] = e / float(np.sqrt(np.mean(x ** 2))) if key == "torque_rms" else e
    return out


def linkage_floor(ref, h: float, fmu_dir=None, parameters: dict | None = None) -> np.ndarray:
    """The ElasticLinkage FMU alone on the reference's crank speed sampled every h [s] with its slope
    (what a converged iterated master hands it: no master can do better on the linkage's side); a
    record like a co-simulation's for :func:`window_errors`. parameters: "linkage.<name>" values.
    """
    from .coupling import FmuParticipant
    from .fmi import Archive, Instance
    from .motor_linkage import LINKAGE_OUTPUTS, fmu_paths

    at = _at_step(ref, h)
    w = at["motor.speed"]
    n = len(at) - 1
    rows = np.empty((n + 1, len(LINKAGE_OUTPUTS)))
    values = {k.partition(".")[2]: v for k, v in (parameters or {}).items() if k.startswith("linkage.")}
    with Instance(Archive.load(fmu_paths(fmu_dir)["linkage"]), "linkage") as inst:
        inst.set(values)
        inst.initialize(float(at["time"][0]), float(at["time"][-1]), crank_speed=float(w[0]))
        part, read = FmuParticipant(inst, interpolate=("crank_speed",)), inst.real_reader(list(LINKAGE_OUTPUTS))
        rows[0] = read()
        for k in range(n):
            t, dt = float(at["time"][k]), float(at["time"][k + 1] - at["time"][k])
            part.time = t
            part.set_inputs({"crank_speed": float(w[k])}, {"crank_speed": float((w[k + 1] - w[k]) / dt)})
            inst.step(t, dt)
            rows[k + 1] = read()
    return structured({"time": at["time"], "motor.speed": w,
                       **{f"linkage.{o}": rows[:, j] for j, o in enumerate(LINKAGE_OUTPUTS)}})


def _linkage_model(fmu_dir=None):
    """(ReducedFourBarModel, ReducedIntegrator, internal_step [s]) with the ElasticLinkage FMU's parameter
    start values (its modelDescription): the model and integrator its doStep runs."""
    from dataclasses import fields

    from linkdamp.fourbar import FourBarParameters
    from linkdamp.fourbar.reduced import ReducedFourBarModel, ReducedIntegrator

    from .fmi import Archive
    from .motor_linkage import fmu_paths

    v = Archive.load(fmu_paths(fmu_dir)["linkage"]).start_values()
    params = FourBarParameters(**{f.name: v[f.name] for f in fields(FourBarParameters) if f.name in v})
    if not v["reduced_basis_size"]:
        raise ValueError("the ElasticLinkage FMU's default model is the full one (reduced_basis_size 0)")
    model = ReducedFourBarModel(params, int(v["reduced_basis_size"]), condense_above=v["condensation_frequency"] or None)
    scheme = ("exponential", "forcing")[int(v["iteration_scheme"])]
    reuse = float(v.get("exponential_reuse_tolerance", 0.0)) if scheme == "forcing" else 0.0
    integrator = ReducedIntegrator(model, tol=float(v["iteration_tolerance"]), pade_delta=float(v["pade_tolerance"]),
                                   iteration=scheme, exponential_reuse=reuse)
    return model, integrator, float(v["internal_step"])


def crank_hold_study(ref, steps=(5e-4, 1e-3, 2e-3), holds=CRANK_HOLDS, internal_steps=(None,), windows=None,
                     fmu_dir=None, motor=None, loads=None) -> dict:
    """What the linkage's side of the exchange can reach with a better crank motion than a speed linear
    over each communication step, at model level (no master, no FMI): the linkage model of the
    ElasticLinkage FMU (its parameter start values, :func:`_linkage_model`) stepped over each
    communication step h [s] of `steps`, in equal internal steps of at most internal_step [s] (None: the
    FMU's own), on the monolithic reference's crank motion in one of CRANK_HOLDS:

    - "linear": the speed linear over the step through the reference's ω_k, ω_(k+1) (the first-order hold
      the FMU is handed, fmi2SetRealInputDerivatives order 1; α the secant over the step);
    - "hermite": the cubic Hermite speed through (ω_k, α_k) and (ω_(k+1), α_(k+1)), the reference's crank
      acceleration at the points (linkdamp.kinematics.PolynomialCrankMotion.hermite; C¹ at the points);
    - "hermite_motor": the same with α_k from the motor's equation J_c α = n k i − b n² ω − T at the
      reference's current and speed, T the reference torque averaged over the step ending at t_k (the
      held load crank_torque_mean a motor FMU sees): the slope a motor FMU could report itself;
    - "quintic": the quintic Hermite speed through (ω, α, dα/dt) at both points, dα/dt of the reference
      by five-point differences on its grid (what a C² exchange would carry: it needs the rate of the
      crank torque, which neither FMU reports);
    - "exact": the reference's own motion (its cubic Hermite on its own grid): no interface error, the
      linkage's own step and model error alone.

    "hermite" is also what a motor FMU would report if it had the linkage's instantaneous torque at the
    point: the reference's α solves the motor's equation with it, exactly.

    ref: a :func:`harness.monolithic.simulate_monolithic` record from rest on a grid that every step
    divides. windows: {name: (lo, hi)} [s] (default run-up [0, 0.1] and steady [0.3, end] as far as ref
    reaches). motor: linkdamp.motor.DcMotorParameters of the reference (default the DcMotor FMU's with
    no flywheel). loads: None (the FMU's step) or an experiment, LOAD_HOLDS to compare (the step's load held
    at its midpoint, linear or quadratic in time within the step: _PolynomialLoadStep, Python and scipy's
    expm, slow). Returns {"rows": [{hold, step, internal_step, substeps, cpu_seconds, "<window>.<error>"
    of :func:`window_errors`} (and load)], "windows"}; the linkage starts at rest undeformed (quasi-static
    at ω = 0) as the FMU and the reference do.
    """
    from linkdamp.motor import crank_side_inertia

    unknown = [h for h in holds if h not in CRANK_HOLDS]
    if unknown:
        raise ValueError(f"holds must be among {CRANK_HOLDS}, got {unknown}")
    t_ref = ref["time"]
    end = float(t_ref[-1])
    windows = dict(windows) if windows is not None else \
        {"runup": (0.0, min(0.1, end)), **({"steady": (0.3, end)} if end > 0.3 else {})}
    if motor is None:
        motor = replace(motor_physics(fmu_dir), flywheel_inertia=0.0)
    grid = float(t_ref[1] - t_ref[0])
    W, A, TH, T = ref["motor.speed"], ref["crank_acceleration"], ref["motor.angle"], ref["motor.load_torque"]
    dense = _ReferenceMotion(t_ref, TH, W, A)
    rows = []
    for h in steps:
        idx = _on_step(ref, h)
        at = ref[idx]
        tk, wk, ak = at["time"], at["motor.speed"], at["crank_acceleration"]
        if "hermite_motor" in holds:
            work = np.concatenate(([0.0], np.cumsum(0.5 * (T[1:] + T[:-1]) * np.diff(t_ref))))[idx]
            mean = np.concatenate(([T[0]], np.diff(work) / np.diff(tk)))
            n = motor.gear_ratio
            a_motor = (n * motor.torque_constant * at["motor.current"] - motor.viscous_friction * n * n * wk
                       - mean) / crank_side_inertia(motor)
        if "quintic" in holds:
            jerk = np.gradient(A, grid, edge_order=2)
            jerk[2:-2] = (A[:-4] - 8.0 * A[1:-3] + 8.0 * A[3:-1] - A[4:]) / (12.0 * grid)
            jk = jerk[idx]
        for hold, internal, load in itertools.product(holds, internal_steps, loads or (None,)):
            model, integrator, default_internal = _linkage_model(fmu_dir)
            if load is not None:
                integrator = _PolynomialLoadStep(integrator, load)
            m_sub = max(1, math.ceil(h / (internal or default_internal) * (1.0 - 1e-12)))
            c0 = _time.process_time()
            z = model.quasi_static_state(0.0, CrankMotion(0.0, float(TH[0]), float(W[0]), 0.0))
            theta = float(at["motor.angle"][0])
            out = {k: np.empty(len(tk)) for k in ("crank_torque", "coupler_mid_strain", "rocker_mid_strain",
                                                   "crank_torque_mean")}
            first = model.outputs(0.0, z, CrankMotion(0.0, theta, float(wk[0]), 0.0))
            for k in out:
                out[k][0] = first.get(k, first["crank_torque"])
            for k in range(len(tk) - 1):
                t0, dt = float(tk[k]), float(tk[k + 1] - tk[k])
                w0, w1 = float(wk[k]), float(wk[k + 1])
                if hold == "linear":
                    motion = CrankMotion(t0, theta, w0, (w1 - w0) / dt)
                elif hold == "exact":
                    motion = dense
                elif hold == "quintic":
                    motion = _SpeedPolynomial.quintic_hermite(t0, theta, dt, (w0, float(ak[k]), float(jk[k])),
                                                              (w1, float(ak[k + 1]), float(jk[k + 1])))
                else:
                    a = ak if hold == "hermite" else a_motor
                    motion = PolynomialCrankMotion.hermite(t0, theta, dt, w0, w1, float(a[k]), float(a[k + 1]))
                work_k = 0.0
                for j in range(m_sub):
                    step, mean_j, _ = integrator.step_with_torque(z, t0 + j * dt / m_sub, dt / m_sub, motion)
                    if not step.converged:
                        raise RuntimeError(f"crank_hold_study: {hold}, h = {h!r} s: the linkage step from "
                                           f"t = {t0 + j * dt / m_sub!r} s did not converge ({step.message})")
                    z = step.z
                    work_k += mean_j * dt / m_sub
                theta = motion.state(t0 + dt)[0]
                o = model.outputs(t0 + dt, z, motion)
                for name in ("crank_torque", "coupler_mid_strain", "rocker_mid_strain"):
                    out[name][k + 1] = o[name]
                out["crank_torque_mean"][k + 1] = work_k / dt
            run = structured({"time": tk, "motor.speed": wk, **{f"linkage.{k}": v for k, v in out.items()}})
            row = {"hold": hold, "step": float(h), "internal_step": float(dt / m_sub), "substeps": m_sub,
                   "cpu_seconds": _time.process_time() - c0, **({"load": load} if load is not None else {})}
            for w, (lo, hi) in windows.items():
                e = window_errors(run, at, lo, hi)
                row.update({f"{w}.{q}": e[q] for q in ("torque_rms", "coupler_strain_rms", "rocker_strain_rms")})
            rows.append(row)
    return {"rows": rows, "windows": windows, "reference_grid": grid}


class _SpeedPolynomial(CrankMotion):
    """A crank speed polynomial in s = t − t0: ω = Σ c_i s^i (coefficients c, shape (m,)), the angle its
    integral from theta0 [rad] (a CrankMotion subclass: the model's Python step, which evaluates ``state``)."""

    def __init__(self, t0: float, theta0: float, coefficients):
        c = np.asarray(coefficients, dtype=float)
        super().__init__(float(t0), float(theta0), float(c[0]), float(c[1]) if c.size > 1 else 0.0)
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "c_angle", np.concatenate(([theta0], c / np.arange(1, c.size + 1))))
        object.__setattr__(self, "c_rate", c[1:] * np.arange(1, c.size))

    @classmethod
    def quintic_hermite(cls, t0: float, theta0: float, h: float, start, end) -> "_SpeedPolynomial":
        """Through (ω, α, dα/dt) = start at t0 and end at t0 + h [s]."""
        rows = [[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0],
                [1, h, h ** 2, h ** 3, h ** 4, h ** 5], [0, 1, 2 * h, 3 * h ** 2, 4 * h ** 3, 5 * h ** 4],
                [0, 0, 2, 6 * h, 12 * h ** 2, 20 * h ** 3]]
        return cls(t0, theta0, np.linalg.solve(np.array(rows, dtype=float), np.array([*start, *end], dtype=float)))

    def state(self, t: float):
        s = t - self.t0
        return (float(np.polynomial.polynomial.polyval(s, self.c_angle)),
                float(np.polynomial.polynomial.polyval(s, self.c)),
                float(np.polynomial.polynomial.polyval(s, self.c_rate)))


class _ReferenceMotion(CrankMotion):
    """The monolithic reference's crank motion at any t [s]: the cubic Hermite of its speed and crank
    acceleration on its own grid (times, angles [rad], speeds [rad/s], accelerations [rad/s²]; shapes
    (n,)), the angle its exact integral from the grid point before. A CrankMotion subclass, so the
    model takes its Python step, which evaluates ``state``."""

    def __init__(self, times, angles, speeds, accelerations):
        super().__init__(0.0, float(angles[0]), float(speeds[0]), float(accelerations[0]))
        for name, x in zip(("t", "th", "w", "a"), (times, angles, speeds, accelerations)):
            object.__setattr__(self, name, np.asarray(x, dtype=float))
        object.__setattr__(self, "h", float(self.t[1] - self.t[0]))

    def state(self, t: float):
        k = min(max(int(math.floor(t / self.h + 1e-9)), 0), len(self.t) - 2)
        return PolynomialCrankMotion.hermite(float(self.t[k]), float(self.th[k]), self.h, float(self.w[k]),
                                             float(self.w[k + 1]), float(self.a[k]), float(self.a[k + 1])).state(t)


def internal_step_dissipation(fmu_dir=None, periods_per_revolution=(1200, 600, 300, 240, 220, 200, 160, 150, 140, 130,
                                                                     120, 110, 100, 90, 80, 75), speed: float = 200.0 / RPM,
                              revolutions: int = 2, modes: int = 12, out_dir=None, show_plot: bool = False) -> dict:
    """The ElasticLinkage FMU alone at a constant crank speed [rad/s] against its internal step h =
    T_rev / n (= the communication step): the mean of crank_torque and of crank_torque_mean over
    `revolutions` after one to settle, and the bands of the lowest `modes` natural frequencies [Hz]
    (with f h near a whole number the samples alias a vibration to a mean the work does not have).
    """
    from .motor_linkage import constant_speed_run

    period = 2.0 * math.pi / speed
    rows = []
    for n in sorted(periods_per_revolution):
        h = period / n
        r = constant_speed_run(fmu_dir, speed, (1 + revolutions) * period, h,
                               parameters={"linkage.internal_step": h})
        T = r["linkage.crank_torque"][n:(1 + revolutions) * n]   # whole revolutions, each sample once
        Tm = r["linkage.crank_torque_mean"][n + 1:(1 + revolutions) * n + 1]   # the steps that end there
        rows.append({"step": h, "step_frequency_Hz": 1.0 / h, "mean_torque_Nm": float(np.mean(T)),
                     "step_mean_torque_Nm": float(np.mean(Tm)), "power_W": float(np.mean(T) * speed),
                     "step_mean_power_W": float(np.mean(Tm) * speed)})
    model = FourBarModel()
    f = np.array([model.natural_frequencies(th, k=modes) for th in np.radians(np.arange(0.0, 360.0, 10.0))])
    out = {"rows": rows, "speed": speed, "mode_bands_Hz": [(float(a), float(b)) for a, b in zip(f.min(0), f.max(0))]}
    if out_dir is not None:
        out["files"] = internal_step_figure(out_dir, out, show_plot)
    return out


def internal_step_figure(out_dir, scan, show=False):
    """Mean crank torque of the linkage alone against its step frequency, the mode bands shaded; [PNG]."""
    fig, ax = new_figure(1, 1, figsize=(10, 4.5), show=show)
    a = ax[0, 0]
    rows = scan["rows"]
    a.semilogy([r["step_frequency_Hz"] for r in rows], [abs(r["mean_torque_Nm"]) for r in rows], "o-",
               label="mean of the crank_torque samples (internal step = communication step h)")
    a.semilogy([r["step_frequency_Hz"] for r in rows], [abs(r["step_mean_torque_Nm"]) for r in rows], "s-",
               label="mean of crank_torque_mean (the work over the steps)")
    top = 1.1 * max(r["step_frequency_Hz"] for r in rows)
    for i, (lo, hi) in enumerate(scan["mode_bands_Hz"]):
        for m, color in ((1, "C1"), (2, "C2")):   # f h = m: the mode aliases to zero frequency
            if lo / m < top:
                a.axvspan(lo / m - 1.0, hi / m + 1.0, color=color, alpha=0.25,
                          label=None if i else f"1/h = f{'' if m == 1 else ' / 2'}: natural frequency bands")
    finest = min(rows, key=lambda r: r["step"])
    a.axhline(abs(finest["step_mean_torque_Nm"]), color="k", ls=":", lw=1,
              label=f"crank_torque_mean at the finest step ({finest['step'] * 1e3:.2g} ms)")
    a.set_xlim(0, top)
    label_axes(a, "step frequency 1/h [Hz]", "|mean crank torque| [N·m]",
               f"Linkage alone at {scan['speed'] * RPM:.0f} rpm: mean crank torque (power / speed) against its step",
               7, "both")
    return [save_figure(fig, Path(out_dir) / "linkage_internal_step_dissipation.png", show)]


def _reference_work(ref) -> np.ndarray:
    p = ref["motor.load_torque"] * ref["motor.speed"]
    return np.concatenate(([0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(ref["time"]))))


def _cached(cache, key, compute):
    """compute() → (array, info dict), or both from cache/<key>.npy and .json if there."""
    if cache is None:
        return compute()
    cache = Path(cache)
    cache.mkdir(parents=True, exist_ok=True)
    npy, js = cache / f"{key}.npy", cache / f"{key}.json"
    if npy.is_file() and js.is_file():
        return np.load(npy), json.loads(js.read_text())
    result, info = compute()
    if result is not None:
        np.save(npy, result)
    js.write_text(json.dumps(info))
    return result, info


def step_study(out_dir=None, fmu_dir=None, steps=STUDY_STEPS, stop_time: float = 3.3, runup_window: float = 0.1,
               steady_from: float = 0.3, methods=("iqn-ils",), explicit=ALGORITHMS, explicit_flywheel=None,
               options=None, internal_step: float | None = None, ref_rtol: float = 1e-8,
               ref_atol_scale: float = 1.0, voltage: float | None = None, cache=None, select=None,
               show_plot: bool = False, progress: bool = False) -> dict:
    """The long study (``python -m harness cosim --study``): {"rows", "orders", "references", "runs", ...}.

    Iterative `methods` with J_f = 0, the `explicit` orderings with explicit_flywheel to stop_time and
    with J_f = 0 over the run-up window, every step against the monolithic reference: errors over the
    run-up [0, runup_window] and steady [steady_from, stop_time] windows (:func:`window_errors`), the
    crank work against the reference's (:func:`interface_work`), and per step the floors
    (:func:`interface_floor`, :func:`linkage_floor`). internal_step: the linkage's (default: the
    FMU's); cache: a folder that keeps runs and references (a study resumes); select(scheme,
    flywheel_inertia, step) -> bool: only those runs (processes sharing a cache split a study).
    """
    say = (lambda m: print(m, flush=True)) if progress else (lambda m: None)
    steps = tuple(sorted(float(s) for s in steps))
    fine = steps[0]
    n = int(round(stop_time / fine))
    fly = EXPLICIT_COUPLING_FLYWHEEL_INERTIA if explicit_flywheel is None else float(explicit_flywheel)
    motor = motor_parameters(fmu_dir)
    v = float(voltage) if voltage is not None else float(motor["voltage"])
    physics = motor_physics(fmu_dir)
    base = options or CouplingOptions()
    extra = {} if internal_step is None else {"linkage.internal_step": float(internal_step)}
    tag = "" if internal_step is None else f"_is{internal_step:g}"
    refs, ref_seconds = {}, {}
    for J in (0.0,) + ((fly,) if explicit else ()):
        def reference(J=J):
            t0 = _time.perf_counter()
            r = simulate_monolithic(stop_time, fine * np.arange(n + 1), voltage=v,
                                    motor=replace(physics, flywheel_inertia=J), rtol=ref_rtol,
                                    atol_scale=ref_atol_scale)
            return r, {"seconds": _time.perf_counter() - t0}
        say(f"step study: monolithic reference J_f = {J:g} to {stop_time:g} s (Radau rtol {ref_rtol:g})")
        refs[J], info = _cached(cache, f"ref_J{J:g}_T{stop_time:g}_h{fine:g}_rtol{ref_rtol:g}", reference)
        ref_seconds[J] = info["seconds"]

    def run(scheme, J, h, stop):
        def compute():
            t1 = _time.perf_counter()
            opts = base if scheme in ALGORITHMS else replace(base, method=scheme)
            master = (lambda *a, **k: CouplingMaster(*a, coupling=opts, **k))
            try:
                r, summary = cosimulate(fmu_dir, h, stop, scheme, voltage=v, master=master, summary=True,
                                        parameters={"motor.flywheel_inertia": J, **extra})
            except (CouplingError, FmiError) as e:
                return None, {"stable": False, "failed_at": getattr(e, "time", math.nan), "message": str(e)[:300],
                              "seconds": _time.perf_counter() - t1}
            its = summary.pop("iterations", [1] * (len(r) - 1))
            return r, {"stable": True, "seconds": _time.perf_counter() - t1, "iterations": list(map(int, its)),
                       **summary}
        say(f"step study: {scheme}, J_f = {J:g}, h = {h:g} s, to {stop:g} s")
        return _cached(cache, f"{scheme}_J{J:g}_h{h:g}_T{stop:g}{tag}", compute)

    rows, runs = [], {}
    plan = [(m, 0.0, stop_time) for m in methods] + [(a, fly, stop_time) for a in explicit] \
        + [(a, 0.0, runup_window) for a in explicit]
    for scheme, J, stop in plan:
        for h in steps:
            if select is not None and not select(scheme, J, h):
                continue
            r, info = run(scheme, J, h, stop)
            row = {"scheme": scheme, "flywheel_inertia": J, "step": h, "stop_time": stop,
                   **{k: val for k, val in info.items() if k != "iterations"}}
            if r is not None:
                its = np.array(info["iterations"]) if "iterations" in info else np.ones(len(r) - 1)
                row.update(iterations_mean=float(its.mean()), iterations_max=int(its.max()))
                at = _at_step(refs[J], h)[: len(r)]
                windows = {"runup": (0.0, min(runup_window, stop))}
                if stop > steady_from:
                    windows["steady"] = (steady_from, stop)
                for w, (lo, hi) in windows.items():
                    row.update({f"{w}.{k}": val for k, val in window_errors(r, at, lo, hi).items()})
                work = interface_work(r, "step" if scheme not in ALGORITHMS else "start")
                wref = _reference_work(refs[J])[_on_step(refs[J], h)][: len(r)]   # on the finest grid
                row.update(work_J=float(work[-1]), work_ref_J=float(wref[-1]),
                           work_rel_error=float((work[-1] - wref[-1]) / wref[-1]))
                if "steady" in windows:
                    k0 = int(np.searchsorted(r["time"], steady_from - 1e-12))
                    dw, dref = work[-1] - work[k0], wref[-1] - wref[k0]
                    row["steady.work_rel_error"] = float((dw - dref) / dref)
                    row["steady.power_error_W"] = float((dw - dref) / (stop - steady_from))
                    row["steady.power_ref_W"] = float(dref / (stop - steady_from))
                runs[(scheme, J, h)] = (r, its if scheme not in ALGORITHMS else None)
            rows.append(row)
    orders = {}
    for key in dict.fromkeys((r["scheme"], r["flywheel_inertia"]) for r in rows):
        sel = [r for r in rows if (r["scheme"], r["flywheel_inertia"]) == key and r.get("stable")
               and "runup.speed_rms" in r]
        if len(sel) >= 2:
            orders[f"{key[0]} J_f={key[1]:g}"] = {
                m: observed_order([r["step"] for r in sel], [abs(r.get(m, math.nan)) for r in sel])
                for m in sel[0] if m.startswith(("runup.", "steady.")) and not m.endswith("mean_Nm")}
    windows = (("runup", (0.0, runup_window)), ("steady", (steady_from, stop_time)))
    floor = []
    for h in steps:
        if select is not None and not select("linkage_floor", 0.0, h):
            continue
        say(f"step study: linkage floor, h = {h:g} s")
        lf, _ = _cached(cache, f"linkage_floor_h{h:g}_T{stop_time:g}{tag}",
                        lambda h=h: (linkage_floor(refs[0.0], h, fmu_dir, extra), {}))
        at = _at_step(refs[0.0], h)
        row = {"step": h}
        for w, (lo, hi) in windows:
            row.update({f"{w}.{k}": val for k, val in interface_floor(refs[0.0], h, lo, hi).items()})
            e = window_errors(lf, at, lo, hi)
            row.update({f"{w}.linkage_{k}": e[k] for k in ("torque_rms", "coupler_strain_rms", "rocker_strain_rms")})
        floor.append(row)
    result = {"steps": steps, "stop_time": stop_time, "runup_window": runup_window, "steady_from": steady_from,
              "explicit_flywheel": fly, "internal_step": internal_step, "rows": rows, "orders": orders,
              "interface_floor": floor,
              "reference_seconds": ref_seconds, "references": refs, "runs": runs, "voltage": v}
    if out_dir is not None:
        result["files"] = _write(Path(out_dir), result, show_plot)
    return result


def _write(out_dir: Path, s: dict, show_plot: bool) -> list:

    out_dir.mkdir(parents=True, exist_ok=True)
    table = rows_table(s["rows"], "scheme", text=("scheme", "message"))
    files = [str(write_csv(out_dir / "cosim_step_study.csv", table))]
    fl = s.get("interface_floor") or []
    if fl:
        files.append(str(write_csv(out_dir / "cosim_step_study_interface_floor.csv",
                                   structured({k: [f[k] for f in fl] for k in fl[0]}, first="step"))))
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
        label_axes(a, None, "crank speed [rpm]", legend=7, grid=None)
        a = ax[1, col]
        a.plot(ref["time"][rsel], ref["motor.load_torque"][rsel], "k-", lw=1.5, label="monolithic")
        a.plot(run["time"][sel], run["linkage.crank_torque"][sel], "C0.--", ms=3, lw=0.8, label=method)
        label_axes(a, None, "crank torque [N·m]", legend=7, grid=None)
        a = ax[2, col]
        for name, c in (("coupler_mid_strain", "C0"), ("rocker_mid_strain", "C3")):
            a.plot(ref["time"][rsel], ref[f"linkage.{name}"][rsel] * 1e6, "k-", lw=1.2)
            a.plot(run["time"][sel], run[f"linkage.{name}"][sel] * 1e6, c + ".--", ms=2, lw=0.6,
                   label=f"{name.split('_')[0]} ({method}); black: monolithic")
        label_axes(a, "time [s]", "mid surface strain [µε]", legend=7, grid=None)
    fig.suptitle("Motor as specified (no flywheel), iterative coupling, against the monolithic reference")
    files.append(str(save_figure(fig, out_dir / "cosim_step_study_runup.png", show=show_plot)))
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
    label_axes(ax[0], "crank angle [deg]", "crank speed [rpm]", "speed ripple, last revolution, J_f = 0", 7, None)
    for key in sorted(iterative, key=lambda k: k[2]):
        r, it = runs[key]
        ax[1].plot(r["time"][1:], it, lw=0.8, label=f"{key[0]} h = {key[2]:g} s (mean {it.mean():.2f})")
    ax[1].set_xscale("symlog", linthresh=1e-2)
    label_axes(ax[1], "time [s]", "evaluations per macro step", legend=7, grid=None)
    files.append(str(save_figure(fig, out_dir / "cosim_step_study_ripple_iterations.png", show=show_plot)))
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
            if metric in ("speed_rms", "torque_rms"):
                fl = [f for f in s.get("interface_floor") or [] if f[f"{w}.{metric}"] > 0]
                a.loglog([f["step"] for f in fl], [f[f"{w}.{metric}"] for f in fl], "k:", lw=1.2,
                         label="reference sampled at h, linear in between (J_f = 0)")
            if metric != "speed_rms":
                fl = [f for f in s.get("interface_floor") or [] if f.get(f"{w}.linkage_{metric}", 0) > 0]
                a.loglog([f["step"] for f in fl], [f[f"{w}.linkage_{metric}"] for f in fl], "k--", lw=1.2,
                         label="linkage alone on the reference's speed sampled at h (J_f = 0)")
            label_axes(a, "communication step [s]", label, f"{w} window", 7, "both")
            if metric != "speed_rms":
                a.axhline(1e-3, color="gray", ls=":", lw=0.8)
    fig.suptitle("Coupling error against the monolithic reference (dotted: the 0.1 % target)")
    files.append(str(save_figure(fig, out_dir / "cosim_step_study_error_vs_step.png", show=show_plot)))
    return files
