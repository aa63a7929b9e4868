"""DOF maps of the four-bar and the elastic links in their co-rotating frames.

Model DOFs (n_dof = 6 N for N elements per link): coupler node 0 theta,
coupler nodes 1..N (ux, uy, theta; node N = the joint B), then rocker node 0
theta, rocker nodes 1..N-1 (ux, uy, theta), rocker node N theta. The coupler
node at the crank pin A and the rocker node at the ground pivot D have no
elastic translation (rigid crank, fixed pivot); the coupler end and the
rocker end at B share their translations, not their rotations (a pin).

B's translations are global, rotated into each link by its current angle;
every other node's translations are in its link's co-rotating frame, so the
element matrices of a link are constant. With all-global DOFs and matrices
frozen over a step, the link's rotation within the step would turn transverse
deflection into spurious axial stretch, against an axial stiffness far above
the bending one; with co-rotating interior DOFs only B's small displacement
is rotated step-wise.
"""
from __future__ import annotations

import math

import numpy as np

from ..assembly import chain_dofs, embed, scatter
from ..element import (GAUSS_XI, axial_strain, curvature, frame_damping, frame_geometric_stiffness,
                       frame_mass, frame_stiffness, strain_parts)

__all__ = ["ElasticLink", "dof_maps"]


def dof_maps(N: int):
    """(coupler map, rocker map, model DOFs of B's translations) for N elements per link.

    A map gives the model DOF of each link DOF (u, v, theta of nodes 0..N), -1 if constrained.
    """
    gc = np.empty(3 * (N + 1), dtype=int)
    gc[:3] = (-1, -1, 0)
    gc[3:] = np.arange(1, 3 * N + 1)
    gr = np.empty(3 * (N + 1), dtype=int)
    o = 3 * N + 1
    gr[:3] = (-1, -1, o)
    gr[3:3 * N] = np.arange(o + 1, o + 1 + 3 * (N - 1))
    gr[3 * N:] = (3 * N - 2, 3 * N - 1, 6 * N - 1)
    return gc, gr, np.array([3 * N - 2, 3 * N - 1])


class ElasticLink:
    """One elastic link: element matrices (Sec. 3) computed once and assembled in the link frame.

    Link vector: (u, v, theta) of nodes 0..N in the link's co-rotating frame
    (local x from the first joint to the second), shape (3 (N+1),).

    length L [m], n_el N, youngs_modulus E [Pa], density rho [kg/m^3], width b
    and height h [m] (rectangular section, bending in the plane of h).
    gmap : array of int, shape (3 (N+1),)  Model DOF of each link DOF, -1 if constrained.
    n_dof : int  Number of model DOFs.
    global_node : int or None  Node whose translations are *global* model DOFs
        (rotated into the link by :meth:`transform`); the other nodes' DOFs are
        co-rotating. Default: the last node (the joint B of the four-bar).

    Attributes: m, k (n, n) assembled mass and elastic stiffness; g_unit
    (N, n, n) geometric stiffness of each element per unit axial force
    (K_G = sum_e N_e g_unit[e]); c_unit (N, n_gauss, n, n) damping per unit
    loss factor at each Gauss point with omega = 1 (C = sum g[e, j] c_unit[e, j] / omega,
    exact since c1, c2 of Eq. (10) are linear in g / omega); me, ke, ge: the
    element matrices; elem_dofs (N, 6); g_unit_flat (N, n^2), c_unit_flat (N n_gauss, n^2)
    the same flattened; strain_map (N (1 + n_gauss), n): [eps_n (N,); kappa at the Gauss points
    (N n_gauss,)] = strain_map @ link vector (Eq. (5)).
    """

    def __init__(self, length, n_el, youngs_modulus, density, width, height, gmap, n_dof,
                 global_node: int | None = -1):
        self.length = float(length)
        self.n_el = int(n_el)
        self.le = self.length / n_el
        self.E = float(youngs_modulus)
        self.area = width * height
        self.inertia = width * height**3 / 12.0
        self.height = float(height)
        self.n = n = 3 * (n_el + 1)
        self.stations = self.le * np.arange(n_el + 1)          # node positions from the first joint [m]
        self.elem_dofs = chain_dofs(n_el)                          # (N, 6)
        self.me = frame_mass(density, self.area, self.le)
        self.ke = frame_stiffness(self.E, self.area, self.inertia, self.le)
        self.ge = frame_geometric_stiffness(1.0, self.le)     # per unit axial force
        ng = GAUSS_XI.size
        self.ce_unit = np.stack([frame_damping(self.E, self.area, self.inertia, self.le, 1.0,
                                               np.eye(ng)[j]) for j in range(ng)])  # (ng, 6, 6)
        self.m = scatter(self.me, self.elem_dofs, n)
        self.k = scatter(self.ke, self.elem_dofs, n)
        self.g_unit = embed(np.broadcast_to(self.ge, (n_el, 6, 6)), self.elem_dofs, n)
        self.c_unit = embed(np.broadcast_to(self.ce_unit, (n_el, ng, 6, 6)), self.elem_dofs, n)
        self.c_unit_sum = self.c_unit.sum(axis=(0, 1))         # a constant loss factor: g c_unit_sum / omega
        self.g_unit_flat = self.g_unit.reshape(n_el, n * n)
        self.c_unit_flat = self.c_unit.reshape(n_el * ng, n * n)
        # [eps_n (N,); kappa (N n_gauss,)] = strain_map @ link vector (Eq. (5), linear in the DOFs)
        self.strain_map = np.zeros((n_el * (1 + ng), n))
        eye = np.eye(6)
        for e, d in enumerate(self.elem_dofs):
            self.strain_map[e, d] = axial_strain(eye, self.le)
            self.strain_map[n_el + e * ng:n_el + (e + 1) * ng, d] = curvature(eye, self.le, GAUSS_XI).T
        self.ea_le = self.E * self.area / self.le
        gmap = np.asarray(gmap, dtype=int)
        if gmap.shape != (n,):
            raise ValueError(f"gmap must have shape ({n},), got {gmap.shape}")
        gnode = None if global_node is None else range(n_el + 1)[global_node]
        # Entries of the transform B (link DOFs from model DOFs): identity for the
        # co-rotating DOFs, r(angle) = [[c, s], [-s, c]] on the global node's translations.
        rows, cols, kinds = [], [], []
        kind_of = {(0, 0): 0, (0, 1): 1, (1, 0): 2, (1, 1): 3, (2, 2): 4}
        for node in range(n_el + 1):
            for a in range(3):
                for b in range(3):
                    j = 3 * node + b
                    if gmap[j] < 0:
                        continue
                    if node == gnode and (a, b) in kind_of:
                        kind = kind_of[(a, b)]
                    elif a == b:
                        kind = 4
                    else:
                        continue
                    rows.append(3 * node + a)
                    cols.append(gmap[j])
                    kinds.append(kind)
        self._b_rows = np.array(rows, dtype=int)
        self._b_cols = np.array(cols, dtype=int)
        self._b_kinds = np.array(kinds, dtype=int)
        self.n_dof = int(n_dof)

    def mid_values(self, u_loc, a_loc, axial_forces=None):
        """(axial, bending, deflection) at mid-length: +y surface strain parts [1] and local v [m].

        u_loc : elastic displacements, a_loc : absolute accelerations, link
        vectors of shape (3 (N+1),); axial_forces : shape (N,) [N] of k_G, or None.
        Even N: end forces m_e a + (k_e + N_e k_G1) u of the two elements at the
        mid node (damping excluded), averaged: kappa = M / (E I), eps_n = N / (E A).
        Odd N: interpolated (strain_parts) at xi = 0.5 of the middle element.
        """
        N = self.n_el
        h2 = 0.5 * self.height
        if N % 2 == 0:
            m = N // 2
            forces = []
            for e in (m - 1, m):
                d = self.elem_dofs[e]
                k = self.ke if axial_forces is None else self.ke + axial_forces[e] * self.ge
                forces.append(self.me @ a_loc[d] + k @ u_loc[d])
            left, right = forces
            kappa = (left[5] - right[2]) / (2.0 * self.E * self.inertia)
            axial = (left[3] - right[0]) / (2.0 * self.E * self.area)
            return axial, -h2 * kappa, float(u_loc[3 * m + 1])
        e = N // 2
        ue = u_loc[self.elem_dofs[e]]
        ax, be = strain_parts(ue, self.le, self.height, np.array([0.5]))
        le = self.le
        v = 0.5 * ue[1] + le / 8.0 * ue[2] + 0.5 * ue[4] - le / 8.0 * ue[5]
        return float(ax[0]), float(be[0]), float(v)

    def transform(self, angle: float) -> np.ndarray:
        """B, shape (3 (N+1), n_dof): link vector = B @ model vector, for the link at angle [rad].

        Link matrices map to the model as B^T X B, link forces as B^T f.
        """
        c, s = math.cos(angle), math.sin(angle)
        vals = np.array([c, s, -s, c, 1.0])[self._b_kinds]
        b = np.zeros((self.n, self.n_dof))
        b[self._b_rows, self._b_cols] = vals
        return b

    def axial_forces(self, u_loc: np.ndarray) -> np.ndarray:
        """Element axial forces N_e = E A (u2 - u1) / L_e [N] (tension +), shape (N,)."""
        return self.ea_le * np.diff(u_loc[0::3])

    def rigid_accelerations(self, a_start: np.ndarray, angle: float, w: float, al: float) -> np.ndarray:
        """Rigid-body nodal accelerations in the link frame [m/s^2, rad/s^2], shape (3 (N+1),).

        a_start : shape (2,)  Acceleration of the link's first joint, global [m/s^2];
        angle [rad], w [rad/s], al [rad/s^2] of the link.
        """
        c, s = math.cos(angle), math.sin(angle)
        a = np.empty(self.n)
        a[0::3] = (a_start[0] * c + a_start[1] * s) - self.stations * w * w
        a[1::3] = (-a_start[0] * s + a_start[1] * c) + self.stations * al
        a[2::3] = al
        return a


