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

``expm_pade(..., selection="cost")`` (beyond the paper) keeps ``delta`` and
the meaning of step 2's bound (``r_q(X)^(2^j) = e^(A + E)`` with
``||E|| <= delta ||A||``) but chooses ``(q, j)`` by the number of matrix
products: the bound is taken from the exact series of the backward error
(Higham 2005) at ``max(||X^4||^(1/4), ||X^6||^(1/6))`` (Al-Mohy & Higham
2009) instead of Moler-Van Loan's majorant, which holds only for
``||X|| <= 1/2`` and so never lets a larger ``q`` save squarings; degree 13
is evaluated with 6 products (Paterson-Stockmeyer), as in scipy's ``expm``.
The paper's selection stays the default and the accuracy reference.

The cost selection runs its steps on the transposes (``A^T``, ``E^T``,
...), which a row-major array stores as LAPACK's column-major ``A``: the
solve of step 4 then works in place, without copies.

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


def _check_square(A, name: str, finite: bool = True) -> np.ndarray:
    """Validate a square 2-D numeric array (finite unless ``finite`` is False: the caller then
    checks through its norm, :func:`_check_finite`); return it as float (or complex)."""
    arr = np.asarray(A)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise ValueError(
            f"{name} must be a square 2-D array, shape (n, n), got shape {arr.shape}"
        )
    if arr.dtype.kind not in "fc":  # float and complex pass as they are
        if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_):
            raise ValueError(f"{name} must be a numeric array, got dtype {arr.dtype}")
        arr = arr.astype(float)
    if finite:
        _check_finite(arr, name)
    return arr


def _check_finite(arr: np.ndarray, name: str) -> None:
    """Raise ValueError naming ``name`` and the count of NaN or infinite entries, if any."""
    if not np.isfinite(arr).all():
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise ValueError(
            f"{name} must be finite, got {bad} NaN or infinite entr"
            f"{'y' if bad == 1 else 'ies'} in shape {arr.shape}"
        )


def _times_pow2(X: np.ndarray, e: int) -> np.ndarray:
    """``X 2^e`` exactly (barring under/overflow), for real or complex ``X``.

    A product by a power of two is correctly rounded, so this equals
    ``np.ldexp(X, e)`` (``-1074 <= e <= 1023``).
    """
    return X * math.ldexp(1.0, e)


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
    this way). The sums are taken in the order ``E = ((I + c_2 As^2) + c_4
    As^4) + ...``, in preallocated buffers (:func:`_combine`).
    """
    n = As.shape[0]
    h = q // 2
    if h == 0:
        eye = np.eye(n, dtype=As.dtype)
        return eye, (_pade_coefficients(q)[0] * eye if q >= 1 else np.zeros_like(eye))
    powers = np.empty((h, n, n), dtype=As.dtype)  # As^2, As^4, ...
    np.matmul(As, As, out=powers[0])
    for i in range(1, h):
        np.matmul(powers[i - 1], powers[0], out=powers[i])
    return _combine(powers, q)


@functools.lru_cache(maxsize=None)
def _split_coefficients(q: int) -> tuple[np.ndarray, np.ndarray]:
    """``[[c_2, c_4, ...], [c_3, c_5, ...]]`` (shape (2, h, 1, 1), 0 where P has no term) and ``[[1], [c_1]]``."""
    c = (1.0,) + _pade_coefficients(q)
    h = q // 2
    coef = np.zeros((2, h, 1, 1))
    coef[0, :, 0, 0] = c[2:2 * h + 1:2]
    odd = c[3:q + 1:2]
    coef[1, :len(odd), 0, 0] = odd
    diag = np.array([[1.0], [c[1]]])
    coef.flags.writeable = diag.flags.writeable = False
    return coef, diag


def _combine(powers: np.ndarray, q: int) -> tuple[np.ndarray, np.ndarray]:
    """Step 3's sums ``(E, P)`` from the powers ``As^2, As^4, ...`` (shape (h, n, n), h = q // 2), in order."""
    coef, diag = _split_coefficients(q)
    h = coef.shape[1]
    terms = np.multiply(powers[None], coef)  # [c_2k As^2k; c_(2k+1) As^2k]
    if q % 2 == 0:
        terms[1, h - 1] = 0.0  # q even: no As^q term in P (exact zeros, no 0 * x)
    np.einsum("kii->ki", terms[:, 0])[...] += diag  # + I, + c_1 I
    sums = terms[:, 0]
    for i in range(1, h):
        sums += terms[:, i]
    return sums[0], sums[1]


_GESV = {"d": scipy.linalg.lapack.dgesv, "D": scipy.linalg.lapack.zgesv}


def _lapack_gesv(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """LAPACK gesv on ``a x = b`` (both may be overwritten), its ``info`` checked; returns ``x``."""
    gesv = _GESV.get(a.dtype.char) or scipy.linalg.lapack.get_lapack_funcs("gesv", (a, b))
    _, _, x, info = gesv(a, b, 1, 1)  # overwrite_a, overwrite_b
    if info > 0:
        raise np.linalg.LinAlgError(
            f"Padé denominator D is singular (zero pivot U[{info - 1}, {info - 1}] in gesv)"
        )
    if info < 0:
        raise ValueError(f"LAPACK gesv: argument {-info} is invalid")
    return x


def _gesv(Dt: np.ndarray, Rt: np.ndarray) -> np.ndarray:
    """Sec. 5, step 4: ``D X = R`` by Gaussian elimination (LAPACK gesv), given ``D^T`` and ``R^T``.

    ``Dt`` (n, n) and ``Rt`` (k, n) are C-ordered, so ``Dt.T`` and ``Rt.T``
    are column-major and LAPACK works in place (both are overwritten).
    Returns ``X``, shape (n, k), column-major.
    """
    return _lapack_gesv(Dt.T, Rt.T)


def _solve(D: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Sec. 5, step 4: ``D^-1 R`` (LAPACK gesv) for row-major ``D`` (n, n), ``R`` (n, k), row-major.

    The column-major copies LAPACK needs, as ``numpy.linalg.solve`` makes
    them, and the same LAPACK routine: the same result, without its
    per-call overhead.
    """
    return np.ascontiguousarray(_lapack_gesv(D, R))  # gesv copies to column-major (then overwritten)


def _square(F: np.ndarray, j: int) -> np.ndarray:
    """Sec. 5, step 5: ``F^(2^j)`` by j squarings in two row-major buffers, no temporaries."""
    if j == 0:
        return F
    F = np.ascontiguousarray(F)
    out = np.empty_like(F)
    for _ in range(j):
        np.matmul(F, F, out=out)
        F, out = out, F
    return F


def _pade_sums(As: np.ndarray, q: int):
    """Sec. 5, step 3: numerator N and denominator D of the (q, q) approximant at As (D in the buffer
    of As P)."""
    E, P = _even_odd(As, q)
    odd = np.matmul(As, P)
    return np.add(E, odd), np.subtract(E, odd, out=odd)


def _inf_norm(A: np.ndarray) -> float:
    """``||A||_inf`` (0 for an empty matrix; NaN or inf for non-finite entries)."""
    n = A.shape[0]
    return float((np.abs(A) @ _ones(n)).max()) if n else 0.0


@functools.lru_cache(maxsize=16)
def _ones(n: int) -> np.ndarray:
    """A read-only vector of n ones (row and column sums as matrix-vector products)."""
    v = np.ones(n)
    v.flags.writeable = False
    return v


def _expm_pade(A: np.ndarray, q: int, balance: bool = False) -> tuple[np.ndarray, int]:
    """Sec. 5, steps (1)-(5) on a validated square array; returns ``(e^A, j)``.

    With ``balance``, first ``A = T B T^-1`` with ``T`` a diagonal of powers of
    two (LAPACK gebal, no permutation, exact in floating point), then
    ``e^A = T e^B T^-1``; steps (1)-(5) are applied to ``B`` unchanged.

    The sums of step 3 and the squarings in preallocated buffers, the solve
    by LAPACK gesv directly (:func:`_solve`): the same operations as
    ``numpy.linalg.solve`` and fresh arrays, bit for bit.
    """
    n = A.shape[0]
    scale = None
    if balance and n > 1:
        _check_finite(A, "A")
        A, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    norm = _inf_norm(A)
    if not math.isfinite(norm):
        _check_finite(A, "A")
        raise ValueError(f"A has an infinite norm ||A||_inf (entries too large), got {norm}")
    j = _scaling_exponent(norm)
    if not n:
        return np.zeros((0, 0), dtype=A.dtype), j
    As = _times_pow2(A, -j) if j else A  # exact division by 2^j
    N, D = _pade_sums(As, q)
    # Step 4: Gaussian elimination with partial pivoting (LAPACK gesv).
    F = _square(_solve(D, N), j)
    if scale is not None:
        F = (scale[:, None] * F) / scale[None, :]
    return F, j


#: Degrees the cost selection considers and the matrix products each takes before the
#: squarings: ``X^2, X^4, X^6`` (and ``X^8`` for 9), the two of Paterson-Stockmeyer for 13,
#: and ``X P``. Below 7 no degree saves a product once ``X^4, X^6`` are formed for the bound;
#: 8, 10-12 cost as much as 9 and 13 at a smaller ``theta``.
_COST_DEGREES = {7: 4, 9: 5, 13: 6}

#: Terms of the backward-error series summed exactly (beyond them, a bound on the tail).
_SERIES_TERMS = 200


@functools.lru_cache(maxsize=None)
def _backward_series(q: int) -> tuple[tuple[tuple[int, float], ...], float]:
    """Backward error of the (q, q) approximant: ``r_q(x) = e^(x + h(x))``, ``h(x) = sum_k b_k x^k``.

    ``N(x) = prod_i (1 - x / rho_i)`` over the roots of the numerator and
    ``D(x) = N(-x)``, so ``h(x) = log(e^-x N(x) / D(x)) = -x - 2 sum_(k odd)
    s_k x^k / k`` with the power sums ``s_k = sum_i rho_i^-k``, exact
    rationals from Newton's identities on the coefficients of step 3
    (``b_k = 0`` for ``k <= 2q``, checked; ``b_(2q+1) = (q!)^2 / ((2q)!
    (2q+1)!)``). Returns ``((k, log|b_k|), ...)`` for the first
    ``_SERIES_TERMS`` nonzero odd ``k`` and the radius of convergence
    ``nu = min |rho_i|``.
    """
    f = math.factorial
    a = [Fraction(f(2 * q - k) * f(q), f(2 * q) * f(k) * f(q - k)) for k in range(q + 1)]
    top = 2 * q + 1 + 2 * _SERIES_TERMS
    s = [Fraction(0)]
    for k in range(1, top + 1):
        acc = sum(a[i] * s[k - i] for i in range(1, min(k - 1, q) + 1))
        s.append(-(acc + k * a[k]) if k <= q else -acc)
    b = {k: -2 * s[k] / k - (1 if k == 1 else 0) for k in range(1, top + 1, 2)}
    if any(b[k] for k in range(1, 2 * q, 2)) or b[2 * q + 1] != Fraction(f(q) ** 2, f(2 * q) * f(2 * q + 1)):
        raise ArithmeticError(f"backward-error series of degree {q} is not O(x^{2 * q + 1})")
    logs = tuple((k, math.log(abs(v.numerator)) - math.log(v.denominator))
                 for k, v in b.items() if k > 2 * q and v)
    nu = float(np.abs(np.roots([float(x) for x in reversed(a)])).min())
    return logs, nu


def _backward_bound(q: int, theta: float) -> float:
    """``sum_k |b_k| theta^(k-1)`` (:func:`_backward_series`), with a bound on the omitted tail.

    This bounds ``||h(X)|| / ||X||`` when ``max(||X^4||^(1/4), ||X^6||^(1/6))
    <= theta`` (Al-Mohy & Higham 2009, Thm. 4.2, ``h`` being odd); infinite
    at or beyond ``0.999999 nu``. Beyond the series terms, ``|s_k| <= q
    nu^-k``.
    """
    logs, nu = _backward_series(q)
    if theta <= 0.0:
        return 0.0
    nu *= 1.0 - 1e-6
    if theta >= nu:
        return math.inf
    lt = math.log(theta)
    total = math.fsum(math.exp(lb + (k - 1) * lt) for k, lb in logs)
    last = logs[-1][0]
    r = theta / nu
    return total + 2.0 * q / (last * theta) * r ** (last + 1) / (1.0 - r)


@functools.lru_cache(maxsize=256)
def _theta(q: int, delta: float) -> float:
    """Largest ``theta`` (to 1e-12 relative, from below) with ``_backward_bound(q, theta) <= delta``."""
    lo, hi = 0.0, _backward_series(q)[1]
    while hi - lo > 1e-12 * hi:
        mid = 0.5 * (lo + hi)
        if _backward_bound(q, mid) <= delta:
            lo = mid
        else:
            hi = mid
    return lo


def _steps(eta: float, theta: float) -> int:
    """Smallest ``j >= 0`` with ``eta / 2^j <= theta``."""
    if eta <= theta:
        return 0
    m, e = math.frexp(eta / theta)  # eta / theta = m 2^e, m in [1/2, 1)
    j = e - 1 if m == 0.5 else e
    while math.ldexp(eta, -j) > theta:  # guard the rounding of eta / theta
        j += 1
    return j


def _one_norm(A: np.ndarray) -> float:
    """``||A||_1`` (0 for an empty matrix; NaN or inf for non-finite entries)."""
    n = A.shape[0]
    return float((_ones(n) @ np.abs(A)).max()) if n else 0.0


@functools.lru_cache(maxsize=256)
def _cost_coefficients(q: int, shift: int) -> tuple[np.ndarray, np.ndarray]:
    """Step 3's sums for the cost selection as rows on the powers ``B^2, B^4, ...`` of ``B = X 2^shift``.

    Degrees 7 and 9: rows ``[c_2, c_4, ...]`` and ``[c_3, c_5, ...]`` (E and
    P less their identity terms). Degree 13 (Paterson-Stockmeyer on ``X^2,
    X^4, X^6``): ``E = L_E + X^6 T_E``, ``P = L_P + X^6 T_P`` with rows
    ``T_E = (c_8, c_10, c_12)``, ``L_E = (c_2, c_4, c_6)``, ``T_P = (c_9,
    c_11, c_13)``, ``L_P = (c_3, c_5, c_7)``. Each coefficient is that of a
    power ``X^k`` (``k`` odd in P, whose terms are ``c_k X^(k-1)``) times
    ``2^(k shift)``: then the sums on the powers of ``B`` are E and
    ``P' = 2^shift P``, and ``B P' = X P``. Powers of two, so every product
    is the same as on ``X``. Returns the rows and the identity terms
    ``[[1], [c_1 2^shift]]``.
    """
    c = (1.0,) + _pade_coefficients(q)
    if q == 13:
        rows = [c[8:13:2], c[2:7:2], c[9:14:2], c[3:8:2]]
        exps = [(8, 10, 12), (2, 4, 6), (9, 11, 13), (3, 5, 7)]
    else:
        rows = [c[2:q:2], c[3:q + 1:2]]
        exps = [range(2, q, 2), range(3, q + 1, 2)]
    out = np.array([[math.ldexp(x, k * shift) for x, k in zip(row, ks)] for row, ks in zip(rows, exps)])
    eye = np.array([[1.0], [math.ldexp(c[1], shift)]])
    out.flags.writeable = eye.flags.writeable = False
    return out, eye


#: Beyond this many squarings the cost selection forms the powers again from ``X = A / 2^j``
#: (else the coefficients ``2^(-13 j) c_k`` of :func:`_cost_coefficients` could underflow).
_MAX_DIRECT_STEPS = 60


@functools.lru_cache(maxsize=64)
def _thetas(delta: float) -> tuple[float, float, float]:
    """``_theta(q, delta)`` for q = 7, 9, 13."""
    return tuple(_theta(q, delta) for q in (7, 9, 13))


def _powers_t(Bt: np.ndarray, powers: np.ndarray) -> None:
    """Transposes of ``B^2, B^4, B^6`` into ``powers[:3]`` from ``Bt = B^T``: 3 products."""
    np.matmul(Bt, Bt, out=powers[0])
    np.matmul(powers[0], powers[0], out=powers[1])
    np.matmul(powers[0], powers[1], out=powers[2])


def _eta(powers: np.ndarray, ones: np.ndarray) -> float:
    """``max(||B^4||_1^(1/4), ||B^6||_1^(1/6))`` from the transposes (1-norm = largest row sum)."""
    n4, n6 = (np.abs(powers[1:3]) @ ones).max(axis=1).tolist()
    return max(n4 ** 0.25, n6 ** (1.0 / 6.0))


def _expm_cost(A: np.ndarray, delta: float) -> tuple[np.ndarray, int, int, int]:
    """``(e^A, j, q, products)`` with ``(q, j)`` chosen by cost; steps 3-5 as in :func:`_expm_pade`.

    ``A^2, A^4, A^6`` are formed first, ``eta = max(||A^4||^(1/4),
    ||A^6||^(1/6))`` (1-norm), then degree 7, 9 or 13 (:data:`_COST_DEGREES`)
    with its ``j``, whichever has the fewest products, ties going to fewer
    squarings. The powers of ``A`` serve for those of ``X = A / 2^j``
    through the coefficients (:func:`_cost_coefficients`). If they overflow
    (``||A||`` beyond about ``1e50``), they are formed of ``A / 2^j0``,
    ``||A / 2^j0||_1 < 1``, instead, and from ``X`` itself if the two
    scalings differ by more than ``2^8``; also from ``X`` beyond
    :data:`_MAX_DIRECT_STEPS` squarings.
    """
    n = A.shape[0]
    if not n:
        return np.zeros((0, 0), dtype=A.dtype), 0, 7, 0
    ones = _ones(n)
    powers = np.empty((4, n, n), dtype=A.dtype)  # transposes of B^2, B^4, B^6 (and B^8)
    Bt = A.T
    with np.errstate(over="ignore", invalid="ignore"):  # overflow: handled below
        _powers_t(Bt, powers)
        eta = _eta(powers, ones)
    j0 = 0  # B = A / 2^j0
    if not math.isfinite(eta):
        with np.errstate(over="ignore", invalid="ignore"):
            norm = _one_norm(A)
        if not math.isfinite(norm):
            _check_finite(A, "A")
            raise ValueError(f"A has an infinite norm ||A||_1 (entries too large), got {norm}")
        j0 = _scaling_exponent(norm)
        Bt = _times_pow2(A, -j0).T
        _powers_t(Bt, powers)
        eta = math.ldexp(_eta(powers, ones), j0)
    best = None
    for q, theta in zip((7, 9, 13), _thetas(delta)):
        j = _steps(eta, theta)
        key = (_COST_DEGREES[q] + j, j, q)
        if best is None or key < best:
            best = key
    products, j, q = best
    shift = j0 - j  # X = B 2^shift
    if (j0 and not -8 <= shift <= 8) or j > _MAX_DIRECT_STEPS:
        Bt = _times_pow2(A, -j).T
        _powers_t(Bt, powers)
        products += 3
        shift = 0
    h = 3
    if q == 9:
        np.matmul(powers[1], powers[1], out=powers[3])
        h = 4
    coef, eye = _cost_coefficients(q, shift)
    rows = coef.shape[0]
    # Each array is reused once its content is spent (a small working set, no temporaries).
    sums = np.empty((4, n, n), dtype=np.result_type(coef, powers))
    np.matmul(coef, powers[:h].reshape(h, n * n), out=sums[:rows].reshape(rows, n * n))
    if q == 13:
        ep = powers[:2]  # B^2, B^4 are spent
        np.matmul(sums[0::2], powers[2], out=ep)  # (B^6 T)^T = T^T (B^6)^T
        ep += sums[1::2]
    else:
        ep = sums[:2]
    ep.reshape(2, n * n)[:, :: n + 1] += eye  # + I, + c_1 2^shift I
    Et = ep[0]
    odd = np.matmul(ep[1], Bt, out=sums[3 if q == 13 else 2])  # (X P)^T = (P 2^shift)^T B^T
    Nt = np.add(Et, odd, out=ep[1])
    Dt = np.subtract(Et, odd, out=odd)
    F = _gesv(Dt, Nt).T  # in ep[1]
    out = np.empty((n, n), dtype=F.dtype)  # the result: its own array
    if j == 0:
        out[...] = F
    else:
        # Step 5, the squarings alternating between two spent arrays, the last into the result.
        bufs = (F, sums[0])
        for i in range(j - 1):
            np.matmul(bufs[i % 2], bufs[i % 2], out=bufs[(i + 1) % 2])
        last = bufs[(j - 1) % 2]
        np.matmul(last, last, out=out)
    return out.T, j, q, products


def expm_pade(
    A, delta: float = DEFAULT_PADE_DELTA, return_info: bool = False, *, balance: bool = False,
    selection: str = "paper",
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
    selection : {"paper", "cost"}
        How ``(q, j)`` are chosen. ``"paper"`` (default, the accuracy
        reference): Sec. 5, steps 1 and 2. ``"cost"`` (beyond the paper): at
        the same ``delta``, the pair with the fewest matrix products whose
        Padé backward-error bound is ``<= delta``, as scipy's ``expm`` does
        for the unit roundoff (Higham 2005; Al-Mohy & Higham 2009). The
        bound is that of step 2, ``r_q(X)^(2^j) = e^(A + E)``, ``||E|| <=
        delta ||A||``, from the series of the backward error
        (:func:`_backward_series`) evaluated at ``max(||X^4||^(1/4),
        ||X^6||^(1/6))`` of ``X = A / 2^j`` (1-norm) instead of
        Moler-Van Loan's majorant at ``||X|| <= 1/2``, which never lets a
        larger ``q`` save squarings. The powers ``A^2, A^4, A^6`` are formed
        first, then degree 7, 9 or 13 (4, 5 or 6 products) with ``j``
        squarings, whichever totals fewest (:func:`_expm_cost`). Like the
        paper's bound it covers the truncation, not the rounding.

    Returns
    -------
    F : ndarray, shape (n, n)
        Approximation of ``e^A``.
    info : dict
        Only if ``return_info``: ``{"j": int, "q": int, "products": int}``:
        squarings, Padé degree, and all matrix products (powers, ``As P``,
        squarings; the solve of step 4 not counted).

    Raises
    ------
    ValueError
        ``A`` not square 2-D, not finite, ``delta`` outside (0, 1), or
        ``selection`` neither "paper" nor "cost".
    """
    A = _check_square(A, "A", finite=False)  # checked through its norm (or before balancing)
    if selection == "paper":
        q = pade_order(delta)
        F, j = _expm_pade(A, q, balance=bool(balance))
        products = q // 2 + 1 + j
    elif selection == "cost":
        delta = _check_delta(delta)
        scale = None
        if balance and A.shape[0] > 1:
            _check_finite(A, "A")
            A, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
        F, j, q, products = _expm_cost(A, delta)
        if scale is not None:
            F = (scale[:, None] * F) / scale[None, :]
    else:
        raise ValueError(f"selection must be 'paper' or 'cost', got {selection!r}")
    if return_info:
        return F, {"j": j, "q": q, "products": products}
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
    matrix ``X / 2^j`` (before the squarings), as views of one row-major
    (n, 2n) array.
    """
    n = A.shape[0]
    norm = _inf_norm(A) + abs(h)
    if not math.isfinite(norm):
        raise ValueError(f"A has an infinite norm ||A||_inf (entries too large), got {norm}")
    j = _scaling_exponent(norm)
    if not n:
        sol = np.zeros((0, 0), dtype=A.dtype)
        return sol, sol, j
    As = _times_pow2(A, -j) if j else A
    hs = math.ldexp(h, -j)
    E, P = _even_odd(As, q)
    odd = np.matmul(As, P)
    rhs = np.empty((n, 2 * n), dtype=np.result_type(E.dtype, hs))  # [E + As P, 2 hs P]
    np.add(E, odd, out=rhs[:, :n])
    np.multiply(P, 2.0 * hs, out=rhs[:, n:])
    sol = _solve(np.subtract(E, odd, out=odd), rhs)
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
        powers = []
        if j:
            powers.append(phi)
            for _ in range(j - 1):
                powers.append(np.matmul(powers[-1], powers[-1]))
        self.powers = powers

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
