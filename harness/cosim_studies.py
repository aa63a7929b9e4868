"""Studies of the motor–linkage co-simulation: coupling error against the step, stability against the flywheel.

(b) :func:`coupling_study`: coupling error against the communication step for each ordering
    (Gauss–Seidel, Jacobi), against the physical monolithic reference (:mod:`harness.monolithic`:
    both models in one ODE, no FMI, the crank acceleration in the linkage's inertia loads resolved
    exactly), with the observed order (least-squares slope of log error against log step), and the
    drift between the crank angle integrated by the motor (``angle``) and by the linkage
    (``crank_angle``).
(c) :func:`flywheel_stability`: the stability of the explicit coupling against the motor's
    crank-shaft flywheel. The ElasticLinkage FMU estimates the crank acceleration from its input
    history, so the linkage's inertia torque reaches the motor one step late; without the flywheel
    the loop diverges.
"""
from __future__ import annotations

import math
import time as _time

import numpy as np

from .fmi import FmiError
from .master import CosimMaster, Progress
from .motor_linkage import RPM, cosimulate, inertia_margin, motor_parameters, motor_physics
from .signals import observed_order

__all__ = ["ALGORITHMS", "DEFAULT_STEPS", "REFERENCES", "coupling_study", "flywheel_stability", "predicted_drift"]

ALGORITHMS = ("gauss-seidel", "jacobi")


DEFAULT_STEPS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3)


REFERENCES = ("physical", "zero_order_hold")


METRICS = ("speed_end", "speed_rms", "torque_rms", "strain_rms")


def _at_step(reference, h: float) -> np.ndarray:
    """Rows of a reference (on the grid of the finest step) at the multiples of h."""
    t = reference["time"]
    idx = np.flatnonzero(np.isclose(np.rint(t / h) * h, t, rtol=0, atol=1e-12))
    if idx.size < 2 or not math.isclose(t[idx[-1]], t[-1], abs_tol=1e-12):
        raise ValueError(f"the step {h!r} s is not on the reference grid")
    return reference[idx]


def _errors(g, ref, torque="linkage.crank_torque") -> dict:
    """Error metrics of a run g against a reference ref on the same times (g's crank torque: `torque`)."""
    e_w = g["motor.speed"] - ref["motor.speed"]
    e_T = g[torque] - ref["motor.load_torque"]
    e_s = g["linkage.coupler_mid_strain"] - ref["linkage.coupler_mid_strain"]
    return {"speed_end": float(abs(e_w[-1])),
            "speed_rms": float(np.sqrt(np.mean(e_w ** 2))),
            "torque_rms": float(np.sqrt(np.mean(e_T ** 2)) / np.sqrt(np.mean(ref["motor.load_torque"] ** 2))),
            "strain_rms": float(np.sqrt(np.mean(e_s ** 2))
                                / np.sqrt(np.mean(ref["linkage.coupler_mid_strain"] ** 2)))}


def predicted_drift(result: np.ndarray, algorithm: str, h: float) -> float:
    """motor.angle − linkage.crank_angle at the end of a run from rest, from the recorded speeds.

    The motor integrates the crank angle exactly; the linkage as Σ (u_k h + α_k h²/2) with the
    speed u_k it was handed and α_k = (u_k − u_(k−1))/h (0 on the first step). With ω_k the
    motor's speed at t_k, the exact integral is the trapezoidal sum − h²/12 (α(t_n) − α(0))
    (α(0) = 0 from rest, α(t_n) ≈ (ω_n − ω_(n−1))/h). Gauss–Seidel hands the linkage
    u_k = ω_(k+1) (the end of its step) and the extrapolation runs further ahead:
    drift = −h (ω_n − (ω_0 + ω_1)/2) − h (ω_n − ω_(n−1))/12, first order. Jacobi hands it
    u_k = ω_k and the extrapolation is second-order accurate: the sums telescope to
    drift = h (ω_n − ω_(n−1)) / 2 − h (ω_n − ω_(n−1))/12 = (5/12) h (ω_n − ω_(n−1))
    ≈ (5/12) h² α(t_n).
    """
    w = result["motor.speed"]
    last = w[-1] - w[-2]
    if algorithm == "gauss-seidel":
        return float(-h * (w[-1] - 0.5 * (w[0] + w[1])) - h * last / 12.0)
    return float(5.0 / 12.0 * h * last)


def coupling_study(fmu_dir=None, steps=DEFAULT_STEPS, algorithms=ALGORITHMS, window: float = 0.1,
                   voltage: float | None = None, references=("physical",), ref_rtol: float = 1e-7,
                   ref_atol_scale: float = 10.0, check_rtol: float | None = 1e-6,
                   check_atol_scale: float = 100.0, parameters: dict | None = None,
                   progress: bool = False, master=CosimMaster) -> dict:
    """Coupling error against communication step, per ordering, against monolithic references.

    references: any of
      "physical"         the motor and the linkage as one physical system (harness.monolithic):
                         the crank acceleration α enters the linkage's inertia loads, the algebraic
                         loop resolved exactly. The ElasticLinkage FMU extrapolates its crank speed
                         with the α estimated from its input history, so the co-simulation
                         converges to it as h → 0: the difference is the coupling error.
      "zero_order_hold"  diagnostic: the same ODE with α left out of the inertia loads (what a
                         linkage holding crank_speed over each step would converge to).
    The motor of the references is the DcMotor FMU's (:func:`motor_physics`, with any
    "motor.<parameter>" of `parameters`); `parameters` also go to every co-simulation.
    Each run is compared with the reference at its own communication points (the reference is
    computed on the grid of the finest step, which holds the others), over [0, window].
    Metrics per run and reference (keys "<reference>.<metric>" in each row):
      speed_end   |ω(window) − ω_ref(window)| [rad/s]
      speed_rms   RMS of ω − ω_ref [rad/s]
      torque_rms  RMS of the crank torque error / RMS of the reference torque [1]
      strain_rms  RMS of the coupler mid strain error / RMS of the reference strain [1]
    and drift_end (motor.angle − linkage.crank_angle at the end [rad]), drift_max (largest
    |·|), drift_predicted (:func:`predicted_drift`: first order for Gauss–Seidel, second order
    for Jacobi).
    Orders: least-squares slope of log(metric) against log(step), per ordering and reference.
    Each reference is recomputed at check_rtol (if given); reference_check holds the change,
    to set against the coupling errors.
    """
    from dataclasses import replace

    from .monolithic import simulate_monolithic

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


def flywheel_stability(fmu_dir=None, flywheel_inertias=(0.0,), steps=DEFAULT_STEPS, algorithms=ALGORITHMS,
                       stop_time: float = 1.0, voltage: float | None = None, progress: bool = False,
                       master=CosimMaster) -> list:
    """Run-ups from rest with the motor's flywheel_inertia set: does the explicit coupling stay stable?

    For each flywheel inertia [kg.m2], ordering and communication step [s], a co-simulation from
    rest to stop_time [s] (1 s: the run-up and about two steady revolutions with the default
    flywheel). Returns one dict per run: flywheel_inertia, algorithm, step,
    drive_over_max_rigid_inertia ((J n² + J_f) / max I(θ)), stable, seconds, and either
    failed_at [s], component and message (a diverging state makes the linkage's integrator fail
    and the FMU refuse the step) or
      max_torque_Nm    largest |crank torque| after 0.1 s
      oscillation_Nm   largest |T_(k+1) − 2 T_k + T_(k−1)| / 4 after 0.1 s: the amplitude of a
                       step-to-step oscillation (for a smooth torque it is h² |T''| / 4, below
                       0.011 N.m at h = 2 ms)
      ripple_percent   speed ripple (max − min) / mean over the last 0.3 s.
    stable: the run reached stop_time with oscillation_Nm below 2 % of the torque swing of the
    rigid linkage at 200 rpm (max − min over θ of T(θ, ω, 0) = 3.09 N.m, so 0.062 N.m);
    a larger value is a burst of the loop (an oscillation that grew before it decayed).
    """
    from linkdamp.fourbar import FourBarModel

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
