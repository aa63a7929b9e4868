"""Sec. 5: matrix exponential by diagonal Padé approximation with scaling and squaring.

The paper computes ``e^A`` with the diagonal Padé approximant "with variable
scale" of its reference [6]; the steps printed in Sec. 5 are Algorithm 11.3.1
of Golub & Van Loan, *Matrix Computations* (3rd ed.), from

    C. Moler and C. Van Loan, "Nineteen dubious ways to compute the
    exponential of a matrix", SIAM Review 20 (1978) 801-836; "... twenty-five
    years later", SIAM Review 45 (2003) 3-49.

1. ``j = max(0, 1 + floor(log2 ||A||_inf))``, ``A <- A / 2^j``;
2. ``q`` = the smallest non-negative integer with
   ``2^(3-2q) (q!)^2 / ((2q)! (2q+1)!) <= delta`` (:func:`pade_bound`);
3. for ``k = 1..q``: ``c = (2q-k)! q! / ((2q)! k! (q-k)!)``, ``X <- A X``,
   ``N <- N + c X``, ``D <- D + (-1)^k c X`` (``N = D = X = I`` at the start);
4. solve ``D F = N`` by Gaussian elimination;
5. square ``F`` ``j`` times.

``pade_bound(q)`` is the Moler-Van Loan bound on the relative backward error
of the ``(q, q)`` approximant, ``e^(A+E) = r_qq(A)`` with
``||E|| <= pade_bound(q) ||A||``, valid for ``||A||_inf <= 1/2``. Table 3 of
the paper ("the calculation precision of different q") lists this bound to
its order of magnitude: for q = 1..8 the printed delta is
``10^floor(log10(pade_bound(q)))``, so ``pade_bound(q)`` lies in
``[delta_printed, 10 delta_printed)`` and ``pade_order(delta_printed)`` is
``q + 1``, not ``q`` (e.g. the default ``delta = 1e-16`` gives ``q = 7``,
since ``pade_bound(6) = 3.39e-16``).

Note that step 1 leaves ``||A / 2^j||_inf`` in ``[1/2, 1)`` whenever
``j >= 1`` (and anywhere below 1 when ``j = 0``), so the bound's hypothesis
``||A|| <= 1/2`` holds only at the lower edge; the bound is an indication of
the truncation error, not a guarantee. In floating point the error of the
squarings grows like ``2^j`` times the unit roundoff ``u = 2^-53`` when
``||A||_inf`` overstates the size of ``A`` (large norm, strong non-normality,
bad scaling: e.g. ~1e-12 relative error at ``||A||_inf ~ 1e4``, ``j = 14``).
By default nothing here balances the matrix, as the paper does not;
``balance=True`` (beyond the paper) applies an exact power-of-two diagonal
similarity first, which removes most of that error for badly scaled
matrices such as the state matrices of Eq. (12).

:func:`expm_with_forcing` gives both terms of Eq. (14) from one exponential
of an augmented matrix (C. Van Loan, "Computing integrals involving the
matrix exponential", IEEE Trans. Automat. Control 23 (1978) 395-404).
"""
from __future__ import annotations

import functools
import math
import operator
from fractions import Fraction

import numpy as np
import scipy.linalg

__all__ = ["DEFAULT_PADE_DELTA", "pade_bound", "pade_order", "expm_pade", "expm_with_forcing",
           "expm_and_integral"]

#: Default precision ``delta`` of Sec. 5, step 2 (gives ``q = 7``).
DEFAULT_PADE_DELTA = 1e-16


@functools.lru_cache(maxsize=None)
def _bound_exact(q: int) -> Fraction:
    """Sec. 5, step 2: ``2^(3-2q) (q!)^2 / ((2q)! (2q+1)!)`` as an exact fraction."""
    f = math.factorial
    return Fraction(2) ** (3 - 2 * q) * Fraction(f(q) ** 2, f(2 * q) * f(2 * q + 1))


def pade_bound(q: int) -> float:
    """Sec. 5, step 2 / Table 3: error bound ``2^(3-2q) (q!)^2 / ((2q)! (2q+1)!)``.

    Parameters
    ----------
    q : int
        Degree of the diagonal Padé approximant, ``q >= 0``.

    Returns
    -------
    float
        The bound, correctly rounded from the exact rational value
        (``pade_bound(0) = 8``, ``pade_bound(4) = 1.23e-9``).
    """
    try:
        q = operator.index(q)
    except TypeError:
        raise ValueError(f"q must be a non-negative integer, got {q!r}") from None
    if q < 0:
        raise ValueError(f"q must be a non-negative integer, got {q}")
    return float(_bound_exact(q))


def _check_delta(delta, name: str = "pade_delta") -> float:
    """Validate the Padé precision: a real number in the open interval (0, 1)."""
    try:
        value = float(delta)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number in (0, 1), got {delta!r}") from None
    if not (0.0 < value < 1.0):  # also rejects NaN
        raise ValueError(f"{name} must be in (0, 1), got {delta!r}")
    return value


def pade_order(delta: float) -> int:
    """Sec. 5, step 2: smallest ``q >= 0`` with ``pade_bound(q) <= delta``.

    Parameters
    ----------
    delta : float
        Precision ``pade_delta``, in the open interval (0, 1) [-].

    Returns
    -------
    int
        The Padé degree ``q`` (``pade_order(1e-16) = 7``; Table 3 rows: see the
        module docstring).
    """
    return _order(_check_delta(delta))


@functools.lru_cache(maxsize=64)
def _order(delta: float) -> int:
    """:func:`pade_order` on a validated ``delta`` (cached: it is called on every step)."""
    # The bound decreases strictly with q and is 8 > delta at q = 0.
    q = 0
    while pade_bound(q) > delta:
        q += 1
    return q


@functools.lru_cache(maxsize=None)
def _pade_coefficients(q: int) -> tuple[float, ...]:
    """Sec. 5, step 3: ``c_k = (2q-k)! q! / ((2q)! k! (q-k)!)`` for ``k = 1..q``."""
    f = math.factorial
    return tuple(
        float(Fraction(f(2 * q - k) * f(q), f(2 * q) * f(k) * f(q - k)))
        for k in range(1, q + 1)
    )


def _check_square(A, name: str) -> np.ndarray:
    """Validate a finite square 2-D numeric array; return it as float (or complex)."""
    arr = np.asarray(A)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise ValueError(
            f"{name} must be a square 2-D array, shape (n, n), got shape {arr.shape}"
        )
    if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_):
        raise ValueError(f"{name} must be a numeric array, got dtype {arr.dtype}")
    if not np.issubdtype(arr.dtype, np.inexact):
        arr = arr.astype(float)
    if not np.isfinite(arr).all():
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise ValueError(
            f"{name} must be finite, got {bad} NaN or infinite entr"
            f"{'y' if bad == 1 else 'ies'} in shape {arr.shape}"
        )
    return arr


def _times_pow2(X: np.ndarray, e: int) -> np.ndarray:
    """``X 2^e`` exactly (barring under/overflow), for real or complex ``X``."""
    if np.iscomplexobj(X):
        return X * math.ldexp(1.0, e)
    return np.ldexp(X, e)


def _scaling_exponent(norm: float) -> int:
    """Sec. 5, step 1: ``j = max(0, 1 + floor(log2(norm)))``, exactly (via frexp)."""
    if norm == 0.0:
        return 0
    # norm = m 2^e with m in [1/2, 1): floor(log2(norm)) = e - 1 exactly.
    _, e = math.frexp(norm)
    return max(0, e)


def _even_odd(As: np.ndarray, q: int):
    """Step 3 with fewer products: (E, P) with N = E + As P and D = E - As P.

    ``E = sum_(k even) c_k As^k`` and ``P = sum_(k odd) c_k As^(k-1)`` are
    polynomials in ``As^2``: the same approximant as the term-by-term sums of
    Sec. 5, step 3, from ``floor(q/2)`` products for the powers of ``As^2``
    instead of ``q - 1`` (scipy's ``expm`` evaluates its Padé approximants
    this way).
    """
    n = As.shape[0]
    c = (1.0,) + _pade_coefficients(q)
    eye = np.eye(n, dtype=As.dtype)
    E = eye.copy()
    P = c[1] * eye if q >= 1 else np.zeros_like(eye)
    power = eye
    A2 = As @ As if q >= 2 else None
    for i in range(1, q // 2 + 1):
        power = A2 if i == 1 else power @ A2
        E += c[2 * i] * power
        if 2 * i + 1 <= q:
            P += c[2 * i + 1] * power
    return E, P


def _pade_sums(As: np.ndarray, q: int):
    """Sec. 5, step 3: numerator N and denominator D of the (q, q) approximant at As."""
    E, P = _even_odd(As, q)
    odd = As @ P
    return E + odd, E - odd


def _expm_pade(A: np.ndarray, q: int, balance: bool = False) -> tuple[np.ndarray, int]:
    """Sec. 5, steps (1)-(5) on a validated square array; returns ``(e^A, j)``.

    With ``balance``, first ``A = T B T^-1`` with ``T`` a diagonal of powers of
    two (LAPACK gebal, no permutation, exact in floating point), then
    ``e^A = T e^B T^-1``; steps (1)-(5) are applied to ``B`` unchanged.
    """
    n = A.shape[0]
    scale = None
    if balance and n > 1:
        A, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    norm = float(np.abs(A).sum(axis=1).max()) if n else 0.0  # ||A||_inf
    if not math.isfinite(norm):
        raise ValueError(f"A has an infinite norm ||A||_inf (entries too large), got {norm}")
    j = _scaling_exponent(norm)
    As = _times_pow2(A, -j) if j else A  # exact division by 2^j
    N, D = _pade_sums(As, q)
    # Step 4: Gaussian elimination with partial pivoting (LAPACK gesv).
    F = np.linalg.solve(D, N) if n else N
    for _ in range(j):
        F = F @ F
    if scale is not None:
        F = (scale[:, None] * F) / scale[None, :]
    return F, j


def expm_pade(
    A, delta: float = DEFAULT_PADE_DELTA, return_info: bool = False, *, balance: bool = False
):
    """Sec. 5: ``e^A`` by the diagonal Padé approximant with scaling and squaring.

    Parameters
    ----------
    A : array_like, shape (n, n)
        Finite square matrix (in Eq. (14), ``A = F dt`` [-]).
    delta : float
        Precision ``pade_delta`` of step 2, in (0, 1); selects ``q`` by
        :func:`pade_order` (default 1e-16 gives q = 7). Table 3 relates
        ``delta`` and ``q`` (see the module docstring).
    return_info : bool
        Also return ``{"j": j, "q": q}``: number of squarings and Padé degree.
    balance : bool
        Beyond the paper (default False: the paper's algorithm exactly).
        Balance ``A`` first by an exact diagonal similarity of powers of two
        (:func:`scipy.linalg.matrix_balance`) and undo it afterwards. For badly
        scaled matrices, such as state matrices ``[[0, I], [-K, -C]] dt`` whose
        ``||.||_inf`` is ``~ omega_max^2 dt`` while their spectral radius is
        ``~ omega_max dt``, this removes most squarings and their rounding
        error (``~ 2^j`` unit roundoffs). ``j`` in ``info`` is then that of
        the balanced matrix.

    Returns
    -------
    F : ndarray, shape (n, n)
        Approximation of ``e^A``.
    info : dict
        Only if ``return_info``: ``{"j": int, "q": int}``.

    Raises
    ------
    ValueError
        ``A`` not square 2-D, not finite, or ``delta`` outside (0, 1).
    """
    A = _check_square(A, "A")
    q = pade_order(delta)
    F, j = _expm_pade(A, q, balance=bool(balance))
    if return_info:
        return F, {"j": j, "q": q}
    return F


def expm_with_forcing(
    F, g, dt: float, delta: float = DEFAULT_PADE_DELTA, *, balance: bool = False
):
    """Eq. (14): ``Phi = e^(F dt)`` and ``gamma = (int_0^dt e^(F t) dt) g``.

    Both come from one exponential (:func:`expm_pade`) of the augmented matrix
    (Van Loan 1978)::

        exp([[F, g], [0, 0]] dt) = [[Phi, gamma], [0, I]],

    so that ``Z(t0 + dt) = Phi Z(t0) + gamma`` with ``g = G P`` (Eq. (12)-(14)).

    The forcing block is scaled by an exact power of two ``s <= 1`` before the
    exponential (and ``gamma`` divided by it afterwards) so that it does not
    raise ``||.||_inf`` of the augmented matrix above that of ``F dt`` by more
    than about 0.1 %: the top-right block is exactly linear in ``g``, and this
    keeps the number of squarings, hence the rounding error of ``Phi``,
    independent of the size of the load.

    Parameters
    ----------
    F : array_like, shape (n, n)
        State matrix of Eq. (12) [1/s].
    g : array_like, shape (n,) or (n, m)
        Forcing ``G P`` [state units / s]; a matrix gives ``m`` forcing columns.
    dt : float
        Step ``dt >= 0`` [s].
    delta : float
        Padé precision ``pade_delta`` in (0, 1), as in :func:`expm_pade`.
    balance : bool
        Balance the augmented matrix first, as in :func:`expm_pade`
        (default False: the paper's algorithm).

    Returns
    -------
    Phi : ndarray, shape (n, n)
        ``e^(F dt)`` [-].
    gamma : ndarray, shape (n,) or (n, m), like ``g``
        ``int_0^dt e^(F t) dt g`` [state units].

    Raises
    ------
    ValueError
        Bad shapes, non-finite values, ``dt < 0`` or ``delta`` outside (0, 1).
    """
    F = _check_square(F, "F")
    n = F.shape[0]
    g_arr = np.asarray(g)
    if g_arr.ndim not in (1, 2) or g_arr.shape[0] != n:
        raise ValueError(
            f"g must have shape ({n},) or ({n}, m) to match F of shape {F.shape}, "
            f"got shape {g_arr.shape}"
        )
    if not (np.issubdtype(g_arr.dtype, np.number) or g_arr.dtype == np.bool_):
        raise ValueError(f"g must be a numeric array, got dtype {g_arr.dtype}")
    if not np.all(np.isfinite(g_arr)):
        raise ValueError(f"g must be finite, got NaN or infinite entries in shape {g_arr.shape}")
    try:
        dt_value = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a finite number >= 0 [s], got {dt!r}") from None
    if not (math.isfinite(dt_value) and dt_value >= 0.0):
        raise ValueError(f"dt must be a finite number >= 0 [s], got {dt!r}")
    q = pade_order(delta)

    G = g_arr.reshape(n, -1)
    m = G.shape[1]
    dtype = np.result_type(F.dtype, G.dtype, float)
    A = F.astype(dtype) * dt_value
    B = G.astype(dtype) * dt_value

    # Exact power-of-two scaling of the forcing columns (see docstring).
    norm_a = float(np.linalg.norm(A, np.inf)) if n else 0.0
    norm_b = float(np.linalg.norm(B, np.inf)) if n and m else 0.0
    exponent = 0
    if norm_b > 0.0:
        target = max(norm_a, 1.0) / 1024.0
        exponent = min(0, math.frexp(target)[1] - math.frexp(norm_b)[1] - 1)

    aug = np.zeros((n + m, n + m), dtype=dtype)
    aug[:n, :n] = A
    aug[:n, n:] = _times_pow2(B, exponent) if exponent else B
    E, _ = _expm_pade(aug, q, balance=bool(balance))
    Phi = E[:n, :n].copy()
    gamma = _times_pow2(E[:n, n:], -exponent) if exponent else E[:n, n:].copy()
    return Phi, gamma.reshape(g_arr.shape)


def _scaled_phi_gamma(A: np.ndarray, h: float, q: int):
    """Steps 1-4 of Sec. 5 on Van Loan's ``X = [[A, h I], [0, 0]]`` using its block structure.

    ``e^X = [[e^A, Gamma], [0, I]]`` with ``Gamma = h int_0^1 e^(A s) ds``.
    The powers ``X^k = [[A^k, h A^(k-1)], [0, 0]]`` make the numerator and
    denominator of the approximant ``[[N(A), h Ns], [0, I]]`` and
    ``[[D(A), h Ds], [0, I]]`` with ``Ns - Ds = 2 P`` (``P`` the odd part of
    :func:`_even_odd`), so ``r(X)`` has top-right block ``D(A)^-1 2 h P``: no
    products beyond those of ``e^A``. Steps 1 and 2 use
    ``||X||_inf = ||A||_inf + h``. Returns ``(Phi, Gamma, j)`` of the scaled
    matrix ``X / 2^j`` (before the squarings).
    """
    n = A.shape[0]
    norm = (float(np.abs(A).sum(axis=1).max()) if n else 0.0) + abs(h)
    if not math.isfinite(norm):
        raise ValueError(f"A has an infinite norm ||A||_inf (entries too large), got {norm}")
    j = _scaling_exponent(norm)
    As = _times_pow2(A, -j) if j else A
    hs = math.ldexp(h, -j)
    E, P = _even_odd(As, q)
    odd = As @ P
    sol = np.linalg.solve(E - odd, np.hstack((E + odd, (2.0 * hs) * P))) if n else np.zeros((0, 0))
    return sol[:, :n], sol[:, n:], j


def _phi_gamma(A: np.ndarray, h: float, q: int) -> tuple[np.ndarray, np.ndarray, int]:
    """``(e^A, h int_0^1 e^(A s) ds, j)``: :func:`_scaled_phi_gamma` and step 5 on the block
    matrix, a squaring being ``(Phi, Gamma) <- (Phi^2, Gamma + Phi Gamma)``."""
    phi, gam, j = _scaled_phi_gamma(A, h, q)
    for _ in range(j):
        gam = gam + phi @ gam
        phi = phi @ phi
    return phi, gam, j


class StepIntegral:
    """``x -> Gamma x`` with ``Gamma = int_0^dt e^(F t) dt``, without forming ``Gamma``.

    From the squarings of step 5, ``Gamma_(2h) = (I + Phi_h) Gamma_h``, so
    ``Gamma x = (I + Phi_(2^(j-1) h)) ... (I + Phi_h) Gamma_h x``: the powers
    ``Phi_h, Phi_2h, ...`` are the squarings of ``e^A`` alone, and applying
    ``Gamma`` costs ``j + 1`` matrix-vector products instead of ``j`` extra
    matrix products to form it. ``F dt`` is given as ``A``, the step as ``h``.
    """

    __slots__ = ("gamma0", "powers")

    def __init__(self, A: np.ndarray, h: float, q: int):
        phi, self.gamma0, j = _scaled_phi_gamma(A, h, q)
        self.powers = [phi]
        for _ in range(j - 1):
            self.powers.append(self.powers[-1] @ self.powers[-1])
        if j == 0:
            self.powers = []

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        y = self.gamma0 @ x
        for phi in self.powers:
            y = y + phi @ y
        return y


def expm_and_integral(F, dt: float, delta: float = DEFAULT_PADE_DELTA):
    """Eq. (14) for any forcing: ``Phi = e^(F dt)`` and ``Gamma = int_0^dt e^(F t) dt``.

    With both, ``Z(t0 + dt) = Z(t0) + Gamma (F Z(t0) + G P)`` for any load
    ``G P`` held over the step, so one exponential serves every load (the
    passes of the nonlinear iteration, steps with the same matrices). This is
    the paper's Padé algorithm applied to Van Loan's augmented matrix
    ``[[F, I], [0, 0]] dt`` (:func:`_phi_gamma`), at about the cost of ``e^(F dt)``
    alone.

    Parameters
    ----------
    F : array_like, shape (n, n)
        State matrix of Eq. (12) [1/s].
    dt : float
        Step, ``dt >= 0`` [s].
    delta : float
        Padé precision in (0, 1), as in :func:`expm_pade`.

    Returns
    -------
    Phi : ndarray, shape (n, n)  [-]
    Gamma : ndarray, shape (n, n)  [s]
    """
    F = _check_square(F, "F")
    try:
        h = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a finite number >= 0 [s], got {dt!r}") from None
    if not (math.isfinite(h) and h >= 0.0):
        raise ValueError(f"dt must be a finite number >= 0 [s], got {dt!r}")
    phi, gam, _ = _phi_gamma(F * h, h, pade_order(delta))
    return phi, gam
