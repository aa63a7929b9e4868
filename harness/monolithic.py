"""Monolithic reference for the motor–linkage co-simulation: one ODE, one process, no FMI.

The DC motor (:mod:`linkdamp.motor`) and the elastic four-bar
(:class:`linkdamp.fourbar.FourBarModel`) are integrated together as one
strongly coupled system with state

    y = [i, ω_m, θ, U, U'],   shape (3 + 2 n_dof,)

(armature current [A], rotor speed [rad/s], crank angle [rad], elastic nodal
displacements and velocities of the linkage):

    L di/dt     = V − R i − k ω_m
    J_m n α     = k i − b ω_m − T(θ, ω, α, U, U') / n     (α = dω/dt, ω = ω_m / n)
    dθ/dt       = ω
    M U'' + C U' + K U = P(θ, ω, α)                      (Eq. (11), crank motion (θ, ω, α))

with J_m = J + J_f / n² the rotor and crank-shaft flywheel inertia on the
motor side (:func:`linkdamp.motor.motor_side_inertia`; the motor parameters
are a :class:`linkdamp.motor.DcMotorParameters`, by default the DcMotor FMU's
defaults, which its table reads from the same dataclass — harness.cosim
builds them from the FMU's modelDescription).

The crank torque T the linkage demands depends on the crank acceleration α
through the inertia loads P: an algebraic loop. At a given state (θ, ω, U,
U') T is *affine* in α (P, the elastic accelerations and the pin force are
linear in the rigid-body accelerations, which are affine in α; C and K do
not depend on α), so it is resolved exactly at every right-hand-side
evaluation: T0 = T(α = 0), T1 = T(α = 1) − T0, then

    α = (k i − b ω_m − T0 / n) / (J_m n + T1 / n).

The combined ODE is integrated with ``scipy.integrate.solve_ivp`` (Radau,
implicit, for the stiff higher elastic modes) at a tight relative tolerance
(harness.cosim_studies.coupling_study recomputes it at a second tolerance, to
show it is converged far below the coupling errors it measures).

Initial state: the motor at rest (i = 0, ω = 0, θ = θ0) and the linkage
undeformed at rest (the quasi-static state of a crank at rest), which is what
the FMUs start from when the motor's initial speed is 0.
"""
from __future__ import annotations

import math
import time as _time

import numpy as np
from scipy.integrate import solve_ivp

from linkdamp.fourbar import OUTPUT_NAMES, FourBarModel, FourBarParameters
from linkdamp.kinematics import CrankMotion
from linkdamp.motor import DcMotorParameters, motor_side_inertia

__all__ = ["MotorLinkageSystem", "simulate_monolithic", "RECORD_NAMES"]

#: Columns of :func:`simulate_monolithic`, named like the co-simulation record
#: ("component.variable" with the FMUs' variable names).
RECORD_NAMES = (("motor.speed", "motor.angle", "motor.current", "motor.motor_torque",
                 "motor.load_torque", "crank_acceleration")
                + tuple(f"linkage.{n}" for n in OUTPUT_NAMES))


class MotorLinkageSystem:
    """The coupled motor + linkage ODE dy/dt = f(t, y).

    motor : DcMotorParameters
    linkage : FourBarParameters
    voltage : float  Constant terminal voltage [V]
    acceleration_loads : bool  True (physical): the crank acceleration α enters the linkage's
        inertia loads. False: the linkage is driven at (θ, ω) with α = 0 in its loads, the
        semantics of an ElasticLinkage that would hold crank_speed over each step without
        acceleration (a diagnostic reference: the limit such a co-simulation would converge to;
        the ElasticLinkage FMU extrapolates the speed, so it converges to the physical one).
    """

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

    @property
    def size(self) -> int:
        """Length of y: 3 + 2 n_dof."""
        return 3 + 2 * self.n_dof

    def initial_state(self, angle: float = 0.0) -> np.ndarray:
        """Motor at rest at crank angle [rad], linkage undeformed at rest; shape (size,)."""
        y = np.zeros(self.size)
        y[2] = angle
        return y

    def torque(self, t: float, theta: float, omega: float, alpha: float, z: np.ndarray) -> float:
        """Crank torque [N.m] for crank state (theta [rad], omega [rad/s], alpha [rad/s²]) and z = [U; U']."""
        return self.linkage.outputs(t, z, CrankMotion(t, theta, omega, alpha))["crank_torque"]

    def crank_acceleration(self, t: float, y: np.ndarray) -> tuple[float, float]:
        """(α [rad/s²], T [N.m]) solving the algebraic loop T = T0 + T1 α exactly at state y (T0, T1
        from the torques at α = 0 and 1, FourBarModel.crank_torques: the state's damping once)."""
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
        # the equations at the resolved α, solved anew: U'' from the line through α = 0 and 1 would
        # carry the stiff directions' K U rounding times α, noise that Radau's difference Jacobian sees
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


def simulate_monolithic(stop_time: float, times=None, *, voltage: float = 24.0,
                        motor: DcMotorParameters | None = None, linkage: FourBarParameters | None = None,
                        rtol: float = 1e-10, atol_scale: float = 1.0, method: str = "Radau",
                        initial_angle: float = 0.0, max_step: float = np.inf,
                        acceleration_loads: bool = True) -> np.ndarray:
    """Integrate the coupled ODE from rest at t = 0 to stop_time [s].

    times : 1-D array [s] or None  Output times (default 1e-3 s spacing); must lie in [0, stop_time]
    rtol : float  solve_ivp relative tolerance; atol_scale multiplies :meth:`MotorLinkageSystem.atol`
    acceleration_loads : see :class:`MotorLinkageSystem` (False: the diagnostic α = 0 reference)
    Returns a structured array: ``time`` then RECORD_NAMES.
    Raises RuntimeError if the integrator fails.
    """
    if not (math.isfinite(stop_time) and stop_time > 0):
        raise ValueError(f"stop_time must be > 0 [s], got {stop_time!r}")
    if times is None:
        n = int(round(stop_time / 1e-3))
        times = np.linspace(0.0, stop_time, n + 1)
    times = np.asarray(times, dtype=float)
    if times.min() < 0 or times.max() > stop_time * (1 + 1e-12):
        raise ValueError("times must lie in [0, stop_time]")
    times = np.minimum(times, stop_time)
    system = MotorLinkageSystem(motor, linkage, voltage, acceleration_loads)
    y0 = system.initial_state(initial_angle)
    t_start = _time.perf_counter()
    sol = solve_ivp(system.rhs, (0.0, stop_time), y0, method=method, t_eval=times, rtol=rtol,
                    atol=system.atol(atol_scale), max_step=max_step)
    if not sol.success:
        raise RuntimeError(f"monolithic reference: solve_ivp ({method}) failed: {sol.message}")
    out = np.empty(times.size, dtype=[("time", float)] + [(n, float) for n in RECORD_NAMES])
    out["time"] = times
    for j in range(times.size):
        rec = system.record(float(times[j]), sol.y[:, j])
        for name in RECORD_NAMES:
            out[name][j] = rec[name]
    simulate_monolithic.last_info = {"n_rhs": system.n_eval, "nfev": int(sol.nfev), "njev": int(sol.njev),
                                     "seconds": _time.perf_counter() - t_start, "method": method,
                                     "rtol": rtol}
    return out


simulate_monolithic.last_info = {}
