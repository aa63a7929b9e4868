"""Reduced (Ritz) model of the four-bar: the KED equations of FourBarModel projected on a constant basis.

With u = Phi q (Phi: n_dof x r, constant) the Galerkin projection of
Eq. (11) is

    M_r(theta) q'' + C_r q' + K_r q = p_r,   M_r = Phi^T M Phi,  C_r = Phi^T C Phi,
    K_r = Phi^T (K_e + K_G) Phi,  p_r = Phi^T P,

the standard of flexible multibody codes (Ritz / modal projection, component
mode synthesis). The full model stays the accuracy reference: with r = n_dof
the reduced model is the full one in other coordinates.

The basis (:func:`ritz_basis`) spans, at ``angles`` crank angles over a
revolution, the lowest ``modes_per_angle`` modes of (K_e(theta), M(theta))
and the quasi-static deflections K_e^-1 P_1, K_e^-1 P_2 under the two parts
of the inertia load (P is linear in the crank speed squared and the crank
acceleration at a given angle: P = omega^2 P_1(theta) + alpha P_2(theta)).
The quasi-static deflections carry the strains the mechanism's inertia
imposes (its forced response below the first resonance); the lowest modes
carry its free vibration. Both move little with the crank angle, so a
constant basis of a few vectors holds them over the whole revolution. The
statics come first, orthonormalised by an SVD in the mass metric of the mean
M over the angles, then the modes with the statics' span removed, likewise;
the basis is truncated at r vectors (directions whose singular value is below
``tol`` times the largest are dropped).

Per evaluation nothing of size n_dof is assembled. Every link matrix X
enters as B(phi)^T X B(phi), and the transform of a link at angle phi is
B = B_0 + cos(phi) B_1 + sin(phi) B_2 (only the joint B's translations
rotate), so with a = (1, cos phi, sin phi)

    Phi^T B^T X B Phi = sum_ij a_i a_j (B_i Phi)^T X (B_j Phi),

exact, with the nine r x r products per link matrix computed once. The
rocker's damping sum_(e,j) g_ej c_unit_ej / omega, the geometric stiffness
sum_e N_e g_unit_e, the inertia load (linear in the link's rigid
accelerations, which are linear in four link-frame quantities), the rocker's
Gauss-point strains (strain_map B Phi) and the outputs (linear in u, u'' and
the axial forces: ElasticLink.mid_values and the crank-pin force of
FourBarModel.outputs, taken as linear maps) are tensors contracted with the
products of a, the loss factors and the axial forces: a few small
matrix-vector products per evaluation.

The kinetostatic axial forces N(theta, omega, alpha) = omega^2 N_1(theta) +
alpha N_2(theta) of the geometric stiffness (the full model solves K_e U = P
for them) are smooth 2 pi-periodic functions of the crank angle: they are
sampled at AXIAL_SAMPLES angles of the full model and evaluated as their
trigonometric interpolant (tested against the full model's); the reduced
K_G = sum_e N_e G_e(phi) is that of these forces, with the elements'
G_e = sum_ab a_a a_b (B_a Phi)^T g_unit_e (B_b Phi) contracted once per crank
angle (only the element at the joint B turns: the others' G_e are constant).
omega of Eq. (9) is the full model's (the same grid and interpolation).

The rocker's damping per Gauss point is of rank two (Eq. (10): c1 + c2 of the
axial strain and of the curvature there), so with the strains S = strain_map
B Phi of the angle the state-dependent damping is
sum_(e,j) g_ej c_unit_ej / omega = S^T diag(d) S / omega, d the loss factors
times the Gauss weights' E A L_e w_j (axial, summed over the element) and
E I L_e w_j (curvature): no per-Gauss-point r x r matrices.

Why statics first: they carry the strains, including the axial ones of
modes far above the load's harmonics that respond quasi-statically; the
lowest modes after them carry the vibration. Ordered by singular value in a
single SVD, the modes (more of them, of unit mass norm) would push the
statics' directions down the list and a small basis would miss the axial
strain. The SVD is in the mass metric so that the [m] and [rad] DOFs are
weighted by their kinetic energy.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from ..damping import ConstantLoss
from ..element import GAUSS_W
from ..integrator import ExponentialIntegrator, StepResult, iterate_passes, not_converged, step_arguments
from . import kernel as _kernel
from . import startup as _startup
from .loads import OMEGA_GRID
from ..pade import DEFAULT_PADE_DELTA, _pade_coefficients, pade_order
from .model import FourBarModel, _motion
from .outputs import step_mean_crank_torque

__all__ = ["ReducedFourBarModel", "ReducedIntegrator", "ritz_basis", "AXIAL_SAMPLES", "BASIS_TOLERANCE", "DEFAULT_BASIS_SIZE",
           "DEFAULT_CONDENSATION"]

#: Default basis size r: the smallest (of 8, 10, ..., 20) whose peak-to-peak mid strains at 200 rpm
#: are within 0.1 % of the full model's at the same step for the rocker heights 1.5 / 2.0 / 2.5 mm;
#: within 1 % of the refined full solution at the FMU's step (tests/test_reduced_fourbar.py).
DEFAULT_BASIS_SIZE = 16

#: The ElasticLinkage FMU's default condense_above [Hz] (ReducedFourBarModel's own default is None, no
#: condensation): the basis directions whose frequency (of the mean configuration) is above it follow the
#: others quasi-statically. 1000 Hz lies in the gap of the default basis' spectrum (below: up to 776 / 897 Hz
#: at rocker 2.0 / 2.5 mm, dynamic; above: from 1.69 kHz, among them the stiff axial directions): peak-to-peak
#: mid strains and crank torque within 0.1 % of the step-converged full model at 1 ms
#: (tests/test_reduced_condensed.py; docs/performance.md).
DEFAULT_CONDENSATION = 1000.0

#: Crank angles per revolution at which the kinetostatic axial forces are sampled for their
#: trigonometric interpolant (harmonics 0 .. AXIAL_SAMPLES / 2 - 1).
AXIAL_SAMPLES = 64
#: The largest reuse tolerance of the kept exponential (ReducedIntegrator(exponential_reuse=tau)): the
#: relative change of the balanced state matrix up to which a step takes an earlier step's exponential
#: and moves the change into its load; the passes' contraction slows as tau grows (docs/performance.md)
EXPONENTIAL_REUSE_MAX = 0.1
#: Steps whose lengths differ by at most this (relative) are the same step for the kept exponential: a host's
#: step t_(k+1) - t_k varies in its last bits (fmpy's t_0 + (k + 1) h - (t_0 + k h)); the kept dt_k's
#: exponential is then taken, an error of at most this in the step's length
SAME_STEP = 1e-9

#: Relative singular value below which a direction of the stacked basis vectors is dropped.
BASIS_TOLERANCE = 1e-10


def _check_basis_arguments(n: int, r, angles, modes_per_angle) -> None:
    """ValueError naming the argument of ritz_basis (for a model of n DOFs) that is out of its range."""
    if isinstance(angles, bool) or not isinstance(angles, (int, np.integer)) or angles < 1:
        raise ValueError(f"angles must be an integer >= 1, got {angles!r}")
    if (isinstance(modes_per_angle, bool) or not isinstance(modes_per_angle, (int, np.integer))
            or not 0 <= modes_per_angle <= n):
        raise ValueError(f"modes_per_angle must be an integer in 0..{n}, got {modes_per_angle!r}")
    if r is not None and (isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 1):
        raise ValueError(f"the basis size r must be an integer >= 1 (capped at the basis rank), got {r!r}")


def ritz_basis(model: FourBarModel, r: int | None = None, *, angles: int = 8, modes_per_angle: int = 4,
               tol: float = BASIS_TOLERANCE) -> np.ndarray:
    """Constant Ritz basis Phi, shape (n_dof, r), of a FourBarModel (module docstring).

    At `angles` equally spaced crank angles: the quasi-static deflections K_e^-1 P_1, K_e^-1 P_2
    (P = omega^2 P_1 + alpha P_2) and the lowest `modes_per_angle` modes of (K_e, M), each of unit
    mass norm. First the static deflections, orthonormalised by an SVD in the mass metric of the
    mean M over the angles (directions below tol times the largest singular value dropped), then
    the modes with that span removed, likewise (none if the statics span the whole space); truncated
    at r columns (None: all; r is capped at the rank found). Phi^T M_mean Phi = I.
    """
    n = model.n_dof
    _check_basis_arguments(n, r, angles, modes_per_angle)
    statics, modes, masses = [], [], []
    for theta in 2.0 * math.pi * np.arange(angles) / angles:
        cfg = model._build_config(float(theta))
        masses.append(cfg.M)
        for w, al in ((1.0, 0.0), (0.0, 1.0)):
            statics.append(np.linalg.solve(cfg.Ke, model._build_load((float(theta), w, al)).p))
        if modes_per_angle:
            modes.append(scipy.linalg.eigh(cfg.Ke, cfg.M, subset_by_index=[0, modes_per_angle - 1])[1])
    L = np.linalg.cholesky(sum(masses) / len(masses))         # M_mean = L L^T; y = L^T u: mass metric

    def orthonormal(Y):
        Y = Y / np.linalg.norm(Y, axis=0)[None, :]
        U, s, _ = np.linalg.svd(Y, full_matrices=False)
        return U[:, :int(np.sum(s > tol * s[0]))] if s.size and s[0] > 0.0 else U[:, :0]

    Q = orthonormal(L.T @ np.column_stack(statics))
    if modes and Q.shape[1] < n:   # (with 1 element per link the statics span the whole space: the modes'
        Y = L.T @ np.hstack(modes)  # remainders are rounding, which orthonormal's scaling would make directions)
        Y = Y - Q @ (Q.T @ Y)
        Q = np.hstack((Q, orthonormal(Y)))
    if r is not None:
        Q = Q[:, :int(r)]
    return scipy.linalg.solve_triangular(L.T, Q, lower=False)


class _Geometry:
    """State-independent quantities at one crank state: kinematics, a = (1, cos, sin) of each link and
    their products, M_r, K_e,r, the constant-loss C_r, omega, the load's link-frame parts k and p_r,
    the kinetostatic axial forces and K_r (None if state dependent), the rocker's strain map S Phi."""

    __slots__ = ("kin", "a_c", "a_r", "aa_c", "aa_r", "M", "Ke", "C_lin", "omega", "k_c", "k_r", "p",
                 "axial", "K", "S", "cond")


_F64 = np.dtype(np.float64)   # the states' dtype (step_with_torque tests identity first: cheaper than ==)
_COMPILED_MOTIONS = _kernel.COMPILED_MOTIONS   # the crank motions the compiled kernel evaluates

#: The products of a = (1, cos, sin) in aa = a (x) a (flat indices) that _T_mkc's rows sum, by
#: _products(a): cos, sin, cos^2, cos sin, sin^2 (the constant a_0 a_0 in _mkc0).
_FOLD = ((1, 3), (2, 6), (4,), (5, 7), (8,))


def _products(c3: float, s3: float, c4: float, s4: float) -> np.ndarray:
    """The distinct non-constant products of a_c (x) a_c, a_r (x) a_r in the order of _FOLD, shape (10,)."""
    return np.array((c3, s3, c3 * c3, c3 * s3, s3 * s3, c4, s4, c4 * c4, c4 * s4, s4 * s4))


def _rotation_parts(link) -> np.ndarray:
    """(B_0, B_1, B_2), shape (3, 3 (N+1), n_dof): B(phi) = B_0 + cos(phi) B_1 + sin(phi) B_2."""
    parts = np.zeros((3, link.n, link.n_dof))
    # kinds of ElasticLink.transform: values (c, s, -s, c, 1)
    part = np.array([1, 2, 2, 1, 0])[link._b_kinds]
    sign = np.array([1.0, 1.0, -1.0, 1.0, 1.0])[link._b_kinds]
    parts[part, link._b_rows, link._b_cols] = sign
    return parts


def _sandwich(P: np.ndarray, X: np.ndarray) -> np.ndarray:
    """T[i, j] = P[i]^T X P[j], flattened to shape (9, r r)."""
    r = P.shape[2]
    return np.matmul(P.transpose(0, 2, 1)[:, None], np.matmul(X, P)[None, :]).reshape(9, r * r)


class ReducedFourBarModel:
    """The four-bar's KED model projected on a constant Ritz basis; a SecondOrderSystem in q (u = Phi q).

    params : FourBarParameters (default: Table 4); r : basis size (default DEFAULT_BASIS_SIZE;
    None: the whole basis of :func:`ritz_basis`; capped at its rank); angles, modes_per_angle, tol: of :func:`ritz_basis`; axial_force: as
    FourBarModel ("kinetostatic" or "elastic"); condense_above [Hz]: static condensation (None, the
    default: none; DEFAULT_CONDENSATION the FMU's default; not with axial_force "elastic"): the basis is
    rotated to the modes of
    its mean (K_e, M) over the crank angles (``basis_frequencies``, ascending) and the ``condensed``
    directions above that frequency (never the slowest one) follow the others quasi-statically (see
    "static condensation" below; ReducedIntegrator steps the others). The state stays z = [q; q'].

    The same interface as FourBarModel (matrices, outputs, quasi_static_state, simulate,
    divergence_cause, ...), with the state z = [q; q'] of shape (2 r,); ``full`` is the full model
    the basis and the references come from, ``basis`` is Phi; :meth:`full_state` maps z to the full
    model's [u; u'].
    """

    def __init__(self, params=None, r: int | None = DEFAULT_BASIS_SIZE, *, angles: int = 8, modes_per_angle: int = 4,
                 tol: float = BASIS_TOLERANCE, axial_force: str = "kinetostatic", kernel: bool | None = None,
                 condense_above: float | None = None, startup_tables: bool = True):
        full = self.full = FourBarModel(params, axial_force=axial_force)
        # the tables computed from the parameters alone: from the start-up tables where they hold them (an
        # FMU's default parameters, linkdamp.fourbar.startup), else computed (and recorded there)
        use = bool(startup_tables)
        self.params, self.geometry, self.law, self.reading = full.params, full.geometry, full.law, full.reading
        self.axial_force = axial_force
        self.coupler, self.rocker, self.n_el = full.coupler, full.rocker, full.n_el
        self.state_dependent = full.state_dependent
        self._stiffening, self._elastic_axial = full._stiffening, full._elastic_axial
        self._rocker_linear = isinstance(self.law, ConstantLoss)
        _check_basis_arguments(full.n_dof, r, angles, modes_per_angle)
        if condense_above is not None:
            if (isinstance(condense_above, bool) or not isinstance(condense_above, (int, float, np.floating))
                    or not (math.isfinite(condense_above) and condense_above > 0.0)):
                raise ValueError(f"condense_above must be None (no condensation) or a frequency > 0 [Hz], "
                                 f"got {condense_above!r}")
            if axial_force == "elastic":
                raise ValueError("condense_above needs a stiffness of the crank state alone: axial_force "
                                 "'kinetostatic', got 'elastic'")
        # the basis (rotated to its mean modes where condensed; the condensation's frequency only splits it)
        rotated = condense_above is not None
        basis_inputs = dict(r=r, angles=angles, modes_per_angle=modes_per_angle, tol=tol, axial_force=axial_force,
                            rotated=rotated)
        keys = {name: _startup.key(name, full.params, **basis_inputs) for name in ("basis", "basis_frequencies")}
        Phi = _startup.lookup(keys["basis"]) if use else None
        freq = _startup.lookup(keys["basis_frequencies"]) if use and rotated else None
        if (Phi is None or Phi.ndim != 2 or Phi.shape[0] != full.n_dof
                or (rotated and (freq is None or freq.shape != (Phi.shape[1],)))):
            Phi = ritz_basis(full, r, angles=angles, modes_per_angle=modes_per_angle, tol=tol)
            if rotated:
                V, freq = self._mean_modes(full, Phi, angles)
                Phi = Phi @ V
                _startup.computed(keys["basis_frequencies"], freq)
            _startup.computed(keys["basis"], Phi)
        r_ = Phi.shape[1]
        self.condense_above, self.condensed, self.basis_frequencies = None, 0, None
        if rotated:
            nc = min(int(np.sum(freq > condense_above)), r_ - 1)     # the slowest direction stays dynamic
            self.condense_above, self.condensed, self.basis_frequencies = float(condense_above), nc, freq
        self.basis = Phi
        self.n_dof = r_
        p = self.params
        links = (self.coupler, self.rocker)
        P = [np.einsum("ian,nr->iar", _rotation_parts(lk), Phi) for lk in links]   # B_i Phi, (3, n, r)
        self._P = P
        # M_r = [aa_c, aa_r] @ TM + lumped, K_e,r likewise
        iB = full.iB
        self._TM = np.vstack([_sandwich(Pl, lk.m) for Pl, lk in zip(P, links)])
        self._M_lumped = p.lumped_mass * Phi[iB].T @ Phi[iB]
        self._TK = np.vstack([_sandwich(Pl, lk.k) for Pl, lk in zip(P, links)])
        # damping: the coupler's constant loss (and a constant-loss rocker) per 1/omega
        self._TC_c = p.coupler_loss_factor * _sandwich(P[0], self.coupler.c_unit_sum)
        if self._rocker_linear:
            self._TC_c = np.vstack([self._TC_c, self.law.eta * _sandwich(P[1], self.rocker.c_unit_sum)])
        lk = self.rocker
        ng = lk.c_unit.shape[1]
        # the rocker's damping S^T diag(d) S: d = [sum_j g_ej wa_j (N,); g_ej wb_j (N ng,)] (module docstring)
        self._damping_weights = np.array([lk.E * lk.area * lk.le * GAUSS_W, lk.E * lk.inertia * lk.le * GAUSS_W])
        # geometric stiffness per unit axial force of each element: [kron(Nc, aa_c), kron(Nr, aa_r)] @ TG
        self._TG = np.vstack([_sandwich(Pl, lk_.g_unit[e]) for Pl, lk_ in zip(P, links)
                              for e in range(lk_.n_el)])
        # inertia load: ar = ax_l E0 + ay_l E1 - w^2 S0 + al (S1 + E2) in each link's frame
        self._Tp = np.vstack([self._load_tensor(Pl, lk_) for Pl, lk_ in zip(P, links)]
                             + [-p.lumped_mass * Phi[iB]])
        # rocker strains at its Gauss points: [eps_n; kappa] = (a @ SP) q
        self._SP = np.einsum("sn,inr->isr", lk.strain_map, P[1]).reshape(3, -1)
        self._n_strain = lk.strain_map.shape[0]
        # element axial forces of the state (axial_force="elastic"): N = (a @ DP) q per link
        self._DP = [np.einsum("en,inr->ier", self._axial_rows(lk_), Pl).reshape(3, -1) for Pl, lk_ in zip(P, links)]
        # omega of Eq. (9): the full model's grid values
        self._omega_nodes = None
        if p.omega is None:
            self._omega_nodes = _startup.table(
                _startup.key("omega_nodes", full.params, grid=OMEGA_GRID, axial_force=axial_force),
                lambda: np.array([full._omega_node(i) for i in range(OMEGA_GRID)]),
                lambda a: a.shape == (OMEGA_GRID,), use)
            # the full model's grid values are these (FourBarModel._omega_node: each once; computed, the same)
            full._omega_nodes.update((i, float(w)) for i, w in enumerate(self._omega_nodes))
        self._harmonics = np.arange(1, AXIAL_SAMPLES // 2, dtype=float)
        self._axial_fourier = None
        if self._stiffening and not self._elastic_axial:
            self._axial_fourier = _startup.table(
                _startup.key("axial_fourier", full.params, samples=AXIAL_SAMPLES, axial_force=axial_force),
                self._axial_interpolant, lambda a: a.shape == (AXIAL_SAMPLES - 1, 4 * self.n_el), use)
        # one product per crank state: [aa_c, aa_r] @ [TM | TK | TC] -> M_r, K_e,r, omega C_lin, with the
        # equal products of aa (a_i a_j = a_j a_i) summed and the constant ones (a_0 a_0 = 1) of both links
        # and the lumped mass in _mkc0: _mkc0 + _products(a) @ _T_mkc (_FOLD: the rows of aa summed)
        rr = r_ * r_
        TC = np.zeros((18, rr))
        TC[:self._TC_c.shape[0]] = self._TC_c
        T = np.hstack((self._TM, self._TK, TC))
        self._mkc0 = T[0] + T[9]
        self._mkc0[:rr] += self._M_lumped.ravel()
        self._T_mkc = np.array([sum(T[9 * link + k] for k in rows) for link in (0, 1) for rows in _FOLD])
        self._rr = rr
        # the kinetostatic K_G of the interpolated axial forces (else state dependent or none)
        self._kinetostatic = self._axial_fourier is not None
        self._out = [_startup.table(_startup.key(name, full.params, **basis_inputs),   # of the basis and parameters
                                    lambda Pl=Pl, lk_=lk_: self._output_tensor(Pl, lk_, torque=(lk_ is self.coupler)),
                                    lambda a, lk_=lk_: a.ndim == 2 and a.shape[1] == 3 * (3 + lk_.n_el) * r_ + 4, use)
                     for name, Pl, lk_ in zip(("output_tensor_coupler", "output_tensor_rocker"), P, links)]
        self._key = None
        self._geo = None
        if kernel not in (None, True, False):
            raise ValueError(f"kernel must be None (the compiled step when available), True or False, got {kernel!r}")
        self._kernel = _kernel.kernel_for(self, kernel)   # linkdamp.fourbar.kernel: the compiled step, or None

    # ------------------------------------------------------------ precomputation
    @staticmethod
    def _mean_modes(full, Phi, angles: int):
        """(V, f): V (r, r) the modes of the basis' mean (K_e, M) over `angles` crank angles by ascending
        frequency f [Hz], V^T M_mean,r V = I: Phi V orders the basis from the slowest to the stiffest direction."""
        th = 2.0 * math.pi * np.arange(angles) / angles
        cfgs = [full._build_config(float(t)) for t in th]
        Km = sum(Phi.T @ c.Ke @ Phi for c in cfgs) / angles
        Mm = sum(Phi.T @ c.M @ Phi for c in cfgs) / angles
        lam, V = scipy.linalg.eigh(Km, Mm)
        return V, np.sqrt(np.maximum(lam, 0.0)) / (2.0 * math.pi)

    @staticmethod
    def _accel_vectors(lk) -> np.ndarray:
        """(E0, E1, S0, S1 + E2), shape (4, n): the rigid accelerations' link-frame parts."""
        V = np.zeros((4, lk.n))
        V[0, 0::3] = 1.0
        V[1, 1::3] = 1.0
        V[2, 0::3] = lk.stations
        V[3, 1::3] = lk.stations
        V[3, 2::3] = 1.0
        return V

    def _load_tensor(self, Pl, lk) -> np.ndarray:
        """-(B_i Phi)^T m V_k, shape (12, r): p_r of the link = kron(a, k) @ it, k = (ax, ay, -w^2, al)."""
        return -np.einsum("inr,nm,km->ikr", Pl, lk.m, self._accel_vectors(lk)).reshape(12, -1)

    @staticmethod
    def _axial_rows(lk) -> np.ndarray:
        """D with N_e = D @ link vector (ElasticLink.axial_forces), shape (N, n)."""
        return np.stack([lk.axial_forces(e) for e in np.eye(lk.n)], axis=1)

    def _axial_interpolant(self):
        """Trigonometric interpolants of N_1, N_2 (N = omega^2 N_1 + alpha N_2), coefficients (2K+1, 2 n_el, 2)."""
        full = self.full
        th = 2.0 * math.pi * np.arange(AXIAL_SAMPLES) / AXIAL_SAMPLES
        samples = np.empty((AXIAL_SAMPLES, 2, 2 * self.n_el))
        for j, t in enumerate(th):
            for k, (w, al) in enumerate(((1.0, 0.0), (0.0, 1.0))):
                ld = full._build_load((float(t), w, al))
                samples[j, k] = np.concatenate(full._kinetostatic_axial(ld))
        K = AXIAL_SAMPLES // 2 - 1
        c = np.fft.rfft(samples, axis=0) / AXIAL_SAMPLES            # (AXIAL_SAMPLES/2 + 1, 2, 2N)
        coef = np.empty((2 * K + 1, 2, 2 * self.n_el))
        coef[0] = c[0].real
        coef[1:K + 1] = 2.0 * c[1:K + 1].real                        # cos k theta
        coef[K + 1:] = -2.0 * c[1:K + 1].imag                        # sin k theta
        return coef.reshape(2 * K + 1, -1)

    def _output_tensor(self, Pl, lk, torque: bool) -> np.ndarray:
        """Rows (axial, bending, deflection[, crank-pin force x, y in the link frame]) as a map of the
        features [kron(a, q), kron(kron(N, a), q), kron(a, q''), kron(a, q') / omega, k]."""
        n, N = lk.n, lk.n_el
        zero, zeroN = np.zeros(n), np.zeros(N)
        eye = np.eye(n)
        Ru = np.array([lk.mid_values(e, zero, zeroN) for e in eye]).T               # (3, n)
        Ra = np.array([lk.mid_values(zero, e, zeroN) for e in eye]).T
        Rg = np.array([[np.array(lk.mid_values(e, zero, np.eye(N)[k])) - Ru[:, j] for j, e in enumerate(eye)]
                       for k in range(N)]).transpose(0, 2, 1)                      # (N, 3, n)
        Rv = np.zeros((3, n))
        if torque:   # f_loc[0:2] of the coupler's first element at the pin (FourBarModel.outputs)
            d = lk.elem_dofs[0]
            F = lambda X: np.array([np.bincount(d, X[i], minlength=n) for i in (0, 1)])  # noqa: E731
            Ru = np.vstack([Ru, F(lk.ke)])
            Ra = np.vstack([Ra, F(lk.me)])
            Rv = np.vstack([Rv, self.params.coupler_loss_factor * F(lk.c_unit_sum[np.ix_(d, d)])])
            Rg = np.concatenate([Rg, np.stack([F(lk.ge) if k == 0 else np.zeros((2, n)) for k in range(N)])],
                                axis=1)
        rows = Ru.shape[0]
        parts = [np.einsum("on,inr->oir", Ru, Pl).reshape(rows, -1),
                 np.einsum("kon,inr->okir", Rg, Pl).reshape(rows, -1),
                 np.einsum("on,inr->oir", Ra, Pl).reshape(rows, -1),
                 np.einsum("on,inr->oir", Rv, Pl).reshape(rows, -1),
                 Ra @ self._accel_vectors(lk).T]
        return np.hstack(parts)

    # ------------------------------------------------------------------ per time
    def _omega_at(self, theta: float) -> float:
        """omega of Eq. (9) [rad/s], as FourBarModel._omega."""
        if self._omega_nodes is None:
            return float(self.params.omega)
        x = (theta % (2.0 * math.pi)) * (OMEGA_GRID / (2.0 * math.pi))
        i = min(int(x), OMEGA_GRID - 1)
        f = x - i
        nodes = self._omega_nodes
        return float((1.0 - f) * nodes[i] + f * nodes[(i + 1) % OMEGA_GRID])

    def _kinetostatic_axial(self, theta: float, w: float, al: float) -> np.ndarray:
        """Kinetostatic axial forces (coupler elements, rocker elements) [N], shape (2 N,)."""
        return self._kinetostatic_axial_exact(theta, w, al)

    def _kinetostatic_axial_exact(self, theta: float, w: float, al: float) -> np.ndarray:
        x = theta * self._harmonics
        h = np.concatenate(((1.0,), np.cos(x), np.sin(x)))
        return (h @ self._axial_fourier).reshape(2, -1).T @ np.array([w * w, al])

    def _geometry_at(self, theta: float, w: float, al: float):
        """The state-independent quantities at a crank state (cached for the last one)."""
        key = (theta, w, al)
        if self._key == key:
            return self._geo
        kin = self.geometry._state_scalar(theta, w, al)
        c3, s3 = math.cos(kin["phi3"]), math.sin(kin["phi3"])
        c4, s4 = math.cos(kin["phi4"]), math.sin(kin["phi4"])
        a = np.array((1.0, c3, s3, c3, c3 * c3, c3 * s3, s3, s3 * c3, s3 * s3,
                      1.0, c4, s4, c4, c4 * c4, c4 * s4, s4, s4 * c4, s4 * s4))
        a_c, a_r, aa_c, aa_r = a[:3], a[9:12], a[:9], a[9:]
        r, rr = self.n_dof, self._rr
        mkc = self._mkc0 + _products(c3, s3, c4, s4) @ self._T_mkc
        M = mkc[:rr].reshape(r, r)
        Ke = mkc[rr:2 * rr].reshape(r, r)
        omega = self._omega_at(theta)
        C_lin = mkc[2 * rr:].reshape(r, r) * (1.0 / omega)
        aA, aB = kin["aA"], kin["aB"]
        k_c = (aA[0] * c3 + aA[1] * s3, -aA[0] * s3 + aA[1] * c3, -kin["w3"] ** 2, kin["a3"])
        k_r = (0.0, 0.0, -kin["w4"] ** 2, kin["a4"])
        p = np.array([x * y for x in (1.0, c3, s3) for y in k_c] + [x * y for x in (1.0, c4, s4) for y in k_r]
                     + [aB[0], aB[1]]) @ self._Tp
        axial = K = None
        if self._kinetostatic:
            x = theta * self._harmonics
            h = np.concatenate(((1.0,), np.cos(x), np.sin(x)))
            axial = (h @ self._axial_fourier).reshape(2, -1).T @ np.array([w * w, al])
            K = Ke + (axial @ self._element_geometric(aa_c, aa_r)).reshape(r, r)
        elif not self._stiffening:
            K = Ke
        g = _Geometry()
        g.kin, g.a_c, g.a_r, g.aa_c, g.aa_r, g.M, g.Ke, g.C_lin, g.omega = kin, a_c, a_r, aa_c, aa_r, M, Ke, C_lin, omega
        g.k_c, g.k_r, g.p, g.axial, g.K = k_c, k_r, p, axial, K
        g.S = (a_r @ self._SP).reshape(self._n_strain, r)
        g.cond = None
        self._key, self._geo = key, g
        return g

    def _element_geometric(self, aa_c, aa_r) -> np.ndarray:
        """G_e = sum_ab aa[ab] (B_a Phi)^T g_unit_e (B_b Phi) of each element (coupler, rocker), shape (2 N, r r):
        K_G = axial @ G_e."""
        N = self.n_el
        T = self._TG.reshape(2, N, 9, -1)
        return np.concatenate((np.einsum("b,ebk->ek", aa_c, T[0]), np.einsum("b,ebk->ek", aa_r, T[1])))

    def _state_axial(self, g, q) -> np.ndarray:
        """Element axial forces (coupler, rocker) [N] of the state q, shape (2 N,)."""
        return np.concatenate(((g.a_c @ self._DP[0]).reshape(self.n_el, -1) @ q,
                               (g.a_r @ self._DP[1]).reshape(self.n_el, -1) @ q))

    def _axial_and_stiffness(self, g, q):
        """(axial forces or None, K_r) of the state q."""
        if g.K is not None:
            return g.axial, g.K
        axial = self._state_axial(g, q)
        return axial, g.Ke + (axial @ self._element_geometric(g.aa_c, g.aa_r)).reshape(self.n_dof, self.n_dof)

    def _damping_of(self, g, q, qd) -> np.ndarray:
        """C_r(q, q') of Eq. (11), shape (r, r): C_lin + S^T diag(d) S / omega."""
        if self._rocker_linear:
            return g.C_lin
        S, d = g.S, self._damping_diagonal(g, q, qd)
        return g.C_lin + ((S.T * d) @ S) * (1.0 / g.omega)

    def _damping_force(self, g, q, qd) -> np.ndarray:
        """C_r(q, q') q' of Eq. (11), shape (r,): C_lin q' + S^T (d S q') / omega."""
        if self._rocker_linear:
            return g.C_lin @ qd
        S, d = g.S, self._damping_diagonal(g, q, qd)
        return g.C_lin @ qd + (S.T @ (d * (S @ qd))) * (1.0 / g.omega)

    def _damping_diagonal(self, g, q, qd) -> np.ndarray:
        """d of the rocker's damping S^T diag(d) S / omega (module docstring), shape (N (1 + n_gauss),): the
        loss factors of the state's strain amplitudes at the Gauss points times the damping weights."""
        omega, S = g.omega, g.S
        N = self.n_el
        x = S @ q
        eps_n, kappa = x[:N, None], x[N:].reshape(N, -1)
        half_h = 0.5 * self.rocker.height
        if self.reading == "instantaneous":
            amp = np.abs(eps_n) + half_h * np.abs(kappa)
        else:
            v = (S @ qd) / omega
            # sqrt(x^2 + v^2): hypot's value to an ulp without its scaling (which strains never need), as the
            # compiled kernel computes it
            va, vk = v[:N, None], v[N:].reshape(N, -1)
            amp = np.sqrt(eps_n * eps_n + va * va) + half_h * np.sqrt(kappa * kappa + vk * vk)
        g = self.law.of_valid_amplitudes(amp)     # amp >= 0 or NaN by construction (NaN: checked path raises)
        wa, wb = self._damping_weights
        return np.concatenate(((g * wa).sum(axis=1), (g * wb).ravel()))

    # ------------------------------------------------------- SecondOrderSystem
    def matrices(self, t: float, q: np.ndarray, qd: np.ndarray, motion):
        """(M_r, C_r, K_r, p_r) at time t [s], state (q, q') and crank motion; shapes (r, r) x3, (r,)."""
        g = self._geometry_at(*_motion(motion).state(t))
        return g.M, self._damping_of(g, q, qd), self._axial_and_stiffness(g, q)[1], g.p

    rhs = FourBarModel.rhs
    jacobian = FourBarModel.jacobian

    # -------------------------------------------------------- static condensation
    # With condensed = c > 0 the last c basis directions (the modes of the mean (K_e, M) above
    # condense_above: among them the links' axial ones at 7.9-27 kHz) follow the others quasi-statically:
    # q = (s, f), their inertia and damping forces neglected, f = G s + h with G = -K_ff^-1 K_fs,
    # h = K_ff^-1 p_f of the crank state, and the dynamics are those of s in the Guyan projection
    # q = T s + (0, h), T = (I, G): T^T M T s'' + T^T C T s' + (K_ss + K_sf G) s = p_s + G^T p_f
    # (T^T K (0, h) = 0). The step (ReducedIntegrator) advances [s; s'] with the exponential of these
    # 2 (r - c) x 2 (r - c) matrices and sets f = G s + h, f' = G s' with (G, h) of the step's end.
    def _condensation(self, g):
        """(G, h, M_c, K_c, p_c, T^T C_lin T, S T) of the crank state's geometry g (kept on it)."""
        c = g.cond
        if c is None:
            ns = self.n_dof - self.condensed
            K, p = g.K, g.p
            sol = np.linalg.solve(K[ns:, ns:], np.column_stack((K[ns:, :ns], p[ns:])))
            G, h = -sol[:, :ns], sol[:, ns]
            c = g.cond = (G, h, self._guyan(g.M, G), K[:ns, :ns] + K[:ns, ns:] @ G, p[:ns] + G.T @ p[ns:],
                          self._guyan(g.C_lin, G), g.S[:, :ns] + g.S[:, ns:] @ G)
        return c

    def _guyan(self, X: np.ndarray, G: np.ndarray) -> np.ndarray:
        """T^T X T, T = (I, G): X_ss + X_sf G + G^T (X_fs + X_ff G)."""
        ns = self.n_dof - self.condensed
        W = X[:, :ns] + X[:, ns:] @ G
        return W[:ns] + G.T @ W[ns:]

    def condensed_matrices(self, t: float, q: np.ndarray, qd: np.ndarray, motion):
        """(M_c, C_c, K_c, p_c) of the slow coordinates s = q[:r - condensed] at time t [s], state (q, q')
        (the damping's strains of the whole q); M_c, K_c, p_c are the same arrays for the same crank state."""
        g = self._geometry_at(*_motion(motion).state(t))
        _, _, Mc, Kc, pc, Cc, ST = self._condensation(g)
        if not self._rocker_linear:     # T^T (C_lin + S^T diag(d) S / omega) T
            Cc = Cc + ((ST.T * self._damping_diagonal(g, q, qd)) @ ST) * (1.0 / g.omega)
        return Mc, Cc, Kc, pc

    def static_part(self, t: float, motion):
        """(G, h) with f = G s + h of the condensed directions at the crank state of time t [s]."""
        G, h = self._condensation(self._geometry_at(*_motion(motion).state(t)))[:2]
        return G, h


    # ------------------------------------------------------------------ outputs
    def outputs(self, t: float, z: np.ndarray, motion) -> dict:
        """FourBarModel.outputs of the state z = [q; q'] (shape (2 r,)): dict with the keys OUTPUT_NAMES."""
        r = self.n_dof
        z = np.asarray(z, dtype=float)
        k = self._kernel
        if k is not None and type(motion) in _COMPILED_MOTIONS and z.shape == (2 * r,) and isinstance(t, (int, float)):
            out = k.outputs(t, np.ascontiguousarray(z), motion)
            if out is not None:
                return dict(zip(_kernel.OUTPUT_KEYS, out.tolist()))
        q, qd = z[:r], z[r:]
        theta, w, al = motion.state(t)
        g = self._geometry_at(theta, w, al)
        kin, a_c, omega = g.kin, g.a_c, g.omega
        cqd = self._damping_force(g, q, qd)
        axial, K = self._axial_and_stiffness(g, q)
        qdd = np.linalg.solve(g.M, g.p - cqd - K @ q)
        N = self.n_el
        if axial is None:
            axial = np.zeros(2 * N)
        c, rk = (self._link_rows(a, ax, k, T, q, qd, qdd, omega)
                 for a, ax, k, T in ((a_c, axial[:N], g.k_c, self._out[0]), (g.a_r, axial[N:], g.k_r, self._out[1])))
        A = kin["A"]
        fx, fy = self._pin_force(a_c, c)
        return {"coupler_mid_strain": float(c[0] + c[1]), "rocker_mid_strain": float(rk[0] + rk[1]),
                "coupler_mid_strain_axial": float(c[0]), "coupler_mid_strain_bending": float(c[1]),
                "rocker_mid_strain_axial": float(rk[0]), "rocker_mid_strain_bending": float(rk[1]),
                "coupler_mid_deflection": float(c[2]), "rocker_mid_deflection": float(rk[2]),
                "crank_angle": float(theta), "rocker_angle": float(kin["phi4"]),
                "crank_torque": float(A[0] * fy - A[1] * fx)}

    @staticmethod
    def _link_rows(a, ax, k, T, q, qd, qdd, omega) -> np.ndarray:
        """A link's output rows T @ features (_output_tensor) of (q, q', q'') at its (1, cos, sin) a, element
        axial forces ax and rigid-acceleration quantities k."""
        # outer products by broadcasting (np.outer's own arithmetic, without its wrapper's cost)
        a_ = a[:, None]
        aq = (a_ * q).ravel()
        f = np.concatenate((aq, (ax[:, None] * aq).ravel(), (a_ * qdd).ravel(), (a_ * qd).ravel() * (1.0 / omega), k))
        return T @ f

    @staticmethod
    def _pin_force(a_c, c):
        """(F_x, F_y) [N] of the crank pin's force on the coupler from its link-frame rows c[3], c[4]."""
        c3, s3 = a_c[1], a_c[2]
        return c3 * c[3] - s3 * c[4], s3 * c[3] + c3 * c[4]

    def crank_torque_at(self, t: float, z: np.ndarray, qdd: np.ndarray, motion) -> float:
        """The crank_torque of :meth:`outputs` [N m] at time t [s] and state z = [q; q'] (2 r,) with the
        accelerations q'' = qdd (r,) given instead of solved from the equations of motion (Python; the
        compiled step-mean torque does the same)."""
        r = self.n_dof
        z = np.asarray(z, dtype=float)
        g = self._geometry_at(*motion.state(t))
        axial = self._axial_and_stiffness(g, z[:r])[0]
        ax = np.zeros(self.n_el) if axial is None else axial[:self.n_el]
        c = self._link_rows(g.a_c, ax, g.k_c, self._out[0], z[:r], z[r:], np.asarray(qdd, dtype=float), g.omega)
        fx, fy = self._pin_force(g.a_c, c)
        A = g.kin["A"]
        return float(A[0] * fy - A[1] * fx)

    def rocker_strain_amplitude(self, theta: float, z: np.ndarray, reading: str = "instantaneous") -> float:
        """Largest extreme-fibre strain [1] over the rocker's Gauss points (as
        linkdamp.periodic.rocker_strain_amplitude, "instantaneous" reading, or "amplitude" with omega of
        Eq. (9) at theta)."""
        r = self.n_dof
        kin = self.geometry._state_scalar(float(theta), 0.0, 0.0)
        a_r = np.array([1.0, math.cos(kin["phi4"]), math.sin(kin["phi4"])])
        S = (a_r @ self._SP).reshape(self._n_strain, r)
        N = self.n_el
        x = S @ z[:r]
        eps_n, kappa = x[:N, None], x[N:].reshape(N, -1)
        half_h = 0.5 * self.rocker.height
        if reading == "instantaneous":
            return float(np.max(np.abs(eps_n) + half_h * np.abs(kappa)))
        v = (S @ z[r:]) / self._omega_at(float(theta))
        return float(np.max(np.hypot(eps_n, v[:N, None]) + half_h * np.hypot(kappa, v[N:].reshape(N, -1))))

    def rocker_strain_amplitude_at(self, t: float, z: np.ndarray, motion) -> float:
        """rocker_strain_amplitude(theta, z, "instantaneous") at the crank state motion.state(t), from
        the geometry kept by the last outputs (or matrices) at that state: no kinematics again."""
        if self._kernel is not None:     # the outputs ran compiled and kept no geometry here
            return self.rocker_strain_amplitude(motion.state(t)[0], z, "instantaneous")
        g = self._geometry_at(*motion.state(t))
        N = self.n_el
        x = g.S @ z[:self.n_dof]
        eps_n, kappa = x[:N, None], x[N:].reshape(N, -1)
        return float(np.max(np.abs(eps_n) + (0.5 * self.rocker.height) * np.abs(kappa)))

    def full_state(self, z: np.ndarray) -> np.ndarray:
        """[u; u'] = [Phi q; Phi q'] of the full model, shape (2 n_dof_full,)."""
        r = self.n_dof
        return np.concatenate((self.basis @ z[:r], self.basis @ z[r:]))

    # ------------------------------------------------------------ quasi-static
    def _solve_static(self, g, rhs: np.ndarray, tol: float = 1e-10, max_iter: int = 200) -> np.ndarray:
        """q with K_r(q) q = rhs, shape (r,); elastic axial forces by fixed point."""
        if not self._elastic_axial:
            return np.linalg.solve(g.K, rhs)
        q = np.linalg.solve(g.Ke, rhs)
        for _ in range(max_iter):
            q_new = np.linalg.solve(self._axial_and_stiffness(g, q)[1], rhs)
            if float(np.max(np.abs(q_new - q))) <= tol * float(np.max(np.abs(q_new))):
                return q_new
            q = q_new
        raise RuntimeError("geometric-stiffness fixed point did not converge (axial force near buckling?)")

    def _quasi_static_u(self, theta: float, w: float, al: float) -> np.ndarray:
        g = self._geometry_at(float(theta), float(w), float(al))
        return self._solve_static(g, g.p)

    def _dynamic_correction(self, crank_state, u0: np.ndarray, ud: np.ndarray, udd: np.ndarray) -> np.ndarray:
        """q with K_r q = p_r - M_r qdd - C_r(q0, qd) qd at the crank state (theta, w, al)."""
        g = self._geometry_at(*crank_state)
        return self._solve_static(g, g.p - g.M @ udd - self._damping_of(g, u0, ud) @ ud)

    _corrected_u = FourBarModel._corrected_u

    quasi_static_state = FourBarModel.quasi_static_state

    # --------------------------------------------------- stability (full model's)
    def euler_loads(self):
        return self.full.euler_loads()

    def compressive_axial_forces(self, crank_speed: float, samples: int = 72):
        return self.full.compressive_axial_forces(crank_speed, samples)

    def divergence_cause(self, crank_speed: float) -> str:
        return self.full.divergence_cause(crank_speed)

    def natural_frequencies(self, theta: float, k: int = 1) -> np.ndarray:
        """Lowest k undamped natural frequencies [Hz] of the reduced system (K_e,r, M_r) at theta [rad]."""
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= self.n_dof:
            raise ValueError(f"k must be an integer in 1..{self.n_dof}, got {k!r}")
        g = self._geometry_at(float(theta), 0.0, 0.0)
        lam = scipy.linalg.eigh(g.Ke, g.M, eigvals_only=True, subset_by_index=[0, k - 1])
        return np.sqrt(lam) / (2.0 * math.pi)

    rigid_inverse_dynamics_torque = FourBarModel.rigid_inverse_dynamics_torque
    simulate = FourBarModel.simulate



def _step_result(z, passes: int, converged: bool, change: float, message: str) -> StepResult:
    """StepResult(z, passes, converged, change, message), the same object, without the frozen dataclass's
    __init__ (an object.__setattr__ per field: a fifth of the Python work of a compiled step at the FMU's
    defaults): its fields written into its __dict__ at once."""
    result = _new(StepResult)
    result.__dict__.update(z=z, passes=passes, converged=converged, change=change, message=message)
    return result


_new = object.__new__


class ReducedIntegrator:
    """Sec. 4/5 (Eq. (14), the iteration of Eq. (15)/(16), the Padé exponential with scaling and
    squaring) specialised for ReducedFourBarModel: the arguments, ``step`` and ``march`` of
    ExponentialIntegrator, the same passes and convergence test.

    iteration="exponential" (the paper's): a new exponential of the pass's (M, C, K) in every pass,
    as ExponentialIntegrator, with the balancing scale (powers of two, an exact similarity)
    computed once from the undamped state matrix of the first step, the Padé sums from one
    stacked product of the powers of (F dt / 2^j)^2, Gamma formed by the squarings
    (Gamma_2h = Gamma_h + Phi_h Gamma_h) and applied as one product.

    iteration="forcing" (the fast one): the exponential of pass 1 is kept and the change of C and
    K in later passes moves into the load, as in ExponentialIntegrator.

    exponential_reuse = tau (iteration="forcing" only; 0 <= tau <= EXPONENTIAL_REUSE_MAX, dimensionless):
    0, a new exponential in every step. tau > 0: a step whose state matrix F (pass 1's) differs from
    the kept one F_k, that of the last step that computed an exponential, by at most tau in the balanced
    infinity norm, ||D^-1 (F - F_k) D|| <= tau ||D^-1 F_k D|| (D = diag(s_k), the balancing of the
    exponential when the first key was made, kept in the key and handed on to the keys after it: a relative
    change, free of units, that depends on the keys alone, not on the balancing a new integrator takes from
    its own first step), with the same step (dt within SAME_STEP of the kept dt_k, whose
    exponential it takes) and the same size (the condensation's partition), takes F_k's Gamma and solves y' = F_k y + (F - F_k) y + b: its rate F y0 +
    M^-1 f as without reuse (F y0 = F_k y0 + (F - F_k) y0), and the defect's rest (F - F_k) (y - y0)
    linear over the step through the previous pass's end y_(k-1): its response W w, w = [0; (F - F_k)
    (y_(k-1) - y0)], W = F_k^-1 (Gamma_k - dt I) / dt = int_0^dt e^(F_k (dt - s)) s ds / dt, is Gamma_k u /
    dt - u with u = F_k^-1 w = [F_bl^-1 w_bot; 0] (F_k = [[0, I], [F_bl, F_br]]; Gamma_k and F_k commute), so
    that a pass applies Gamma_k once, to rate + u / dt: a consistent integration of the step's own
    equations whose error falls with tau; a linear system then iterates too. Any other step computes F's
    exponential, which becomes the kept one once the step is taken (converged). With tau > 0 every step
    applies Gamma_k as F_k^-1 (e^(F_k dt) - I) (_apply_kept: a product with e^(F_k dt) and a solve with
    F_k's blocks, cheaper per pass than Gamma's squarings), the same Gamma up to rounding.

    Every result is a pure function of (z0, t0, dt, inputs) and, with tau > 0, of the kept key
    (kept_exponential: dt and F_k; its exponential is a function of them, computed again where it is not
    at hand), which an FMU state therefore carries; the integrator holds nothing else that changes
    results (a kept exponential is that of the same arrays).
    """

    def __init__(self, system, tol: float = 1e-9, max_passes: int = 30,
                 pade_delta: float = DEFAULT_PADE_DELTA, iteration: str = "exponential",
                 exponential_reuse: float = 0.0):
        ref = ExponentialIntegrator(system, tol=tol, max_passes=max_passes, pade_delta=pade_delta,
                                    iteration=iteration)     # validates the arguments
        tau = exponential_reuse
        if (isinstance(tau, bool) or not isinstance(tau, (int, float)) or not math.isfinite(tau)
                or not 0.0 <= tau <= EXPONENTIAL_REUSE_MAX):
            raise ValueError(f"exponential_reuse must be in [0, {EXPONENTIAL_REUSE_MAX!r}] [1], got {tau!r}")
        if tau and iteration != "forcing":
            raise ValueError(f"exponential_reuse = {tau!r} needs iteration='forcing' (the paper's iteration takes "
                             f"a new exponential in every pass), got iteration={iteration!r}")
        self.system, self.n_dof, self.tol, self.max_passes = system, ref.n_dof, ref.tol, ref.max_passes
        self.pade_delta, self.iteration = ref.pade_delta, iteration
        q = self._q = pade_order(ref.pade_delta)
        c = (1.0,) + _pade_coefficients(q)
        k = q // 2 + 1                                   # powers I, X^2, ..., X^(2 (k-1)) of X = F dt / 2^j
        self._coef = np.zeros((2, k))
        for i in range(k):
            self._coef[0, i] = c[2 * i]
            if 2 * i + 1 <= q:
                self._coef[1, i] = c[2 * i + 1]
        self._nc = getattr(system, "condensed", 0)       # directions condensed statically (the model's)
        self._eye2 = np.eye(2 * (self.n_dof - self._nc))
        self._ratio = None
        self._key = None
        self.exponentials = 0
        self._compiled = None      # the kernel's view with this integrator's settings (after the first step)
        self._advance = None       # its ldk_advance (ReducedKernel.advancer)
        self._z_shape = (2 * self.n_dof,)
        self.exponential_reuse = float(tau)
        # the kept exponential's key, shared with the compiled step (_reduced_kernel.c, kept_exponential):
        # [current slot (-1 none, 0, 1), the slot a new exponential was written to, then two slots of (dt, n2,
        # the balancing s with room for 2 n_dof, F with room for (2 n_dof)^2)]; None with tau = 0
        self._slot = 2 + 2 * self.n_dof + 4 * self.n_dof ** 2
        self._f_at = 2 + 2 * self.n_dof      # F's place in a slot
        self._keys = np.array([-1.0, -1.0] + [math.nan] * (2 * self._slot)) if tau else None
        self._kept_gamma = None    # (dt, F_k's bytes, Gamma) of the Python step (not state: a function of the key)

    def _scale(self, F) -> np.ndarray:
        """F_B = F * ratio = D^-1 F D (D = diag(s), powers of two, from the undamped part of the first F)."""
        if self._ratio is None:
            n = F.shape[0] // 2
            undamped = F.copy()
            undamped[n:, n:] = 0.0
            s = self._balance = scipy.linalg.matrix_balance(undamped, permute=False, separate=True)[1][0]
            self._ratio = s[None, :] / s[:, None]
        return self._ratio

    def _state_matrix(self, M, C, K):
        n = M.shape[0]
        sol = np.linalg.solve(M, np.hstack((K, C)))     # M^-1 [K, C], solved (no M^-1 formed)
        F = np.zeros((2 * n, 2 * n))
        F[:n, n:] = self._eye2[:n, :n]
        F[n:, :n] = -sol[:, :n]
        F[n:, n:] = -sol[:, n:]
        return F, M

    def _gamma(self, F, dt: float, phi: bool = False) -> np.ndarray:
        """Gamma = int_0^dt e^(F t) dt by Sec. 5 on Van Loan's block matrix (pade._scaled_phi_gamma); phi:
        e^(F dt) instead (the same squarings)."""
        ratio = self._scale(F)
        A = (F * ratio) * dt
        norm = float(np.abs(A).sum(axis=1).max()) + dt
        if not math.isfinite(norm):
            raise FloatingPointError("non-finite M^-1 K or M^-1 C (ill-conditioned M?)")
        j = max(0, math.frexp(norm)[1])
        As = np.ldexp(A, -j) if j else A
        hs = math.ldexp(dt, -j)
        A2 = As @ As
        powers = [self._eye2, A2]
        while len(powers) < self._coef.shape[1]:
            powers.append(powers[-1] @ A2)
        E, P = np.tensordot(self._coef, np.stack(powers[:self._coef.shape[1]]), 1)
        odd = As @ P
        n2 = F.shape[0]
        sol = np.linalg.solve(E - odd, np.hstack((E + odd, (2.0 * hs) * P)))
        expm, gam = sol[:, :n2], sol[:, n2:]
        for _ in range(j):
            gam = gam + expm @ gam
            expm = expm @ expm
        self.exponentials += 1
        return (expm if phi else gam) / ratio      # Gamma = D Gamma_B D^-1

    def exponential(self, M, C, K, dt: float):
        """(F, Gamma, M) of (M, C, K, dt) (kept for the same arrays; M for the solves M^-1 f)."""
        key = self._key
        if key is not None and key[0] == dt and key[1] is M and key[2] is C and key[3] is K:
            return self._ex
        F, _ = self._state_matrix(M, C, K)
        ex = (F, self._gamma(F, dt), M)
        self._key, self._ex = (dt, M, C, K), ex
        return ex

    def kept_exponential(self):
        """The key of the kept exponential (state, as z: with exponential_reuse > 0 the next step's result
        depends on it): [dt [s], F_k as n2 lists of n2 floats, the balancing s_k it was made with (n2 floats)],
        or None (none kept, or exponential_reuse 0). Plain floats, so that states compare with == and serialize
        as they are."""
        keys = self._keys
        if keys is None or keys[0] not in (0.0, 1.0):
            return None
        off = 2 + int(keys[0]) * self._slot
        n2, f = int(keys[off + 1]), off + self._f_at
        return [float(keys[off]), keys[f:f + n2 * n2].reshape(n2, n2).tolist(), keys[off + 2:off + 2 + n2].tolist()]

    def set_kept_exponential(self, key) -> None:
        """Restore a key of kept_exponential (None: none kept); no effect with exponential_reuse 0. The
        exponential itself is computed again from it when a step takes it (the same bits)."""
        keys = self._keys
        if keys is None:
            return
        if key is not None:
            dt, F, s = self._checked_key(key)
            n2 = F.shape[0]
        keys[0] = keys[1] = -1.0
        if key is not None:
            keys[2], keys[3] = dt, n2
            keys[4:4 + n2] = s
            keys[2 + self._f_at:2 + self._f_at + n2 * n2] = F.ravel()
            keys[0] = 0.0

    def _checked_key(self, key):
        """(dt, F, s) of a key of kept_exponential, or ValueError naming the field, what it must be and the
        value: dt finite > 0 [s], F square of an even size 2 ... 2 n_dof and finite, s of F's size, finite, > 0."""
        try:
            dt, F, s = float(key[0]), np.asarray(key[1], dtype=float), np.asarray(key[2], dtype=float)
        except (TypeError, ValueError, IndexError, KeyError) as exc:
            raise ValueError(f"kept exponential key: expected [dt, F (n2 lists of n2 floats), s (n2 floats)], "
                             f"got {str(key)[:80]} ({exc})") from None
        n_max = 2 * self.n_dof
        if F.ndim != 2 or F.shape[0] != F.shape[1] or F.shape[0] % 2 or not 2 <= F.shape[0] <= n_max:
            raise ValueError(f"kept exponential key: F must be square of an even size 2 ... {n_max}, "
                             f"got shape {F.shape}")
        if s.shape != (F.shape[0],):
            raise ValueError(f"kept exponential key: the balancing s must have {F.shape[0]} entries, got shape {s.shape}")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"kept exponential key: dt must be finite and > 0 [s], got {dt!r}")
        if not np.all(np.isfinite(F)):
            raise ValueError("kept exponential key: F must be finite, got a non-finite entry")
        if not np.all(np.isfinite(s) & (s > 0.0)):
            raise ValueError(f"kept exponential key: the balancing s must be finite and > 0, got {s.min()!r}")
        return dt, F, s

    def keep_exponential(self) -> None:
        """Make the exponential of the step just taken the kept one (a step that computed one wrote its key
        into the free slot, keys[1]); called once the step is taken, so that a step not taken leaves the key."""
        keys = self._keys
        if keys is not None and keys[1] in (0.0, 1.0):
            keys[0] = keys[1]
            keys[1] = -1.0

    def _kept_exponential(self, F, dt: float):
        """(F_k, e^(F_k dt)) if the kept key applies to the state matrix F (shape (n2, n2)) of a step of dt
        [s] (the class docstring; _reduced_kernel.c's kept_exponential), else (None, e^(F dt)), F then
        written into the free slot (keep_exponential makes it the kept one)."""
        keys, n2 = self._keys, F.shape[0]
        cur = keys[0]
        if cur in (0.0, 1.0):
            off = 2 + int(cur) * self._slot
            dtk = float(keys[off])
            if abs(dt - dtk) <= SAME_STEP * dtk and keys[off + 1] == n2:
                f = off + self._f_at
                Fk = keys[f:f + n2 * n2].reshape(n2, n2).copy()
                s = keys[off + 2:off + 2 + n2]
                ratio = s[None, :] / s[:, None]     # the key's balancing (kept_exponential)
                dnorm = float((np.abs(F - Fk) * ratio).sum(axis=1).max())
                knorm = float((np.abs(Fk) * ratio).sum(axis=1).max())
                if dnorm <= self.exponential_reuse * knorm:       # NaN: a new exponential
                    kept, key = self._kept_gamma, Fk.tobytes()
                    if kept is None or kept[0] != dtk or kept[1] != key:
                        kept = self._kept_gamma = (dtk, key, self._gamma(Fk, dtk, phi=True))
                    return Fk, kept[2]
        expm = self._gamma(F, dt, phi=True)
        self._kept_gamma = (dt, F.tobytes(), expm)
        other = 1 if cur == 0.0 else 0
        off = 2 + other * self._slot
        old = 2 + int(cur) * self._slot if cur in (0.0, 1.0) and keys[2 + int(cur) * self._slot + 1] == n2 else None
        # the balancing of the key before it (handed on: the chain keeps the first key's), else the integrator's
        keys[off + 2:off + 2 + n2] = keys[old + 2:old + 2 + n2] if old is not None else self._balance
        keys[off], keys[off + 1] = dt, n2
        keys[off + self._f_at:off + self._f_at + n2 * n2] = F.ravel()
        keys[1] = other
        return None, expm

    @staticmethod
    def _apply_kept(F, expm, v):
        """Gamma v = F^-1 (e^(F dt) - I) v (shape (n2,)): t = e^(F dt) v - v, then F^-1 t = [F_bl^-1 (t_bot -
        F_br t_top); t_top] (F = [[0, I], [F_bl, F_br]]; _reduced_kernel.c's gamma_kept)."""
        r = F.shape[0] // 2
        t = expm @ v - v
        return np.concatenate((np.linalg.solve(F[r:, :r], t[r:] - F[r:, r:] @ t[:r]), t[:r]))

    march = ExponentialIntegrator.march

    def step(self, z0, t0: float, dt: float, inputs=None) -> StepResult:
        """ExponentialIntegrator.step: advance z0 (shape (2 n_dof,)) from t0 [s] to t0 + dt [s].

        With the model's compiled kernel (linkdamp.fourbar.kernel) every step runs there (the
        balancing scale of the first step's F is taken here first, as the Python step takes it); a
        failure there re-takes the step here."""
        compiled = self._compiled
        if (type(inputs) in _COMPILED_MOTIONS and isinstance(t0, (int, float)) and isinstance(dt, (int, float))
                and (compiled is not None or getattr(self.system, "_kernel", None) is not None)):
            z0a = np.ascontiguousarray(z0, dtype=float)
            n = self.n_dof
            if z0a.shape == (2 * n,) and compiled is None and math.isfinite(t0) and math.isfinite(dt):
                try:
                    M, C, K, _ = self._matrices(t0 + 0.5 * dt, z0a, inputs)
                    self._scale(self._state_matrix(M, C, K)[0])
                except (ValueError, np.linalg.LinAlgError, FloatingPointError):
                    return self._python_step(z0, t0, dt, inputs)      # its exceptions and messages
                k = self.system._kernel
                compiled = self._compiled = (k,) + k.for_integrator(self.iteration, self.tol, self.max_passes,
                                                                    self._coef, self._balance,
                                                                    self.exponential_reuse, self._keys)
                self._advance = k.advancer(compiled[1])
            if z0a.shape == (2 * n,) and compiled is not None:
                status, z, passes, change, exps = compiled[0].step(compiled[1], z0a, t0, dt, inputs)
                self.exponentials += exps
                result = self._compiled_result(status, z, passes, change)
                if result is not None and not result.converged and self._own_exponential(exps):
                    status, z, passes, change, exps = compiled[0].step(compiled[1], z0a, t0, dt, inputs)
                    self.exponentials += exps
                    result = self._compiled_result(status, z, passes, change)
                if result is not None:
                    if exps and result.converged and self._keys is not None:
                        self.keep_exponential()
                    return result
        return self._python_step(z0, t0, dt, inputs)

    def _own_exponential(self, exps: int) -> bool:
        """After a compiled step that did not converge: True if it reused the kept exponential (exps 0), which
        is then dropped so that the step is taken again with its own (a reuse's defect iteration may need
        more passes than the step itself)."""
        keys = self._keys
        if exps or keys is None or keys[0] not in (0.0, 1.0):
            return False
        keys[0] = -1.0
        return True

    def _compiled_result(self, status: int, z: np.ndarray, passes: int, change: float) -> StepResult | None:
        """The StepResult of a compiled step's status (None: it failed there, re-take it in Python)."""
        if status == _kernel.STATUS_OK:
            if not self.system.state_dependent and passes == 1:
                return StepResult(z, 1, True, 0.0, "LTI system: one pass")
            return _step_result(z, passes, True, change, f"converged in {passes} passes")
        if status == _kernel.STATUS_NOT_CONVERGED:
            return StepResult(z, self.max_passes, False, change, not_converged(self.max_passes, change, self.tol))
        return None

    def step_with_torque(self, z0, t0: float, dt: float, motion, t_out: float | None = None):
        """``step`` and, if it converged, its step-mean crank torque (linkdamp.fourbar.outputs.
        step_mean_crank_torque of the step's end states): (StepResult, torque [N m] or None, extra or None).
        t_out [s] (the last internal step of a communication step): also the outputs at t_out of the step's
        end state, in extra (a list of 13 floats: the 11 outputs in the order of kernel.OUTPUT_KEYS, the rocker's
        strain amplitude rocker_strain_amplitude_at(t_out, z, motion) and |q|, computed compiled), else None
        (the caller computes them).

        With the compiled kernel, one call (linkdamp.fourbar.kernel: ldk_advance) whose crank states'
        matrices are shared: the same numbers as ``step`` and the separate calls."""
        advance = self._advance
        if (advance is not None and type(motion) in _COMPILED_MOTIONS and type(t0) is float and type(dt) is float
                and type(z0) is np.ndarray and (z0.dtype is _F64 or z0.dtype == _F64)
                and z0.shape == self._z_shape):
            status, z, passes, change, exps, mean, extra = advance(z0, t0, dt, motion, t_out)
            self.exponentials += exps
            step = self._compiled_result(status, z, passes, change)
            if step is not None and not step.converged and self._own_exponential(exps):
                status, z, passes, change, exps, mean, extra = advance(z0, t0, dt, motion, t_out)
                self.exponentials += exps
                step = self._compiled_result(status, z, passes, change)
            if step is not None and not step.converged:
                return step, None, None
            if step is not None:
                if exps and self._keys is not None:
                    self.keep_exponential()
                if mean is None:
                    mean = step_mean_crank_torque(self.system, t0, dt, z0, z, motion)
                return step, mean, extra
        step = self.step(z0, t0, dt, motion)
        if not step.converged:
            return step, None, None
        return step, step_mean_crank_torque(self.system, t0, dt, z0, step.z, motion), None

    def _matrices(self, t: float, z: np.ndarray, inputs):
        """(M, C, K, p) of the dynamic coordinates at t [s] and the state z = [q; q']: the model's, or
        its condensed ones (ReducedFourBarModel.condensed_matrices)."""
        n = self.n_dof
        if self._nc:
            return self.system.condensed_matrices(t, z[:n], z[n:], inputs)
        return self.system.matrices(t, z[:n], z[n:], inputs)

    def _python_step(self, z0, t0: float, dt: float, inputs=None) -> StepResult:
        """The step in Python (the reference of the compiled one).

        With condensed directions (ReducedFourBarModel.condensed) the step advances the slow
        coordinates y = [s; s'] (the first r - condensed of q and q') and sets the condensed ones
        from them at the step's end: f = G s + h, f' = G s' ((G, h) of the end's crank state)."""
        n = self.n_dof
        z0, dt, norm0 = step_arguments(z0, 2 * n, t0, dt)
        forcing = self.iteration == "forcing"
        kept = None      # (M, C, K, their exponential, F y0) of pass 1
        reuse = self._keys is not None
        if reuse:
            self._keys[1] = -1.0    # the free slot: only a key this step writes is committed (keep_exponential)
        dF = Fk = None   # with a reused exponential: the bottom rows of F - F_k; with reuse F_k (or F)
        ns = n - self._nc
        if self._nc:
            G_end, h_end = self.system.static_part(t0 + dt, inputs)
            y0 = np.concatenate((z0[:ns], z0[n:n + ns]))
        else:
            y0 = z0

        def matrices(k, t_mid, z_est):
            return self._matrices(t_mid, z_est, inputs)

        def advance(k, mats, z_est):
            nonlocal kept, dF, Fk
            M, C, K, p = mats
            if forcing and kept is not None and M is kept[0]:
                # the exponential of pass 1; the change of C and K moves into the load
                f = p - (C - kept[1]) @ z_est[n:n + ns] - (K - kept[2]) @ z_est[:ns]
            else:
                if reuse:   # the kept exponential if it applies (_kept_exponential), else F's own
                    F = self._state_matrix(M, C, K)[0]
                    Fk, expm = self._kept_exponential(F, dt)
                    ex = (F, expm, M)     # with reuse: e^(F_k dt) in Gamma's place (_apply_kept)
                    if Fk is not None:
                        dF = (F - Fk)[ns:]
                    else:
                        Fk = F
                else:
                    ex = self.exponential(M, C, K, dt)
                kept = (M, C, K, ex, ex[0] @ y0)
                f = p
            _, gam, M_ = kept[3]
            rate = kept[4].copy()
            rate[ns:] += np.linalg.solve(M_, f)
            if not reuse:
                y = y0 + gam @ rate
            elif dF is not None and k > 1:    # the defect's response Gamma u / dt - u (the class docstring)
                y_est = np.concatenate((z_est[:ns], z_est[n:n + ns])) if self._nc else z_est
                u = np.linalg.solve(Fk[ns:, :ns], dF @ (2.0 * (y_est - y0)))
                rate[:ns] += u / dt
                y = self._apply_kept(Fk, gam, rate)
                y[:ns] -= u
                y = y0 + y
            else:
                y = y0 + self._apply_kept(Fk, gam, rate)
            if not self._nc:
                return y
            s, sd = y[:ns], y[ns:]
            return np.concatenate((s, G_end @ s + h_end, sd, G_end @ sd))

        lti = not self.system.state_dependent
        result = iterate_passes(matrices, advance, z0, t0, dt, norm0, self.tol, self.max_passes,
                                (lambda: dF is None) if (lti and reuse) else lti)
        if reuse and not result.converged and dF is not None and self._keys[0] in (0.0, 1.0):
            self._keys[0] = -1.0     # a reuse that does not converge: the step again with its own exponential
            return self._python_step(z0, t0, dt, inputs)
        if reuse and result.converged:
            self.keep_exponential()
        return result


ReducedFourBarModel.integrator_class = ReducedIntegrator
