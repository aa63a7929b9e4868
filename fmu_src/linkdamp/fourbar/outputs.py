"""Outputs of the four-bar: mid-length strains and deflections, link angles, crank torque; references.

Surface strain at mid-length (local +y surface, eps = u' - (h/2) v''): for
even N the mid-length is a node and the strain is recovered from the element
end forces of the two adjacent elements (element equation (10) without its
damping part), averaged, which is exact at nodes for a uniform beam under
any distributed load; the interpolated curvature would err by the load's
q L_e^2 / 12 there. For odd N the strain is interpolated at the middle of
the middle element.

Step-mean crank torque (:func:`step_mean_crank_torque`): the crank torque
averaged over an integrator step, the work the crank does over the step
divided by its angle increment at constant speed. The instantaneous torque at
the step ends is a sample: a vibration near a multiple of the step frequency
1/h (which the frozen step excites where 1/h meets a natural frequency)
aliases to a mean in those samples that the step's work does not have.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from .kernel import COMPILED_MOTIONS

__all__ = ["Outputs", "OUTPUT_NAMES", "step_mean_crank_torque"]

#: Keys of :meth:`FourBarModel.outputs`, in order.
OUTPUT_NAMES = (
    "coupler_mid_strain", "rocker_mid_strain",
    "coupler_mid_strain_axial", "coupler_mid_strain_bending",
    "rocker_mid_strain_axial", "rocker_mid_strain_bending",
    "coupler_mid_deflection", "rocker_mid_deflection",
    "crank_angle", "rocker_angle", "crank_torque",
)


def step_mean_crank_torque(model, t0: float, h: float, z0: np.ndarray, z1: np.ndarray, motion) -> float:
    """(1/h) ∫ T dt [N m] of the crank torque T over the step [t0, t0 + h] [s] from z0 to z1 (the step's
    end states, [u; u'] or the reduced [q; q']) of the crank motion (CrankMotion), for a FourBarModel or a
    ReducedFourBarModel (``matrices`` and ``outputs``).

    Over the step the integrator solves M q'' + C q' + K q = p with (M, C, K, p) frozen at the midpoint
    t_m = t0 + h/2 and the mean end state (Eq. (14)); the moments of that solution follow from its end
    states alone, exactly, whatever it contains between them (s = t - t_m):

        ∫ q' = Δq,   ∫ q'' = Δq',   K ∫ q = p h - M Δq' - C Δq,
        ∫ s q' = h (q0 + q1) / 2 - ∫ q,   ∫ s q'' = h (q0' + q1') / 2 - Δq,
        K ∫ s q = -M ∫ s q'' - C ∫ s q'    (∫ s p = 0).

    T is affine in (q, q', q'') with coefficients of the crank state, T = b(t) + L_t(q, q', q''); with
    them linear over the step,

        ∫ T = h T_(t_m)(∫ q / h, Δq / h) + [L_(t1)(∫ s q, ∫ s q') - L_(t0)(∫ s q, ∫ s q')] / h,

    the mean's term with its q'' = Δq' / h (``crank_torque_at``: the mean acceleration, which the frozen
    equation M Δq' = p h - C Δq - K ∫ q gives it, not solved for again), the moment's terms evaluations
    of ``outputs`` (their q'' from the equation of motion, which the first moment satisfies without
    load), L_t(y)
    = T_t(y) - T_t(0), evaluated at y / h^2 (a state-sized vector: the difference from the offset
    T_t(0) keeps its digits) times h^2. Error: second order in h times the coefficients' change
    over the step.
    """
    kernel = getattr(model, "_kernel", None)   # the reduced model's compiled kernel: the same arithmetic
    if (kernel is not None and type(motion) in COMPILED_MOTIONS and isinstance(t0, (int, float))
            and isinstance(h, (int, float))):
        z0c, z1c = np.ascontiguousarray(z0, dtype=float), np.ascontiguousarray(z1, dtype=float)
        if z0c.shape == z1c.shape == (2 * model.n_dof,):
            value = kernel.step_mean_torque(float(t0), float(h), z0c, z1c, motion)
            if value is not None:
                return value
    return _step_mean_crank_torque(model, t0, h, z0, z1, motion)


def _step_mean_crank_torque(model, t0: float, h: float, z0, z1, motion) -> float:
    """step_mean_crank_torque in Python (the reference of the compiled one)."""
    z0 = np.asarray(z0, dtype=float)
    z1 = np.asarray(z1, dtype=float)
    n = z0.shape[0] // 2
    t_m, t1 = t0 + 0.5 * h, t0 + h
    z_mid = 0.5 * (z0 + z1)
    M, C, K, p = model.matrices(t_m, z_mid[:n], z_mid[n:], motion)
    q0, v0, q1, v1 = z0[:n], z0[n:], z1[:n], z1[n:]
    dq, dv = q1 - q0, v1 - v0
    lu = scipy.linalg.lu_factor(K)
    mean_q = scipy.linalg.lu_solve(lu, p * h - M @ dv - C @ dq)
    v_s = 0.5 * h * (q0 + q1) - mean_q
    a_s = 0.5 * h * (v0 + v1) - dq
    # the first moment / h^2, of the size of a state: its torque is not lost beside the offset T_t(0)
    moment = np.concatenate((scipy.linalg.lu_solve(lu, -(M @ a_s + C @ v_s)), v_s)) / (h * h)
    zero = np.zeros_like(z0)

    def torque(t, z):
        return model.outputs(t, z, motion)["crank_torque"]

    mean = model.crank_torque_at(t_m, np.concatenate((mean_q / h, dq / h)), dv / h, motion)
    slope = (torque(t1, moment) - torque(t1, zero)) - (torque(t0, moment) - torque(t0, zero))
    return float(mean + slope)


class Outputs:
    """Mixin of FourBarModel: outputs and the independent references used to check them."""

    def outputs(self, t: float, z: np.ndarray, motion) -> dict:
        """Measured quantities at time t [s], state z (2 n_dof,), crank motion (CrankMotion): dict
        with the keys OUTPUT_NAMES.

        Strains [1] on the local +y surface at mid-length (axial + bending and
        each part); mid-length local-y elastic deflections [m]; crank_angle
        theta(t) (not wrapped) and rocker_angle phi4 [rad]; crank_torque [N m],
        the torque the rigid massless crank must deliver: A x F_A with F_A the
        force of the crank pin on the coupler, from the coupler's first-element
        equation m_e U''_abs + c_e U' + (k_e + k_G) U at the pin node.
        """
        n = self.n_dof
        z = np.asarray(z, dtype=float)
        u, ud = z[:n], z[n:]
        theta, w, al = motion.state(t)
        ld = self._load(theta, w, al)
        cfg, ar_c, ar_r = ld.cfg, ld.ar_c, ld.ar_r
        C = self._damping(cfg, u, ud)
        udd, axial = self._accelerations(ld, C, u, ud)
        nc, nr = (None, None) if axial is None else axial
        out = {}
        for name, link, B, ar, nf in (("coupler", self.coupler, cfg.Bc, ar_c, nc),
                                      ("rocker", self.rocker, cfg.Br, ar_r, nr)):
            ax, be, dv = link.mid_values(B @ u, ar + B @ udd, nf)
            out[f"{name}_mid_strain"] = ax + be
            out[f"{name}_mid_strain_axial"] = ax
            out[f"{name}_mid_strain_bending"] = be
            out[f"{name}_mid_deflection"] = dv
        out["crank_angle"] = float(theta)
        out["rocker_angle"] = cfg.phi4
        out["crank_torque"] = self._crank_torque(ld, u, ud, udd, nc)
        return {k: float(out[k]) for k in OUTPUT_NAMES}

    def crank_torques(self, t: float, z: np.ndarray, motions) -> list:
        """[(crank_torque [N m], U'' shape (n_dof,))] of the state z (2 n_dof,) at time t [s] under each
        crank motion of `motions` (CrankMotions that differ in the crank state only, e.g. its
        acceleration): the torque of :meth:`outputs` and the elastic accelerations of the equations of
        motion, the damping of the state computed once."""
        n = self.n_dof
        z = np.asarray(z, dtype=float)
        u, ud = z[:n], z[n:]
        C = None
        out = []
        for motion in motions:
            ld = self._load(*motion.state(t))
            if C is None:
                C = self._damping(ld.cfg, u, ud)
            udd, axial = self._accelerations(ld, C, u, ud)
            out.append((self._crank_torque(ld, u, ud, udd, None if axial is None else axial[0]), udd))
        return out

    def crank_torque_at(self, t: float, z: np.ndarray, udd: np.ndarray, motion) -> float:
        """The crank_torque of :meth:`outputs` [N m] at time t [s] and state z (2 n_dof,) with the elastic
        accelerations U'' = udd (n_dof,) given instead of solved from the equations of motion."""
        n = self.n_dof
        z = np.asarray(z, dtype=float)
        ld = self._load(*motion.state(t))
        axial = self._axial(ld, z[:n])
        return self._crank_torque(ld, z[:n], z[n:], np.asarray(udd, dtype=float),
                                  None if axial is None else axial[0])

    def _accelerations(self, ld, C: np.ndarray, u: np.ndarray, ud: np.ndarray):
        """(U'' of Eq. (11) at the crank state of ld with the damping C, the axial forces or None)."""
        K = self._stiffness(ld, u)
        udd = np.linalg.solve(ld.cfg.M, ld.p - C @ ud - K @ u)
        return udd, self._axial(ld, u)

    def _crank_torque(self, ld, u: np.ndarray, ud: np.ndarray, udd: np.ndarray, nc) -> float:
        """A x F_A [N m], F_A the force of the crank pin on the coupler: node 0 of the coupler's element
        equation (nc: the coupler's element axial forces or None)."""
        cfg = ld.cfg
        lk = self.coupler
        d = lk.elem_dofs[0]
        uc, vc, ac = cfg.Bc @ u, cfg.Bc @ ud, ld.ar_c + cfg.Bc @ udd
        c_loc = (self.params.coupler_loss_factor / self._omega(cfg)) * lk.c_unit_sum
        k_e = lk.ke if nc is None else lk.ke + nc[0] * lk.ge
        f_loc = lk.me @ ac[d] + c_loc[np.ix_(d, d)] @ vc[d] + k_e @ uc[d]
        c3, s3 = math.cos(cfg.phi3), math.sin(cfg.phi3)
        fx = c3 * f_loc[0] - s3 * f_loc[1]
        fy = s3 * f_loc[0] + c3 * f_loc[1]
        return float(cfg.A[0] * fy - cfg.A[1] * fx)

    # ------------------------------------------------------------- references
    def rigid_inverse_dynamics_torque(self, theta, omega, alpha):
        """Rigid-body crank torque [N m] by virtual work (independent of the FE model).

        T = sum_bodies m a_G . dr_G/dtheta + I_G phi'' dphi/dtheta, with the
        coupler and rocker as uniform rods (coupler about its centre, I = m L^2/12;
        rocker about its pivot, I = m L^2/3) and the lumped mass at B; the
        kinematic coefficients d./dtheta are the velocities at unit crank speed.
        theta [rad], omega [rad/s], alpha [rad/s^2]: floats or arrays (broadcast).
        """
        p = self.params
        g = self.geometry
        th, w, al = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (theta, omega, alpha)))
        kin = g.state(th, w, al)
        k1 = g.state(th, np.ones_like(th), np.zeros_like(th))
        m_c = p.coupler_density * p.link_width * p.coupler_height * p.coupler_length
        m_r = p.rocker_density * p.link_width * p.rocker_height * p.rocker_length
        i_c = m_c * p.coupler_length**2 / 12.0
        i_r = m_r * p.rocker_length**2 / 3.0
        aG = 0.5 * (kin["aA"] + kin["aB"])
        kG = 0.5 * (k1["vA"] + k1["vB"])
        torque = (m_c * np.sum(aG * kG, axis=-1) + i_c * kin["a3"] * k1["w3"]
                  + i_r * kin["a4"] * k1["w4"]
                  + p.lumped_mass * np.sum(kin["aB"] * k1["vB"], axis=-1))
        return float(torque) if np.ndim(torque) == 0 else torque

    def natural_frequencies(self, theta: float, k: int = 1, crank_speed: float = 0.0,
                            crank_acceleration: float = 0.0, with_axial_forces: bool = False) -> np.ndarray:
        """Lowest k undamped natural frequencies [Hz] of the mechanism at crank angle theta [rad], shape (k,).

        with_axial_forces: include K_G of the quasi-static axial forces at
        (crank_speed [rad/s], crank_acceleration [rad/s^2]).
        """
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= self.n_dof:
            raise ValueError(f"k must be an integer in 1..{self.n_dof}, got {k!r}")
        cfg = self._config(float(theta))
        K = cfg.Ke
        if with_axial_forces:
            ld = self._load(float(theta), float(crank_speed), float(crank_acceleration))
            u = self._quasi_static_u(ld.cfg.theta, float(crank_speed), float(crank_acceleration))
            axial = self._axial(ld, u) if self._stiffening else self._kinetostatic_axial(ld)
            K = K + self._geometric_stiffness(cfg, axial)
        lam = scipy.linalg.eigh(K, cfg.M, eigvals_only=True, subset_by_index=[0, k - 1])
        return np.sqrt(lam) / (2.0 * math.pi)

