"""Sec. 4, Eq. (12)-(16): exponential step of M u'' + C u' + K u = p with the nonlinear iteration.

With Z = [U; U'] Eq. (11) reads Z' = F Z + G P (Eq. (12)),

    F = [[0, I], [-M^-1 K, -M^-1 C]],    G P = [0; M^-1 P]   (:func:`first_order`),

and with F, G, P frozen over [t0, t0 + dt] the step is exact (Eq. (14)).
It is taken in increment form, Z(t0 + dt) = Z0 + Gamma (F Z0 + G P) with
Gamma = int_0^dt e^(F t) dt (equal to e^(F dt) Z0 + Gamma G P since
e^(F dt) = I + Gamma F): its rounding scales with dZ/dt, so a static
equilibrium stays put. Gamma comes from the Padé exponential of Van Loan's
augmented matrix (:func:`linkdamp.pade.expm_and_integral`) and serves any
load, so steps that see the same (dt, M, C, K) share one exponential; a
reused exponential gives bit for bit the result of a recomputed one, and the
integrator has no state that changes results.

The iteration of Sec. 4 steps (1)-(3), Eq. (15)/(16) (fmu_src/README.md):
pass 1 freezes the matrices at (t0 + dt/2, Z0), pass k >= 2 at
(t0 + dt/2, (Z0 + Z_(k-1))/2), every pass re-takes the step from Z0, until

    ||Z_k - Z_(k-1)||_inf <= tol * max(||Z_k||_inf, ||Z0||_inf).

``iteration="exponential"`` (the paper's algorithm, the accuracy
reference) computes a new exponential in each pass. ``iteration="forcing"``
keeps the exponential of pass 1 and moves the change of C and K since pass 1
into the load, P - dC U' - dK U at the pass's estimate: the same fixed point
to O(dt^2 dC), at one exponential per step. A system with
``state_dependent = False`` takes one pass.

F is balanced by an exact power-of-two diagonal similarity before the
exponential: it mixes [m], [rad] and their rates, and its infinity norm can
exceed its spectral radius by orders of magnitude, which would cost extra
squarings of Sec. 5 step (5) and their rounding.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.linalg

from .pade import DEFAULT_PADE_DELTA, StepIntegral, pade_order

__all__ = ["SecondOrderSystem", "StepResult", "ExponentialIntegrator", "FirstOrderForm", "first_order",
           "ITERATIONS", "iterate_passes", "PassFailure"]


class SecondOrderSystem(Protocol):
    """M u'' + C u' + K u = p, the shared interface of fmu_src/README.md."""

    n_dof: int
    state_dependent: bool

    def matrices(self, t: float, u: np.ndarray, udot: np.ndarray, inputs=None):
        """(M, C, K, p): shapes (n_dof, n_dof) x3 and (n_dof,), at time t [s], state (u, udot)
        and the inputs held over the step (model-specific; None: the model's default)."""


ITERATIONS = ("exponential", "forcing")

_GEBAL = scipy.linalg.get_lapack_funcs("gebal", (np.zeros((1, 1)),))


def _finite(*arrays) -> bool:
    """True if every entry of the arrays is finite: a finite sum proves it (NaN and inf propagate
    through it); a non-finite sum is checked entry by entry (it may be an overflow of the sum)."""
    return all(math.isfinite(float(np.add.reduce(a, axis=None))) or bool(np.isfinite(a).all())
               for a in arrays)


def step_arguments(z0, size: int, t0: float, dt: float):
    """(z0 as a float array, dt as a float, ||z0||_inf) of a step from t0 [s] by dt [s]; ValueError
    naming the argument when z0 is not finite of shape (size,), t0 is not finite or dt is not > 0."""
    z0 = np.asarray(z0, dtype=float)
    if z0.shape != (size,):
        raise ValueError(f"z0 must have shape ({size},), got {z0.shape}")
    norm0 = float(np.max(np.abs(z0)))      # NaN or inf if any entry is
    if not math.isfinite(norm0):
        raise ValueError("z0 must be finite, got NaN or infinite entries")
    if not math.isfinite(t0):
        raise ValueError(f"t0 must be finite [s], got {t0!r}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be > 0 [s], got {dt!r}")
    return z0, float(dt), norm0


def pass_change(z: np.ndarray, z_prev: np.ndarray, norm0: float) -> float:
    """Relative change of a pass, ||z - z_prev||_inf / max(||z||_inf, norm0) [1] (Sec. 4 step (3))."""
    scale = max(float(np.max(np.abs(z))), norm0)
    diff = float(np.max(np.abs(z - z_prev)))
    return diff / scale if scale > 0.0 else (0.0 if diff == 0.0 else math.inf)


class PassFailure(Exception):
    """A pass that cannot be taken (e.g. non-finite matrices from the system); its message ends the step."""


def iterate_passes(matrices, advance, z0: np.ndarray, t0: float, dt: float, norm0: float, tol: float,
                   max_passes: int, lti: bool) -> StepResult:
    """Sec. 4 steps (1)-(3), Eq. (15)/(16): pass k freezes the matrices at (t0 + dt/2, z_est),
    mats = matrices(k, t_mid, z_est) (z_est = z0 in pass 1, then (z0 + z_(k-1)) / 2), and re-takes
    the step from z0, z = advance(k, mats, z_est), until the relative change meets tol.

    matrices may raise PassFailure (its message ends the step; other exceptions propagate);
    advance may raise LinAlgError, FloatingPointError or ValueError (a failed exponential).
    lti: True (one pass), False, or a function of no arguments asked after pass 1 (a linear system whose
    step reuses an earlier exponential iterates: linkdamp.fourbar.reduced.ReducedIntegrator).
    """
    t_mid = t0 + 0.5 * dt
    z_est, z_prev, change = z0, None, math.nan
    z = z0.copy()
    for k in range(1, max_passes + 1):
        try:
            mats = matrices(k, t_mid, z_est)
        except PassFailure as exc:
            return StepResult(z, k, False, change, str(exc))
        try:
            z = advance(k, mats, z_est)
        except (np.linalg.LinAlgError, FloatingPointError, ValueError) as exc:
            return StepResult(z, k, False, change, f"matrix exponential failed at t = {t_mid!r} s "
                              f"(pass {k}): {exc}")
        if not _finite(z):
            return StepResult(z, k, False, change, f"non-finite state at t = {t0 + dt!r} s (pass {k})")
        if lti is True or (lti is not False and lti()):
            return StepResult(z, 1, True, 0.0, "LTI system: one pass")
        if z_prev is not None:
            change = pass_change(z, z_prev, norm0)
            if change <= tol:
                return StepResult(z, k, True, change, f"converged in {k} passes")
        z_prev = z
        z_est = 0.5 * (z0 + z)
    return StepResult(z, max_passes, False, change, not_converged(max_passes, change, tol))


def not_converged(max_passes: int, change: float, tol: float) -> str:
    """The message of a step whose passes did not meet tol."""
    if max_passes == 1:
        return ("not converged: max_passes = 1, a state-dependent system needs >= 2 passes "
                "to measure the change")
    return f"not converged in {max_passes} passes: relative change {change:.3g} > tol {tol:.3g}"


def first_order(M, C, K, p):
    """Eq. (12): (F, G P) of Z' = F Z + G P from (M, C, K, p); shapes (2n, 2n), (2n,).

    Raises FloatingPointError if M^-1 [K, C, p] is not finite (singular or ill-conditioned M).
    """
    n = M.shape[0]
    sol = np.linalg.solve(M, np.column_stack((K, C, p)))
    if not np.all(np.isfinite(sol)):
        raise FloatingPointError("non-finite M^-1 [K, C, p] (ill-conditioned M?)")
    F = np.zeros((2 * n, 2 * n))
    F[:n, n:] = np.eye(n)
    F[n:] = -sol[:, :2 * n]
    return F, np.concatenate((np.zeros(n), sol[:, 2 * n]))


def _state_matrix(m_inv, C, K) -> np.ndarray:
    """F of Eq. (12) from M^-1, C, K (raises FloatingPointError if not finite)."""
    n = m_inv.shape[0]
    F = np.zeros((2 * n, 2 * n))
    F[:n, n:] = np.eye(n)
    F[n:, :n] = -(m_inv @ K)
    F[n:, n:] = -(m_inv @ C)
    if not _finite(F):
        raise FloatingPointError("non-finite M^-1 K or M^-1 C (ill-conditioned M?)")
    return F


class FirstOrderForm:
    """Eq. (12) of a SecondOrderSystem as an ODE Z' = f(t, Z) for other solvers (scipy solve_ivp).

    Mixed into the models: ``rhs`` and ``jacobian`` from ``matrices``.
    """

    def rhs(self, t: float, z: np.ndarray, inputs=None) -> np.ndarray:
        """dZ/dt = [U'; M^-1 (p - C U' - K U)] with the matrices at (t, Z), shape (2 n_dof,)."""
        n = self.n_dof
        z = np.asarray(z, dtype=float)
        M, C, K, p = self.matrices(t, z[:n], z[n:], inputs)
        return np.concatenate((z[n:], np.linalg.solve(M, p - C @ z[n:] - K @ z[:n])))

    def jacobian(self, t: float, z: np.ndarray, inputs=None) -> np.ndarray:
        """F of Eq. (12) with the matrices frozen at (t, Z), shape (2 n_dof, 2 n_dof) [1/s].

        Omits the derivatives of C and K with respect to Z (an approximate
        Jacobian for the Newton iterations of implicit solvers; it does not
        change their solution).
        """
        n = self.n_dof
        z = np.asarray(z, dtype=float)
        return first_order(*self.matrices(t, z[:n], z[n:], inputs))[0]


@dataclass(frozen=True)
class StepResult:
    """Outcome of one step.

    z : ndarray, shape (2 n_dof,)  End state [u; udot] (last pass; may be non-finite on failure).
    passes : int  Passes taken.
    converged : bool  True when the relative change met tol (always for an LTI system).
    change : float  Last relative change ||z_k - z_{k-1}||_inf / max(||z_k||_inf, ||z0||_inf) [1]
        (0.0 for an LTI system; nan when it could not be measured).
    message : str  Human-readable status.
    """

    z: np.ndarray
    passes: int
    converged: bool
    change: float
    message: str


def _positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


class _Exponential:
    """(dt, M, C, K) and their (F, Gamma): one exponential of Eq. (14)."""

    __slots__ = ("dt", "M", "C", "K", "F", "gamma", "scale", "m_inv")

    def matches(self, dt, M, C, K) -> bool:
        return (self.dt == dt and np.array_equal(self.C, C) and np.array_equal(self.K, K)
                and np.array_equal(self.M, M))


class ExponentialIntegrator:
    """Sec. 4/5: exponential (Eq. (14)) step with the fixed-point iteration of Eq. (15)/(16).

    system : SecondOrderSystem  Provides n_dof, state_dependent and matrices(t, u, udot, inputs).
    tol : float  Relative precision index eps1 of Sec. 4 step (3), > 0 [1].
    max_passes : int  Maximum passes per step, >= 1.
    pade_delta : float  Padé precision delta of Sec. 5, in (0, 1).
    iteration : "exponential" (the paper's: an exponential per pass) or
        "forcing" (one exponential per step, later passes correct the load).

    The integrator keeps the last exponential and its balancing: pure
    functions of (dt, M, C, K), reused when they recur (an LTI system costs one
    exponential per run). A reused exponential gives exactly the result of a
    recomputed one, so nothing of it belongs to a saved state.
    """

    def __init__(self, system, tol: float = 1e-9, max_passes: int = 30,
                 pade_delta: float = DEFAULT_PADE_DELTA, iteration: str = "exponential"):
        try:
            tol = float(tol)
        except (TypeError, ValueError):
            raise ValueError(f"tol must be a number > 0 [1], got {tol!r}") from None
        if not (math.isfinite(tol) and tol > 0.0):
            raise ValueError(f"tol must be > 0 [1], got {tol!r}")
        delta = float(pade_delta)
        if not (0.0 < delta < 1.0):
            raise ValueError(f"pade_delta must be in (0, 1), got {pade_delta!r}")
        if iteration not in ITERATIONS:
            raise ValueError(f"iteration must be one of {ITERATIONS}, got {iteration!r}")
        self.system = system
        self.n_dof = _positive_int(system.n_dof, "system.n_dof")
        self.tol = tol
        self.max_passes = _positive_int(max_passes, "max_passes")
        self.pade_delta = delta
        self.iteration = iteration
        self._q = pade_order(delta)
        self._last: _Exponential | None = None
        self._scale_key = None    # (M, K) of the balancing scale below
        self._scale = None
        self.exponentials = 0     # exponentials computed (a counter for benchmarks)

    def _balancing(self, M, K, F):
        """Power-of-two balancing scale of F, from its undamped part (a pure function of M, K)."""
        key = self._scale_key
        if key is None or not (np.array_equal(key[0], M) and np.array_equal(key[1], K)):
            undamped = F.copy()
            n = self.n_dof
            undamped[n:, n:] = 0.0
            # LAPACK's gebal as scipy.linalg.matrix_balance(permute=False) calls it, without the wrapper
            _, lo, hi, s, info = _GEBAL(undamped, scale=1, permute=0, overwrite_a=1)
            if info < 0 or lo != 0 or hi != undamped.shape[0] - 1:
                raise FloatingPointError(f"balancing of F failed (xGEBAL info {info})")
            self._scale_key, self._scale = (M.copy(), K.copy()), s
        return self._scale

    def exponential(self, M, C, K, dt: float) -> _Exponential:
        """F of Eq. (12) and x -> Gamma x, Gamma = int_0^dt e^(F t) dt, for (M, C, K); reused if they recur."""
        last = self._last
        if last is not None and last.matches(dt, M, C, K):
            return last
        m_inv = np.linalg.inv(M)
        F = _state_matrix(m_inv, C, K)
        s = self._balancing(M, K, F)
        # Gamma = D Gamma_B D^-1 with B = D^-1 F D (D = diag(s), powers of 2: exact).
        ex = _Exponential()
        ex.dt, ex.M, ex.C, ex.K = dt, M.copy(), C.copy(), K.copy()
        ex.m_inv = m_inv
        ex.F, ex.gamma, ex.scale = F, StepIntegral((F * s[None, :] / s[:, None]) * dt, dt, self._q), s
        self._last = ex
        self.exponentials += 1
        return ex

    @staticmethod
    def _advance(ex: _Exponential, z0: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Eq. (14) in increment form: z0 + Gamma (F z0 + g), Gamma = D Gamma_B D^-1."""
        return z0 + ex.scale * (ex.gamma @ ((ex.F @ z0 + g) / ex.scale))

    def march(self, z0, dt: float, n_steps: int, outputs, progress=None, return_states: bool = False,
              inputs=None) -> dict:
        """n_steps steps of dt [s] from z0 at t = 0, recording outputs(t, z) -> dict of floats.

        Times t_k = k dt from the step counter; ``inputs`` are passed to every
        step. Returns arrays of shape (n_steps + 1,): "time" [s], each key of
        outputs, "passes" (0 at t = 0), "converged" (bool); and "z"
        (n_steps + 1, 2 n_dof) if return_states. progress(k, n_steps) is
        called after each step. Raises RuntimeError if a step fails.
        """
        z = np.asarray(z0, dtype=float)
        first = outputs(0.0, z)
        res = {"time": dt * np.arange(n_steps + 1)}
        res.update({key: np.empty(n_steps + 1) for key in first})
        res["passes"] = np.zeros(n_steps + 1, dtype=int)
        res["converged"] = np.ones(n_steps + 1, dtype=bool)
        states = np.empty((n_steps + 1, z.size)) if return_states else None
        for k in range(n_steps + 1):
            if k:
                step = self.step(z, (k - 1) * dt, dt, inputs)
                if not np.all(np.isfinite(step.z)):
                    raise RuntimeError(f"step to t = {k * dt!r} s failed: {step.message}")
                z = step.z
                res["passes"][k] = step.passes
                res["converged"][k] = step.converged
            for key, val in (first if k == 0 else outputs(k * dt, z)).items():
                res[key][k] = val
            if states is not None:
                states[k] = z
            if progress is not None and k:
                progress(k, n_steps)
        if states is not None:
            res["z"] = states
        return res

    def step(self, z0, t0: float, dt: float, inputs=None) -> StepResult:
        """Advance z0 = [u; udot] (shape (2 n_dof,)) from t0 [s] to t0 + dt [s].

        ``inputs`` (held over the step) are passed to ``system.matrices``.
        Raises ValueError for bad arguments (dt <= 0, non-finite t0 or z0,
        wrong shape); numerical failure (non-finite matrices or result,
        singular M, no convergence within max_passes) returns
        ``converged=False`` with a message.
        """
        n = self.n_dof
        z0, dt, norm0 = step_arguments(z0, 2 * n, t0, dt)
        forcing = self.iteration == "forcing"
        ex = None

        def matrices(k, t_mid, z_est):
            M, C, K, p = (np.asarray(a, dtype=float) for a in
                          self.system.matrices(t_mid, z_est[:n], z_est[n:], inputs))
            if not _finite(M, C, K, p):
                raise PassFailure(f"non-finite M, C, K or p from the system at t = {t_mid!r} s (pass {k})")
            return M, C, K, p

        def advance(k, mats, z_est):
            nonlocal ex
            M, C, K, p = mats
            if forcing and ex is not None and np.array_equal(ex.M, M):
                # the exponential of pass 1; the change of C and K moves into the load
                f = p - (C - ex.C) @ z_est[n:] - (K - ex.K) @ z_est[:n]
            else:
                ex = self.exponential(M, C, K, dt)
                f = p
            return self._advance(ex, z0, np.concatenate((np.zeros(n), ex.m_inv @ f)))

        return iterate_passes(matrices, advance, z0, t0, dt, norm0, self.tol, self.max_passes,
                              not self.system.state_dependent)
