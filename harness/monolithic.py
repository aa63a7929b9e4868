"""Monolithic reference for the motor–linkage co-simulation: one ODE, one process, no FMI.

The DC motor (:mod:`linkdamp.motor`) and the elastic four-bar (:class:`linkdamp.fourbar.FourBarModel`)
as one system with state y = [i, ω_m, θ, U, U'], shape (3 + 2 n_dof,):

    L di/dt = V − R i − k ω_m,   J_m n α = k i − b ω_m − T(θ, ω, α, U, U') / n,   dθ/dt = ω = ω_m / n,
    M U'' + C U' + K U = P(θ, ω, α)                                                 (Eq. (11))

with J_m = J + J_f / n² (:func:`linkdamp.motor.motor_side_inertia`). The crank torque T is affine in
α at a given state, so the algebraic loop is resolved exactly in every right-hand side: with T0 =
T(α = 0) and T1 = T(α = 1) − T0, α = (k i − b ω_m − T0 / n) / (J_m n + T1 / n). Integrated with
solve_ivp's Radau (stiff higher modes) from the motor at rest and the linkage undeformed, what the
FMUs start from.
"""
from __future__ import annotations

import math
import time as _time

import numpy as np
from scipy.integrate import solve_ivp

from linkdamp.fourbar import OUTPUT_NAMES, FourBarModel, FourBarParameters
from linkdamp.kinematics import CrankMotion
from linkdamp.motor import DcMotorParameters, motor_side_inertia

from .results import structured

__all__ = ["MotorLinkageSystem", "simulate_monolithic", "RECORD_NAMES"]

#: Columns of :func:`simulate_monolithic`, named like the co-simulation record.
RECORD_NAMES = (("motor.speed", "motor.angle", "motor.current", "motor.motor_torque",
                 "motor.load_torque", "crank_acceleration")
                + tuple(f"linkage.{n}" for n in OUTPUT_NAMES))


class MotorLinkageSystem:
    """The coupled motor + linkage ODE dy/dt = f(t, y) at a constant voltage [V]. acceleration_loads
    False: α left out of the linkage's inertia loads (the limit of a linkage holding crank_speed over
    each step: a diagnostic reference)."""

    def __init__(self, motor: DcMotorParameters | None = None, linkage: FourBarParameters | None = None,
                 voltage: float = 24.0, acceleration_loads: bool = True):
        self.motor = motor if motor is not None else DcMotorParameters()
        self.linkage = FourBarModel(linkage if linkage is not None else FourBarParameters())
        if not math.isfinite(voltage):
            raise ValueError(f"voltage must be finite [V], got {voltage!r}")
        self.voltage = float(voltage)
        self.acceleration_loads = bool(acceleration_loads)
        self.n_dof = self.linkage.n_dof
        self.n_eval = 0

    def initial_state(self, angle: float = 0.0) -> np.ndarray:
        """Motor at rest at crank angle [rad], linkage undeformed at rest; shape (3 + 2 n_dof,)."""
        y = np.zeros(3 + 2 * self.n_dof)
        y[2] = angle
        return y

    def torque(self, t: float, theta: float, omega: float, alpha: float, z: np.ndarray) -> float:
        """Crank torque [N.m] for crank state (theta [rad], omega [rad/s], alpha [rad/s²]) and z = [U; U']."""
        return self.linkage.outputs(t, z, CrankMotion(t, theta, omega, alpha))["crank_torque"]

    def crank_acceleration(self, t: float, y: np.ndarray) -> tuple[float, float]:
        """(α [rad/s²], T [N.m]) solving the loop T = T0 + T1 α exactly at state y."""
        p = self.motor
        i, wm, th = y[0], y[1], y[2]
        z = y[3:]
        w = wm / p.gear_ratio
        motions = (CrankMotion(t, th, w, 0.0),) + ((CrankMotion(t, th, w, 1.0),) if self.acceleration_loads else ())
        torques = [T for T, _ in self.linkage.crank_torques(t, z, motions)]
        t0 = torques[0]
        t1 = torques[1] - t0 if self.acceleration_loads else 0.0
        n = p.gear_ratio
        alpha = (p.torque_constant * i - p.viscous_friction * wm - t0 / n) / (motor_side_inertia(p) * n + t1 / n)
        return float(alpha), float(t0 + t1 * alpha)

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt, shape (size,)."""
        self.n_eval += 1
        p = self.motor
        n = p.gear_ratio
        alpha, _ = self.crank_acceleration(t, y)
        i, wm, th = y[0], y[1], y[2]
        w = wm / n
        # the equations solved anew at the resolved α (a line through α = 0 and 1 would carry rounding noise)
        dz = self.linkage.rhs(t, y[3:], CrankMotion(t, th, w, alpha if self.acceleration_loads else 0.0))
        out = np.empty_like(y)
        out[0] = (self.voltage - p.resistance * i - p.torque_constant * wm) / p.inductance
        out[1] = alpha * n
        out[2] = w
        out[3:] = dz
        return out

    def record(self, t: float, y: np.ndarray) -> dict:
        """The RECORD_NAMES quantities at (t, y)."""
        p = self.motor
        alpha, torque = self.crank_acceleration(t, y)
        th, w = y[2], y[1] / p.gear_ratio
        motion = CrankMotion(t, th, w, alpha if self.acceleration_loads else 0.0)
        out = {"motor.speed": w, "motor.angle": th, "motor.current": y[0],
               "motor.motor_torque": p.torque_constant * y[0], "motor.load_torque": torque,
               "crank_acceleration": alpha}
        for k, v in self.linkage.outputs(t, y[3:], motion).items():
            out[f"linkage.{k}"] = v
        return out

    def atol(self, scale: float = 1.0) -> np.ndarray:
        """Absolute tolerances per state [A, rad/s, rad, m or rad, m/s or rad/s], times scale."""
        n = self.n_dof
        return scale * np.concatenate(([1e-9, 1e-7, 1e-10], np.full(n, 1e-12), np.full(n, 1e-9)))


def simulate_monolithic(stop_time: float, times, *, voltage: float = 24.0, motor: DcMotorParameters | None = None,
                        rtol: float = 1e-10, atol_scale: float = 1.0, acceleration_loads: bool = True) -> np.ndarray:
    """The coupled ODE from rest at t = 0 to stop_time [s] (Radau at rtol, MotorLinkageSystem.atol ×
    atol_scale), at `times` [s] in [0, stop_time]: ``time`` then RECORD_NAMES."""
    if not (math.isfinite(stop_time) and stop_time > 0):
        raise ValueError(f"stop_time must be > 0 [s], got {stop_time!r}")
    times = np.asarray(times, dtype=float)
    if times.min() < 0 or times.max() > stop_time * (1 + 1e-12):
        raise ValueError("times must lie in [0, stop_time]")
    times = np.minimum(times, stop_time)
    system = MotorLinkageSystem(motor, None, voltage, acceleration_loads)
    t_start = _time.perf_counter()
    sol = solve_ivp(system.rhs, (0.0, stop_time), system.initial_state(), method="Radau", t_eval=times, rtol=rtol,
                    atol=system.atol(atol_scale))
    if not sol.success:
        raise RuntimeError(f"monolithic reference: solve_ivp (Radau) failed: {sol.message}")
    recs = [system.record(float(t), y) for t, y in zip(times, sol.y.T)]
    out = structured({"time": times, **{name: np.array([float(r[name]) for r in recs]) for name in RECORD_NAMES}})
    simulate_monolithic.last_info = {"n_rhs": system.n_eval, "nfev": int(sol.nfev), "njev": int(sol.njev),
                                     "seconds": _time.perf_counter() - t_start, "method": "Radau",
                                     "rtol": rtol}
    return out


simulate_monolithic.last_info = {}
