"""Per-configuration and per-crank-state quantities of the four-bar: transforms, M, K_e, P, omega.

A configuration (crank angle theta) fixes the link angles, the transforms B
of the link DOFs and so M and the elastic K_e; a crank state (theta, omega,
alpha) adds the rigid-body accelerations and the inertia load
P = -M_full U''_rigid (the consistent element masses acting on the rigid
nodal accelerations, exact since the rigid field lies in the elements'
shape-function space) with -m a_B of the lumped mass at B. Both are pure
functions of their key, kept in small caches shared by the integrator's
passes and the outputs.
"""
from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
import scipy.linalg

__all__ = ["Configurations", "OMEGA_GRID"]

#: Crank angles per revolution at which omega of Eq. (9) is computed (then interpolated).
OMEGA_GRID = 72


class _Config:
    """Quantities of one configuration (crank angle): kinematics, transforms, M, K_e; the rest lazily."""

    __slots__ = ("theta", "phi3", "phi4", "A", "B", "Bc", "Br", "M", "Ke", "omega", "C_lin", "S_r")


class _Load:
    """Quantities of one crank state (theta, omega, alpha): rigid accelerations, P; kinetostatic K lazily."""

    __slots__ = ("cfg", "kin", "ar_c", "ar_r", "p", "axial", "K")



class Configurations:
    """Mixin of FourBarModel: the cached configurations and loads, omega of Eq. (9)."""

    def _cached(self, cache: OrderedDict, key, build):
        hit = cache.get(key)
        if hit is not None:
            cache.move_to_end(key)
            return hit
        value = cache[key] = build(key)
        if len(cache) > self.cache_size:
            cache.popitem(last=False)
        return value

    def _config(self, theta: float, kin: dict | None = None) -> _Config:
        """Configuration at crank angle theta [rad] (cached: the integrator's passes share it);
        kin: the kinematic state at theta, if at hand (its positions are used)."""
        return self._cached(self._configs, float(theta), lambda key: self._build_config(key, kin))

    def _build_config(self, theta: float, kin: dict | None = None) -> _Config:
        if kin is None:
            kin = self.geometry.state(theta, 0.0, 0.0)
        cfg = _Config()
        cfg.theta, cfg.phi3, cfg.phi4 = theta, kin["phi3"], kin["phi4"]
        cfg.A, cfg.B = kin["A"], kin["B"]
        cfg.Bc = self.coupler.transform(cfg.phi3)
        cfg.Br = self.rocker.transform(cfg.phi4)
        cfg.M = cfg.Bc.T @ self.coupler.m @ cfg.Bc + cfg.Br.T @ self.rocker.m @ cfg.Br
        cfg.M[self.iB, self.iB] += self.params.lumped_mass
        cfg.Ke = cfg.Bc.T @ self.coupler.k @ cfg.Bc + cfg.Br.T @ self.rocker.k @ cfg.Br
        cfg.omega = cfg.C_lin = cfg.S_r = None
        return cfg

    def _load(self, theta: float, w: float, al: float) -> _Load:
        """Crank state (theta [rad], w [rad/s], al [rad/s^2]): rigid nodal accelerations and P (cached)."""
        return self._cached(self._loads, (float(theta), float(w), float(al)), self._build_load)

    def _build_load(self, key) -> _Load:
        theta, w, al = key
        ld = _Load()
        ld.kin = kin = self.geometry.state(theta, w, al)
        ld.cfg = cfg = self._config(theta, kin)
        ld.ar_c = self.coupler.rigid_accelerations(kin["aA"], cfg.phi3, float(kin["w3"]), float(kin["a3"]))
        ld.ar_r = self.rocker.rigid_accelerations(np.zeros(2), cfg.phi4, float(kin["w4"]), float(kin["a4"]))
        # P = -M_full U''_rigid (link vectors mapped by B^T) and -m a_B of the lumped mass.
        ld.p = -(cfg.Bc.T @ (self.coupler.m @ ld.ar_c)) - cfg.Br.T @ (self.rocker.m @ ld.ar_r)
        ld.p[self.iB] -= self.params.lumped_mass * kin["aB"]
        ld.axial = ld.K = None
        return ld

    def _omega(self, cfg: _Config) -> float:
        """omega of Eq. (9) [rad/s]: the fixed parameter, or the first natural circular frequency.

        The latter, sqrt of the lowest eigenvalue of (K_e, M), is a smooth
        2 pi-periodic function of the crank angle that varies little over a
        revolution: it is computed at OMEGA_GRID crank angles (each once) and
        interpolated linearly, instead of an eigensolution per step.
        """
        if cfg.omega is None:
            if self.params.omega is not None:
                cfg.omega = float(self.params.omega)
            else:
                x = (cfg.theta % (2.0 * math.pi)) * (OMEGA_GRID / (2.0 * math.pi))
                i = min(int(x), OMEGA_GRID - 1)
                f = x - i
                cfg.omega = (1.0 - f) * self._omega_node(i) + f * self._omega_node((i + 1) % OMEGA_GRID)
        return cfg.omega

    def _omega_node(self, i: int) -> float:
        """First natural circular frequency [rad/s] at the grid angle 2 pi i / OMEGA_GRID."""
        w = self._omega_nodes.get(i)
        if w is None:
            cfg = self._build_config(2.0 * math.pi * i / OMEGA_GRID)
            lam = scipy.linalg.eigh(cfg.Ke, cfg.M, eigvals_only=True, subset_by_index=[0, 0])
            w = self._omega_nodes[i] = math.sqrt(float(lam[0]))
        return w
