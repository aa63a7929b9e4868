"""Sec. 6.1: the Al-33Zn-6Si cantilever specimen (Fig. 2) with strain-dependent damping.

The beam lies along x, clamped at x = 0 and free at x = L, with a tip force
along +y. It is meshed with ``elements`` frame elements (:mod:`linkdamp.element`);
the degrees of freedom are (u, v, theta) of nodes 1..n (node 0 is clamped),
so ``n_dof = 3 elements`` and the tip deflection is DOF ``n_dof - 2``.

Equations of motion, Eq. (10)/(11): M u'' + C(u, u') u' + K u = p(t), C
assembled from Eq. (10)'s c1 + c2 with the loss factor g (Eq. (8)) of the
selected damping model evaluated at each Gauss point at the extreme-fibre
strain of the selected reading (:func:`linkdamp.element.fiber_strain_magnitude`).
The same equations are offered to the exponential integrator (``matrices``)
and, as a first-order ODE, to any other solver (``rhs``, ``jacobian``). The
input held over a step is the tip force (``inputs`` of ``matrices``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.linalg

from .damping import DAMPING_MODELS, DAMPING_READINGS, DEFAULT_LINEAR_LOSS, make_law
from .element import (GAUSS_XI, fiber_strain_magnitude, frame_damping, frame_mass,
                      frame_stiffness, strain_parts)
from .assembly import chain_dofs, scatter
from .integrator import ExponentialIntegrator, FirstOrderForm
from .pade import DEFAULT_PADE_DELTA

__all__ = ["CantileverParameters", "CantileverModel"]

MAX_ELEMENTS = 200


def _positive(obj, name: str, unit: str) -> None:
    value = getattr(obj, name)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a number > 0 [{unit}], got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be > 0 [{unit}], got {value!r}")
    setattr(obj, name, float(value))


def _choice(obj, name: str, allowed) -> None:
    value = getattr(obj, name)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value not in allowed:
        raise ValueError(f"{name} must be an integer in {sorted(allowed)}, got {value!r}")
    setattr(obj, name, int(value))


@dataclass
class CantileverParameters:
    """Specimen of Sec. 6.1 (Fig. 2) and its damping options.

    length L [m], width b [m], height h [m] (thickness in the bending plane),
    youngs_modulus E [Pa], density rho [kg/m^3], elements (1..200),
    damping_model: 0 linear (constant loss factor), 1 parabolic Eq. (2),
    2 exponential Eq. (3), 3 identified local law; damping_reading:
    0 amplitude, 1 instantaneous (fmu_src/README.md); linear_loss_factor
    eta in (0, 1) [1] of model 0; omega [rad/s] of Eq. (1), None for the
    first natural circular frequency of the model.
    """

    length: float = 0.130
    width: float = 0.0125
    height: float = 0.002
    youngs_modulus: float = 0.69e11
    density: float = 2700.0
    elements: int = 10
    damping_model: int = 1
    damping_reading: int = 0
    linear_loss_factor: float = DEFAULT_LINEAR_LOSS
    omega: float | None = None

    def __post_init__(self):
        for name, unit in (("length", "m"), ("width", "m"), ("height", "m"),
                           ("youngs_modulus", "Pa"), ("density", "kg/m^3")):
            _positive(self, name, unit)
        _choice(self, "elements", range(1, MAX_ELEMENTS + 1))
        _choice(self, "damping_model", set(DAMPING_MODELS))
        _choice(self, "damping_reading", set(DAMPING_READINGS))
        eta = self.linear_loss_factor
        if isinstance(eta, bool) or not isinstance(eta, (int, float, np.floating)) or not 0.0 < eta < 1.0:
            raise ValueError(f"linear_loss_factor must be in (0, 1) [1], got {eta!r}")
        self.linear_loss_factor = float(eta)
        if self.omega is not None:
            _positive(self, "omega", "rad/s")

    @property
    def area(self) -> float:
        """Cross-section area b h [m^2]."""
        return self.width * self.height

    @property
    def inertia(self) -> float:
        """Second moment of area b h^3 / 12 [m^4]."""
        return self.width * self.height**3 / 12.0


class CantileverModel(FirstOrderForm):
    """Clamped-free beam of Sec. 6.1; implements the SecondOrderSystem protocol.

    Attributes: n_dof (3 elements), state_dependent (False only for the
    constant loss factor), M, K (n_dof, n_dof), omega [rad/s], law (g of
    Eq. (8)). The input of ``matrices``, ``rhs`` and ``jacobian`` is the tip
    force [N]: a number or a callable of t [s] (None: 0).
    """

    def __init__(self, params: CantileverParameters | None = None):
        self.params = p = params if params is not None else CantileverParameters()
        self.n_el = p.elements
        self.n_dof = 3 * p.elements
        self.element_length = p.length / p.elements
        # DOFs of each element; the clamped node 0 gets negative (dropped) numbers.
        self._dofs = chain_dofs(self.n_el, first=-3)
        self.M = scatter(frame_mass(p.density, p.area, self.element_length), self._dofs, self.n_dof)
        self.K = scatter(frame_stiffness(p.youngs_modulus, p.area, p.inertia, self.element_length),
                         self._dofs, self.n_dof)
        self._k_chol = scipy.linalg.cho_factor(self.K)
        self.omega = p.omega if p.omega is not None else 2.0 * math.pi * self.natural_frequencies(1)[0]
        self.reading = DAMPING_READINGS[p.damping_reading]
        self.law = make_law(p.damping_model, p.linear_loss_factor, reading=self.reading)
        self.state_dependent = p.damping_model != 0
        self._c_basis = frame_damping(p.youngs_modulus, p.area, p.inertia, self.element_length,
                                      self.omega, np.eye(GAUSS_XI.size))   # (n_gauss, 6, 6)
        self._c_const = (self._damping(np.zeros(self.n_dof), np.zeros(self.n_dof))
                         if not self.state_dependent else None)

    def element_displacements(self, u: np.ndarray) -> np.ndarray:
        """Local DOFs of every element, shape (n_el, 6), from u of shape (n_dof,) [m, rad]."""
        return np.concatenate((np.zeros(3), u))[self._dofs + 3]

    def gauss_strain(self, u: np.ndarray, udot: np.ndarray) -> np.ndarray:
        """Strain amplitude at which g is evaluated (reading of Eq. (9)), shape (n_el, n_gauss) [1]."""
        p = self.params
        return fiber_strain_magnitude(self.element_displacements(u), self.element_displacements(udot),
                                      self.element_length, p.height, self.omega, GAUSS_XI, self.reading)

    def _damping(self, u: np.ndarray, udot: np.ndarray) -> np.ndarray:
        """Eq. (10)/(11): assembled C(u, udot), shape (n_dof, n_dof) [N s/m ...].

        c_e is linear in the Gauss-point loss factors: c_e = sum_g g_eg c_g with
        c_g = frame_damping(..., unit g at Gauss point g), precomputed.
        """
        g = np.broadcast_to(self.law(self.gauss_strain(u, udot)), (self.n_el, GAUSS_XI.size))
        return scatter(np.tensordot(g, self._c_basis, axes=(1, 0)), self._dofs, self.n_dof)

    def damping_matrix(self, u: np.ndarray, udot: np.ndarray) -> np.ndarray:
        """C(u, udot) of Eq. (11), shape (n_dof, n_dof)."""
        return self._c_const if self._c_const is not None else self._damping(u, udot)

    def load(self, t: float, tip_force=None) -> np.ndarray:
        """External load vector p(t), shape (n_dof,) [N, N m]: tip_force [N] (number, callable of t, None: 0)."""
        f = tip_force(t) if callable(tip_force) else (0.0 if tip_force is None else tip_force)
        p = np.zeros(self.n_dof)
        p[self.n_dof - 2] = f
        return p

    # ------------------------------------------------- SecondOrderSystem
    def matrices(self, t: float, u: np.ndarray, udot: np.ndarray, inputs=None):
        """(M, C, K, p) at time t [s], state (u, udot) and tip force ``inputs`` [N] (see :meth:`load`)."""
        return self.M, self.damping_matrix(u, udot), self.K, self.load(t, inputs)

    # ------------------------------------------------------------ outputs
    def natural_frequencies(self, k: int = 3) -> np.ndarray:
        """Lowest k undamped natural frequencies [Hz], shape (k,) (bending and axial modes)."""
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= self.n_dof:
            raise ValueError(f"k must be an integer in 1..{self.n_dof}, got {k!r}")
        lam = scipy.linalg.eigh(self.K, self.M, eigvals_only=True, subset_by_index=[0, k - 1])
        return np.sqrt(lam) / (2.0 * math.pi)

    def static_state(self, tip_force: float) -> np.ndarray:
        """Static deflection under a tip force [N] (K u = p), zero velocity: z shape (2 n_dof,)."""
        p = np.zeros(self.n_dof)
        p[self.n_dof - 2] = tip_force
        return np.concatenate((scipy.linalg.cho_solve(self._k_chol, p), np.zeros(self.n_dof)))

    def root_strain(self, z: np.ndarray) -> float:
        """Surface strain (axial + bending, Eq. (5)) at the clamped end on the +y surface [1].

        A tip force along +y bends the beam with v'' > 0 and compresses the
        +y fibre: the static root strain is -P L (h/2) / (E I).
        """
        ue = np.concatenate((np.zeros(3), z[:3]))
        axial, bending = strain_parts(ue, self.element_length, self.params.height, np.zeros(1))
        return float(axial[0] + bending[0])

    def tip_displacement(self, z: np.ndarray) -> float:
        """Transverse (+y) displacement of the free end [m]."""
        return float(z[self.n_dof - 2])

    def kinetic_energy(self, z: np.ndarray) -> float:
        """1/2 udot^T M udot [J]."""
        ud = z[self.n_dof:]
        return 0.5 * float(ud @ self.M @ ud)

    def strain_energy(self, z: np.ndarray) -> float:
        """1/2 u^T K u [J]."""
        u = z[:self.n_dof]
        return 0.5 * float(u @ self.K @ u)

    def mechanical_energy(self, z: np.ndarray) -> float:
        """Kinetic plus strain energy [J]."""
        return self.kinetic_energy(z) + self.strain_energy(z)

    def damping_power(self, z: np.ndarray) -> float:
        """Dissipated power udot^T C(u, udot) udot [W]."""
        n = self.n_dof
        ud = z[n:]
        return float(ud @ self.damping_matrix(z[:n], ud) @ ud)

    # ------------------------------------------------------------ driver
    def simulate(self, t_end: float, dt: float, initial_tip_force: float,
                 tip_force: float | Callable[[float], float] = 0.0, tol: float = 1e-9,
                 max_passes: int = 30, pade_delta: float = DEFAULT_PADE_DELTA,
                 return_states: bool = False, iteration: str = "exponential") -> dict:
        """Release test: start static under ``initial_tip_force`` [N], then apply ``tip_force``.

        Steps of dt [s] up to t_end [s] (a multiple of dt) with
        :class:`ExponentialIntegrator` (tol, max_passes, pade_delta, iteration); times
        t_k = k dt from the step counter. Returns arrays of shape (n + 1,):
        ``time`` [s], ``root_strain`` [1], ``tip_displacement`` [m], ``passes``
        (0 at t = 0), ``converged`` (bool), and ``z`` (n + 1, 2 n_dof) if
        return_states. Raises RuntimeError if the state becomes non-finite.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be > 0 [s], got {dt!r}")
        if not (math.isfinite(t_end) and t_end >= 0.0):
            raise ValueError(f"t_end must be >= 0 [s], got {t_end!r}")
        n_steps = round(t_end / dt)
        if not math.isclose(n_steps * dt, t_end, rel_tol=1e-9, abs_tol=1e-15):
            raise ValueError(f"t_end must be a multiple of dt, got t_end={t_end!r}, dt={dt!r}")
        integ = ExponentialIntegrator(self, tol=tol, max_passes=max_passes, pade_delta=pade_delta,
                                      iteration=iteration)
        z = self.static_state(initial_tip_force)
        return integ.march(z, dt, n_steps, lambda t, z: {"root_strain": self.root_strain(z),
                                                         "tip_displacement": z[self.n_dof - 2]},
                           return_states=return_states, inputs=tip_force)
