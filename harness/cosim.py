"""Motor–linkage co-simulation: run-up to 200 rpm and the coupling error against a monolithic reference.

DcMotor.fmu drives ElasticLinkage.fmu through our master (:mod:`harness.master`):

    motor.speed         → linkage.crank_speed   [rad/s]
    linkage.crank_torque → motor.load_torque    [N.m]

(a) Run-up from rest at a constant voltage: speed (and its ripple), current,
    torque and strains against time and against the crank angle; the strains
    of the last revolution against those of the constant-speed run (the
    ElasticLinkage FMU alone, driven at the mean steady speed).
(b) Coupling error against the communication step for each ordering
    (Gauss–Seidel, Jacobi), against the physical monolithic reference
    (:mod:`harness.monolithic`: both models in one ODE, no FMI, the crank
    acceleration in the linkage's inertia loads resolved exactly), with the
    observed order (least-squares slope of log error against log step), and
    the drift between the crank angle integrated by the motor (``angle``) and
    by the linkage (``crank_angle``).
(c) Optionally, the stability of the explicit coupling against the motor's
    crank-shaft flywheel (:func:`flywheel_stability`): the ElasticLinkage FMU
    estimates the crank acceleration from its input history, so the
    linkage's inertia torque reaches the motor one step late; without the
    flywheel the loop diverges.

:func:`run_cosim` writes CSV (``time`` first) and PNG files and returns every
key number in a dict.
"""
from __future__ import annotations

import math
import sys
import time as _time
from pathlib import Path

import numpy as np

from .fmi import Archive, FmiError
from .master import CosimMaster

__all__ = ["run_cosim", "cosimulate", "constant_speed_run", "steady_state", "strains_by_angle",
           "coupling_study", "flywheel_stability", "observed_order", "fmu_paths", "motor_parameters",
           "motor_physics", "expected_mean_speed", "CONNECTIONS", "RECORD"]

ROOT = Path(__file__).resolve().parents[1]
RPM = 30.0 / math.pi  # rpm per rad/s

CONNECTIONS = ("motor.speed -> linkage.crank_speed", "linkage.crank_torque -> motor.load_torque")
LINKAGE_OUTPUTS = ("coupler_mid_strain", "rocker_mid_strain", "coupler_mid_strain_axial",
                   "coupler_mid_strain_bending", "rocker_mid_strain_axial", "rocker_mid_strain_bending",
                   "coupler_mid_deflection", "rocker_mid_deflection", "crank_angle", "rocker_angle",
                   "crank_torque")
RECORD = (("motor.speed", "motor.angle", "motor.current", "motor.motor_torque", "motor.load_torque")
          + tuple(f"linkage.{n}" for n in LINKAGE_OUTPUTS))
ALGORITHMS = ("gauss-seidel", "jacobi")
DEFAULT_STEPS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3)


# --------------------------------------------------------------------------- helpers

def fmu_paths(fmu_dir=None) -> dict[str, Path]:
    """{"motor": DcMotor.fmu, "linkage": ElasticLinkage.fmu} in fmu_dir (default build/fmus)."""
    folder = Path(fmu_dir) if fmu_dir is not None else ROOT / "build" / "fmus"
    paths = {"motor": folder / "DcMotor.fmu", "linkage": folder / "ElasticLinkage.fmu"}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"FMUs not found: {missing}; build them with "
                                f"`python build/build.py --out {folder}`")
    return paths


def motor_parameters(fmu_dir=None) -> dict:
    """The DcMotor FMU's parameter and input start values (its modelDescription) by name."""
    return Archive.load(fmu_paths(fmu_dir)["motor"]).start_values()


def motor_physics(fmu_dir=None):
    """linkdamp.motor.DcMotorParameters from the DcMotor FMU's parameter start values.

    The monolithic reference is built from these, so that it integrates the motor the FMU
    simulates (its defaults come from the same dataclass through linkdamp_fmi.tables).
    """
    from dataclasses import fields

    from linkdamp.motor import DcMotorParameters

    values = motor_parameters(fmu_dir)
    return DcMotorParameters(**{f.name: float(values[f.name]) for f in fields(DcMotorParameters)})


def expected_mean_speed(motor: dict, voltage: float, mean_load_torque: float) -> float:
    """Mean crank speed [rad/s] of the periodic steady state from the motor equations.

    Averaging L di/dt = V − R i − k ω_m and J dω_m/dt = k i − b ω_m − T/n over a
    period (the derivatives average to zero) gives the DC steady state with the
    mean load: ω̄ = (V k − R T̄ / n) / ((k² + R b) n), exactly (the motor is linear).
    """
    R, k, b, n = (motor["resistance"], motor["torque_constant"], motor["viscous_friction"],
                  motor["gear_ratio"])
    return (voltage * k - R * mean_load_torque / n) / ((k * k + R * b) * n)


class _Progress:
    def __init__(self, label: str, enabled: bool):
        self.label, self.enabled, self.last = label, enabled, -1

    def __call__(self, k: int, n: int):
        if not self.enabled:
            return
        pct = (100 * k) // n
        if pct // 10 != self.last // 10 or k == n:
            self.last = pct
            print(f"  {self.label}: {pct:3d} %", file=sys.stderr, flush=True)


def _figure(show_plot: bool, nrows: int, ncols: int = 1, figsize=(9, 6), **kw):
    """(fig, axes as a flat array) from harness.plots (Agg canvas unless show_plot)."""
    from .plots import new_figure

    fig, axes = new_figure(nrows, ncols, figsize=figsize, show=show_plot, **kw)
    return fig, axes.ravel()


def _save(fig, path, show_plot):
    from .plots import save_figure

    return str(save_figure(fig, path, show=show_plot))


# --------------------------------------------------------------------------- runs

def cosimulate(fmu_dir=None, step: float = 5e-4, stop_time: float = 2.0, algorithm: str = "gauss-seidel",
               voltage: float | None = None, parameters: dict | None = None, record=RECORD,
               progress=None) -> np.ndarray:
    """The motor–linkage co-simulation from rest; record as a structured array (``time`` first).

    voltage [V]: the motor's constant supply (default: its nominal start value).
    parameters: extra "component.variable" values (e.g. {"linkage.rocker_height": 0.0025}).
    """
    paths = fmu_paths(fmu_dir)
    values = dict(parameters or {})
    if voltage is not None:
        values["motor.voltage"] = float(voltage)
    with CosimMaster(paths, CONNECTIONS, step, algorithm=algorithm, order=("motor", "linkage"),
                     parameters=values, stop_time=stop_time) as master:
        master.initialize()
        return master.run(stop_time, record=record, progress=progress)


def constant_speed_run(fmu_dir=None, speed: float = 200.0 / RPM, stop_time: float = 0.9,
                       step: float = 5e-4, parameters: dict | None = None, progress=None) -> np.ndarray:
    """ElasticLinkage alone at a constant crank speed [rad/s] (its input held), from its quasi-static start."""
    paths = fmu_paths(fmu_dir)
    values = {"linkage.crank_speed": float(speed), **(parameters or {})}
    record = tuple(f"linkage.{n}" for n in LINKAGE_OUTPUTS)
    with CosimMaster({"linkage": paths["linkage"]}, (), step, parameters=values,
                     stop_time=stop_time) as master:
        master.initialize()
        return master.run(stop_time, record=record, progress=progress)


# --------------------------------------------------------------------------- analysis

def _last_revolutions(angle: np.ndarray, revolutions: int = 1) -> slice:
    """Rows of the last `revolutions` whole crank turns: from the last row with
    angle ≤ angle[-1] − 2π·revolutions to the end."""
    target = angle[-1] - 2.0 * math.pi * revolutions
    if angle[0] > target:
        raise ValueError(f"the run covers {(angle[-1] - angle[0]) / (2 * math.pi):.2f} revolutions, "
                         f"fewer than {revolutions}")
    start = int(np.searchsorted(angle, target, side="right")) - 1
    return slice(max(start, 0), angle.size)


def steady_state(result: np.ndarray, motor: dict, voltage: float, revolutions: int = 1) -> dict:
    """Mean speed, ripple, current and load of the last `revolutions` crank turns of a co-simulation.

    The mean speed is Δθ/Δt of the motor's crank angle over those turns (exact for the
    sampled grid); the ripple is max − min of the sampled speed there.
    """
    t = result["time"]
    th = result["motor.angle"]
    w = result["motor.speed"]
    sl = _last_revolutions(th, revolutions)
    tt, ww = t[sl], w[sl]
    mean_speed = (th[sl][-1] - th[sl][0]) / (tt[-1] - tt[0])
    torque = result["linkage.crank_torque"][sl]
    # time averages by the trapezoidal rule over the window
    mean_torque = float(np.trapezoid(torque, tt) / (tt[-1] - tt[0]))
    mean_current = float(np.trapezoid(result["motor.current"][sl], tt) / (tt[-1] - tt[0]))
    expected = expected_mean_speed(motor, voltage, mean_torque)
    no_load = expected_mean_speed(motor, voltage, 0.0)
    return {
        "window_s": (float(tt[0]), float(tt[-1])),
        "mean_speed_rad_s": float(mean_speed),
        "mean_speed_rpm": float(mean_speed * RPM),
        "speed_min_rpm": float(ww.min() * RPM),
        "speed_max_rpm": float(ww.max() * RPM),
        "ripple_pp_rpm": float((ww.max() - ww.min()) * RPM),
        "ripple_percent": float(100.0 * (ww.max() - ww.min()) / mean_speed),
        "mean_current_A": mean_current,
        "mean_load_torque_Nm": mean_torque,
        "torque_min_Nm": float(torque.min()),
        "torque_max_Nm": float(torque.max()),
        "expected_mean_speed_rpm": float(expected * RPM),
        "no_load_speed_rpm": float(no_load * RPM),
        "mean_speed_vs_expected": float(mean_speed / expected - 1.0),
    }


def inertia_margin(motor: dict) -> dict:
    """The linkage's rigid-body inertia at the crank against the drive's (rotor and flywheel).

    I(θ) = ∂T/∂α of the rigid linkage (linkdamp's rigid inverse dynamics, default Table 4
    linkage, 0.1° grid); drive: J n² + J_f of the motor parameters (dict of the FMU's start
    values). ElasticLinkage estimates α from its input history, so I(θ) α reaches the motor one
    step late; the explicit coupling needs J n² + J_f well above I(θ) (see
    :func:`flywheel_stability` and linkdamp/motor.py for the measured bound).
    """
    from linkdamp.fourbar import FourBarModel

    th = np.radians(np.arange(0.0, 360.0, 0.1))
    inertia = FourBarModel().rigid_inverse_dynamics_torque(th, np.zeros_like(th), np.ones_like(th))
    n = motor["gear_ratio"]
    drive = motor["rotor_inertia"] * n * n + motor["flywheel_inertia"]
    return {"rigid_inertia_min_kgm2": float(inertia.min()), "rigid_inertia_max_kgm2": float(inertia.max()),
            "drive_inertia_at_crank_kgm2": float(drive),
            "drive_over_max_rigid_inertia": float(drive / inertia.max())}


def strains_by_angle(result: np.ndarray, names, revolutions: int = 1, n_points: int = 360,
                     prefix: str = "linkage.") -> dict:
    """The last revolution of `names` against crank angle: {"angle_deg": grid, name: values on it}.

    The crank angle (linkage.crank_angle, unwrapped) is reduced modulo 2π; values are
    interpolated linearly onto n_points angles in [0°, 360°).
    """
    th = result[f"{prefix}crank_angle"]
    sl = _last_revolutions(th, revolutions)
    a = np.mod(th[sl], 2.0 * math.pi)
    order = np.argsort(a, kind="stable")
    a = a[order]
    grid = np.linspace(0.0, 2.0 * math.pi, n_points, endpoint=False)
    out = {"angle_deg": np.degrees(grid)}
    for n in names:
        v = result[f"{prefix}{n}"][sl][order]
        out[n] = np.interp(grid, a, v, period=2.0 * math.pi)
    return out


def observed_order(steps, errors) -> float:
    """Least-squares slope of log(error) against log(step)."""
    steps, errors = np.asarray(steps, float), np.asarray(errors, float)
    ok = errors > 0
    if ok.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(steps[ok]), np.log(errors[ok]), 1)[0])


def _at_step(reference, h: float) -> np.ndarray:
    """Rows of a reference (on the grid of the finest step) at the multiples of h."""
    t = reference["time"]
    idx = np.flatnonzero(np.isclose(np.rint(t / h) * h, t, rtol=0, atol=1e-12))
    if idx.size < 2 or not math.isclose(t[idx[-1]], t[-1], abs_tol=1e-12):
        raise ValueError(f"the step {h!r} s is not on the reference grid")
    return reference[idx]


REFERENCES = ("physical", "zero_order_hold")


def _reference_check(a, b) -> dict:
    """Differences between two monolithic solutions on the same grid (same metrics as the study)."""
    return {
        "speed_rms": float(np.sqrt(np.mean((a["motor.speed"] - b["motor.speed"]) ** 2))),
        "speed_end": float(abs(a["motor.speed"][-1] - b["motor.speed"][-1])),
        "torque_rms": float(np.sqrt(np.mean((a["motor.load_torque"] - b["motor.load_torque"]) ** 2))
                            / np.sqrt(np.mean(b["motor.load_torque"] ** 2))),
        "strain_rms": float(np.sqrt(np.mean((a["linkage.coupler_mid_strain"] - b["linkage.coupler_mid_strain"]) ** 2))
                            / np.sqrt(np.mean(b["linkage.coupler_mid_strain"] ** 2))),
    }


def _errors(g, ref) -> dict:
    """Error metrics of a co-simulation g against a reference ref on the same times."""
    e_w = g["motor.speed"] - ref["motor.speed"]
    e_T = g["linkage.crank_torque"] - ref["motor.load_torque"]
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


METRICS = ("speed_end", "speed_rms", "torque_rms", "strain_rms")


def coupling_study(fmu_dir=None, steps=DEFAULT_STEPS, algorithms=ALGORITHMS, window: float = 0.1,
                   voltage: float | None = None, references=("physical",), ref_rtol: float = 1e-7,
                   ref_atol_scale: float = 10.0, check_rtol: float | None = 1e-6,
                   check_atol_scale: float = 100.0, parameters: dict | None = None,
                   progress: bool = False) -> dict:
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
                            **_reference_check(other, refs[name])}
    rows, runs = [], {}
    for alg in algorithms:
        for h in steps:
            t1 = _time.perf_counter()
            r = cosimulate(fmu_dir, h, window, alg, voltage=v, parameters=parameters,
                           progress=_Progress(f"coupling {alg} h={h:g} s", progress))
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
                       stop_time: float = 1.0, voltage: float | None = None, progress: bool = False) -> list:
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
                                   progress=_Progress(f"stability J_f={fly:g} {alg} h={h:g} s", progress))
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


# --------------------------------------------------------------------------- scenario

def run_cosim(out_dir, voltage: float | None = None, stop_time: float | None = None, step: float = 5e-4,
              algorithm: str = "gauss-seidel", steps=DEFAULT_STEPS, show_plot: bool = False,
              progress: bool = True, short: bool = False, fmu_dir=None,
              error_window: float | None = None, references=("physical",),
              stability_flywheels=None) -> dict:
    """Run-up, coupling study and flywheel stability; CSV and PNG files into out_dir; the key numbers.

    voltage [V]: default the DcMotor's nominal (start value of its input ``voltage``).
    stop_time [s]: run-up length (default 2.0; short 0.9 = about 2.5 revolutions).
    step [s], algorithm: communication step and ordering of the run-up.
    steps: communication steps of the coupling study (default 0.1, 0.2, 0.5, 1, 2 ms, also short).
    error_window [s]: length of the coupling study from rest (default 0.1; short 0.04).
    references: monolithic references of the coupling study (see coupling_study).
    stability_flywheels: flywheel inertias [kg.m2] for :func:`flywheel_stability` over `steps`
        (default (0.0, the FMU's default); short: none).
    short: the reduced form used by the tests.
    """
    from .results import structured, write_csv

    t_all = _time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    motor = motor_parameters(fmu_dir)
    v = float(voltage) if voltage is not None else float(motor["voltage"])
    if stop_time is None:
        stop_time = 0.9 if short else 2.0
    if error_window is None:
        error_window = 0.04 if short else 0.1
    if stability_flywheels is None:
        stability_flywheels = () if short else (0.0, float(motor["flywheel_inertia"]))
    files = []
    say = (lambda msg: print(msg, file=sys.stderr, flush=True)) if progress else (lambda msg: None)

    # (a) run-up ------------------------------------------------------------
    say(f"cosim: run-up from rest at {v:g} V, {algorithm}, h = {step:g} s, to {stop_time:g} s")
    t1 = _time.perf_counter()
    runup = cosimulate(fmu_dir, step, stop_time, algorithm, voltage=v,
                       progress=_Progress("run-up", progress))
    runup_seconds = _time.perf_counter() - t1
    files.append(str(write_csv(out_dir / "cosim_runup.csv", runup)))
    steady = steady_state(runup, motor, v)
    steady.update(inertia_margin(motor))
    say(f"cosim: steady mean speed {steady['mean_speed_rpm']:.3f} rpm, ripple {steady['ripple_pp_rpm']:.3f} rpm")

    const_time = 0.9  # three revolutions at 200 rpm: periodic after about one
    t1 = _time.perf_counter()
    const = constant_speed_run(fmu_dir, steady["mean_speed_rad_s"], const_time, step,
                               progress=_Progress("constant speed", progress))
    const_seconds = _time.perf_counter() - t1
    files.append(str(write_csv(out_dir / "cosim_constant_speed.csv", const)))
    names = ("coupler_mid_strain", "rocker_mid_strain", "crank_torque")
    by_angle_cs = strains_by_angle(runup, names)
    by_angle_c = strains_by_angle(const, names)
    strain_cmp = {}
    for n in names:
        a, b = by_angle_cs[n], by_angle_c[n]
        strain_cmp[n] = {"pp_cosim": float(a.max() - a.min()), "pp_constant_speed": float(b.max() - b.min()),
                         "max_abs_diff": float(np.max(np.abs(a - b))),
                         "max_diff_vs_pp": float(np.max(np.abs(a - b)) / (b.max() - b.min()))}
    angle_table = structured({"crank_angle_deg": by_angle_cs["angle_deg"],
                              **{f"cosim_{n}": by_angle_cs[n] for n in names},
                              **{f"constant_speed_{n}": by_angle_c[n] for n in names}}, first="crank_angle_deg")
    files.append(str(write_csv(out_dir / "cosim_last_revolution_by_angle.csv", angle_table)))
    files += _plot_runup(out_dir, runup, steady, by_angle_cs, by_angle_c, show_plot)

    # (b) coupling error ------------------------------------------------------
    say(f"cosim: coupling study over {error_window:g} s, steps {', '.join(f'{s:g}' for s in steps)} s; "
        "monolithic references (solve_ivp Radau) first")
    ref_kw = ({"ref_rtol": 1e-6, "ref_atol_scale": 100.0, "check_rtol": 1e-5, "check_atol_scale": 1000.0}
              if short else {})
    study = coupling_study(fmu_dir, steps, ALGORITHMS, error_window, voltage=v, progress=False,
                           references=references, **ref_kw)
    table = structured({k: [row[k] for row in study["rows"]] for k in study["rows"][0]}, first="algorithm")
    files.append(str(write_csv(out_dir / "cosim_coupling_error.csv", table)))
    for name, ref in study["references"].items():
        files.append(str(write_csv(out_dir / f"cosim_monolithic_{name}.csv", ref)))
    files += _plot_coupling(out_dir, study, show_plot)
    for row in study["rows"]:
        say(f"  {row['algorithm']:12s} h = {row['step']:.0e} s: "
            + ", ".join(f"{name}: speed rms {row[f'{name}.speed_rms']:.2e} rad/s, strain rms "
                        f"{row[f'{name}.strain_rms']:.2e}" for name in study["references"])
            + f", drift {row['drift_end']:.2e} rad")

    # (c) stability against the flywheel ---------------------------------------
    stability = []
    if stability_flywheels:
        say("cosim: stability of the explicit coupling, flywheel_inertia "
            f"{', '.join(f'{f:g}' for f in stability_flywheels)} kg.m2, run-ups of 1 s")
        stability = flywheel_stability(fmu_dir, stability_flywheels, steps, ALGORITHMS, 1.0, voltage=v,
                                       progress=progress)
        def cell(row, k):  # CSV cells: no commas or newlines in the texts
            value = row.get(k, "" if k in ("message", "component") else math.nan)
            return value.replace(",", ";").replace("\n", " ") if isinstance(value, str) else value

        table = structured({k: [cell(row, k) for row in stability]
                            for k in ("flywheel_inertia", "algorithm", "step", "drive_over_max_rigid_inertia",
                                      "stable", "failed_at", "max_torque_Nm", "oscillation_Nm",
                                      "ripple_percent", "component", "message", "seconds")},
                           first="flywheel_inertia")
        files.append(str(write_csv(out_dir / "cosim_flywheel_stability.csv", table)))
        for row in stability:
            say(f"  J_f = {row['flywheel_inertia']:g} kg.m2 {row['algorithm']:12s} h = {row['step']:.0e} s: "
                + ("stable" if row["stable"] else "UNSTABLE")
                + (f", failed at t = {row['failed_at']:.4f} s" if "failed_at" in row else
                   f", torque oscillation {row['oscillation_Nm']:.2e} N.m"))

    result = {
        "voltage": v,
        "stop_time": stop_time,
        "step": step,
        "algorithm": algorithm,
        "steady": steady,
        "strains_vs_constant_speed": strain_cmp,
        "drift_runup_end_rad": float(runup["motor.angle"][-1] - runup["linkage.crank_angle"][-1]),
        "coupling": {
            "window": error_window,
            "steps": list(study["steps"]),
            "references": list(study["references"]),
            "rows": study["rows"],
            "orders": study["orders"],
            "reference_info": study["reference_info"],
            "reference_check": study["reference_check"],
        },
        "stability": stability,
        "seconds": {"runup": runup_seconds, "constant_speed": const_seconds,
                    "references": {k: v["seconds"] for k, v in study["reference_info"].items()},
                    "coupling_runs": float(sum(r["seconds"] for r in study["rows"])),
                    "stability_runs": float(sum(r["seconds"] for r in stability)),
                    "total": _time.perf_counter() - t_all},
        "files": files,
    }
    result["summary"] = _summary(result)
    return result


def _summary(r: dict) -> str:
    s = r["steady"]
    lines = [f"Run-up at {r['voltage']:g} V ({r['algorithm']}, h = {r['step']:g} s): mean speed over the last "
             f"revolution {s['mean_speed_rpm']:.3f} rpm (motor equations with the mean load "
             f"{s['mean_load_torque_Nm']:.4f} N.m: {s['expected_mean_speed_rpm']:.3f} rpm; no load "
             f"{s['no_load_speed_rpm']:.3f} rpm), ripple {s['ripple_pp_rpm']:.3f} rpm peak-to-peak "
             f"({s['ripple_percent']:.2f} %)."]
    c = r["coupling"]
    for alg, o in c["orders"].items():
        parts = [f"{name}: {o[f'{name}.strain_rms']:.2f} (coupler strain), {o[f'{name}.speed_rms']:.2f} (speed), "
                 f"{o[f'{name}.torque_rms']:.2f} (torque)" for name in c["references"]]
        lines.append(f"{alg}: observed orders against " + "; against ".join(parts) + ".")
    if "physical" in c["references"]:
        finest = [row for row in c["rows"] if row["step"] == min(c["steps"])]
        worst = max(row["physical.strain_rms"] for row in finest)
        lines.append(
            "The ElasticLinkage FMU extrapolates crank_speed over each step with the crank acceleration "
            "estimated from its input history, so the inertia loads of the crank's acceleration enter the "
            "co-simulated linkage and the error against the physical reference shrinks with the step "
            f"(coupler strain RMS {worst:.2%} of the reference at h = {min(c['steps']):g} s).")
    lines.append(
        f"Drive inertia at the crank J n² + J_f = {s['drive_inertia_at_crank_kgm2']:.4g} kg.m², "
        f"{s['drive_over_max_rigid_inertia']:.1f} × the linkage's largest rigid inertia "
        f"(I(θ) = {s['rigid_inertia_min_kgm2']:.1e} … {s['rigid_inertia_max_kgm2']:.1e} kg.m²): the estimated "
        "acceleration reaches the motor one step late, and the flywheel keeps that loop stable.")
    stab = r.get("stability") or []
    for fly in sorted({row["flywheel_inertia"] for row in stab}):
        sel = [row for row in stab if row["flywheel_inertia"] == fly]
        bad = [f"{row['algorithm']} {row['step']:g} s" + (f" (failed at {row['failed_at']:.3f} s)"
                                                          if "failed_at" in row else " (burst)")
               for row in sel if not row["stable"]]
        lines.append(f"flywheel_inertia = {fly:g} kg.m² ({sel[0]['drive_over_max_rigid_inertia']:.1f} × max I): "
                     + (f"unstable in {len(bad)} of {len(sel)} runs: " + ", ".join(bad) if bad
                        else f"stable in all {len(sel)} runs") + ".")
    return "\n".join(lines)


def _plot_runup(out_dir, runup, steady, by_cs, by_c, show_plot):
    files = []
    t = runup["time"]
    fig, ax = _figure(show_plot, 4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, runup["motor.speed"] * RPM)
    ax[0].axhline(steady["mean_speed_rpm"], color="k", lw=0.8, ls="--",
                  label=f"mean of last revolution {steady['mean_speed_rpm']:.2f} rpm")
    ax[0].set_ylabel("crank speed [rpm]")
    ax[0].legend(loc="lower right")
    ax[1].plot(t, runup["motor.current"])
    ax[1].set_ylabel("armature current [A]")
    ax[2].plot(t, runup["linkage.crank_torque"], label="crank torque (linkage)")
    ax[2].set_ylabel("torque at the crank [N·m]")
    ax[2].legend(loc="upper right")
    ax[3].plot(t, runup["linkage.coupler_mid_strain"] * 1e6, label="coupler mid")
    ax[3].plot(t, runup["linkage.rocker_mid_strain"] * 1e6, label="rocker mid")
    ax[3].set_ylabel("surface strain [µε]")
    ax[3].set_xlabel("time [s]")
    ax[3].legend(loc="upper right")
    fig.suptitle("DcMotor + ElasticLinkage: run-up from rest at constant voltage")
    files.append(_save(fig, out_dir / "cosim_runup_time.png", show_plot))

    fig, ax = _figure(show_plot, 3, 1, figsize=(9, 9), sharex=True)
    sl = _last_revolutions(runup["linkage.crank_angle"])
    deg = np.degrees(np.mod(runup["linkage.crank_angle"][sl], 2 * math.pi))
    order = np.argsort(deg)
    ax[0].plot(deg[order], runup["motor.speed"][sl][order] * RPM, ".", ms=2)
    ax[0].set_ylabel("crank speed [rpm]")
    ax[0].set_title("last revolution of the run-up")
    ax[1].plot(by_cs["angle_deg"], by_cs["crank_torque"], label="co-simulation")
    ax[1].plot(by_c["angle_deg"], by_c["crank_torque"], "--", label="constant speed")
    ax[1].set_ylabel("crank torque [N·m]")
    ax[1].legend()
    for n, c in (("coupler_mid_strain", "C0"), ("rocker_mid_strain", "C1")):
        ax[2].plot(by_cs["angle_deg"], by_cs[n] * 1e6, color=c, label=f"{n.split('_')[0]}, co-simulation")
        ax[2].plot(by_c["angle_deg"], by_c[n] * 1e6, "--", color=c, label=f"{n.split('_')[0]}, constant speed")
    ax[2].set_ylabel("mid surface strain [µε]")
    ax[2].set_xlabel("crank angle [deg]")
    ax[2].legend(fontsize=8)
    files.append(_save(fig, out_dir / "cosim_runup_angle.png", show_plot))
    return files


def _plot_coupling(out_dir, study, show_plot):
    refs = list(study["references"])
    fig, ax = _figure(show_plot, 2, 2, figsize=(12, 9))
    styles = {("gauss-seidel", "physical"): "o-", ("jacobi", "physical"): "s-",
              ("gauss-seidel", "zero_order_hold"): "o:", ("jacobi", "zero_order_hold"): "s:"}
    panels = (("speed_rms", "RMS crank speed error [rad/s]"),
              ("torque_rms", "RMS crank torque error / RMS torque [1]"),
              ("strain_rms", "RMS coupler mid strain error / RMS strain [1]"))
    for alg in ALGORITHMS:
        rows = [r for r in study["rows"] if r["algorithm"] == alg]
        if not rows:
            continue
        h = np.array([r["step"] for r in rows])
        o = study["orders"][alg]
        for name in refs:
            for a, (metric, _) in zip(ax, panels):
                a.loglog(h, [r[f"{name}.{metric}"] for r in rows], styles[(alg, name)],
                         label=f"{alg} vs {name} (order {o[f'{name}.{metric}']:.2f})")
        ax[3].loglog(h, [max(r["drift_max"], 1e-18) for r in rows], styles[(alg, "physical")],
                     label=f"{alg} (order {o['drift_max']:.2f})")
    for name, chk in study["reference_check"].items():
        for a, (metric, _) in zip(ax, panels):
            a.axhline(chk[metric], color="gray", lw=0.8, ls="--")
    for a, (_, label) in zip(ax, panels):
        a.set_ylabel(label)
    ax[3].set_ylabel("max |motor.angle − linkage.crank_angle| [rad]")
    from matplotlib.ticker import NullFormatter

    for a in ax:
        a.set_xlabel("communication step [s]")
        a.xaxis.set_minor_formatter(NullFormatter())
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle(f"Coupling error against the monolithic reference, first {study['window']:g} s of the "
                 "run-up (dashed grey: change of the reference under tolerance refinement)")
    return [_save(fig, out_dir / "cosim_coupling_error.png", show_plot)]
