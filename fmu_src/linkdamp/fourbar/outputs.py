"""Outputs of the four-bar: mid-length strains and deflections, link angles, crank torque; references.

Surface strain at mid-length (local +y surface, eps = u' - (h/2) v''): for
even N the mid-length is a node and the strain is recovered from the element
end forces of the two adjacent elements (element equation (10) without its
damping part), averaged, which is exact at nodes for a uniform beam under
any distributed load; the interpolated curvature would err by the load's
q L_e^2 / 12 there. For odd N the strain is interpolated at the middle of
the middle element.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg

__all__ = ["Outputs", "OUTPUT_NAMES"]

#: Keys of :meth:`FourBarModel.outputs`, in order.
OUTPUT_NAMES = (
    "coupler_mid_strain", "rocker_mid_strain",
    "coupler_mid_strain_axial", "coupler_mid_strain_bending",
    "rocker_mid_strain_axial", "rocker_mid_strain_bending",
    "coupler_mid_deflection", "rocker_mid_deflection",
    "crank_angle", "rocker_angle", "crank_torque",
)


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
        K = self._stiffness(ld, u)
        udd = np.linalg.solve(cfg.M, ld.p - C @ ud - K @ u)
        axial = self._axial(ld, u)
        nc, nr = (None, None) if axial is None else axial
        out = {}
        for name, link, B, ar, nf in (("coupler", self.coupler, cfg.Bc, ar_c, nc),
                                      ("rocker", self.rocker, cfg.Br, ar_r, nr)):
            ax, be, dv = link.mid_values(B @ u, ar + B @ udd, nf)
            out[f"{name}_mid_strain"] = ax + be
            out[f"{name}_mid_strain_axial"] = ax
            out[f"{name}_mid_strain_bending"] = be
            out[f"{name}_mid_deflection"] = dv
        # Force of the crank pin on the coupler: node 0 of the coupler's element equation.
        lk = self.coupler
        d = lk.elem_dofs[0]
        uc, vc, ac = cfg.Bc @ u, cfg.Bc @ ud, ar_c + cfg.Bc @ udd
        c_loc = (self.params.coupler_loss_factor / self._omega(cfg)) * lk.c_unit_sum
        k_e = lk.ke if nc is None else lk.ke + nc[0] * lk.ge
        f_loc = lk.me @ ac[d] + c_loc[np.ix_(d, d)] @ vc[d] + k_e @ uc[d]
        c3, s3 = math.cos(cfg.phi3), math.sin(cfg.phi3)
        fx = c3 * f_loc[0] - s3 * f_loc[1]
        fy = s3 * f_loc[0] + c3 * f_loc[1]
        out["crank_angle"] = float(theta)
        out["rocker_angle"] = cfg.phi4
        out["crank_torque"] = float(cfg.A[0] * fy - cfg.A[1] * fx)
        return {k: float(out[k]) for k in OUTPUT_NAMES}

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

