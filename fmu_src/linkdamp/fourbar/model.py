"""The KED model of the elastic crank-rocker, Eq. (10)-(11): FourBarModel.

    M(theta) U'' + C(theta, U, U') U' + (K_e(theta) + K_G) U = P(theta, theta', theta'')

with U the small elastic nodal displacements superposed on the rigid-body
motion (:mod:`.links` for the DOFs, :mod:`.loads` for M, K_e and P,
:mod:`.forces` for C and K_G, :mod:`.outputs`). The crank motion is an input
of every call (:class:`linkdamp.kinematics.CrankMotion`), not model state.
Classic KED, as in the paper: the coupling of elastic and rigid motion
(Coriolis, Euler and centripetal terms of the co-rotating elastic
displacements) is dropped; horizontal platform, no gravity.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from typing import Callable

import numpy as np

from ..damping import DAMPING_READINGS, VALIDATED_MAX_AMPLITUDE, ConstantLoss, make_law
from ..integrator import ExponentialIntegrator, FirstOrderForm
from ..kinematics import CrankMotion
from .forces import Forces
from .links import ElasticLink, dof_maps
from .loads import Configurations
from .outputs import Outputs
from .parameters import DEFAULT_CRANK_SPEED, FourBarParameters

__all__ = ["FourBarModel", "Divergence", "STRAIN_LIMIT"]

_AXIAL_FORCE_SOURCES = ("elastic", "kinetostatic")

#: Largest |mid-length strain| [1] of a run taken as physical (small-strain theory; the
#: range on which the damping laws are checked, linkdamp.damping.VALIDATED_MAX_AMPLITUDE).
STRAIN_LIMIT = VALIDATED_MAX_AMPLITUDE


class Divergence(RuntimeError):
    """A run left the range where the model holds; the message names the physical cause."""


def _motion(motion) -> CrankMotion:
    if not isinstance(motion, CrankMotion):
        raise ValueError(f"the crank motion must be a linkdamp.kinematics.CrankMotion, got {motion!r}")
    return motion


class FourBarModel(Configurations, Forces, Outputs, FirstOrderForm):
    """KED model of the elastic crank-rocker; implements the SecondOrderSystem protocol.

    params : FourBarParameters (default: Table 4, rocker height 2 mm).
    axial_force : source of the element axial forces of the geometric
        stiffness (with params.axial_force_stiffening): "kinetostatic"
        (default: from the quasi-static solution, K depends on time only, the
        model is linear in U with linear damping) or "elastic" (from the
        current state): see :mod:`.forces`.

    The input of ``matrices``, ``rhs``, ``jacobian``, ``outputs`` and
    ``quasi_static_state`` is the crank motion, a CrankMotion.

    Attributes: n_dof (6 N), state_dependent, geometry (FourBarGeometry),
    law (rocker's g of Eq. (8)), coupler, rocker (ElasticLink), iB (model DOFs
    of B's translations), cache_size (how many crank angles' matrices are kept:
    raise it for a caller that revisits more angles, e.g. one revolution of shooting).
    """

    #: The integrator of :meth:`simulate`.
    integrator_class = ExponentialIntegrator

    def __init__(self, params: FourBarParameters | None = None, *, axial_force: str = "kinetostatic"):
        self.params = p = params if params is not None else FourBarParameters()
        p.validate()
        if axial_force not in _AXIAL_FORCE_SOURCES:
            raise ValueError(f"axial_force must be one of {_AXIAL_FORCE_SOURCES}, got {axial_force!r}")
        self.axial_force = axial_force
        self.geometry = p.geometry()
        N = self.n_el = int(p.elements_per_link)
        self.n_dof = 6 * N
        gc, gr, self.iB = dof_maps(N)
        self.coupler = ElasticLink(p.coupler_length, N, p.coupler_youngs_modulus, p.coupler_density,
                                   p.link_width, p.coupler_height, gc, self.n_dof)
        self.rocker = ElasticLink(p.rocker_length, N, p.rocker_youngs_modulus, p.rocker_density,
                                  p.link_width, p.rocker_height, gr, self.n_dof)
        self.reading = DAMPING_READINGS[int(p.damping_reading)]
        self.law = make_law(int(p.damping_model), p.linear_loss_factor, reading=self.reading)
        self._rocker_linear = isinstance(self.law, ConstantLoss)
        self._stiffening = bool(p.axial_force_stiffening)
        self._elastic_axial = self._stiffening and axial_force == "elastic"
        self.state_dependent = self._elastic_axial or not self._rocker_linear
        self._configs: OrderedDict = OrderedDict()
        self._loads: OrderedDict = OrderedDict()
        self._omega_nodes: dict = {}
        self.cache_size = 8

    # ------------------------------------------------------- SecondOrderSystem
    def matrices(self, t: float, u: np.ndarray, udot: np.ndarray, motion):
        """(M, C, K, p) at time t [s], state (u, udot) and crank motion; shapes (n_dof, n_dof) x3, (n_dof,)."""
        ld = self._load(*_motion(motion).state(t))
        return ld.cfg.M, self._damping(ld.cfg, u, udot), self._stiffness(ld, u), ld.p

    # ------------------------------------------------------------ quasi-static
    def _solve_static(self, ld, rhs: np.ndarray, tol: float = 1e-10, max_iter: int = 200) -> np.ndarray:
        """u with K(u) u = rhs, shape (n_dof,); elastic axial forces by fixed point."""
        if not self._elastic_axial:
            return np.linalg.solve(self._stiffness(ld, None), rhs)
        cfg = ld.cfg
        u = np.linalg.solve(cfg.Ke, rhs)
        for _ in range(max_iter):
            u_new = np.linalg.solve(self._stiffness(ld, u), rhs)
            if float(np.max(np.abs(u_new - u))) <= tol * float(np.max(np.abs(u_new))):
                return u_new
            u = u_new
        raise RuntimeError(f"geometric-stiffness fixed point did not converge at theta = {cfg.theta!r} rad "
                           f"(axial force near buckling?)")

    def _quasi_static_u(self, theta: float, w: float, al: float) -> np.ndarray:
        """Quasi-static deflection K u = P under the inertia loads at crank state (theta, w, al), shape (n_dof,)."""
        ld = self._load(theta, w, al)
        return self._solve_static(ld, ld.p)

    def _corrected_u(self, t: float, h: float, motion: CrankMotion) -> np.ndarray:
        """First dynamic correction at t [s]: K u = P - M u0'' - C u0', u0 the quasi-static solution."""
        u0 = self._quasi_static_u(*motion.state(t))
        up = self._quasi_static_u(*motion.state(t + h))
        um = self._quasi_static_u(*motion.state(t - h))
        ud = (up - um) / (2.0 * h)
        udd = (up - 2.0 * u0 + um) / (h * h)
        return self._dynamic_correction(motion.state(t), u0, ud, udd)

    def _dynamic_correction(self, crank_state, u0: np.ndarray, ud: np.ndarray, udd: np.ndarray) -> np.ndarray:
        """u with K u = P - M udd - C(u0, ud) ud at the crank state (theta, w, al)."""
        ld = self._load(*crank_state)
        return self._solve_static(ld, ld.p - ld.cfg.M @ udd - self._damping(ld.cfg, u0, ud) @ ud)


    def quasi_static_state(self, t: float, motion, corrections: int = 1, h: float = 1e-4) -> np.ndarray:
        """z0 = [u; udot], shape (2 n_dof,), consistent with the crank motion at t [s].

        corrections = 0: u is the quasi-static deflection K u = P(t) under the
        inertia loads, with the geometric stiffness (fixed point on the axial
        forces for axial_force="elastic").
        corrections = 1 (default): u additionally carries the first dynamic
        correction, K u = P - M u0'' - C u0' with u0 the quasi-static solution
        (u0', u0'' by central differences, step 10 h), which removes most of the
        start-up ringing of a run started from this state. udot: derivative of u
        along the motion, central difference with step h [s].
        """
        motion = _motion(motion)
        if isinstance(corrections, bool) or corrections not in (0, 1):
            raise ValueError(f"corrections must be 0 or 1, got {corrections!r}")
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError(f"h must be > 0 [s], got {h!r}")
        if corrections == 0:
            f = lambda s: self._quasi_static_u(*motion.state(s))
        else:
            f = lambda s: self._corrected_u(s, 10.0 * h, motion)
        u = f(t)
        return np.concatenate((u, (f(t + h) - f(t - h)) / (2.0 * h)))

    # ------------------------------------------------------------- stability
    def euler_loads(self) -> tuple[float, float]:
        """Euler buckling loads pi^2 E I / L^2 [N] of the coupler and the rocker (pinned-pinned)."""
        return tuple(math.pi**2 * lk.E * lk.inertia / lk.length**2 for lk in (self.coupler, self.rocker))

    def compressive_axial_forces(self, crank_speed: float, samples: int = 72) -> tuple[float, float]:
        """Largest compressive kinetostatic axial force [N] (>= 0) in the coupler and the rocker over
        a revolution at constant crank_speed [rad/s] (sampled at `samples` crank angles)."""
        worst = [0.0, 0.0]
        for theta in np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False):
            ld = self._load(float(theta), float(crank_speed), 0.0)
            for i, n in enumerate(self._kinetostatic_axial(ld)):
                worst[i] = max(worst[i], float(-np.min(n)))
        return worst[0], worst[1]

    def divergence_cause(self, crank_speed: float) -> str:
        """Why a run at crank_speed [rad/s] can diverge: each link's compression against its Euler load."""
        parts = []
        for name, force, euler in zip(("coupler", "rocker"), self.compressive_axial_forces(crank_speed),
                                      self.euler_loads()):
            verdict = ("above it: the link buckles" if force >= euler else
                       f"{100.0 * force / euler:.0f} % of it")
            parts.append(f"the {name}'s largest compressive axial force {force:.4g} N against its Euler "
                         f"load pi^2 E I / L^2 = {euler:.4g} N ({verdict})")
        text = "; ".join(parts)
        if not self._stiffening:
            text += " (axial_force_stiffening is off: the model does not see buckling)"
        elif max(f / e for f, e in zip(self.compressive_axial_forces(crank_speed), self.euler_loads())) < 1.0:
            text += ("; below buckling, a growing response at this speed is a resonance of the periodic "
                     "axial forces with the bending modes (parametric resonance)")
        return text

    # ------------------------------------------------------------------ driver
    def simulate(self, t_end: float, dt: float, crank_speed: float = DEFAULT_CRANK_SPEED,
                 theta0: float = 0.0, progress: Callable[[int, int], None] | None = None, *,
                 tol: float = 1e-9, max_passes: int = 30, return_states: bool = False,
                 iteration: str = "exponential", strain_limit: float = STRAIN_LIMIT) -> dict:
        """Constant-speed run from the quasi-static state: theta(t) = theta0 + crank_speed t.

        t_end [s] (rounded to a whole number of steps dt [s]), crank_speed
        [rad/s], theta0 [rad]; progress(k, n_steps) is called after each step;
        tol, max_passes, iteration: of :class:`ExponentialIntegrator`.
        Returns arrays of shape (n_steps + 1,): "time" = k dt from the step
        counter [s], every key of OUTPUT_NAMES, "passes" (0 at t = 0),
        "converged" (bool); and "z" (n_steps + 1, 2 n_dof) if return_states.

        Raises Divergence (a RuntimeError) when the state becomes non-finite
        or a mid-length strain leaves [-strain_limit, strain_limit] (beyond
        the small-strain theory of the model), naming the links' compressive
        axial forces against their Euler loads.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be > 0 [s], got {dt!r}")
        if not (math.isfinite(t_end) and t_end >= 0.0):
            raise ValueError(f"t_end must be >= 0 [s], got {t_end!r}")
        if not (math.isfinite(strain_limit) and strain_limit > 0.0):
            raise ValueError(f"strain_limit must be > 0 [1], got {strain_limit!r}")
        n_steps = int(round(t_end / dt))
        motion = CrankMotion(0.0, theta0, crank_speed, 0.0)
        integ = self.integrator_class(self, tol=tol, max_passes=max_passes, iteration=iteration)

        def outputs(t, z):
            out = self.outputs(t, z, motion)
            for key in ("coupler_mid_strain", "rocker_mid_strain"):
                if not abs(out[key]) <= strain_limit:
                    raise Divergence(f"the state diverged at t = {t:.6g} s: {key} = {out[key]:.3g} is outside "
                                     f"[-{strain_limit:g}, {strain_limit:g}] (small strains) at "
                                     f"{crank_speed * 60.0 / (2.0 * math.pi):.4g} rpm; "
                                     f"{self.divergence_cause(crank_speed)}")
            return out

        try:
            return integ.march(self.quasi_static_state(0.0, motion), dt, n_steps, outputs, progress,
                               return_states, inputs=motion)
        except Divergence:
            raise
        except RuntimeError as exc:
            raise Divergence(f"{exc} at {crank_speed * 60.0 / (2.0 * math.pi):.4g} rpm; "
                             f"{self.divergence_cause(crank_speed)}") from None
