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

Reduced model (:class:`ReducedCantilever`): M, K and the tip load are
constant and only C depends on the state, through the Gauss-point strains.
The displacement is sought in a constant Ritz basis V (n_dof, r), u = V q:
the static deflection under a tip force (the release starts from it, so the
start state is in the basis exactly) and the lowest r - 1 bending modes,
M-orthonormalized. Then M_r = V^T M V, K_r = V^T K V, p_r = V^T p, and C_r =
V^T C(V q, V q') V = sum_eg g_eg V^T c_eg V with the Gauss-point strains a
linear map of (q, q') (the projected strain map) and the per-Gauss-point
damping matrices V^T c_eg V computed once: the same laws and readings at the
same Gauss points, on 2 r states instead of 2 n_dof. :class:`ReducedStepper`
steps it with one exponential per step length: that of the damping at zero
strain amplitude C0_r, the whole strain-dependent part C_r - C0_r in the load
with the fixed-point iteration of Sec. 4 (the iteration of
``ExponentialIntegrator(iteration="forcing")`` with the exponential of C0_r
instead of pass 1's). ``ExponentialIntegrator`` steps the reduced model as
well (the paper's iteration on the reduced equations).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.linalg

from .damping import DAMPING_MODELS, DAMPING_READINGS, DEFAULT_LINEAR_LOSS, make_law
from .element import (GAUSS_XI, curvature, fiber_strain_magnitude, frame_damping, frame_mass,
                      frame_stiffness, strain_parts)
from .assembly import chain_dofs, scatter
from .integrator import ExponentialIntegrator, FirstOrderForm, StepResult, not_converged, step_arguments
from .pade import DEFAULT_PADE_DELTA, expm_and_integral

__all__ = ["CantileverParameters", "CantileverModel", "ReducedCantilever", "ReducedStepper"]

MAX_ELEMENTS = 200
#: Ritz vectors of the reduced model by default (the static tip-load deflection and the lowest bending
#: modes; ReducedCantilever); 0 selects the full model where a caller offers the choice (the FMU).
DEFAULT_RITZ_VECTORS = 8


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


def _step_count(t_end: float, dt: float) -> int:
    """Steps of dt [s] > 0 in a run to t_end [s] >= 0, a multiple of dt (ValueError otherwise)."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be > 0 [s], got {dt!r}")
    if not (math.isfinite(t_end) and t_end >= 0.0):
        raise ValueError(f"t_end must be >= 0 [s], got {t_end!r}")
    n_steps = round(t_end / dt)
    if not math.isclose(n_steps * dt, t_end, rel_tol=1e-9, abs_tol=1e-15):
        raise ValueError(f"t_end must be a multiple of dt, got t_end={t_end!r}, dt={dt!r}")
    return n_steps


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
        n_steps = _step_count(t_end, dt)
        integ = ExponentialIntegrator(self, tol=tol, max_passes=max_passes, pade_delta=pade_delta,
                                      iteration=iteration)
        z = self.static_state(initial_tip_force)
        return integ.march(z, dt, n_steps, lambda t, z: {"root_strain": self.root_strain(z),
                                                         "tip_displacement": z[self.n_dof - 2]},
                           return_states=return_states, inputs=tip_force)


# --------------------------------------------------------------- reduced model
class ReducedCantilever(FirstOrderForm):
    """Ritz reduction u = V q of a :class:`CantileverModel`; implements the SecondOrderSystem protocol.

    full : the CantileverModel reduced; ritz_vectors r (1 .. 2 elements): the static
    deflection under a tip force and the lowest r - 1 bending modes of the full model,
    M-orthonormalized (module docstring). n_dof = r; the state is z = [q; q'] [sqrt(kg) m,
    sqrt(kg) m/s]; ``full_state`` and ``reduced_state`` map it to and from the full model's
    [u; u']. The input of ``matrices`` is the tip force [N], as for the full model. The damping
    uses the full model's law, reading and omega at its Gauss points.
    """

    def __init__(self, full: CantileverModel, ritz_vectors: int):
        n_bending = 2 * full.n_el
        if (isinstance(ritz_vectors, bool) or not isinstance(ritz_vectors, (int, np.integer))
                or not 1 <= ritz_vectors <= n_bending):
            raise ValueError(f"ritz_vectors must be an integer in 1..{n_bending} (2 x elements = "
                             f"{full.n_el}), got {ritz_vectors!r}")
        self.full = full
        self.n_dof = r = int(ritz_vectors)
        self.params, self.omega, self.law, self.reading = full.params, full.omega, full.law, full.reading
        self.state_dependent = full.state_dependent
        n = full.n_dof
        static = full.static_state(1.0)[:n]
        # the bending DOFs (v, theta of every node): the straight beam's M and K do not couple them to
        # the axial ones, so its bending modes are those of this block, with zero axial displacement
        bending = np.flatnonzero(np.arange(n) % 3 != 0)
        static[np.arange(n) % 3 == 0] = 0.0        # zero already (no axial load): exactly so
        basis = np.zeros((n, r))
        basis[:, -1] = static
        if r > 1:
            ix = np.ix_(bending, bending)
            _, vec = scipy.linalg.eigh(full.K[ix], full.M[ix], subset_by_index=[0, r - 2])
            basis[bending, :r - 1] = vec
        # Ritz vectors: M-orthonormal, K-orthogonal in the span of the basis
        mr, kr = basis.T @ full.M @ basis, basis.T @ full.K @ basis
        _, w = scipy.linalg.eigh(0.5 * (kr + kr.T), 0.5 * (mr + mr.T))
        self.V = V = basis @ w                                               # (n_dof_full, r)
        self.M = 0.5 * (V.T @ full.M @ V + (V.T @ full.M @ V).T)
        self.K = 0.5 * (V.T @ full.K @ V + (V.T @ full.K @ V).T)
        self._m_chol = scipy.linalg.cho_factor(self.M)
        self._k_chol = scipy.linalg.cho_factor(self.K)
        self._tip = V[n - 2].copy()                                          # p_r = V^T p per N of tip force
        # projected strain maps: element local DOFs, axial strain, Gauss-point curvature per Ritz vector
        ue = np.stack([full.element_displacements(V[:, k]) for k in range(r)], axis=-1)   # (n_el, 6, r)
        L, half_h = full.element_length, 0.5 * full.params.height
        self._shape = (full.n_el, GAUSS_XI.size)
        # extreme-fibre bending strain (h/2) kappa at the Gauss points, (n_el ng, r), and axial strain
        # per element, (n_el, r) (zero for this basis: no axial load, K has no axial-bending coupling)
        kappa = np.stack([curvature(ue[..., k], L, GAUSS_XI) for k in range(r)], axis=-1)
        self._bending = half_h * kappa.reshape(-1, r)
        self._axial = (ue[:, 3] - ue[:, 0]) / L
        self._has_axial = bool(np.any(self._axial != 0.0))
        self._m = m = self._bending.shape[0]
        self._bending_rates = np.zeros((2 * m, 2 * r))           # [(h/2) kappa; (h/2) kappa' / omega]
        self._bending_rates[:m, :r] = self._bending
        self._bending_rates[m:, r:] = self._bending / self.omega
        self._bending_only = self.reading == "amplitude" and not self._has_axial
        self._law_values = self.law.of_valid_amplitudes
        root_axial, root_bending = strain_parts(np.moveaxis(ue[0], -1, 0), L, full.params.height,
                                                np.zeros(1))
        self._root = (root_axial + root_bending)[:, 0]                                    # (r,)
        # V^T c_eg V per element e and Gauss point g, flattened to (n_el ng, r r): C_r = g @ it
        cb = np.einsum("eir,gij,ejs->egrs", ue, full._c_basis, ue)
        self._c_basis = (0.5 * (cb + np.swapaxes(cb, -1, -2))).reshape(-1, r * r)
        self._c_const = self._damping(np.zeros(r), np.zeros(r)) if not self.state_dependent else None

    # ------------------------------------------------------------ strains
    def gauss_strain(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Strain amplitude at which g is evaluated (reading of Eq. (9)), shape (n_el, n_gauss) [1]."""
        return self._gauss_strain(q, qdot).reshape(self._shape)

    def _gauss_strain(self, q, qdot):
        """gauss_strain flattened, shape (n_el n_gauss,)."""
        if self.reading == "instantaneous":
            out = np.abs(self._bending @ q)
            if self._has_axial:
                out = (out.reshape(self._shape) + np.abs(self._axial @ q)[:, None]).ravel()
            return out
        w = self.omega
        if not self._has_axial:
            x = self._bending_rates @ np.concatenate((q, qdot))
            return np.hypot(x[:self._m], x[self._m:])
        out = np.hypot(self._bending @ q, (self._bending @ qdot) / w)
        return (out.reshape(self._shape) + np.hypot(self._axial @ q, (self._axial @ qdot) / w)[:, None]).ravel()

    def gauss_loss_factor(self, z: np.ndarray) -> np.ndarray:
        """Loss factor g at every Gauss point for the state z = [q; q'], shape (n_el n_gauss,) [1]."""
        if self._bending_only:
            x = self._bending_rates @ z
            m = self._m
            return self._law_values(np.hypot(x[:m], x[m:]))
        r = self.n_dof
        return self._law_values(self._gauss_strain(z[:r], z[r:]))

    @property
    def damping_basis(self) -> np.ndarray:
        """V^T c_eg V per Gauss point, shape (n_el n_gauss, r r): C_r = (g @ it).reshape(r, r)."""
        return self._c_basis

    def _damping(self, q, qdot) -> np.ndarray:
        eps = self._gauss_strain(q, qdot)
        g = self.law.of_valid_amplitudes(eps) if self.state_dependent else self.law(eps)
        r = self.n_dof
        return (g @ self._c_basis).reshape(r, r)

    def damping_matrix(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """C_r(q, q') = V^T C(V q, V q') V, shape (r, r)."""
        return self._c_const if self._c_const is not None else self._damping(q, qdot)

    def zero_strain_damping(self) -> np.ndarray:
        """C_r with the loss factor at zero strain amplitude at every Gauss point, shape (r, r)."""
        return self._damping(np.zeros(self.n_dof), np.zeros(self.n_dof))

    def load(self, t: float, tip_force=None) -> np.ndarray:
        """p_r(t) = V^T p(t), shape (r,): tip_force [N] (number, callable of t, None: 0)."""
        f = tip_force(t) if callable(tip_force) else (0.0 if tip_force is None else tip_force)
        return f * self._tip

    def matrices(self, t: float, q: np.ndarray, qdot: np.ndarray, inputs=None):
        """(M_r, C_r, K_r, p_r) at time t [s], state (q, q') and tip force ``inputs`` [N]."""
        return self.M, self.damping_matrix(q, qdot), self.K, self.load(t, inputs)

    # ------------------------------------------------------------ states and outputs
    def natural_frequencies(self, k: int | None = None) -> np.ndarray:
        """Undamped natural frequencies of the reduced model [Hz], lowest k (None: all r)."""
        k = self.n_dof if k is None else k
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= self.n_dof:
            raise ValueError(f"k must be an integer in 1..{self.n_dof}, got {k!r}")
        lam = scipy.linalg.eigh(self.K, self.M, eigvals_only=True, subset_by_index=[0, k - 1])
        return np.sqrt(lam) / (2.0 * math.pi)

    def static_state(self, tip_force: float) -> np.ndarray:
        """Static deflection under a tip force [N] (K_r q = p_r), zero velocity: z shape (2 r,)."""
        return np.concatenate((scipy.linalg.cho_solve(self._k_chol, tip_force * self._tip),
                               np.zeros(self.n_dof)))

    def full_state(self, z: np.ndarray) -> np.ndarray:
        """[V q; V q'] of the full model, shape (2 n_dof_full,)."""
        r = self.n_dof
        return np.concatenate((self.V @ z[:r], self.V @ z[r:]))

    def reduced_state(self, z_full: np.ndarray) -> np.ndarray:
        """M-orthogonal projection of a full state [u; u'] on the basis: [q; q'], shape (2 r,)."""
        n, M = self.full.n_dof, self.full.M
        return np.concatenate((scipy.linalg.cho_solve(self._m_chol, self.V.T @ (M @ z_full[:n])),
                               scipy.linalg.cho_solve(self._m_chol, self.V.T @ (M @ z_full[n:]))))

    def root_strain(self, z: np.ndarray) -> float:
        """Surface strain at the clamped end on the +y surface [1] (as CantileverModel.root_strain)."""
        return float(self._root @ z[:self.n_dof])

    def tip_displacement(self, z: np.ndarray) -> float:
        """Transverse (+y) displacement of the free end [m]."""
        return float(self._tip @ z[:self.n_dof])

    def mechanical_energy(self, z: np.ndarray) -> float:
        """Kinetic plus strain energy [J]."""
        r = self.n_dof
        return 0.5 * float(z[r:] @ self.M @ z[r:] + z[:r] @ self.K @ z[:r])

    def simulate(self, t_end: float, dt: float, initial_tip_force: float,
                 tip_force: float | Callable[[float], float] = 0.0, tol: float = 1e-9,
                 max_passes: int = 30, pade_delta: float = DEFAULT_PADE_DELTA,
                 return_states: bool = False, iteration: str = "reduced", midpoint: str = "half-step") -> dict:
        """Release test as :meth:`CantileverModel.simulate`; ``iteration`` "reduced" (ReducedStepper,
        with ``midpoint``) or one of ExponentialIntegrator's ("exponential", "forcing"). ``z`` are
        reduced states."""
        n_steps = _step_count(t_end, dt)
        if iteration == "reduced":
            integ = ReducedStepper(self, tol=tol, max_passes=max_passes, pade_delta=pade_delta,
                                   midpoint=midpoint)
        else:
            integ = ExponentialIntegrator(self, tol=tol, max_passes=max_passes, pade_delta=pade_delta,
                                          iteration=iteration)
        z = self.static_state(initial_tip_force)
        return integ.march(z, dt, n_steps, lambda t, z: {"root_strain": self.root_strain(z),
                                                         "tip_displacement": self.tip_displacement(z)},
                           return_states=return_states, inputs=tip_force)


class ReducedStepper:
    """Exponential step of a :class:`ReducedCantilever` with one exponential per step length.

    The exponential is that of the damping at zero strain amplitude, C0 (a
    constant), and the strain-dependent rest enters the load held over the step,
    f = -(C(z_m) - C0) q'_m at an estimate z_m of the state at the step's midpoint
    t0 + dt/2. Each pass re-takes the step from z0 with the load of the previous
    pass's estimate, until ||z_k - z_(k-1)||_inf <= tol max(||z_k||_inf, ||z0||_inf)
    (Sec. 4's test). The midpoint estimate (``midpoint``):

    - "half-step" (default): z0 advanced by dt/2 with the same exponential and load,
      a point of the step's own trajectory (the first pass: with C0 alone);
    - "chord": (z0 + z_k) / 2, Sec. 4's estimate (the first pass: z_k the step with
      C0 alone). For an oscillation the chord's midpoint lies inside the orbit, by
      the factor cos(omega dt / 2): the amplitude reading of Eq. (9) then reads the
      strain amplitude low, and the loss factor with it.

    A constant loss factor takes one pass (C = C0: exact). Exponential and
    integral Gamma from the Padé algorithm of Sec. 5
    (linkdamp.pade.expm_and_integral) on the power-of-two balanced F, for dt and
    dt/2 per step length; they are pure functions of (dt, M, C0, K), so the
    stepper has no state that changes results. Same interface as
    ExponentialIntegrator.step.
    """

    MIDPOINTS = ("half-step", "chord")

    def __init__(self, system: ReducedCantilever, tol: float = 1e-9, max_passes: int = 30,
                 pade_delta: float = DEFAULT_PADE_DELTA, midpoint: str = "half-step"):
        probe = ExponentialIntegrator(system, tol=tol, max_passes=max_passes, pade_delta=pade_delta)
        if midpoint not in self.MIDPOINTS:
            raise ValueError(f"midpoint must be one of {self.MIDPOINTS}, got {midpoint!r}")
        self.system, self.n_dof, self.midpoint = system, system.n_dof, midpoint
        self.tol, self.max_passes, self.pade_delta = probe.tol, probe.max_passes, probe.pade_delta
        r = self.n_dof
        self._c0 = system.zero_strain_damping()
        self._g0 = system.gauss_loss_factor(np.zeros(2 * r))
        m_inv = np.linalg.inv(system.M)
        F = np.zeros((2 * r, 2 * r))
        F[:r, r:] = np.eye(r)
        F[r:, :r] = -(m_inv @ system.K)
        F[r:, r:] = -(m_inv @ self._c0)
        self._F, self._m_inv = F, m_inv
        self._scale = scipy.linalg.matrix_balance(F, permute=False, separate=True)[1][0]
        self._dt = None
        self.exponentials = 0

    #: n_steps steps from z0 recording outputs: ExponentialIntegrator.march (it calls only ``step``)
    march = ExponentialIntegrator.march

    def _gamma(self, dt):
        s = self._scale
        _, gamma_b = expm_and_integral(self._F * s[None, :] / s[:, None], dt, self.pade_delta)
        self.exponentials += 1
        return gamma_b * s[:, None] / s[None, :]

    def _matrices(self, dt: float):
        """(A, B, b): [z1; z_half] = [z0; z0] + A z0 + B f + b tip_force for a force f (r,) held over the
        step, A = [Gamma F; Gamma_h F], B = [Gamma; Gamma_h] [0; M^-1], b = B V^T e_tip (Gamma_h of dt/2)."""
        if self._dt != dt:
            r = self.n_dof
            gamma = self._gamma(dt)
            gamma_h = self._gamma(0.5 * dt) if self.midpoint == "half-step" else np.zeros_like(gamma)
            g2 = np.vstack((gamma, gamma_h))
            self._A, self._B = g2 @ self._F, g2[:, r:] @ self._m_inv
            self._b = self._B @ self.system.load(0.0, 1.0)
            self._dt = dt
        return self._A, self._B, self._b

    def step(self, z0, t0: float, dt: float, inputs=None) -> StepResult:
        """Advance z0 = [q; q'] (shape (2 r,)) from t0 [s] to t0 + dt [s] with the tip force ``inputs``
        [N] held (number, callable of t, None: 0); ValueError for bad arguments, numerical failure as
        ``converged=False`` with a message (as ExponentialIntegrator.step)."""
        r = self.n_dof
        n = 2 * r
        z0, dt, norm0 = step_arguments(z0, n, t0, dt)
        system = self.system
        A, B, b = self._matrices(dt)
        force = inputs(t0 + 0.5 * dt) if callable(inputs) else (0.0 if inputs is None else inputs)
        # [the step; the half step] with C0: exact for a constant loss factor
        base = np.concatenate((z0, z0)) + A @ z0 + b * force
        z = base[:n]
        if not math.isfinite(float(np.abs(base).max())):
            return StepResult(z, 1, False, math.nan, f"non-finite state at t = {t0 + dt!r} s (pass 1)")
        if not system.state_dependent:
            return StepResult(z, 1, True, 0.0, "constant loss factor: one pass")
        half = self.midpoint == "half-step"
        z_prev, change, tol = z, math.nan, self.tol
        z_mid = base[n:] if half else 0.5 * (z0 + z)
        loss_factor, c_basis, g0 = system.gauss_loss_factor, system.damping_basis, self._g0
        for k in range(1, self.max_passes + 1):
            try:
                dg = loss_factor(z_mid) - g0
            except ValueError as exc:       # a law refusing the strain (outside its validated range)
                return StepResult(z, k, False, change, f"damping failed at t = {t0 + 0.5 * dt!r} s "
                                  f"(pass {k}): {exc}")
            y = base - B @ ((dg @ c_basis).reshape(r, r) @ z_mid[r:])
            z = y[:n]
            diff = float(np.abs(z - z_prev).max())      # z_prev is finite: so is diff unless z is not
            if not math.isfinite(diff):
                return StepResult(z, k, False, change, f"non-finite state at t = {t0 + dt!r} s (pass {k})")
            # the test of Sec. 4, diff <= tol max(||z_k||, ||z0||), with ||z_k|| taken only when needed
            if diff <= tol * norm0 or diff <= tol * float(np.abs(z).max()):
                scale = max(float(np.abs(z).max()), norm0)
                return StepResult(z, k, True, diff / scale if scale > 0.0 else 0.0, f"converged in {k} passes")
            scale = max(float(np.abs(z).max()), norm0)
            change = diff / scale if scale > 0.0 else math.inf
            z_prev = z
            z_mid = y[n:] if half else 0.5 * (z0 + z)
        return StepResult(z, self.max_passes, False, change, not_converged(self.max_passes, change, self.tol))
