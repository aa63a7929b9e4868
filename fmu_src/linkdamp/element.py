"""Sec. 3: planar frame (beam) element, Eq. (4)-(10).

Local degrees of freedom, in this order: ``u = (u1, v1, theta1, u2, v2, theta2)``
[m, m, rad, m, m, rad]; node 1 at x = 0, node 2 at x = L, station ``xi = x / L``.

- Axial displacement, linear N1 (Eq. (4)): ``u(xi) = (1 - xi) u1 + xi u2``.
- Transverse displacement, cubic Hermite N2 (Eq. (4)):
  ``v(xi) = H1 v1 + L H2 theta1 + H3 v2 + L H4 theta2`` with
  ``H1 = 1 - 3 xi^2 + 2 xi^3``, ``H2 = xi - 2 xi^2 + xi^3``,
  ``H3 = 3 xi^2 - 2 xi^3``, ``H4 = -xi^2 + xi^3``.
- Strain, Eq. (5): ``eps = eps_n + eps_m`` with ``eps_n = N1' u`` and the
  bending part at the local +y surface ``eps_m = -(h/2) kappa``,
  ``kappa = v'' = N2'' u`` (README sign convention: positive curvature
  compresses the +y fibre; the paper's ``y N2'' u`` takes y downwards).
- Eq. (10): ``m_e``, ``k_e = k1 + k2`` and ``c_e = c1 + c2`` with (reading of
  the printed typos: README, readings of the paper) ``c1 = int E A g / omega N1'^T N1' dx`` and
  ``c2 = int E I g / omega N2''^T N2'' dx``, g evaluated at the extreme-fibre
  strain (:func:`fiber_strain_magnitude`).

Every function accepting ``u_local`` of shape (6,) also accepts a batch of
elements, shape (n_el, 6) (any leading shape ``(...)``), with ``length`` and
``height`` scalars or arrays broadcasting against the leading shape.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "GAUSS_XI", "GAUSS_W", "frame_mass", "frame_stiffness",
    "frame_geometric_stiffness", "frame_damping", "axial_strain", "curvature",
    "strain_parts", "fiber_strain_magnitude", "rotation_matrix",
]

# Gauss-Legendre rule on [0, 1] for the damping integrals c1, c2 (Eq. (10)).
# N2''^T N2'' is quadratic in xi; with the paper's parabola g(eps) of a strain
# linear in xi the c2 integrand is of degree 4, with a g of degree <= 5 in xi
# it is of degree <= 7: 4 points integrate degree 7 exactly, and keep the
# quadrature error of the non-polynomial cases (exponential law, |.| and
# sqrt of the strain readings) far below the scatter of the data.
_X, _W = np.polynomial.legendre.leggauss(4)
GAUSS_XI: np.ndarray = 0.5 * (_X + 1.0)  #: Gauss stations xi in (0, 1), shape (4,) [1]
GAUSS_W: np.ndarray = 0.5 * _W           #: Gauss weights on [0, 1], shape (4,), sum 1 [1]
GAUSS_XI.flags.writeable = False
GAUSS_W.flags.writeable = False

_AXIAL = np.array([0, 3])          # positions of u1, u2
_BENDING = np.array([1, 2, 4, 5])  # positions of v1, theta1, v2, theta2


def _embed(axial: np.ndarray | None, bending: np.ndarray | None) -> np.ndarray:
    """(6, 6) matrix from a (2, 2) axial block and a (4, 4) bending block."""
    out = np.zeros((6, 6))
    if axial is not None:
        out[np.ix_(_AXIAL, _AXIAL)] = axial
    if bending is not None:
        out[np.ix_(_BENDING, _BENDING)] = bending
    return out


def frame_mass(density: float, area: float, length: float) -> np.ndarray:
    """Eq. (6): consistent mass matrix m_e = int rho A N^T N dx, shape (6, 6) [kg, kg m, kg m^2].

    density [kg/m^3], area [m^2], length [m]. Rotary inertia of the section is
    neglected (Euler-Bernoulli), as in the paper.
    """
    L = float(length)
    m = density * area * L
    axial = m / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    bending = m / 420.0 * np.array([
        [156.0, 22.0 * L, 54.0, -13.0 * L],
        [22.0 * L, 4.0 * L * L, 13.0 * L, -3.0 * L * L],
        [54.0, 13.0 * L, 156.0, -22.0 * L],
        [-13.0 * L, -3.0 * L * L, -22.0 * L, 4.0 * L * L],
    ])
    return _embed(axial, bending)


def frame_stiffness(youngs_modulus: float, area: float, inertia: float, length: float) -> np.ndarray:
    """Eq. (10): k_e = k1 + k2 = int E A N1'^T N1' dx + int E I N2''^T N2'' dx, shape (6, 6) [N/m, N, N m].

    youngs_modulus E [Pa], area A [m^2], inertia I [m^4], length L [m].
    """
    L = float(length)
    ea = youngs_modulus * area / L
    ei = youngs_modulus * inertia / L**3
    axial = ea * np.array([[1.0, -1.0], [-1.0, 1.0]])
    bending = ei * np.array([
        [12.0, 6.0 * L, -12.0, 6.0 * L],
        [6.0 * L, 4.0 * L * L, -6.0 * L, 2.0 * L * L],
        [-12.0, -6.0 * L, 12.0, -6.0 * L],
        [6.0 * L, 2.0 * L * L, -6.0 * L, 4.0 * L * L],
    ])
    return _embed(axial, bending)


def frame_geometric_stiffness(axial_force: float, length: float) -> np.ndarray:
    """Consistent geometric stiffness int N N2'^T N2' dx, shape (6, 6) [N/m, N, N m].

    axial_force N [N], tension positive (tension stiffens, compression softens
    bending); length L [m]. From the work of the axial force on the rotation
    of the axis, W = 1/2 int N v'^2 dx; only the transverse DOFs are coupled:
    ``N / (30 L) [[36, 3L, -36, 3L], [3L, 4L^2, -3L, -L^2], ...]``.
    """
    L = float(length)
    bending = axial_force / (30.0 * L) * np.array([
        [36.0, 3.0 * L, -36.0, 3.0 * L],
        [3.0 * L, 4.0 * L * L, -3.0 * L, -L * L],
        [-36.0, -3.0 * L, 36.0, -3.0 * L],
        [3.0 * L, -L * L, -3.0 * L, 4.0 * L * L],
    ])
    return _embed(None, bending)


def _bending_b(length, xi) -> np.ndarray:
    """N2''(xi) on the 6 local DOFs [1/m^2, 1/m], shape (..., n_xi, 6) for length shape (...)."""
    L = np.asarray(length, dtype=float)[..., None]
    xi = np.asarray(xi, dtype=float)
    b = np.zeros(np.broadcast_shapes(L.shape, xi.shape) + (6,))
    b[..., 1] = (12.0 * xi - 6.0) / L**2
    b[..., 2] = (6.0 * xi - 4.0) / L
    b[..., 4] = (6.0 - 12.0 * xi) / L**2
    b[..., 5] = (6.0 * xi - 2.0) / L
    return b


def frame_damping(youngs_modulus, area, inertia, length, omega: float, g_gauss) -> np.ndarray:
    """Eq. (10): c_e = c1 + c2 by Gauss quadrature, shape (6, 6) or (n_el, 6, 6) [N s/m, N s, N m s].

    c1 = int E A g / omega N1'^T N1' dx, c2 = int E I g / omega N2''^T N2'' dx
    (the README's reading of the printed typos), with g the loss factor at the
    Gauss stations GAUSS_XI.

    youngs_modulus E [Pa], area A [m^2], inertia I [m^4], length L [m]:
        scalars, or arrays of shape (n_el,) for a batch of elements.
    omega : float  Circular frequency of Eq. (1) [rad/s].
    g_gauss : array_like, shape (n_gauss,) or (n_el, n_gauss)  Loss factor at GAUSS_XI [1].
    """
    g = np.asarray(g_gauss, dtype=float)
    if g.shape[-1] != GAUSS_XI.size:
        raise ValueError(f"g_gauss must have last dimension {GAUSS_XI.size} (GAUSS_XI), got shape {g.shape}")
    E = np.asarray(youngs_modulus, dtype=float)
    A = np.asarray(area, dtype=float)
    I = np.asarray(inertia, dtype=float)
    L = np.asarray(length, dtype=float)
    lead = np.broadcast_shapes(E.shape, A.shape, I.shape, L.shape, g.shape[:-1])
    wg = g * GAUSS_W * (L[..., None] * E[..., None] / omega)      # (..., n_gauss)  [Pa s m]
    c = np.zeros(lead + (6, 6))
    # c1: N1' = (-1, 1) / L on (u1, u2) is constant along the element.
    ax = A * wg.sum(axis=-1) / L**2
    c[..., 0, 0] = c[..., 3, 3] = ax
    c[..., 0, 3] = c[..., 3, 0] = -ax
    # c2: sum_g w_g I B_g^T B_g.
    b = _bending_b(L, GAUSS_XI)                                      # (..., n_gauss, 6)
    c2 = np.einsum("...g,...gi,...gj->...ij", I[..., None] * wg, b, b)
    c += 0.5 * (c2 + np.swapaxes(c2, -1, -2))                      # exactly symmetric
    return c


def axial_strain(u_local, length) -> np.ndarray:
    """Eq. (5): eps_n = N1' u = (u2 - u1) / L [1]; u_local shape (..., 6), length [m]; returns shape (...)."""
    u = np.asarray(u_local, dtype=float)
    return (u[..., 3] - u[..., 0]) / np.asarray(length, dtype=float)


def curvature(u_local, length, xi) -> np.ndarray:
    """Eq. (5): kappa = v'' = N2'' u [1/m] at stations xi; u_local (..., 6), xi (n_xi,); returns (..., n_xi)."""
    u = np.asarray(u_local, dtype=float)[..., None, :]
    L = np.asarray(length, dtype=float)[..., None]
    xi = np.asarray(xi, dtype=float)
    return ((12.0 * xi - 6.0) * (u[..., 1] - u[..., 4]) / L
            + (6.0 * xi - 4.0) * u[..., 2] + (6.0 * xi - 2.0) * u[..., 5]) / L


def strain_parts(u_local, length, height, xi) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (5) at the local +y surface: (axial, bending) strain [1], each shape (..., n_xi).

    axial = N1' u, bending = -(h/2) N2'' u; surface strain = axial + bending.
    u_local : shape (..., 6) [m, rad]; length L [m], height h [m] (full
    thickness in the plane of bending); xi : stations in [0, 1], shape (n_xi,).
    """
    kappa = curvature(u_local, length, xi)
    eps_n = axial_strain(u_local, length)[..., None]
    half_h = 0.5 * np.asarray(height, dtype=float)[..., None]
    return np.broadcast_to(eps_n, kappa.shape).copy(), -half_h * kappa


_READINGS = {0: "amplitude", 1: "instantaneous", "amplitude": "amplitude",
             "instantaneous": "instantaneous"}


def fiber_strain_magnitude(u_local, udot_local, length, height, omega: float,
                           xi=GAUSS_XI, reading="amplitude") -> np.ndarray:
    """Reading of Eq. (9): strain amplitude at which g is evaluated, shape (..., n_xi) [1].

    - "instantaneous" (1): |eps_n| + (h/2) |kappa| (extreme-fibre strain magnitude);
    - "amplitude" (0, default): sqrt(eps_n^2 + (deps_n/omega)^2)
      + (h/2) sqrt(kappa^2 + (dkappa/omega)^2), the harmonic amplitude of each
      part, exact for a vibration at omega, with no history.

    u_local, udot_local : shape (..., 6)  Local displacements [m, rad] and velocities [m/s, rad/s];
        a batch (n_el, 6) is evaluated in one call.
    length L [m], height h [m] : scalars or shape (...,); omega [rad/s];
    xi : stations, shape (n_xi,) (default GAUSS_XI);
    reading : "amplitude" | "instantaneous" | 0 | 1 (README's damping_reading).
    """
    mode = _READINGS.get(reading) if not isinstance(reading, bool) else None
    if mode is None:
        raise ValueError(f"reading must be 'amplitude' (0) or 'instantaneous' (1), got {reading!r}")
    half_h = 0.5 * np.asarray(height, dtype=float)[..., None]
    eps_n = axial_strain(u_local, length)[..., None]
    kappa = curvature(u_local, length, xi)
    if mode == "instantaneous":
        return np.abs(eps_n) + half_h * np.abs(kappa)
    rate_n = axial_strain(udot_local, length)[..., None] / omega
    rate_k = curvature(udot_local, length, xi) / omega
    return np.hypot(eps_n, rate_n) + half_h * np.hypot(kappa, rate_k)


def rotation_matrix(angle: float) -> np.ndarray:
    """Local-from-global transformation T, u_local = T u_global, shape (6, 6) [1].

    angle [rad]: direction of the element's local x axis, counterclockwise
    from the global x axis. Global element matrices are T^T k T.
    """
    c, s = np.cos(angle), np.sin(angle)
    r = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    t = np.zeros((6, 6))
    t[:3, :3] = r
    t[3:, 3:] = r
    return t
