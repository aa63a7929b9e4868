"""Periodic steady state and its stability by shooting on the exponential integrator.

At constant crank speed Omega the linkage's equations M u'' + C u' + K u = p
are periodic in time with the crank period T = 2 pi / Omega. The integrator
of Sec. 4 (:mod:`linkdamp.integrator`) advances the state over one step with
F, G, P frozen at the step's midpoint and at the mean of the step's end
states, so that one step is an affine map

    z_{k+1} = Phi_k z_k + gamma_k,   Phi_k = e^(F_k dt),  gamma_k = int_0^dt e^(F_k s) ds G_k P_k

(:func:`linkdamp.pade.expm_with_forcing`). With n steps per period the product

    Phi_T = Phi_{n-1} ... Phi_1 Phi_0        (the monodromy matrix)

and the accumulated forcing c give z(T) = Phi_T z(0) + c, and the periodic
solution z(T) = z(0) is one linear solve, (I - Phi_T) z(0) = c (shooting).
The state dependence of the damping (Eq. (9)) makes F_k depend on the
solution: it is frozen along the previous iterate's orbit (each step's
matrices at its midpoint state) and the solve repeated until the orbit no
longer changes. The converged orbit is the fixed point of the integrator's
own converged step, so time marching with the same steps tends to it when it
is stable.

Stability: the eigenvalues mu of Phi_T are the Floquet multipliers. A
deviation e from the periodic orbit evolves as e(kT) = Phi_T^k e(0): it grows
by |mu| per period along the eigenvector of mu, at the rate ln|mu| / T.
|mu| > 1 is instability: mu real > 1 a divergence (buckling: the compressed
link's stiffness is lost for part of the cycle, the orbit is pushed away at
the crank frequency), mu real < -1 a period-doubling (principal parametric
resonance, a mode at half a crank harmonic), complex mu a parametric or
combination resonance at arg(mu) / (2 pi) of the crank frequency modulo
whole crank harmonics. For the nonlinear damping the monodromy used is that
of the frozen damping along the orbit: it omits the derivative of the loss
factor with respect to the strain (d g / d eps eps ~ 1e-4 of the already
small damping matrix here), which moves |mu| by less than the damping does.

:func:`periodic_orbit` works on any system with the SecondOrderSystem
interface (``n_dof``, ``state_dependent``, ``matrices(t, u, udot)``) whose
matrices are T-periodic in t; :func:`fourbar_steady_state` applies it to
:class:`linkdamp.fourbar.FourBarModel` and evaluates the quantities of the
design sweep (harness/sweep.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .damping import load_table1
from .element import GAUSS_XI, fiber_strain_magnitude
from .kinematics import CrankMotion
from .pade import DEFAULT_PADE_DELTA, expm_with_forcing

__all__ = ["PeriodicOrbit", "step_maps", "periodic_orbit", "euler_load", "classify_multiplier",
           "FourBarSteadyState", "fourbar_steady_state", "ELASTIC_LIMIT_STRESS", "TABLE1_STRAIN_RANGE",
           "link_limits", "rocker_strain_amplitude"]

#: Elastic limit (stress) assumed for each link [Pa]. The paper gives none.
#: Coupler: 235 MPa, the lowest common structural steel grade (S235), i.e. the
#: conservative end for an unspecified steel strip. Rocker (Al-33Zn-6Si): 200
#: MPa, an assumed order for a cast Al-Zn-Si alloy (not measured; the sweep
#: reports the strain against it only as a flag). Parameters of
#: :func:`fourbar_steady_state`.
ELASTIC_LIMIT_STRESS = {"coupler": 235e6, "rocker": 200e6}


def _table1_strain_range():
    s = load_table1().strain
    return float(np.min(s)), float(np.max(s))


#: Root strain amplitudes covered by Table 1 [1] (0.181e-3 .. 0.362e-3).
TABLE1_STRAIN_RANGE = _table1_strain_range()


@dataclass
class PeriodicOrbit:
    """Periodic solution of one period and its Floquet multipliers.

    times : ndarray (n + 1,)  t0 + k dt [s]; states : ndarray (n + 1, 2 n_dof), states[n] = states[0]
        to the solve's precision. monodromy : (2 n_dof, 2 n_dof). multipliers : complex (2 n_dof,),
    sorted by decreasing modulus; vectors : columns the eigenvectors (same order).
    iterations : passes of the frozen-damping iteration (1 for a state-independent system);
    converged : the orbit changed by <= tol (relative, inf norm) in the last iteration;
    change : that last relative change; closure : ||z(T) - z(0)||_inf / ||z||_inf of the
    propagated orbit (a check of the solve's conditioning).
    """

    times: np.ndarray
    states: np.ndarray
    monodromy: np.ndarray
    multipliers: np.ndarray
    vectors: np.ndarray
    iterations: int
    converged: bool
    change: float
    closure: float

    @property
    def max_multiplier(self) -> float:
        """Largest |mu| [1]."""
        return float(abs(self.multipliers[0]))

    @property
    def stable(self) -> bool:
        """All |mu| < 1 (asymptotically stable periodic orbit)."""
        return self.max_multiplier < 1.0

    def growth_rate(self, period: float) -> float:
        """ln|mu|_max / period [1/s]: the exponential rate of the fastest deviation."""
        return math.log(self.max_multiplier) / period


def _check_int(value, name, low):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def step_maps(system, t0: float, period: float, n_steps: int, orbit=None,
              pade_delta: float = DEFAULT_PADE_DELTA):
    """Affine step maps (Phi_k, gamma_k) of the integrator over one period, k = 0..n_steps-1.

    Step k covers [t0 + k dt, t0 + (k + 1) dt], dt = period / n_steps, with
    (M, C, K, p) of ``system.matrices`` at the step's midpoint time and at the
    mean of orbit[k] and orbit[k + 1] (orbit: shape (n_steps + 1, 2 n_dof), or
    None for zeros: exact for a state-independent system). Returns Phi of
    shape (n_steps, 2 n_dof, 2 n_dof) and gamma of shape (n_steps, 2 n_dof).
    Raises FloatingPointError for non-finite matrices.
    """
    n = _check_int(system.n_dof, "system.n_dof", 1)
    n_steps = _check_int(n_steps, "n_steps", 1)
    if not (math.isfinite(period) and period > 0.0):
        raise ValueError(f"period must be > 0 [s], got {period!r}")
    dt = period / n_steps
    phis = np.empty((n_steps, 2 * n, 2 * n))
    gammas = np.empty((n_steps, 2 * n))
    eye = np.eye(n)
    zeros = np.zeros(2 * n)
    for k in range(n_steps):
        z_mid = zeros if orbit is None else 0.5 * (orbit[k] + orbit[k + 1])
        t_mid = t0 + (k + 0.5) * dt
        M, C, K, p = (np.asarray(a, dtype=float) for a in system.matrices(t_mid, z_mid[:n], z_mid[n:]))
        sol = np.linalg.solve(M, np.column_stack((K, C, p)))
        F = np.zeros((2 * n, 2 * n))
        F[:n, n:] = eye
        F[n:, :n] = -sol[:, :n]
        F[n:, n:] = -sol[:, n:2 * n]
        g = np.concatenate((zeros[:n], sol[:, 2 * n]))
        if not (np.all(np.isfinite(F)) and np.all(np.isfinite(g))):
            raise FloatingPointError(f"non-finite F or G p at t = {t_mid!r} s")
        phis[k], gammas[k] = expm_with_forcing(F, g, dt, pade_delta, balance=True)
    return phis, gammas


def _shoot(phis, gammas):
    """Monodromy, the periodic initial state and the propagated orbit of the affine maps."""
    m = phis.shape[1]
    mono = np.eye(m)
    c = np.zeros(m)
    for P, g in zip(phis, gammas):
        mono = P @ mono
        c = P @ c + g
    z0 = np.linalg.solve(np.eye(m) - mono, c)
    states = np.empty((phis.shape[0] + 1, m))
    states[0] = z0
    for k, (P, g) in enumerate(zip(phis, gammas)):
        states[k + 1] = P @ states[k] + g
    return mono, states


def periodic_orbit(system, period: float, n_steps: int, *, t0: float = 0.0, tol: float = 1e-8,
                   max_iter: int = 30, pade_delta: float = DEFAULT_PADE_DELTA,
                   unstable_stop: float | None = 1.05) -> PeriodicOrbit:
    """Periodic solution of a T-periodic system by shooting, with its Floquet multipliers.

    period T [s] of the system's matrices in t; n_steps integrator steps per
    period (dt = T / n_steps, the step of time marching it should agree with);
    t0 [s] the start of the period. For a state-dependent system the damping
    (any state dependence) is frozen along the previous orbit and the solve
    repeated until the orbit changes by <= tol relative (inf norm), at most
    max_iter times (not converged: ``converged`` False, the last orbit kept).
    unstable_stop: stop that iteration as soon as the largest |mu| of an
    iterate exceeds it (the orbit is unstable, the linkage never reaches it, and
    the damping's state dependence cannot move |mu| that far: it changes the
    loss factor by tens of percent, i.e. ln|mu| by ~1e-2); None: iterate anyway.
    """
    tol = float(tol)
    if not (math.isfinite(tol) and tol > 0.0):
        raise ValueError(f"tol must be > 0 [1], got {tol!r}")
    max_iter = _check_int(max_iter, "max_iter", 1)
    orbit, change, converged, it = None, math.nan, False, 0
    for it in range(1, max_iter + 1):
        phis, gammas = step_maps(system, t0, period, n_steps, orbit, pade_delta)
        mono, states = _shoot(phis, gammas)
        if not system.state_dependent:
            converged, change = True, 0.0
            break
        if unstable_stop is not None and float(np.max(np.abs(np.linalg.eigvals(mono)))) > unstable_stop:
            orbit = states
            break
        if orbit is not None:
            scale = float(np.max(np.abs(states)))
            change = float(np.max(np.abs(states - orbit))) / scale if scale > 0.0 else 0.0
            if change <= tol:
                orbit = states
                converged = True
                break
        orbit = states
    states = orbit if orbit is not None else states
    scale = float(np.max(np.abs(states)))
    closure = float(np.max(np.abs(states[-1] - states[0]))) / scale if scale > 0.0 else 0.0
    mu, vec = scipy.linalg.eig(mono)
    order = np.argsort(-np.abs(mu), kind="stable")
    times = t0 + (period / n_steps) * np.arange(n_steps + 1)
    return PeriodicOrbit(times, states, mono, mu[order], vec[:, order], it, converged, change, closure)


def euler_load(youngs_modulus: float, width: float, height: float, length: float) -> float:
    """Euler buckling load of a pinned-pinned strip, pi^2 E I / L^2 [N] (I = b h^3 / 12)."""
    return math.pi ** 2 * youngs_modulus * width * height ** 3 / 12.0 / length ** 2


def classify_multiplier(mu: complex, tol: float = 1e-6) -> str:
    """Kind of instability of a multiplier with |mu| > 1 (or of the decay, |mu| <= 1).

    "divergence" (real mu > 0: buckling-type, no oscillation relative to the
    orbit), "period-doubling" (real mu < 0: principal parametric resonance,
    response at half the crank frequency's odd multiples), "flutter" (complex:
    parametric / combination resonance at arg(mu) / (2 pi) crank frequencies).
    """
    if abs(mu.imag) <= tol * max(abs(mu), 1e-300):
        return "divergence" if mu.real > 0 else "period-doubling"
    return "flutter"


# ----------------------------------------------------------------- four-bar
@dataclass
class FourBarSteadyState:
    """Steady periodic response of the four-bar at one crank speed, or its instability.

    rpm : crank speed; stable : all |mu| < 1; max_multiplier : largest |mu|;
    kind : classify_multiplier of that mu; mode_link : "coupler" or "rocker"
    (the link holding most of the eigenvector's energy); mode_index : the
    natural mode (1-based, of the mechanism at theta0 without axial forces)
    with the largest share of the eigenvector; mode_share_coupler : the
    coupler's share of that eigenvector's energy [1]; floquet_fraction :
    arg(mu) / (2 pi) in (-1/2, 1/2] [crank periods^-1].
    Where stable (else NaN): p2p_coupler, p2p_rocker (peak-to-peak mid surface
    strain [1]), torque_min, torque_max [N m]; max_compression_coupler /
    _rocker (largest compressive element axial force [N], elastic, of the
    orbit) and euler_coupler / euler_rocker [N]; max_strain_amplitude_rocker
    (the amplitude reading of Eq. (9) at the rocker's Gauss points, largest
    over the orbit [1], what the loss-factor law sees) and its flag
    table1 ("below", "within", "above" TABLE1_STRAIN_RANGE);
    max_strain_coupler / _rocker (largest |surface strain| at mid-length [1])
    and elastic_limit_coupler / _rocker strains [1]; iterations, converged.
    orbit : the PeriodicOrbit; outputs : dict of arrays over the orbit (OUTPUT_NAMES).
    """

    rpm: float
    stable: bool
    max_multiplier: float
    kind: str
    mode_link: str
    mode_index: int
    mode_share_coupler: float
    floquet_fraction: float
    p2p_coupler: float = math.nan
    p2p_rocker: float = math.nan
    torque_min: float = math.nan
    torque_max: float = math.nan
    max_compression_coupler: float = math.nan
    max_compression_rocker: float = math.nan
    euler_coupler: float = math.nan
    euler_rocker: float = math.nan
    max_strain_amplitude_rocker: float = math.nan
    table1: str = ""
    max_strain_coupler: float = math.nan
    max_strain_rocker: float = math.nan
    elastic_limit_coupler: float = math.nan
    elastic_limit_rocker: float = math.nan
    iterations: int = 0
    converged: bool = False
    orbit: PeriodicOrbit | None = field(default=None, repr=False)
    outputs: dict | None = field(default=None, repr=False)

    def row(self) -> dict:
        """The scalar fields as a flat dict (one row of the sweep table)."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("orbit", "outputs")}


def _link_energy_shares(model, theta: float, vec: np.ndarray):
    """(coupler share of the energy of eigenvector vec, dominant natural mode index 1-based)."""
    n = model.n_dof
    kin = model.geometry.state(theta, 0.0, 0.0)
    Bc = model.coupler.transform(float(kin["phi3"]))
    Br = model.rocker.transform(float(kin["phi4"]))
    u, v = vec[:n], vec[n:]
    e = []
    for link, B in ((model.coupler, Bc), (model.rocker, Br)):
        ul, vl = B @ u, B @ v
        e.append(float(np.real(np.conj(ul) @ link.k @ ul) + np.real(np.conj(vl) @ link.m @ vl)))
    share = e[0] / (e[0] + e[1]) if e[0] + e[1] > 0.0 else math.nan
    M = Bc.T @ model.coupler.m @ Bc + Br.T @ model.rocker.m @ Br
    M[model.iB, model.iB] += model.params.lumped_mass
    K = Bc.T @ model.coupler.k @ Bc + Br.T @ model.rocker.k @ Br
    _, modes = scipy.linalg.eigh(K, M)
    w = np.abs(modes.T @ M @ u)
    return share, int(np.argmax(w)) + 1


class _Driven:
    """A FourBarModel with its crank motion bound: the (t, u, udot) interface of the functions above."""

    def __init__(self, model, motion: CrankMotion):
        self.model, self.motion = model, motion
        self.n_dof, self.state_dependent = model.n_dof, model.state_dependent

    def matrices(self, t, u, udot):
        return self.model.matrices(t, u, udot, self.motion)


def link_limits(params, elastic_limit_stress=None) -> dict:
    """euler_coupler, euler_rocker [N] (pi^2 E I / L^2) and elastic_limit_coupler, elastic_limit_rocker
    (strains [1]: elastic_limit_stress {"coupler": Pa, "rocker": Pa}, default ELASTIC_LIMIT_STRESS, over
    E) of FourBarParameters params."""
    p, stress = params, ELASTIC_LIMIT_STRESS if elastic_limit_stress is None else elastic_limit_stress
    return {"euler_coupler": euler_load(p.coupler_youngs_modulus, p.link_width, p.coupler_height, p.coupler_length),
            "euler_rocker": euler_load(p.rocker_youngs_modulus, p.link_width, p.rocker_height, p.rocker_length),
            "elastic_limit_coupler": stress["coupler"] / p.coupler_youngs_modulus,
            "elastic_limit_rocker": stress["rocker"] / p.rocker_youngs_modulus}


def rocker_strain_amplitude(model, theta: float, z: np.ndarray, reading: str = "amplitude") -> float:
    """Largest strain [1] over the rocker's Gauss points at crank angle theta [rad] and state z, in a
    reading of Eq. (9): "amplitude" (what Table 1's root strain amplitudes are compared with over a
    periodic orbit) or "instantaneous" (the extreme-fibre strain now; its largest value over a run
    is the amplitude reached, and it needs no natural frequency)."""
    n, lk, p = model.n_dof, model.rocker, model.params
    Br = lk.transform(float(model.geometry.state(theta, 0.0, 0.0)["phi4"]))
    w1 = 1.0
    if reading == "amplitude":
        w1 = 2.0 * math.pi * float(model.natural_frequencies(theta)[0]) if p.omega is None else float(p.omega)
    a = fiber_strain_magnitude((Br @ z[:n])[lk.elem_dofs], (Br @ z[n:])[lk.elem_dofs], lk.le, lk.height, w1,
                               GAUSS_XI, reading)
    return float(np.max(a))


def fourbar_steady_state(model, rpm: float, steps_per_rev: int = 360, *, theta0: float = 0.0,
                         tol: float = 1e-8, max_iter: int = 30, elastic_limit_stress=None,
                         keep_orbit: bool = False) -> FourBarSteadyState:
    """Periodic steady state of a FourBarModel at constant crank speed rpm [1/min], or its instability.

    Sets the model's crank motion to theta(t) = theta0 + Omega t. An unstable
    orbit (|mu| >= 1) is reported as such (stable False, the multiplier, its
    kind and mode) with every response field NaN: it is not a state the
    linkage reaches. elastic_limit_stress: {"coupler": Pa, "rocker": Pa}
    (default ELASTIC_LIMIT_STRESS).
    """
    rpm = float(rpm)
    if not (math.isfinite(rpm) and rpm > 0.0):
        raise ValueError(f"rpm must be > 0 [1/min], got {rpm!r}")
    steps_per_rev = _check_int(steps_per_rev, "steps_per_rev", 8)
    omega = rpm * 2.0 * math.pi / 60.0
    period = 2.0 * math.pi / omega
    motion = CrankMotion(0.0, float(theta0), omega, 0.0)
    # The model caches its per-crank-angle matrices (configuration, load, omega) for the last few
    # angles only; the shooting iteration revisits the same steps_per_rev midpoints every pass.
    if getattr(model, "cache_size", None) is not None:
        model.cache_size = max(int(model.cache_size), 2 * steps_per_rev + 8)
    orb = periodic_orbit(_Driven(model, motion), period, steps_per_rev, tol=tol, max_iter=max_iter)
    mu = complex(orb.multipliers[0])
    share, index = _link_energy_shares(model, float(theta0), orb.vectors[:, 0])
    p = model.params
    res = FourBarSteadyState(
        rpm=rpm, stable=orb.stable, max_multiplier=orb.max_multiplier,
        kind=classify_multiplier(mu), mode_link="coupler" if share >= 0.5 else "rocker",
        mode_index=index, mode_share_coupler=share,
        floquet_fraction=float(np.angle(mu) / (2.0 * math.pi)),
        iterations=orb.iterations, converged=orb.converged, **link_limits(p, elastic_limit_stress))
    if keep_orbit:
        res.orbit = orb
    if not orb.stable:
        return res
    n = model.n_dof
    outs = [model.outputs(t, z, motion) for t, z in zip(orb.times[:-1], orb.states[:-1])]
    out = {k: np.array([o[k] for o in outs]) for k in outs[0]}
    comp = {"coupler": 0.0, "rocker": 0.0}
    amp_r = 0.0
    lk = model.rocker
    for t, z in zip(orb.times[:-1], orb.states[:-1]):
        th = motion.state(t)[0]
        kin = model.geometry.state(th, 0.0, 0.0)
        Bc = model.coupler.transform(float(kin["phi3"]))
        Br = lk.transform(float(kin["phi4"]))
        comp["coupler"] = max(comp["coupler"], -float(np.min(model.coupler.axial_forces(Bc @ z[:n]))))
        comp["rocker"] = max(comp["rocker"], -float(np.min(lk.axial_forces(Br @ z[:n]))))
        amp_r = max(amp_r, rocker_strain_amplitude(model, th, z))
    lo, hi = TABLE1_STRAIN_RANGE
    res.p2p_coupler = float(np.ptp(out["coupler_mid_strain"]))
    res.p2p_rocker = float(np.ptp(out["rocker_mid_strain"]))
    res.torque_min = float(np.min(out["crank_torque"]))
    res.torque_max = float(np.max(out["crank_torque"]))
    res.max_compression_coupler = comp["coupler"]
    res.max_compression_rocker = comp["rocker"]
    res.max_strain_amplitude_rocker = amp_r
    res.table1 = "below" if amp_r < lo else ("above" if amp_r > hi else "within")
    res.max_strain_coupler = float(np.max(np.abs(out["coupler_mid_strain"])))
    res.max_strain_rocker = float(np.max(np.abs(out["rocker_mid_strain"])))
    if keep_orbit:
        res.outputs = out
    return res
