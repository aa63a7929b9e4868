"""Rigid-body kinematics of the crank-rocker four-bar (Sec. 6.2, Table 4).

Conventions (fmu_src/README.md): crank pivot O at the origin, rocker pivot D
at (frame, 0); all angles counterclockwise from +x; crank angle theta, crank
pin A = crank (cos theta, sin theta); coupler A -> B at angle phi3, rocker
D -> B at angle phi4. Open assembly: B on the left of the directed line A -> D
(above the frame line for this mechanism).

Loop closure: crank e(theta) + coupler e(phi3) = frame e_x + rocker e(phi4),
e(a) = (cos a, sin a). Differentiating once and twice and projecting on e(phi4)
and e(phi3) gives the closed forms of `FourBarGeometry.velocities` and
`FourBarGeometry.accelerations` (n(a) = (-sin a, cos a)):

    phi3' = -a w sin(phi4 - theta) / (b sin(phi4 - phi3))
    phi4' =  a w sin(phi3 - theta) / (c sin(phi3 - phi4))

with a, b, c the crank, coupler and rocker lengths and w the crank speed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FourBarGeometry", "CrankMotion", "PolynomialCrankMotion", "quintic_hermite_derivatives"]


def _length(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number > 0 [m], got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be > 0 [m], got {value!r}")
    return v


def _set_finite_floats(motion, names) -> None:
    """Set each named field of a frozen crank motion to its float; ValueError naming a field that is not
    a finite number (bool refused)."""
    for name in names:
        v = getattr(motion, name)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
            raise ValueError(f"crank motion {name} must be a finite number, got {v!r}")
        object.__setattr__(motion, name, float(v))


@dataclass(frozen=True)
class CrankMotion:
    """Prescribed crank motion theta(t) = theta0 + omega0 s + alpha s^2 / 2, s = t - t0.

    t0 [s], theta0 [rad], omega0 [rad/s], alpha [rad/s^2]: finite numbers.
    A model step takes the motion as an input held over the step (the FMU
    extrapolates it from the crank-speed input; a constant-speed run uses one
    motion throughout).
    """

    t0: float = 0.0
    theta0: float = 0.0
    omega0: float = 0.0
    alpha: float = 0.0

    def __post_init__(self):
        t0, theta0, omega0, alpha = self.t0, self.theta0, self.omega0, self.alpha
        if (type(t0) is float and type(theta0) is float and type(omega0) is float and type(alpha) is float
                and math.isfinite(t0 + theta0 + omega0 + alpha)):
            return   # four finite floats (the FMU's case, once per step): nothing to convert
        _set_finite_floats(self, ("t0", "theta0", "omega0", "alpha"))

    def state(self, t: float) -> tuple[float, float, float]:
        """(theta [rad], omega [rad/s], alpha [rad/s^2]) at time t [s]."""
        s = t - self.t0
        return self.theta0 + self.omega0 * s + 0.5 * self.alpha * s * s, self.omega0 + self.alpha * s, self.alpha

    @classmethod
    def of_floats(cls, t0: float, theta0: float, omega0: float, alpha: float) -> "CrankMotion":
        """CrankMotion(t0, theta0, omega0, alpha) of four finite floats that the caller has checked (the FMU's
        per-step motion): the same object, its fields set at once instead of through the frozen dataclass's
        __init__ and the checks of __post_init__ (which such arguments pass unchanged)."""
        motion = _new(cls)
        _set(motion, "__dict__", {"t0": t0, "theta0": theta0, "omega0": omega0, "alpha": alpha})
        return motion


_new, _set = object.__new__, object.__setattr__


@dataclass(frozen=True)
class PolynomialCrankMotion(CrankMotion):
    """theta(t) = theta0 + omega0 s + alpha s^2 / 2 + jerk s^3 / 6 + jerk_rate s^4 / 24 + crackle s^5 / 120
    + pop s^6 / 720, s = t - t0: a crank speed polynomial of degree up to 5 in time (alpha [rad/s^2], jerk
    [rad/s^3], jerk_rate [rad/s^4], crackle [rad/s^5], pop [rad/s^6]: the speed's derivatives of orders
    1 to 5 at t0; finite numbers).

    A subclass, not more fields of CrankMotion: CrankMotion's four-float fast path stays as it is.
    The compiled reduced-model kernel (linkdamp.fourbar.kernel) evaluates this motion with the same
    arithmetic as ``state`` (its crank_at). With jerk = jerk_rate = crackle = pop = 0 ``state`` is
    CrankMotion's, bit for bit (the CrankMotion of the same four numbers); with crackle = pop = 0 it is
    the cubic speed's arithmetic, as before those two terms existed.

    The FMU's crank_speed input with its time derivatives of orders 1 to 5 at t0
    (fmi2SetRealInputDerivatives) is this motion: omega0, alpha, jerk, jerk_rate, crackle, pop are the
    Taylor coefficients times 0!, 1!, ..., 5! (:meth:`from_speed_derivatives`).
    """

    jerk: float = 0.0
    jerk_rate: float = 0.0
    crackle: float = 0.0
    pop: float = 0.0

    def __post_init__(self):
        super().__post_init__()
        _set_finite_floats(self, ("jerk", "jerk_rate", "crackle", "pop"))

    @classmethod
    def hermite(cls, t0: float, theta0: float, h: float, omega0: float, omega1: float, alpha0: float,
                alpha1: float) -> "PolynomialCrankMotion":
        """The cubic Hermite crank speed over [t0, t0 + h] [s]: omega0, alpha0 at t0 and omega1, alpha1 at
        t0 + h [rad/s, rad/s^2]; theta0 [rad] at t0. Its angle advance over the step is
        h (omega0 + omega1) / 2 + h^2 (alpha0 - alpha1) / 12 (the corrected trapezoidal rule, exact for it)."""
        _check_step(h)
        d = (omega1 - omega0) / h
        c2 = (3.0 * d - 2.0 * alpha0 - alpha1) / h          # omega = omega0 + alpha0 s + c2 s^2 + c3 s^3
        c3 = (alpha0 + alpha1 - 2.0 * d) / (h * h)
        return cls(t0, theta0, omega0, alpha0, 2.0 * c2, 6.0 * c3)

    @classmethod
    def quintic(cls, t0: float, theta0: float, h: float, start, end) -> "PolynomialCrankMotion":
        """The quintic Hermite crank speed over [t0, t0 + h] [s] through start = (omega, alpha, d alpha/dt)
        at t0 and end = the same at t0 + h [rad/s, rad/s^2, rad/s^3]; theta0 [rad] at t0
        (quintic_hermite_derivatives)."""
        return cls(t0, theta0, float(start[0]), *quintic_hermite_derivatives(h, start, end))

    @classmethod
    def from_speed_derivatives(cls, t0: float, theta0: float, omega0: float,
                               derivatives) -> "CrankMotion | PolynomialCrankMotion":
        """The crank motion whose speed is the Taylor polynomial at t0 [s] of omega0 [rad/s] and its time
        derivatives ``derivatives`` = (d omega/dt [rad/s^2], d2 omega/dt2 [rad/s^3], ..., d5 omega/dt5
        [rad/s^6]), any missing or None taken as 0: omega(t) = omega0 + sum_n derivatives[n-1] s^n / n!,
        s = t - t0; theta0 [rad] at t0. Without a derivative of order 2 or higher, the CrankMotion of (t0,
        theta0, omega0, alpha): the same object a linear speed always was."""
        d = tuple(derivatives)
        if len(d) > 5:
            raise ValueError(f"crank speed derivatives of orders 1 to 5 only, got {len(d)}")
        d += (None,) * (5 - len(d))
        alpha, jerk, rate, crackle, pop = (0.0 if v is None else v for v in d)
        if all(v is None for v in d[1:]):
            return CrankMotion(t0, theta0, omega0, alpha)
        return cls(t0, theta0, omega0, alpha, jerk, rate, crackle, pop)

    def angle_after(self, s: float) -> float:
        """theta [rad] s [s] after t0, the polynomial's own arithmetic (the cubic's without orders 4 and 5);
        ElasticLinkage's angle at the end of a step of length s, which it takes from s itself, not from
        (t0 + s) - t0."""
        a, j, q, c, p = self.alpha, self.jerk, self.jerk_rate, self.crackle, self.pop
        if c == 0.0 and p == 0.0:
            return self.theta0 + s * (self.omega0 + s * (0.5 * a + s * (j / 6.0 + s * q / 24.0)))
        return self.theta0 + s * (self.omega0 + s * (0.5 * a + s * (j / 6.0 + s * (q / 24.0 + s * (
            c / 120.0 + s * p / 720.0)))))

    def state(self, t: float) -> tuple[float, float, float]:
        """(theta [rad], omega [rad/s], alpha [rad/s^2]) at time t [s]."""
        s = t - self.t0
        a, j, q, c, p = self.alpha, self.jerk, self.jerk_rate, self.crackle, self.pop
        if c == 0.0 and p == 0.0:
            if j == 0.0 and q == 0.0:   # CrankMotion's arithmetic (and the compiled kernel's), bit for bit
                return self.theta0 + self.omega0 * s + 0.5 * a * s * s, self.omega0 + a * s, a
            return (self.angle_after(s), self.omega0 + s * (a + s * (0.5 * j + s * q / 6.0)),
                    a + s * (j + 0.5 * s * q))
        return (self.angle_after(s),
                self.omega0 + s * (a + s * (0.5 * j + s * (q / 6.0 + s * (c / 24.0 + s * p / 120.0)))),
                a + s * (j + s * (0.5 * q + s * (c / 6.0 + s * p / 24.0))))


def _check_step(h) -> None:
    if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
        raise ValueError(f"the Hermite step h must be > 0 [s], got {h!r}")


def quintic_hermite_derivatives(h: float, start, end) -> tuple[float, float, float, float, float]:
    """(y', y'', y''', y'''', y''''') at the start of [t, t + h] [s] of the quintic Hermite through start =
    (y, y', y'') at t and end = (y, y', y'') at t + h: its Taylor polynomial at t, y(t + s) = sum_n
    y^(n) s^n / n!. With a, b, c what the quadratic Taylor polynomial of the start misses of y, y', y''
    at the end, y(t + s) = y0 + y0' s + y0'' s^2 / 2 + c3 s^3 + c4 s^4 + c5 s^5 with
    c3 = 10 a / h^3 - 4 b / h^2 + c / (2 h), c4 = -15 a / h^4 + 7 b / h^3 - c / h^2,
    c5 = 6 a / h^5 - 3 b / h^4 + c / (2 h^3) (the three end conditions, solved)."""
    _check_step(h)
    y0, d0, e0 = (float(v) for v in start)
    y1, d1, e1 = (float(v) for v in end)
    a = y1 - (y0 + h * (d0 + 0.5 * h * e0))
    b = d1 - (d0 + h * e0)
    c = e1 - e0
    h2 = h * h
    c3 = (10.0 * a / h - 4.0 * b + 0.5 * h * c) / h2
    c4 = (-15.0 * a / h + 7.0 * b - h * c) / (h2 * h)
    c5 = (6.0 * a / h - 3.0 * b + 0.5 * h * c) / (h2 * h2)
    return d0, e0, 6.0 * c3, 24.0 * c4, 120.0 * c5


@dataclass(frozen=True)
class FourBarGeometry:
    """Grashof crank-rocker with a fully rotating crank (Table 4 by default).

    crank a [m], frame d [m], coupler b [m], rocker c [m]. Raises ValueError
    unless all are finite and > 0, the crank is the shortest link and
    s + l <= p + q (Grashof). At s + l = p + q (change point) the mechanism
    folds flat once per revolution and phi3', phi4' are singular there.
    """

    crank: float = 0.065
    frame: float = 0.360
    coupler: float = 0.336
    rocker: float = 0.270

    def __post_init__(self):
        for name in ("crank", "frame", "coupler", "rocker"):
            object.__setattr__(self, name, _length(getattr(self, name), name))
        lengths = {"crank": self.crank, "frame": self.frame,
                   "coupler": self.coupler, "rocker": self.rocker}
        desc = ", ".join(f"{k} = {v!r} m" for k, v in lengths.items())
        shortest = min(lengths, key=lengths.get)
        if self.crank > min(self.frame, self.coupler, self.rocker):
            raise ValueError(
                f"crank must be the shortest link of a crank-rocker, got {desc} "
                f"(shortest is the {shortest})")
        vals = sorted(lengths.values())
        s, p, q, l = vals
        if s + l > p + q * (1.0 + 1e-12):
            raise ValueError(
                f"Grashof condition s + l <= p + q violated ({s!r} + {l!r} = {s + l!r} > "
                f"{p!r} + {q!r} = {p + q!r}): the crank cannot turn fully, got {desc}")

    # --------------------------------------------------------------- positions
    def positions(self, theta):
        """Open assembly at crank angle theta [rad] (float or ndarray, shape (...)).

        Returns (A, B, phi3, phi4): crank pin A and joint B [m], shape (..., 2),
        coupler angle phi3 and rocker angle phi4 [rad], shape (...), in (-pi, pi].
        """
        th = np.asarray(theta, dtype=float)
        a, b, c, d = self.crank, self.coupler, self.rocker, self.frame
        ax, ay = a * np.cos(th), a * np.sin(th)
        # Vector A -> D, its length f and direction.
        dx, dy = d - ax, -ay
        f2 = dx * dx + dy * dy
        f = np.sqrt(f2)
        # Angle at A between A->D and A->B (law of cosines), B on the left of A->D.
        cos_beta = (b * b + f2 - c * c) / (2.0 * b * f)
        if np.any(np.abs(cos_beta) > 1.0 + 1e-12):
            raise ValueError(f"four-bar cannot be assembled at theta = {theta!r} rad")
        beta = np.arccos(np.clip(cos_beta, -1.0, 1.0))
        phi3 = np.arctan2(dy, dx) + beta
        bx, by = ax + b * np.cos(phi3), ay + b * np.sin(phi3)
        phi4 = np.arctan2(by, bx - d)
        phi3 = np.arctan2(np.sin(phi3), np.cos(phi3))  # wrap to (-pi, pi]
        A = np.stack((ax, ay), axis=-1)
        B = np.stack((bx, by), axis=-1)
        return A, B, phi3, phi4

    def angles(self, theta):
        """(phi3, phi4) [rad] at crank angle theta [rad]; shapes (...)."""
        _, _, phi3, phi4 = self.positions(theta)
        return phi3, phi4

    # -------------------------------------------------------------- velocities
    def velocities(self, theta, omega):
        """(phi3', phi4') [rad/s] for crank angle theta [rad] and speed omega [rad/s]; shapes (...)."""
        th = np.asarray(theta, dtype=float)
        w = np.asarray(omega, dtype=float)
        phi3, phi4 = self.angles(th)
        return self._velocities(th, w, phi3, phi4)

    def _velocities(self, th, w, phi3, phi4):
        a, b, c = self.crank, self.coupler, self.rocker
        s34 = np.sin(phi4 - phi3)
        w3 = -a * w * np.sin(phi4 - th) / (b * s34)
        w4 = -a * w * np.sin(phi3 - th) / (c * s34)
        return w3, w4

    # ----------------------------------------------------------- accelerations
    def accelerations(self, theta, omega, alpha):
        """(phi3'', phi4'') [rad/s^2] for theta [rad], omega [rad/s], alpha [rad/s^2]; shapes (...)."""
        th = np.asarray(theta, dtype=float)
        w = np.asarray(omega, dtype=float)
        al = np.asarray(alpha, dtype=float)
        phi3, phi4 = self.angles(th)
        w3, w4 = self._velocities(th, w, phi3, phi4)
        return self._accelerations(th, w, al, phi3, phi4, w3, w4)

    def _accelerations(self, th, w, al, phi3, phi4, w3, w4):
        a, b, c = self.crank, self.coupler, self.rocker
        # Second derivative of the loop: a(al n2 - w^2 e2) + b(a3 n3 - w3^2 e3) = c(a4 n4 - w4^2 e4).
        # Project on e4 (n4.e4 = 0) and on e3 (n3.e3 = 0); n_i.e_j = sin(phi_j - phi_i).
        s34 = np.sin(phi4 - phi3)
        c34 = np.cos(phi4 - phi3)
        a3 = (a * w * w * np.cos(th - phi4) - a * al * np.sin(phi4 - th)
              + b * w3 * w3 * c34 - c * w4 * w4) / (b * s34)
        a4 = (a * al * np.sin(phi3 - th) - a * w * w * np.cos(th - phi3)
              - b * w3 * w3 + c * w4 * w4 * c34) / (-c * s34)
        return a3, a4

    # ------------------------------------------------------------ all at once
    def state(self, theta, omega, alpha):
        """Positions, velocities and accelerations at once (one position solve).

        Returns a dict of arrays: A, B [m] (..., 2); phi3, phi4 [rad];
        w3, w4 [rad/s]; a3, a4 [rad/s^2]; vA, vB [m/s] (..., 2);
        aA, aB [m/s^2] (..., 2).
        """
        if np.ndim(theta) == 0 and np.ndim(omega) == 0 and np.ndim(alpha) == 0:
            return self._state_scalar(float(theta), float(omega), float(alpha))
        th = np.asarray(theta, dtype=float)
        w = np.asarray(omega, dtype=float)
        al = np.asarray(alpha, dtype=float)
        A, B, phi3, phi4 = self.positions(th)
        w3, w4 = self._velocities(th, w, phi3, phi4)
        a3, a4 = self._accelerations(th, w, al, phi3, phi4, w3, w4)
        a, c = self.crank, self.rocker
        e2 = np.stack((np.cos(th), np.sin(th)), axis=-1)
        n2 = np.stack((-np.sin(th), np.cos(th)), axis=-1)
        e4 = np.stack((np.cos(phi4), np.sin(phi4)), axis=-1)
        n4 = np.stack((-np.sin(phi4), np.cos(phi4)), axis=-1)
        w_, al_, w4_, a4_ = (np.asarray(x)[..., None] for x in (w, al, w4, a4))
        vA = a * w_ * n2
        aA = a * (al_ * n2 - w_ * w_ * e2)
        vB = c * w4_ * n4
        aB = c * (a4_ * n4 - w4_ * w4_ * e4)
        return {"A": A, "B": B, "phi3": phi3, "phi4": phi4, "w3": w3, "w4": w4,
                "a3": a3, "a4": a4, "vA": vA, "vB": vB, "aA": aA, "aB": aB}

    def _state_scalar(self, th: float, w: float, al: float) -> dict:
        """:meth:`state` for scalars with the math module (the same formulas, ~20x less overhead)."""
        a, b, c, d = self.crank, self.coupler, self.rocker, self.frame
        ct, st = math.cos(th), math.sin(th)
        ax, ay = a * ct, a * st
        dx, dy = d - ax, -ay
        f2 = dx * dx + dy * dy
        f = math.sqrt(f2)
        cos_beta = (b * b + f2 - c * c) / (2.0 * b * f)
        if abs(cos_beta) > 1.0 + 1e-12:
            raise ValueError(f"four-bar cannot be assembled at theta = {th!r} rad")
        phi3 = math.atan2(dy, dx) + math.acos(max(-1.0, min(1.0, cos_beta)))
        c3, s3 = math.cos(phi3), math.sin(phi3)
        bx, by = ax + b * c3, ay + b * s3
        phi4 = math.atan2(by, bx - d)
        phi3 = math.atan2(s3, c3)
        c4, s4 = math.cos(phi4), math.sin(phi4)
        s34 = math.sin(phi4 - phi3)
        c34 = math.cos(phi4 - phi3)
        w3 = -a * w * math.sin(phi4 - th) / (b * s34)
        w4 = -a * w * math.sin(phi3 - th) / (c * s34)
        a3 = (a * w * w * math.cos(th - phi4) - a * al * math.sin(phi4 - th)
              + b * w3 * w3 * c34 - c * w4 * w4) / (b * s34)
        a4 = (a * al * math.sin(phi3 - th) - a * w * w * math.cos(th - phi3)
              - b * w3 * w3 + c * w4 * w4 * c34) / (-c * s34)
        return {"A": np.array([ax, ay]), "B": np.array([bx, by]), "phi3": phi3, "phi4": phi4,
                "w3": w3, "w4": w4, "a3": a3, "a4": a4,
                "vA": np.array([-a * w * st, a * w * ct]), "vB": np.array([-c * w4 * s4, c * w4 * c4]),
                "aA": np.array([a * (-al * st - w * w * ct), a * (al * ct - w * w * st)]),
                "aB": np.array([c * (-a4 * s4 - w4 * w4 * c4), c * (a4 * c4 - w4 * w4 * s4)])}

    def loop_closure_error(self, theta):
        """|A + coupler e(phi3) - D - rocker e(phi4)| [m] at theta [rad]; shape (...)."""
        A, _, phi3, phi4 = self.positions(theta)
        rx = A[..., 0] + self.coupler * np.cos(phi3) - self.frame - self.rocker * np.cos(phi4)
        ry = A[..., 1] + self.coupler * np.sin(phi3) - self.rocker * np.sin(phi4)
        return np.hypot(rx, ry)
