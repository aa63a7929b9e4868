"""Damping (Eq. (9)/(10)) and axial forces (geometric stiffness) of the four-bar.

Damping: the rocker with the loss-factor law g of ``damping_model`` evaluated
at each element's Gauss points at the strain of ``damping_reading``; the
coupler with the constant ``coupler_loss_factor``. C is linear in g / omega,
so it is a weighted sum of per-Gauss-point unit matrices: summed in the
link's frame, where they are constant, and mapped to the model DOFs once
(B^T c B), as is K_G.

Geometric stiffness K_G = sum_e N_e k_G1(e) (``axial_force_stiffening``): the
element axial forces N_e come from the quasi-static solution K_e U = P(t)
("kinetostatic", the default: the coupler and rocker pinned at A, B and D
form a statically determinate three-hinged arch, so these are the rigid
joint forces plus the axial inertia along each link, and K depends on time
only), or from the current state, N_e = E A (u2 - u1) / L_e ("elastic",
which adds the vibratory part and makes K state dependent).
"""
from __future__ import annotations

import numpy as np


__all__ = ["Forces"]


class Forces:
    """Mixin of FourBarModel: C(U, U'), K_e + K_G and the element axial forces."""

    def _linear_damping(self, cfg) -> np.ndarray:
        """State-independent part of C: coupler (and a constant-loss rocker), shape (n_dof, n_dof)."""
        if cfg.C_lin is None:
            w = self._omega(cfg)
            c = (self.params.coupler_loss_factor / w) * (cfg.Bc.T @ self.coupler.c_unit_sum @ cfg.Bc)
            if self._rocker_linear:
                c = c + (self.law.eta / w) * (cfg.Br.T @ self.rocker.c_unit_sum @ cfg.Br)
            cfg.C_lin = c
        return cfg.C_lin

    @staticmethod
    def _link_to_model(B: np.ndarray, x: np.ndarray) -> np.ndarray:
        """B^T x B: a link matrix x (n, n) in the model DOFs, shape (n_dof, n_dof)."""
        return B.T @ x @ B

    def _axial_forces_of(self, cfg, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Element axial forces (coupler, rocker) [N], shapes (N,), of the elastic state u."""
        return self.coupler.axial_forces(cfg.Bc @ u), self.rocker.axial_forces(cfg.Br @ u)

    def _geometric_stiffness(self, cfg, axial) -> np.ndarray:
        """K_G = sum_e N_e k_G1(e) for axial forces (coupler, rocker) [N], shape (n_dof, n_dof).

        Summed in each link's frame (the unit matrices are constant there), then mapped once.
        """
        out = None
        for lk, B, n_e in ((self.coupler, cfg.Bc, axial[0]), (self.rocker, cfg.Br, axial[1])):
            k = self._link_to_model(B, (n_e @ lk.g_unit_flat).reshape(lk.n, lk.n))
            out = k if out is None else out + k
        return out

    def _kinetostatic_axial(self, ld):
        """Axial forces of the quasi-static solution K_e U = P (= rigid kinetostatics), cached per load."""
        if ld.axial is None:
            ld.axial = self._axial_forces_of(ld.cfg, np.linalg.solve(ld.cfg.Ke, ld.p))
        return ld.axial

    def _axial(self, ld, u: np.ndarray):
        """Axial forces entering K_G for the state u, or None without stiffening."""
        if not self._stiffening:
            return None
        return self._axial_forces_of(ld.cfg, u) if self._elastic_axial else self._kinetostatic_axial(ld)

    def _stiffness(self, ld, u: np.ndarray) -> np.ndarray:
        """K = K_e + K_G, shape (n_dof, n_dof) (K_e alone without stiffening)."""
        if not self._stiffening:
            return ld.cfg.Ke
        if self._elastic_axial:
            return ld.cfg.Ke + self._geometric_stiffness(ld.cfg, self._axial_forces_of(ld.cfg, u))
        if ld.K is None:
            ld.K = ld.cfg.Ke + self._geometric_stiffness(ld.cfg, self._kinetostatic_axial(ld))
        return ld.K

    def _rocker_strain_map(self, cfg) -> np.ndarray:
        """S with [eps_n (N,); kappa (N n_gauss,)] = S u of the rocker (Eq. (5)), shape (N (1 + n_gauss), n_dof).

        The strain parts are linear in the element DOFs: one product per state
        instead of the element-wise evaluation of fiber_strain_magnitude.
        """
        if cfg.S_r is None:
            cfg.S_r = self.rocker.strain_map @ cfg.Br
        return cfg.S_r

    def _rocker_gauss_loss(self, cfg, u: np.ndarray, udot: np.ndarray) -> np.ndarray:
        """g of the rocker at its Gauss points, shape (N, n_gauss) [1], at the strain of the reading
        of Eq. (9) (as :func:`linkdamp.element.fiber_strain_magnitude`)."""
        lk = self.rocker
        S = self._rocker_strain_map(cfg)
        N = lk.n_el
        x = S @ u
        eps_n, kappa = x[:N, None], x[N:].reshape(N, -1)
        half_h = 0.5 * lk.height
        if self.reading == "instantaneous":
            amp = np.abs(eps_n) + half_h * np.abs(kappa)
        else:
            r = (S @ udot) / self._omega(cfg)
            amp = np.hypot(eps_n, r[:N, None]) + half_h * np.hypot(kappa, r[N:].reshape(N, -1))
        return self.law.of_valid_amplitudes(amp)  # amp >= 0 or NaN by construction (NaN: checked path raises)

    def _damping(self, cfg, u: np.ndarray, udot: np.ndarray) -> np.ndarray:
        """C(u, udot) of Eq. (11), shape (n_dof, n_dof)."""
        c = self._linear_damping(cfg)
        if self._rocker_linear:
            return c
        lk = self.rocker
        g = self._rocker_gauss_loss(cfg, u, udot)
        # sum_(e, j) g_ej c_unit_ej in the rocker's frame (constant unit matrices), then mapped once
        c_link = (g.ravel() @ lk.c_unit_flat).reshape(lk.n, lk.n)
        return c + self._link_to_model(cfg.Br, c_link) * (1.0 / self._omega(cfg))

