"""DC motor with gear and optional crank-shaft flywheel: R–L armature, torque constant, inertia, viscous friction.

State z = [i, ω_m, θ] (armature current [A], rotor speed [rad/s], crank angle
[rad]); inputs u = [V, T_load] (terminal voltage [V], load torque at the crank
[N.m]). With an ideal rigid gear of ratio n (ω_crank = ω_m / n, torque × n)
and a flywheel of inertia J_f on the crank (output) shaft, the flywheel turns
with the crank, so it adds J_f / n² to the rotor inertia seen on the motor side:

    L di/dt      = V − R i − k ω_m                    (armature circuit)
    J_m dω_m/dt  = k i − b ω_m − T_load / n          (rotor, J_m = J + J_f / n²)
    dθ/dt        = ω_m / n                            (crank angle)

or, on the crank side, (J n² + J_f) dω/dt = n k i − b n² ω − T_load.
k is both the torque constant [N.m/A] and the back-EMF constant [V.s/rad]
(equal in SI units). The system is linear and time-invariant, so a step of
length h with the inputs held constant (zero-order hold, the co-simulation
convention) is exact: z(t + h) = Φ(h) z(t) + Γ(h) u with
[[Φ, Γ], [0, I]] = expm([[A, B], [0, 0]] h) (Van Loan 1978, Eq. (1.2)); so is
a step with inputs linear in time (below).

Default parameters
------------------
Representative values for a small 24 V permanent-magnet DC gearmotor of the
100 W class (order of magnitude of catalogue data of such motors, not one
specific product), chosen from these design targets:

- nominal voltage 24 V; no-load motor speed ≈ 3000 rpm, hence
  k = 0.0761 V.s/rad (24 V / 315 rad/s);
- gear ratio n = 15, so that the no-load crank speed at 24 V is
  V k / ((k² + R b) n) = 20.947 rad/s = 200.0 rpm (independent of the
  inertias). The four-bar of Table 4 is nearly conservative (mean load torque
  of a few mN.m from material damping), so the mean crank speed stays near
  200 rpm;
- terminal resistance R = 0.6 Ω: the crank speed drops by
  R / (n² (k² + R b)) = 0.46 rad/s per N.m of crank torque (static droop);
- armature inductance L = 0.6 mH (electrical time constant L/R = 1 ms);
- rotor inertia J = 2.0e-5 kg.m² (rotor plus gear input stage; reflected to
  the crank J n² = 4.5e-3 kg.m²);
- viscous friction b = 3.6e-5 N.m.s/rad (no-load current b ω_m / k ≈ 0.15 A);
- no flywheel by default (J_f = 0): the motor as specified. The option
  ``flywheel_inertia`` models a flywheel rigidly fixed to the crank shaft.

Flywheel and the explicit co-simulation
---------------------------------------
The linkage's rigid-body inertia reduced to the crank exceeds the reflected
rotor inertia J n² over part of a revolution. In an explicit co-simulation
(each communication step taken once) the ElasticLinkage FMU estimates the
crank acceleration from the speeds it was handed, so the linkage's inertia
torque reaches the motor one communication step late, and the lumped mass's
lightly damped modes turn that delay into negative damping: the explicit
schemes need a flywheel, :data:`EXPLICIT_COUPLING_FLYWHEEL_INERTIA` (the
measured stability bound and the disc it stands for: docs/physics.md, "The
DC motor and explicit coupling"). The
motor as specified couples with the iterative scheme of harness.coupling
(each macro step retaken from the saved FMU states until speed and torque
agree), the default of ``python -m harness cosim``.

Inputs over a step
------------------
Each input is held over a step (zero-order hold), or, when the master passed
its first time derivative for the step (fmi2SetRealInputDerivatives, the FMU
declares canInterpolateInputs), it is linear over the step,
u(t_k + s) = u_k + u̇_k s. Both are integrated exactly, by the Van Loan block
expm([[A, B, 0], [0, 0, I], [0, 0, 0]] h) = [[Φ, Γ0, Γ1], …]:
z(t + h) = Φ z + Γ0 u + Γ1 u̇ (Van Loan 1978).

Time derivatives of the state at an instant
-------------------------------------------
From the state z and the inputs u, u̇ at that instant (:meth:`DcMotorModel.state_derivatives`):
z' = A z + B u, z'' = A z' + B u̇. On the crank side z' gives the crank acceleration
(J n² + J_f) dω/dt = n k i − b n² ω − T_load: with T_load the linkage's instantaneous crank torque at a
communication point it is the crank's α there, which a master needs for a crank speed resolved within
the step (a cubic Hermite through ω and α at both points; docs/fmi.md, The crank motion within a step).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from scipy.linalg import expm

__all__ = ["DcMotorParameters", "DcMotorModel", "state_matrix", "input_matrix",
           "no_load_crank_speed", "steady_state", "motor_side_inertia", "crank_side_inertia",
           "mechanical_time_constant", "DEFAULT_FLYWHEEL_INERTIA", "EXPLICIT_COUPLING_FLYWHEEL_INERTIA",
           "foh_matrices"]

#: Flywheel on the crank shaft by default [kg.m2]: none, the motor as specified.
DEFAULT_FLYWHEEL_INERTIA = 0.0

#: The flywheel the explicit co-simulation schemes need to stay stable [kg.m2] (module docstring).
EXPLICIT_COUPLING_FLYWHEEL_INERTIA = 0.15


@dataclass(frozen=True)
class DcMotorParameters:
    """Motor and gear data (SI). See the module docstring for the defaults.

    resistance : float  Armature resistance R [Ohm], > 0
    inductance : float  Armature inductance L [H], > 0
    torque_constant : float  k = k_t = k_e [N.m/A = V.s/rad], > 0
    rotor_inertia : float  J, rotor and gear input stage [kg.m2], > 0
    viscous_friction : float  b [N.m.s/rad], >= 0
    gear_ratio : float  n = ω_motor / ω_crank [1], > 0
    flywheel_inertia : float  J_f, flywheel on the crank (output) shaft [kg.m2], >= 0
    """

    resistance: float = 0.6
    inductance: float = 0.6e-3
    torque_constant: float = 0.0761
    rotor_inertia: float = 2.0e-5
    viscous_friction: float = 3.6e-5
    gear_ratio: float = 15.0
    flywheel_inertia: float = DEFAULT_FLYWHEEL_INERTIA

    def __post_init__(self):
        units = {"resistance": "Ohm", "inductance": "H", "torque_constant": "N.m/A",
                 "rotor_inertia": "kg.m2", "viscous_friction": "N.m.s/rad", "gear_ratio": "1",
                 "flywheel_inertia": "kg.m2"}
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{f.name} must be a finite number [{units[f.name]}], got {value!r}")
            if f.name in ("viscous_friction", "flywheel_inertia"):
                if value < 0:
                    raise ValueError(f"{f.name} must be >= 0 [{units[f.name]}], got {value!r}")
            elif value <= 0:
                raise ValueError(f"{f.name} must be > 0 [{units[f.name]}], got {value!r}")


def motor_side_inertia(p: DcMotorParameters) -> float:
    """J_m = J + J_f / n²: rotor and flywheel inertia on the motor shaft [kg.m2]."""
    return p.rotor_inertia + p.flywheel_inertia / (p.gear_ratio * p.gear_ratio)


def crank_side_inertia(p: DcMotorParameters) -> float:
    """J n² + J_f: the drive's inertia reduced to the crank shaft [kg.m2]."""
    return p.rotor_inertia * p.gear_ratio * p.gear_ratio + p.flywheel_inertia


def mechanical_time_constant(p: DcMotorParameters) -> float:
    """J_m R / (k² + R b) [s]: the speed's time constant for L → 0 (unloaded)."""
    k = p.torque_constant
    return motor_side_inertia(p) * p.resistance / (k * k + p.resistance * p.viscous_friction)


def state_matrix(p: DcMotorParameters) -> np.ndarray:
    """A of z' = A z + B u, z = [i, ω_m, θ]; shape (3, 3) [1/s, A.s/rad, ...]."""
    R, L, k, J, b, n = (p.resistance, p.inductance, p.torque_constant, motor_side_inertia(p),
                        p.viscous_friction, p.gear_ratio)
    return np.array([[-R / L, -k / L, 0.0],
                     [k / J, -b / J, 0.0],
                     [0.0, 1.0 / n, 0.0]])


def input_matrix(p: DcMotorParameters) -> np.ndarray:
    """B of z' = A z + B u, u = [V, T_load]; shape (3, 2)."""
    return np.array([[1.0 / p.inductance, 0.0],
                     [0.0, -1.0 / (p.gear_ratio * motor_side_inertia(p))],
                     [0.0, 0.0]])


def foh_matrices(p: DcMotorParameters, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact step with inputs linear over it, u(t + s) = u + u̇ s: (Φ, Γ0, Γ1), shapes (3, 3), (3, 2), (3, 2).

    z(t + h) = Φ z + Γ0 u + Γ1 u̇ from expm([[A, B, 0], [0, 0, I], [0, 0, 0]] h) (Van Loan 1978);
    Φ and Γ0 are the step with inputs held (u̇ = 0). h : float  Step [s], > 0
    """
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"step must be > 0 [s], got {h!r}")
    m = np.zeros((7, 7))
    m[:3, :3] = state_matrix(p)
    m[:3, 3:5] = input_matrix(p)
    m[3:5, 5:] = np.eye(2)
    e = expm(m * h)
    return e[:3, :3], e[:3, 3:5], e[:3, 5:]


def no_load_crank_speed(p: DcMotorParameters, voltage: float) -> float:
    """Steady crank speed at T_load = 0: V k / ((k² + R b) n) [rad/s]."""
    k = p.torque_constant
    return voltage * k / (k * k + p.resistance * p.viscous_friction) / p.gear_ratio


def steady_state(p: DcMotorParameters, voltage: float, load_torque: float) -> tuple[float, float]:
    """Steady (current [A], crank speed [rad/s]) at constant voltage [V] and crank load torque [N.m]."""
    R, k, b, n = p.resistance, p.torque_constant, p.viscous_friction, p.gear_ratio
    t_motor = load_torque / n
    omega_m = (voltage * k - R * t_motor) / (k * k + R * b)
    current = (voltage - k * omega_m) / R
    return current, omega_m / n


class DcMotorModel:
    """The motor as a stepper. state: ndarray shape (3,) = [i [A], ω_m [rad/s], θ_crank [rad]].

    params : DcMotorParameters
    current : float  Initial armature current [A]
    speed : float  Initial crank speed [rad/s]
    angle : float  Initial crank angle [rad]
    """

    def __init__(self, params: DcMotorParameters, current: float = 0.0, speed: float = 0.0,
                 angle: float = 0.0):
        self.params = params
        self.state = np.array([current, speed * params.gear_ratio, angle], dtype=float)
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    # outputs -----------------------------------------------------------
    @property
    def current(self) -> float:
        """Armature current [A]."""
        return float(self.state[0])

    @property
    def speed(self) -> float:
        """Crank speed ω_m / n [rad/s]."""
        return float(self.state[1] / self.params.gear_ratio)

    @property
    def angle(self) -> float:
        """Crank angle [rad] (not wrapped)."""
        return float(self.state[2])

    @property
    def motor_torque(self) -> float:
        """Electromagnetic torque k i on the rotor [N.m] (motor side of the gear)."""
        return float(self.params.torque_constant * self.state[0])

    # stepping ----------------------------------------------------------
    def _matrices(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # a master's steps t_(k+1) - t_k differ in the last bits: keep a few
        if h not in self._cache:
            if len(self._cache) >= 16:
                self._cache.clear()
            self._cache[h] = foh_matrices(self.params, h)
        return self._cache[h]

    def step(self, voltage: float, load_torque: float, h: float, slopes=None) -> None:
        """One exact step of h [s] from voltage [V] and crank load torque [N.m] at its start.

        slopes : (dV/dt [V/s], dT_load/dt [N.m/s]) or None  the inputs are linear over the step
            (first-order hold); None: held constant.
        """
        phi, g0, g1 = self._matrices(h)
        z = phi @ self.state + g0 @ np.array([voltage, load_torque], dtype=float)
        if slopes is not None:
            z = z + g1 @ np.asarray(slopes, dtype=float)
        self.state = z

    def state_derivatives(self, voltage: float, load_torque: float, slopes=None) -> tuple[np.ndarray, np.ndarray]:
        """(z', z'') [A/s, rad/s², rad/s; A/s², rad/s³, rad/s²] of the current state at inputs voltage [V] and
        crank load torque [N.m] with their time derivatives slopes = (dV/dt [V/s], dT_load/dt [N.m/s]) at
        the same instant (None: 0): z' = A z + B u, z'' = A z' + B u̇ (the equations of the module docstring)."""
        A, B = state_matrix(self.params), input_matrix(self.params)
        d1 = A @ self.state + B @ np.array([voltage, load_torque], dtype=float)
        d2 = A @ d1
        if slopes is not None:
            d2 = d2 + B @ np.asarray(slopes, dtype=float)
        return d1, d2

    def advance(self, voltage: float, load_torque: float, h: float, max_step: float, slopes=None) -> int:
        """Advance by h [s] in ceil(h / max_step) equal exact steps; returns their number.

        slopes : as in :meth:`step` (the inputs u + u̇ s over the whole of h). The result does not
        depend on the number of steps beyond rounding (each is exact for held or linear inputs);
        max_step only bounds the step handed to expm.
        """
        if not (max_step > 0 and math.isfinite(max_step)):
            raise ValueError(f"max_step must be > 0 [s], got {max_step!r}")
        n = max(1, math.ceil(h / max_step * (1.0 - 1e-12)))
        dt = h / n
        for j in range(n):
            if slopes is None:
                self.step(voltage, load_torque, dt)
            else:
                s = j * dt
                self.step(voltage + slopes[0] * s, load_torque + slopes[1] * s, dt, slopes)
        return n
