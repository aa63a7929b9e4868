"""Signal analysis of recorded runs: crank revolutions, steady state, values against crank angle, orders."""
from __future__ import annotations

import math

import numpy as np

from .motor_linkage import RPM, expected_mean_speed

__all__ = ["last_revolutions", "steady_state", "strains_by_angle", "observed_order"]


def last_revolutions(angle: np.ndarray, revolutions: int = 1) -> slice:
    """Rows of the last `revolutions` whole crank turns (from the last row at angle[-1] − 2π·revolutions or before)."""
    target = angle[-1] - 2.0 * math.pi * revolutions
    if angle[0] > target:
        raise ValueError(f"the run covers {(angle[-1] - angle[0]) / (2 * math.pi):.2f} revolutions, "
                         f"fewer than {revolutions}")
    start = int(np.searchsorted(angle, target, side="right")) - 1
    return slice(max(start, 0), angle.size)


def steady_state(result: np.ndarray, motor: dict, voltage: float, revolutions: int = 1) -> dict:
    """Mean speed (Δθ/Δt), ripple (max − min), current and load of the last `revolutions` crank turns."""
    t = result["time"]
    th = result["motor.angle"]
    w = result["motor.speed"]
    sl = last_revolutions(th, revolutions)
    tt, ww = t[sl], w[sl]
    mean_speed = (th[sl][-1] - th[sl][0]) / (tt[-1] - tt[0])
    torque = result["linkage.crank_torque"][sl]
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


def strains_by_angle(result: np.ndarray, names, revolutions: int = 1, n_points: int = 360,
                     prefix: str = "linkage.") -> dict:
    """The last revolution of `names` against crank angle modulo 2π, linear on n_points angles in
    [0°, 360°): {"angle_deg": grid, name: values}."""
    th = result[f"{prefix}crank_angle"]
    sl = last_revolutions(th, revolutions)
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
