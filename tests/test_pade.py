"""Sec. 5 (Table 3) and Eq. (14): Padé matrix exponential and the forcing integral.

Errors are relative: ||X - X_ref||_F / ||X_ref||_F. The unit roundoff is
u = 2^-53 = 1.1e-16. At delta = 1e-16 (q = 7) the Padé truncation error is
below u, so what remains is rounding, which the j squarings amplify: the
observed error of the paper's algorithm is ~ 2^j u whenever ||A||_inf
overstates the size of A (large norm, non-normal or badly scaled matrices).
Cases where that exceeds 1e-12 carry their own, measured, tolerance with the
reason next to it; `balance=True` (beyond the paper) brings them back.

Run ``python tests/test_pade.py`` to print the error table of all hard cases
(ours and scipy.linalg.expm against the exact answer).
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg

from linkdamp.pade import expm_pade, expm_with_forcing, pade_bound, pade_order

U = 2.0**-53  # unit roundoff of binary64
TOL = 1e-12  # target relative error at delta = 1e-16

#: Table 3 of the paper: q -> printed delta.
TABLE3 = {1: 1e-1, 2: 1e-4, 3: 1e-6, 4: 1e-9, 5: 1e-13, 6: 1e-16, 7: 1e-19, 8: 1e-23}


def rel_err(X, ref) -> float:
    """Relative Frobenius error ||X - ref|| / ||ref||."""
    return float(np.linalg.norm(np.asarray(X) - ref) / np.linalg.norm(ref))


# --------------------------------------------------------------------------- #
# Exact references
# --------------------------------------------------------------------------- #
def expm_2x2_exact(A) -> np.ndarray:
    """Closed-form e^A of a real 2x2 matrix, to a few ulp of ||e^A||.

    e^A = C I + S (A - s I), s = tr(A)/2, mu^2 = ((a11 - a22)/2)^2 + a12 a21:
    C = e^s cosh(mu), S = e^s sinh(mu)/mu (cos, sin/nu with nu^2 = -mu^2).
    mu^2 and det(A) are formed exactly (fractions); the real eigenvalues are
    taken without cancellation (the small one as det / the large one) and
    e^s sinh(mu)/mu through expm1, so that overdamped and critically damped
    blocks are exact too. Every term is bounded by 2 ||e^A||.
    """
    a11, a12, a21, a22 = (Fraction(float(x)) for x in np.asarray(A, float).ravel())
    s = (a11 + a22) / 2
    mu2 = ((a11 - a22) / 2) ** 2 + a12 * a21
    det = a11 * a22 - a12 * a21
    sf = float(s)
    if mu2 > 0:
        mu = math.sqrt(float(mu2))
        if sf < 0:
            lam_minus = sf - mu
            lam_plus = float(det) / lam_minus
        else:
            lam_plus = sf + mu
            lam_minus = float(det) / lam_plus if lam_plus else 0.0
        c = 0.5 * (math.exp(lam_plus) + math.exp(lam_minus))
        s_coef = -math.exp(lam_plus) * math.expm1(-2.0 * mu) / (2.0 * mu)
    elif mu2 < 0:
        nu = math.sqrt(float(-mu2))
        c = math.exp(sf) * math.cos(nu)
        s_coef = math.exp(sf) * math.sin(nu) / nu
    else:
        c = s_coef = math.exp(sf)
    d = float((a11 - a22) / 2)
    return np.array([[c + s_coef * d, s_coef * float(a12)], [s_coef * float(a21), c - s_coef * d]])


def nilpotent_exact(N_int) -> np.ndarray:
    """e^N = sum_{k<n} N^k / k! of a strictly upper-triangular integer matrix, in exact rationals."""
    n = len(N_int)
    N = [[Fraction(int(x)) for x in row] for row in N_int]
    total = [[Fraction(int(i == j)) for j in range(n)] for i in range(n)]
    term = [row[:] for row in total]
    for k in range(1, n):
        term = [[sum(term[i][m] * N[m][j] for m in range(n)) / k for j in range(n)] for i in range(n)]
        total = [[a + b for a, b in zip(r1, r2)] for r1, r2 in zip(total, term)]
    return np.array([[float(x) for x in row] for row in total])


def rotation(theta: float) -> tuple[np.ndarray, np.ndarray]:
    """[[0, -theta], [theta, 0]] and its exponential [[cos, -sin], [sin, cos]]."""
    A = np.array([[0.0, -theta], [theta, 0.0]])
    c, s = math.cos(theta), math.sin(theta)
    return A, np.array([[c, -s], [s, c]])


def oscillator_step(omega: float, zeta: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Damped-oscillator step matrix [[0, 1], [-w^2, -2 zeta w]] dt and its exponential."""
    A = np.array([[0.0, 1.0], [-omega**2, -2.0 * zeta * omega]]) * dt
    return A, expm_2x2_exact(A)


def modal_state_matrix(omega, zeta, dt) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (12) state matrix [[0, I], [-K, -C]] dt with M = I, K = diag(w^2), C = diag(2 zeta w).

    omega, zeta : shape (n,); returns A, e^A of shape (2n, 2n). The modes
    decouple into 2x2 blocks (an exact permutation similarity), each
    exponentiated in closed form.
    """
    omega = np.asarray(omega, float)
    zeta = np.broadcast_to(np.asarray(zeta, float), omega.shape)
    n = omega.size
    A = np.zeros((2 * n, 2 * n))
    E = np.zeros((2 * n, 2 * n))
    for i, (w, z) in enumerate(zip(omega, zeta)):
        block, exact = oscillator_step(w, z, dt)
        idx = np.ix_([i, n + i], [i, n + i])
        A[idx] = block
        E[idx] = exact
    return A, E


def badly_scaled_nilpotent(lam: float) -> tuple[np.ndarray, np.ndarray]:
    """T (lam I + N) T^-1 with T = diag(2^20 ... 2^-20) (~1e6 ... 1e-6): exact in floating point.

    N is strictly upper triangular with integer entries; e^(lam I + N) =
    e^lam sum N^k/k!, and the similarity by powers of two is exact.
    """
    rng = np.random.default_rng(11)
    n = 6
    N = np.triu(rng.integers(-3, 4, (n, n)), 1)
    E = math.exp(lam) * nilpotent_exact(N)
    t = np.ldexp(1.0, np.linspace(20, -20, n).round().astype(int))
    A = (t[:, None] * (lam * np.eye(n) + N)) / t[None, :]
    return A, (t[:, None] * E) / t[None, :]


def badly_scaled_random() -> tuple[np.ndarray, np.ndarray]:
    """D A0 D^-1 with D = diag(logspace(-6, 6)), A0 random and well scaled.

    Reference D e^A0 D^-1 with e^A0 from scipy.linalg.expm on the well-scaled
    A0 (||A0||_inf ~ 3, condition ~ 5: accurate to ~1e-15).
    """
    rng = np.random.default_rng(5)
    n = 6
    A0 = rng.standard_normal((n, n)) * 0.5
    d = np.logspace(-6, 6, n)
    E0 = scipy.linalg.expm(A0)
    return (d[:, None] * A0) / d[None, :], (d[:, None] * E0) / d[None, :]


def coupled_state_matrix() -> tuple[np.ndarray, np.ndarray]:
    """Modal state matrix rotated by an orthogonal Q: K = Q diag(w^2) Q^T, C likewise.

    Reference blkdiag(Q, Q) e^A_modal blkdiag(Q, Q)^T (orthogonal similarity,
    exact up to the rounding of Q and of the products, ~1e-15).
    """
    rng = np.random.default_rng(7)
    n = 8
    A, E = modal_state_matrix(np.geomspace(1.0, 3e3, n), np.geomspace(0.01, 10.0, n), 1e-3)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    T = np.kron(np.eye(2), Q)
    return T @ A @ T.T, T @ E @ T.T


# --------------------------------------------------------------------------- #
# Hard cases: (id, builder, tolerance of ours vs exact at delta = 1e-16, reason)
# --------------------------------------------------------------------------- #
_W = np.geomspace(1.0, 3e3, 8)  # [rad/s], eigenvalues over 3.5 decades

HARD_CASES = [
    ("nilpotent-6", lambda: _nilpotent(6, 3), TOL, ""),
    ("nilpotent-10", lambda: _nilpotent(10, 10), TOL, ""),
    ("rotation-0.1", lambda: rotation(0.1), TOL, ""),
    ("rotation-10", lambda: rotation(10.0), TOL, ""),
    ("rotation-1e3", lambda: rotation(1e3), TOL, ""),
    # Measured 1.2e-12, j = 14. The relative condition number of e^A for a
    # normal A is ||A|| = 1e4, so the error floor is ~ 1e4 u = 1.1e-12 for any
    # method (scipy: 9e-12); balancing cannot help (already balanced).
    ("rotation-1e4", lambda: rotation(1e4), 3e-12, "condition number 1e4"),
    ("osc-coupler-31Hz", lambda: oscillator_step(2 * np.pi * 31.0, 0.002, 1e-3), TOL, ""),
    ("osc-cantilever-96.6Hz", lambda: oscillator_step(2 * np.pi * 96.6, 0.0026, 1e-4), TOL, ""),
    ("osc-critical", lambda: oscillator_step(100.0, 1.0, 1e-2), TOL, ""),
    ("osc-overdamped-5", lambda: oscillator_step(100.0, 5.0, 1e-2), TOL, ""),
    ("osc-stiff-3e3", lambda: oscillator_step(3e3, 0.05, 1e-3), TOL, ""),
    # ||A||_inf = 1.04e4 (= w^2 dt) while the spectral radius is ~ 2 zeta w dt
    # = 400: j = 14 squarings, rounding ~ 2^14 u = 1.8e-12; measured 1.85e-12.
    ("osc-overdamped-20-norm1e4", lambda: oscillator_step(1e3, 20.0, 1e-2), 5e-12, "2^j u, j = 14"),
    ("state-light-norm1e2", lambda: modal_state_matrix(np.geomspace(1.0, 1e2, 8), 0.01, 1e-3), TOL, ""),
    ("state-heavy-norm1e3", lambda: modal_state_matrix(np.geomspace(1.0, 1e3, 8), 10.0, 1e-3), TOL, ""),
    # ||A||_inf = 9e3 (w_max^2 dt), spectral radius 3 (zeta = 0.01): j = 14,
    # rounding ~ 2^14 u = 1.8e-12; measured 3.4e-12 (zeta 0.01), 9.0e-13
    # (zeta 1), 6.9e-13 (zeta 10, fast eigenvalue -6e4 dt = -60, slow -5e-5).
    ("state-light-norm9e3", lambda: modal_state_matrix(_W, 0.01, 1e-3), 8e-12, "2^j u, j = 14"),
    ("state-critical-norm9e3", lambda: modal_state_matrix(_W, 1.0, 1e-3), 3e-12, "2^j u, j = 14"),
    ("state-heavy-norm9e3", lambda: modal_state_matrix(_W, 10.0, 1e-3), 3e-12, "2^j u, j = 14"),
    # Same (zeta 0.01 ... 10), coupled by an orthogonal Q: ||A||_inf = 1.3e4, j = 14;
    # measured 3.8e-12.
    ("state-coupled-norm1e4", coupled_state_matrix, 1.5e-11, "2^j u, j = 14"),
    ("badly-scaled-nilpotent", lambda: badly_scaled_nilpotent(0.0), TOL, ""),
    # Similarity by 2^+-20: ||A||_inf = 2e12, j = 42. The diagonal entries
    # lam / 2^42 drop below sqrt(u) and the second-order term of each squaring
    # is rounded away: relative error ~ |lam| 2^-27 = 7.4e-9 (measured 7.4e-9).
    ("badly-scaled-lam-1", lambda: badly_scaled_nilpotent(-1.0), 2e-8, "|lam| sqrt(u/2), j = 42"),
    # Similarity by logspace(-6, 6): ||A||_inf = 6.5e11, j = 40, 2^40 u = 1.2e-4;
    # measured 2.9e-5 (the error follows 2^j u as the scaling range widens:
    # 3e-13 at 2^+-4, 6e-11 at 2^+-8, 1e-8 at 2^+-12). scipy (Al-Mohy & Higham
    # scaling from ||A^k||^(1/k)) gets 2e-16; balanced, ours gets 4e-16.
    ("badly-scaled-random", badly_scaled_random, 1e-4, "2^j u, j = 40"),
]


def _nilpotent(n: int, bound: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(n)
    N = np.triu(rng.integers(-bound, bound + 1, (n, n)), 1)
    return N.astype(float), nilpotent_exact(N)


_IDS = [case[0] for case in HARD_CASES]


# --------------------------------------------------------------------------- #
# Table 3 and the order selection
# --------------------------------------------------------------------------- #
def test_pade_bound_values():
    """Sec. 5 step 2: the bound from its formula, exact for small q."""
    assert pade_bound(0) == 8.0
    assert pade_bound(1) == pytest.approx(1.0 / 6.0, rel=1e-15)
    f = math.factorial
    for q in range(0, 12):
        expected = 2.0 ** (3 - 2 * q) * f(q) ** 2 / (f(2 * q) * f(2 * q + 1))
        assert pade_bound(q) == pytest.approx(expected, rel=1e-14)
        assert pade_bound(q + 1) < pade_bound(q)


@pytest.mark.parametrize("q", sorted(TABLE3))
def test_table3_is_the_bound_to_its_order_of_magnitude(q):
    """Table 3: printed delta_q = 10^floor(log10(bound(q))), i.e. delta_q <= bound(q) < 10 delta_q.

    The printed value truncates (floor), it does not round: for q = 2, 5, 6
    the rounded exponent would be -3, -12, -15 (bound 6.9e-4, 7.8e-13,
    3.4e-16). As a consequence pade_order(delta_q) = q + 1 for every row
    (the bound at q sits just above the printed delta), while
    pade_order(10 delta_q) = q.
    """
    printed = TABLE3[q]
    bound = pade_bound(q)
    assert math.floor(math.log10(bound)) == round(math.log10(printed))
    assert printed <= bound < 10.0 * printed
    assert pade_order(bound) == q
    assert pade_order(printed) == q + 1
    if 10.0 * printed < 1.0:
        assert pade_order(10.0 * printed) == q


def test_table3_rounded_exponent_differs_for_q_2_5_6():
    """Rounding log10(bound) instead of truncating it would not give Table 3 at q = 2, 5, 6."""
    mismatched = [q for q in TABLE3 if round(math.log10(pade_bound(q))) != round(math.log10(TABLE3[q]))]
    assert mismatched == [2, 5, 6]


def test_pade_order_defaults():
    assert pade_order(1e-16) == 7  # bound(6) = 3.39e-16 > 1e-16
    assert pade_order(1e-9) == 5
    assert pade_order(1e-4) == 3
    assert pade_order(0.5) == 1
    assert pade_order(5e-324) > 60
    _, info = expm_pade(np.eye(3), return_info=True)
    assert info["q"] == 7


@pytest.mark.parametrize(
    "norm, j", [(0.0, 0), (0.3, 0), (0.5, 0), (0.999, 0), (1.0, 1), (1.5, 1), (2.0, 2), (1023.0, 10), (1024.0, 11)]
)
def test_scaling_exponent(norm, j):
    """Sec. 5 step 1: j = max(0, 1 + floor(log2 ||A||_inf)), exact at powers of two."""
    A = np.diag([-norm, -norm / 4.0])
    _, info = expm_pade(A, return_info=True)
    assert info["j"] == j


# --------------------------------------------------------------------------- #
# Against exact answers and scipy
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("name, build, tol, reason", HARD_CASES, ids=_IDS)
def test_hard_cases_against_exact(name, build, tol, reason):
    A, exact = build()
    err = rel_err(expm_pade(A), exact)
    assert err <= tol, f"{name}: relative error {err:.3e} > {tol:.1e} ({reason or 'target'})"


@pytest.mark.parametrize(
    "name, build, tol, reason", [c for c in HARD_CASES if c[2] > TOL and "condition" not in c[3]],
    ids=[c[0] for c in HARD_CASES if c[2] > TOL and "condition" not in c[3]],
)
def test_hard_cases_balanced_meet_target(name, build, tol, reason):
    """The loosened cases are lost to scaling (squarings), not to the Padé step: balanced, they meet 1e-12."""
    A, exact = build()
    err = rel_err(expm_pade(A, balance=True), exact)
    assert err <= TOL, f"{name} balanced: relative error {err:.3e}"


@pytest.mark.parametrize("n", [5, 13, 30])
@pytest.mark.parametrize("scale", [0.01, 1.0, 30.0])
def test_random_against_scipy(n, scale):
    rng = np.random.default_rng(100 * n + int(scale * 10))
    A = rng.standard_normal((n, n)) * scale / math.sqrt(n)
    assert rel_err(expm_pade(A), scipy.linalg.expm(A)) <= TOL


def test_diagonal_exact():
    d = np.array([-50.0, -3.0, 0.0, 0.25, 4.0])
    F = expm_pade(np.diag(d))
    assert rel_err(np.diag(F), np.exp(d)) <= TOL
    assert np.all(F[~np.eye(5, dtype=bool)] == 0.0)


def test_zero_and_empty():
    F, info = expm_pade(np.zeros((4, 4)), return_info=True)
    assert info["j"] == 0
    np.testing.assert_array_equal(F, np.eye(4))
    assert expm_pade(np.zeros((0, 0))).shape == (0, 0)
    np.testing.assert_allclose(expm_pade([[2.0]]), [[math.e**2]], rtol=1e-15)


def test_complex_input():
    A = np.array([[0.0, 1.0], [-1.0, 0.0]]) * 1j
    assert rel_err(expm_pade(A), scipy.linalg.expm(A)) <= TOL


# --------------------------------------------------------------------------- #
# delta -> q -> error
# --------------------------------------------------------------------------- #
def _delta_cases():
    rng = np.random.default_rng(3)
    A6 = rng.standard_normal((6, 6))
    return {
        "rotation-1": rotation(1.0),  # scaled norm 1/2: the bound's hypothesis holds
        "rotation-3": rotation(3.0),  # scaled norm 3/4
        "diagonal": (np.diag([-3.0, -1.0, 0.5, 2.0]), np.diag(np.exp([-3.0, -1.0, 0.5, 2.0]))),
        "random-6": (A6, scipy.linalg.expm(A6)),
    }


@pytest.mark.parametrize("case", ["rotation-1", "rotation-3", "diagonal", "random-6"])
def test_error_follows_delta(case):
    """Larger delta: smaller q, larger error, within the Moler-Van Loan bound.

    The bound ||E|| <= bound(q) ||A|| holds for ||A/2^j|| <= 1/2; at a scaled
    norm theta up to 1 (step 1 allows it) the truncation term grows by
    (2 theta)^(2q). rotation-3 (theta = 3/4) exceeds the plain bound by 7x at
    delta = 1e-9 and stays within the corrected one.
    """
    A, exact = _delta_cases()[case]
    errors, orders = [], []
    for delta in (1e-1, 1e-4, 1e-9, 1e-16):
        F, info = expm_pade(A, delta, return_info=True)
        err = float(np.linalg.norm(F - exact, np.inf) / np.linalg.norm(exact, np.inf))
        errors.append(err)
        orders.append(info["q"])
        if delta > 1e-16:
            theta = np.linalg.norm(A, np.inf) / 2.0 ** info["j"]
            allowed = pade_bound(info["q"]) * np.linalg.norm(A, np.inf) * max(1.0, 2 * theta) ** (2 * info["q"])
            assert err <= allowed + 100 * U, f"delta={delta}: {err:.2e} > {allowed:.2e}"
    assert orders == [2, 3, 5, 7]
    # Strictly decreasing until rounding (~1e-14 here) dominates.
    floor = 1e-13
    for coarse, fine in zip(errors, errors[1:]):
        assert fine < coarse or max(coarse, fine) < floor, errors
    assert errors[0] > errors[1] > floor
    assert errors[3] <= TOL


# --------------------------------------------------------------------------- #
# Eq. (14): the forcing integral (Van Loan)
# --------------------------------------------------------------------------- #
def _state_space(n_dof: int, seed: int) -> np.ndarray:
    """F = [[0, I], [-M^-1 K, -M^-1 C]] of a random damped system, w ~ 10..100 rad/s."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n_dof, n_dof)))
    w = np.geomspace(10.0, 100.0, n_dof)
    K = Q @ np.diag(w**2) @ Q.T
    C = Q @ np.diag(2 * 0.05 * w) @ Q.T
    M_inv = np.diag(1.0 / rng.uniform(0.5, 2.0, n_dof))
    Z, I = np.zeros((n_dof, n_dof)), np.eye(n_dof)
    return np.block([[Z, I], [-M_inv @ K, -M_inv @ C]])


@pytest.mark.parametrize("m", [1, 3])
@pytest.mark.parametrize("dt", [1e-3, 2e-2])
def test_forcing_against_cont2discrete(m, dt):
    import scipy.signal

    F = _state_space(3, seed=m)
    G = np.random.default_rng(10 + m).standard_normal((6, m))
    Ad, Bd, *_ = scipy.signal.cont2discrete((F, G, np.eye(6), np.zeros((6, m))), dt, method="zoh")
    Phi, gamma = expm_with_forcing(F, G, dt)
    assert gamma.shape == (6, m)
    assert rel_err(Phi, Ad) <= TOL
    assert rel_err(gamma, Bd) <= TOL
    if m == 1:
        _, gamma1 = expm_with_forcing(F, G[:, 0], dt)
        assert gamma1.shape == (6,)
        assert rel_err(gamma1, Bd[:, 0]) <= TOL


@pytest.mark.parametrize("dt", [1e-3, 0.1, 1.0, 10.0])
def test_forcing_scalar_closed_form(dt):
    a, g = -2.0, 3.5
    Phi, gamma = expm_with_forcing([[a]], [g], dt)
    assert rel_err(Phi, [[math.exp(a * dt)]]) <= TOL
    assert rel_err(gamma, [math.expm1(a * dt) / a * g]) <= TOL
    _, gamma3 = expm_with_forcing([[a]], [[g, -g, 2 * g]], dt)
    assert rel_err(gamma3, np.array([[1.0, -1.0, 2.0]]) * math.expm1(a * dt) / a * g) <= TOL


@pytest.mark.parametrize("dt", [1e-3, 0.5, 7.0])
def test_forcing_double_integrator(dt):
    """Singular F = [[0, 1], [0, 0]], g = [0, 1]: Phi = [[1, dt], [0, 1]], gamma = [dt^2/2, dt]."""
    Phi, gamma = expm_with_forcing([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], dt)
    assert rel_err(Phi, np.array([[1.0, dt], [0.0, 1.0]])) <= TOL
    assert rel_err(gamma, np.array([dt**2 / 2, dt])) <= TOL


def test_forcing_independent_of_load_size():
    """The forcing column is scaled by a power of two: Phi and gamma/|g| do not depend on |g|."""
    F = _state_space(3, seed=4)
    g = np.random.default_rng(0).standard_normal(6)
    dt = 1e-3
    Phi, gamma = expm_with_forcing(F, g, dt)
    for factor in (1e-12, 1e6, 1e12):
        Phi_f, gamma_f = expm_with_forcing(F, factor * g, dt)
        assert rel_err(Phi_f, Phi) <= 1e-14
        assert rel_err(gamma_f / factor, gamma) <= 1e-14
    assert rel_err(Phi, expm_pade(F * dt)) <= 1e-14


def test_forcing_zero_step_and_zero_load():
    F = _state_space(2, seed=1)
    Phi, gamma = expm_with_forcing(F, np.ones(4), 0.0)
    np.testing.assert_array_equal(Phi, np.eye(4))
    np.testing.assert_array_equal(gamma, np.zeros(4))
    Phi, gamma = expm_with_forcing(F, np.zeros(4), 1e-3)
    np.testing.assert_array_equal(gamma, np.zeros(4))


def test_forcing_stiff_balanced():
    """A stiff state matrix (||F dt|| = 9e3): balanced, Phi and gamma meet 1e-12 against cont2discrete."""
    import scipy.signal

    dt = 1e-3
    F, _ = modal_state_matrix(_W, 0.05, 1.0)  # F itself (dt = 1)
    _, exact = modal_state_matrix(_W, 0.05, dt)  # closed-form e^(F dt)
    G = np.vstack([np.zeros((8, 2)), np.ones((8, 2))])
    Ad, Bd, *_ = scipy.signal.cont2discrete((F, G, np.eye(16), np.zeros((16, 2))), dt, method="zoh")
    Phi, gamma = expm_with_forcing(F, G, dt, balance=True)
    assert rel_err(Phi, exact) <= TOL
    assert rel_err(gamma, Bd) <= TOL
    # Unbalanced (the paper's algorithm): j = 14 squarings, ~ 2^j u; measured ~1e-12.
    Phi0, gamma0 = expm_with_forcing(F, G, dt)
    assert rel_err(Phi0, exact) <= 8e-12
    assert rel_err(gamma0, Bd) <= 8e-12


# --------------------------------------------------------------------------- #
# Validation at the public boundary
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("bad", [np.ones((2, 3)), np.ones(3), np.ones((2, 2, 2)), 5.0])
def test_rejects_non_square(bad):
    with pytest.raises(ValueError, match=r"A must be a square 2-D array.*got shape"):
        expm_pade(bad)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_rejects_non_finite(value):
    A = np.eye(3)
    A[1, 2] = value
    with pytest.raises(ValueError, match="A must be finite"):
        expm_pade(A)
    with pytest.raises(ValueError, match="F must be finite"):
        expm_with_forcing(A, np.ones(3), 1e-3)
    with pytest.raises(ValueError, match="g must be finite"):
        expm_with_forcing(np.eye(3), np.array([1.0, value, 0.0]), 1e-3)


@pytest.mark.parametrize("delta", [0.0, 1.0, -1e-3, 2.0, np.nan, "x"])
def test_rejects_bad_delta(delta):
    with pytest.raises(ValueError, match=r"pade_delta must be .*\(0, 1\).*got"):
        pade_order(delta)
    with pytest.raises(ValueError, match="pade_delta"):
        expm_pade(np.eye(2), delta)
    with pytest.raises(ValueError, match="pade_delta"):
        expm_with_forcing(np.eye(2), np.ones(2), 1e-3, delta)


def test_rejects_bad_q_g_dt():
    for q in (-1, 1.5, "2"):
        with pytest.raises(ValueError, match="q must be a non-negative integer"):
            pade_bound(q)
    with pytest.raises(ValueError, match=r"g must have shape \(3,\) or \(3, m\).*got shape \(2,\)"):
        expm_with_forcing(np.eye(3), np.ones(2), 1e-3)
    with pytest.raises(ValueError, match="F must be a square"):
        expm_with_forcing(np.ones((3, 2)), np.ones(3), 1e-3)
    for dt in (-1e-3, np.nan, np.inf, "x"):
        with pytest.raises(ValueError, match=r"dt must be a finite number >= 0 \[s\]"):
            expm_with_forcing(np.eye(3), np.ones(3), dt)


# --------------------------------------------------------------------------- #
def _error_table() -> None:
    """Print ours / scipy against the exact answer for every hard case."""
    print(f"{'case':28s} {'||A||inf':>9s} {'j':>3s} {'ours-exact':>10s} {'scipy-exact':>11s} "
          f"{'ours-scipy':>10s} {'balanced':>9s} {'tol':>7s}")
    for name, build, tol, _ in HARD_CASES:
        A, exact = build()
        F, info = expm_pade(A, return_info=True)
        S = scipy.linalg.expm(A)
        print(f"{name:28s} {np.linalg.norm(A, np.inf):9.2e} {info['j']:3d} {rel_err(F, exact):10.2e} "
              f"{rel_err(S, exact):11.2e} {rel_err(F, S):10.2e} "
              f"{rel_err(expm_pade(A, balance=True), exact):9.2e} {tol:7.0e}")


if __name__ == "__main__":
    _error_table()


# --------------------------------------------------------------------------- #
# Eq. (14) for any load: Phi and Gamma = int_0^dt e^(F t) dt from one exponential
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("n, scale, dt", [(1, 3.0, 0.5), (6, 0.3, 0.37), (20, 5.0, 0.37), (48, 50.0, 1e-2)])
def test_expm_and_integral_against_scipy_augmented(n, scale, dt):
    """Phi, Gamma against scipy.linalg.expm of Van Loan's [[F, I], [0, 0]] dt (twice the size)."""
    from linkdamp.pade import expm_and_integral

    F = np.random.default_rng(n).standard_normal((n, n)) * scale / math.sqrt(n)
    phi, gam = expm_and_integral(F, dt)
    X = np.zeros((2 * n, 2 * n))
    X[:n, :n], X[:n, n:] = F * dt, np.eye(n) * dt
    E = scipy.linalg.expm(X)
    assert rel_err(phi, E[:n, :n]) <= TOL and rel_err(gam, E[:n, n:]) <= TOL


def test_step_integral_applies_the_same_gamma():
    """StepIntegral (Gamma x through the squarings' powers) == the formed Gamma; scalar closed form."""
    from linkdamp.pade import StepIntegral, _phi_gamma

    rng = np.random.default_rng(3)
    A = rng.standard_normal((12, 12)) * 4.0
    x = rng.standard_normal((12, 2))
    _, gam, j = _phi_gamma(A, 0.2, 7)
    assert j >= 3
    assert rel_err(StepIntegral(A, 0.2, 7) @ x, gam @ x) <= 1e-13
    lam, dt = -3.0, 0.7                                  # int_0^dt e^(lam t) dt = (e^(lam dt) - 1) / lam
    g = StepIntegral(np.array([[lam * dt]]), dt, 7) @ np.ones(1)
    assert g[0] == pytest.approx(math.expm1(lam * dt) / lam, rel=1e-15)


# --------------------------------------------------------------------------- #
# selection="cost": (q, j) by fewest products under the Padé backward-error bound
# --------------------------------------------------------------------------- #
#: Higham (2005), "The scaling and squaring method for the matrix exponential
#: revisited", SIAM J. Matrix Anal. Appl. 26, Table 2.3: theta_m, the largest
#: ||X|| with backward-error bound h~(theta)/theta <= u = 2^-53 (also the
#: constants of scipy.linalg.expm).
HIGHAM_THETA = {3: 1.495585217958292e-2, 5: 2.539398330063230e-1, 7: 9.504178996162932e-1,
                9: 2.097847961257068e0, 13: 5.371920351148152e0}


def _backward_error_scalar(q: int, x: float):
    """|h(x)| / |x| with e^(x + h(x)) = r_q(x), for real x: r_q exact (fractions), log and exp in 80 digits."""
    from decimal import Decimal, localcontext

    f = math.factorial
    c = [Fraction(f(2 * q - k) * f(q), f(2 * q) * f(k) * f(q - k)) for k in range(q + 1)]
    X = Fraction(x)
    r = sum(ck * X**k for k, ck in enumerate(c)) / sum(ck * (-X) ** k for k, ck in enumerate(c))
    with localcontext() as ctx:
        ctx.prec = 80
        xd = Decimal(X.numerator) / Decimal(X.denominator)
        h = ((Decimal(r.numerator) / Decimal(r.denominator)) * (-xd).exp()).ln()
        return float(abs(h) / abs(xd))


@pytest.mark.parametrize("q", sorted(HIGHAM_THETA))
def test_cost_theta_is_highams(q):
    """The series of the backward error (exact coefficients) gives Higham's theta_m at u = 2^-53."""
    from linkdamp.pade import _theta

    assert _theta(q, U) == pytest.approx(HIGHAM_THETA[q], rel=1e-11)


@pytest.mark.parametrize("q", [7, 9, 13])
@pytest.mark.parametrize("delta", [1e-16, 1e-10, 1e-4])
def test_cost_bound_holds_and_is_tight_on_scalars(q, delta):
    """At x = +-theta_q(delta) the true backward error |h(x)|/|x| (high precision) is delta.

    The bound is sum |b_k| theta^(k-1); for real x it is attained (the b_k
    share one sign), so the true error there must be <= delta and close to
    it, and far below it at theta / 2 (terms of order 2q and up).
    """
    from linkdamp.pade import _theta

    theta = _theta(q, delta)
    for x in (theta, -theta):
        err = _backward_error_scalar(q, x)
        assert 0.999 * delta <= err <= delta * (1 + 1e-9), (x, err)
    assert _backward_error_scalar(q, theta / 2) <= delta * 2.0 ** (-2 * q + 1)


def _cost_choice_independent(A, delta):
    """(products, j, q) by the rule, from independent powers: min over q of cost(q) + j_q, ties to fewer j."""
    from linkdamp.pade import _theta

    d4 = np.linalg.norm(np.linalg.matrix_power(A, 4), 1) ** 0.25
    d6 = np.linalg.norm(np.linalg.matrix_power(A, 6), 1) ** (1 / 6)
    eta = max(d4, d6)
    best = None
    for q, cost in ((7, 4), (9, 5), (13, 6)):
        j = 0
        while eta / 2.0**j > _theta(q, delta):
            j += 1
        best = min(best or (math.inf,), (cost + j, j, q))
    return best, eta


def _model_matrices():
    from harness.bench import step_matrices

    return step_matrices()


@pytest.mark.parametrize("index", [0, 1], ids=["four-bar", "cantilever"])
def test_cost_on_the_models_matrices(index):
    """The models' step matrices (harness.bench.step_matrices): cost selection against scipy and the
    paper's selection to 1e-12, the bound holding at the chosen (q, j), fewer products than the paper."""
    name, A = _model_matrices()[index]
    F, info = expm_pade(A, return_info=True, selection="cost")
    F0, info0 = expm_pade(A, return_info=True)
    S = scipy.linalg.expm(A)
    assert rel_err(F, S) <= TOL and rel_err(F, F0) <= TOL and rel_err(F0, S) <= TOL
    (products, j, q), eta = _cost_choice_independent(A, 1e-16)
    assert (info["products"], info["j"], info["q"]) == (products, j, q)
    from linkdamp.pade import _backward_bound

    assert _backward_bound(q, eta / 2.0**j) <= 1e-16
    assert info["products"] < info0["products"] == info0["q"] // 2 + 1 + info0["j"]


@pytest.mark.parametrize("name, build, tol, reason", HARD_CASES, ids=_IDS)
def test_cost_hard_cases_against_exact(name, build, tol, reason):
    """Matrices with known exponentials: the cost selection meets each case's tolerance of the paper's
    selection (and the bound holds at its (q, j)); never more products than the paper."""
    A, exact = build()
    F, info = expm_pade(A, return_info=True, selection="cost")
    err = rel_err(F, exact)
    assert err <= tol, f"{name}: relative error {err:.3e} > {tol:.1e}"
    _, info0 = expm_pade(A, return_info=True)
    assert info["products"] <= info0["products"]
    from linkdamp.pade import _backward_bound

    X = A / 2.0 ** info["j"]
    eta = max(np.linalg.norm(np.linalg.matrix_power(X, 4), 1) ** 0.25,
              np.linalg.norm(np.linalg.matrix_power(X, 6), 1) ** (1 / 6))
    assert _backward_bound(info["q"], eta) <= 1e-16 * (1 + 1e-12)


@pytest.mark.parametrize("n", [5, 13, 30])
@pytest.mark.parametrize("scale", [0.01, 1.0, 30.0])
def test_cost_random_against_scipy(n, scale):
    rng = np.random.default_rng(100 * n + int(scale * 10))
    A = rng.standard_normal((n, n)) * scale / math.sqrt(n)
    assert rel_err(expm_pade(A, selection="cost"), scipy.linalg.expm(A)) <= TOL
    assert rel_err(expm_pade(A, selection="cost", balance=True), scipy.linalg.expm(A)) <= TOL


@pytest.mark.parametrize("delta", [1e-4, 1e-9, 1e-16])
def test_cost_error_follows_delta(delta):
    """Normal matrices (condition of e^A ~ ||A||): forward error <= delta ||A|| + rounding."""
    for A, exact in (rotation(3.0), rotation(40.0), (np.diag([-3.0, -1.0, 0.5, 2.0]),
                                                     np.diag(np.exp([-3.0, -1.0, 0.5, 2.0])))):
        F, info = expm_pade(A, delta, return_info=True, selection="cost")
        err = float(np.linalg.norm(F - exact, 1) / np.linalg.norm(exact, 1))
        assert err <= delta * np.linalg.norm(A, 1) + 100 * 2.0 ** info["j"] * U, (delta, info, err)


def test_cost_zero_empty_complex_and_overflowing_powers():
    F, info = expm_pade(np.zeros((4, 4)), return_info=True, selection="cost")
    np.testing.assert_array_equal(F, np.eye(4))
    assert info["j"] == 0
    assert expm_pade(np.zeros((0, 0)), selection="cost").shape == (0, 0)
    np.testing.assert_allclose(expm_pade([[2.0]], selection="cost"), [[math.e**2]], rtol=1e-15)
    A = np.array([[0.0, 1.0], [-1.0, 0.0]]) * 1j
    assert rel_err(expm_pade(A, selection="cost"), scipy.linalg.expm(A)) <= TOL
    # ||A|| = 2^180: A^6 overflows, the powers are formed of A / 2^j instead; e^A underflows to 0.
    F, info = expm_pade(np.diag([-(2.0**180), -(2.0**179)]), return_info=True, selection="cost")
    np.testing.assert_array_equal(F, np.zeros((2, 2)))
    assert info["products"] == 6 + info["j"] + 3


def test_cost_rejects_bad_input():
    with pytest.raises(ValueError, match=r"selection must be 'paper' or 'cost', got 'fast'"):
        expm_pade(np.eye(2), selection="fast")
    with pytest.raises(ValueError, match=r"pade_delta must be in \(0, 1\), got 0.0"):
        expm_pade(np.eye(2), 0.0, selection="cost")
    for value in (np.nan, np.inf):
        A = np.eye(3)
        A[0, 1] = value
        with pytest.raises(ValueError, match="A must be finite, got 1 NaN or infinite entry"):
            expm_pade(A, selection="cost")
        with pytest.raises(ValueError, match="A must be finite, got 1 NaN or infinite entry"):
            expm_pade(A, selection="cost", balance=True)
    with pytest.raises(ValueError, match="A must be a square 2-D array"):
        expm_pade(np.ones((2, 3)), selection="cost")
    with pytest.raises(ValueError, match="A has an infinite norm"):
        expm_pade(np.full((2, 2), 1e308), selection="cost")
