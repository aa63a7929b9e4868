"""Sec. 2: strain-dependent loss factor of Al-33Zn-6Si — Table 1, fits Eq. (2)/(3), laws g.

The loss factor v = g(eps) of Eq. (8) is a function of the strain *amplitude*
eps >= 0 [1] (it was measured that way), never of a signed strain. Table 1
labels each measured loss factor with the specimen's *root* strain, so a
pointwise law g differs from the specimen's effective loss factor: see
`effective_loss_factor` and `identified_local_law`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from importlib.resources import files

import numpy as np
from scipy.optimize import curve_fit

#: Upper end of the strain-amplitude range [1] on which every law is checked > 0.
VALIDATED_MAX_AMPLITUDE = 0.01

#: First root of cos(x) cosh(x) = -1: clamped-free beam, first mode [1].
CANTILEVER_BETA1_L = 1.8751040687119611

DAMPING_MODELS = {0: "linear", 1: "parabolic", 2: "exponential", 3: "identified"}
DAMPING_READINGS = {0: "amplitude", 1: "instantaneous"}

_TABLE1_COLUMNS = ["load_N", "trial1", "trial2", "trial3", "trial4", "trial5",
                   "average_percent", "strain_1e-3"]


# ---------------------------------------------------------------- validation

def _fmt(x):
    """repr of a value for messages, numpy scalars as Python numbers."""
    return repr(x.item() if isinstance(x, np.generic) else x)


def _check_amplitude(amplitude, name="strain amplitude", unit="1"):
    """Return amplitude as a float array; ValueError unless finite and >= 0."""
    a = np.asarray(amplitude, dtype=float)
    bad = ~(np.isfinite(a) & (a >= 0.0))
    if np.any(bad):
        raise ValueError(f"{name} must be finite and >= 0 [{unit}], got {_fmt(a[bad].flat[0])}")
    return a


def _check_positive(value, name, unit):
    """Return value as float; ValueError unless finite and > 0."""
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be > 0 [{unit}], got {_fmt(value)}")
    return v


def _check_loss_factor(value, name):
    """Return value as float; ValueError unless in (0, 1) [1]."""
    v = float(value)
    if not (0.0 < v < 1.0):
        raise ValueError(f"{name} must be in (0, 1) [1], got {_fmt(value)}")
    return v


def _reading_name(reading):
    """Normalize a reading given as 0/1 or "amplitude"/"instantaneous"."""
    if reading in DAMPING_READINGS.values():
        return reading
    if not isinstance(reading, (bool, str)) and reading in DAMPING_READINGS:
        return DAMPING_READINGS[reading]
    choices = ", ".join(f"{k} {v!r}" for k, v in DAMPING_READINGS.items())
    raise ValueError(f"reading must be one of {choices}, got {_fmt(reading)}")


def _as_output(x):
    """Return a float for 0-d input, the array otherwise."""
    return float(x) if np.ndim(x) == 0 else x


# ------------------------------------------------------------------- Table 1

@dataclass(frozen=True, eq=False)
class Table1:
    """Table 1 of the paper, loss factors as fractions (not percent).

    load : ndarray, shape (5,)  Tip load P [N]
    trials : ndarray, shape (5, 5)  Measured loss factors, row = load [1]
    average : ndarray, shape (5,)  Printed "Average" column [1]
    strain : ndarray, shape (5,)  Printed root strain amplitude [1]
    """

    load: np.ndarray
    trials: np.ndarray
    average: np.ndarray
    strain: np.ndarray

    @property
    def trial_mean(self):
        """Mean of the five trials per row [1], shape (5,)."""
        return self.trials.mean(axis=1)

    @property
    def trial_std(self):
        """Sample standard deviation (ddof=1) of the five trials per row [1], shape (5,)."""
        return self.trials.std(axis=1, ddof=1)


# Read once at import: inside an FMU the package lives in an extraction folder
# that the importer may delete while the module stays loaded.
_TABLE1_TEXT = files("linkdamp").joinpath("data/table1.csv").read_text(encoding="utf-8")


def load_table1():
    """Table 1: loads, trials, printed average and printed root strain, from data/table1.csv."""
    text = _TABLE1_TEXT
    lines = [ln for ln in text.splitlines() if ln.strip()]
    header = [h.strip() for h in lines[0].split(",")]
    if header != _TABLE1_COLUMNS:
        raise ValueError(f"table1.csv columns must be {_TABLE1_COLUMNS}, got {header}")
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    cols = [data[:, 0], data[:, 1:6] / 100.0, data[:, 6] / 100.0, data[:, 7] * 1e-3]
    for c in cols:
        c.flags.writeable = False
    return Table1(*cols)


def specimen_root_strain(load, length=0.130, width=0.0125, height=0.002,
                         youngs_modulus=0.69e11):
    """Root extreme-fibre strain of the cantilever under tip load P: eps = P L (h/2) / (E I) [1].

    load : float or ndarray  Tip load P >= 0 [N]; length L [m], width b [m],
    height h [m] (I = b h^3 / 12), youngs_modulus E [Pa].
    """
    p = _check_amplitude(load, "load", "N")
    L = _check_positive(length, "length", "m")
    b = _check_positive(width, "width", "m")
    h = _check_positive(height, "height", "m")
    E = _check_positive(youngs_modulus, "youngs_modulus", "Pa")
    return _as_output(p * L * (h / 2.0) / (E * b * h**3 / 12.0))


# ---------------------------------------------------------------- laws, Eq. (8)

class LossFactorLaw:
    """Eq. (8): loss factor v = g(eps) of the strain amplitude eps >= 0 [1].

    Subclasses implement `_value` and `_slope` on float arrays and are checked
    g > 0 on [0, VALIDATED_MAX_AMPLITUDE] when constructed. Outside that range a
    non-positive value raises instead of being returned.
    """

    name = "law"

    def __call__(self, amplitude):
        """g(eps) [1] for eps [1], float or ndarray of any shape (same shape out)."""
        a = _check_amplitude(amplitude)
        g = self._value(a)
        if np.any(g <= 0.0):
            i = np.argmin(g)
            raise ValueError(
                f"{self.name} loss factor must be > 0 [1], got {g.flat[i]:.6g} at strain "
                f"amplitude {a.flat[i]:.6g} (validated on [0, {VALIDATED_MAX_AMPLITUDE}])")
        return _as_output(g)

    def of_valid_amplitudes(self, a):
        """g(eps) [1] for a float ndarray of amplitudes the caller guarantees finite and >= 0 (not
        checked: the inner loop of a model); a non-positive g raises as in ``__call__``."""
        g = self._value(a)
        if not g.min() > 0.0:
            return self(a)          # the checked path raises with the message
        return g

    def derivative(self, amplitude):
        """dg/deps [1] for eps [1], float or ndarray of any shape (same shape out)."""
        return _as_output(self._slope(_check_amplitude(amplitude)))

    @property
    def coefficients(self):
        """The law's coefficients, as passed to its constructor."""
        raise NotImplementedError

    def _check_positive_on_range(self, extra_points=()):
        """Raise unless g > 0 at 0, VALIDATED_MAX_AMPLITUDE and the given interior points."""
        pts = [0.0, VALIDATED_MAX_AMPLITUDE]
        pts += [p for p in extra_points if 0.0 < p < VALIDATED_MAX_AMPLITUDE]
        with np.errstate(over="ignore"):
            g = self._value(np.array(pts))
        if not np.all(np.isfinite(g) & (g > 0.0)):
            i = int(np.argmin(np.where(np.isfinite(g), g, -np.inf)))
            raise ValueError(
                f"{type(self).__name__}{self.coefficients} must give a finite loss factor > 0 [1] "
                f"on strain amplitudes [0, {VALIDATED_MAX_AMPLITUDE}], got {g[i]:.6g} at {pts[i]:.6g}")


@dataclass(frozen=True)
class ConstantLoss(LossFactorLaw):
    """Linear (complex) damping: g(eps) = eta, eta in (0, 1) [1]."""

    eta: float
    name: str = field(default="linear", compare=False)

    def __post_init__(self):
        object.__setattr__(self, "eta", _check_loss_factor(self.eta, "eta"))

    @property
    def coefficients(self):
        return (self.eta,)

    def _value(self, a):
        return np.full_like(a, self.eta)

    def _slope(self, a):
        return np.zeros_like(a)


@dataclass(frozen=True)
class ParabolicLoss(LossFactorLaw):
    """Eq. (2) form: g(eps) = c2 eps^2 + c1 eps + c0 [1], eps [1]."""

    c2: float
    c1: float
    c0: float
    name: str = field(default="parabolic", compare=False)

    def __post_init__(self):
        for k in ("c2", "c1", "c0"):
            v = float(getattr(self, k))
            if not math.isfinite(v):
                raise ValueError(f"{k} must be finite [1], got {v!r}")
            object.__setattr__(self, k, v)
        vertex = [-self.c1 / (2.0 * self.c2)] if self.c2 != 0.0 else []
        self._check_positive_on_range(vertex)

    @property
    def coefficients(self):
        return (self.c2, self.c1, self.c0)

    def _value(self, a):
        return (self.c2 * a + self.c1) * a + self.c0

    def _slope(self, a):
        return 2.0 * self.c2 * a + self.c1


@dataclass(frozen=True)
class ExponentialLoss(LossFactorLaw):
    """Eq. (3) form: g(eps) = a exp(b eps) [1], a > 0 [1], b [1]."""

    a: float
    b: float
    name: str = field(default="exponential", compare=False)

    def __post_init__(self):
        object.__setattr__(self, "a", _check_positive(self.a, "a", "1"))
        b = float(self.b)
        if not math.isfinite(b):
            raise ValueError(f"b must be finite [1], got {self.b!r}")
        object.__setattr__(self, "b", b)
        self._check_positive_on_range()  # catches overflow to inf

    @property
    def coefficients(self):
        return (self.a, self.b)

    def _value(self, a):
        return self.a * np.exp(self.b * a)

    def _slope(self, a):
        return self.a * self.b * np.exp(self.b * a)


#: Eq. (2) as printed.
PAPER_PARABOLIC = ParabolicLoss(5104.4, -1.68, 0.00266)
#: Eq. (3) as printed.
PAPER_EXPONENTIAL = ExponentialLoss(0.002318, 421.14)
#: Constant loss factor of the "linear damping" model: mean of Table 1's printed averages [1].
DEFAULT_LINEAR_LOSS = float(np.mean(load_table1().average))


# ------------------------------------------------------------------ fits, Table 2

def fit_delta(law, strain, loss):
    """Table 2: residual delta = sqrt(sum (g(eps_i) - v_i)^2) [1]; strain, loss shape (n,)."""
    r = np.asarray(law(np.asarray(strain, dtype=float))) - np.asarray(loss, dtype=float)
    return float(np.sqrt(np.sum(r**2)))


def fit_parabolic(strain, loss):
    """Eq. (2): ordinary least squares v = c2 eps^2 + c1 eps + c0; returns ((c2, c1, c0), delta)."""
    eps = _check_amplitude(strain)
    v = np.asarray(loss, dtype=float)
    c = tuple(float(x) for x in np.polyfit(eps, v, 2))
    return c, float(np.sqrt(np.sum((np.polyval(c, eps) - v) ** 2)))


def fit_exponential(strain, loss):
    """Eq. (3): nonlinear least squares of v = a exp(b eps) on v, from the log-linear start; ((a, b), delta)."""
    eps = _check_amplitude(strain)
    v = np.asarray(loss, dtype=float)
    b0, ln_a0 = np.polyfit(eps, np.log(v), 1)
    model = lambda e, a, b: a * np.exp(b * e)
    (a, b), _ = curve_fit(model, eps, v, p0=(math.exp(ln_a0), b0))
    return (float(a), float(b)), float(np.sqrt(np.sum((model(eps, a, b) - v) ** 2)))


# -------------------------------------------------------- specimen, first mode

def cantilever_mode_curvature(x_over_L):
    """Clamped-free Euler-Bernoulli first mode: normalized curvature psi = phi''(x)/phi''(0) [1].

    x_over_L : float or ndarray in [0, 1]  Station from the clamp [1].
    phi = cosh(bx) - cos(bx) - s (sinh(bx) - sin(bx)), b = 1.87510407/L,
    s = (cosh bL + cos bL)/(sinh bL + sin bL); psi(0) = 1, psi(1) = psi'(1) = 0.
    """
    xi = np.asarray(x_over_L, dtype=float)
    if not np.all((xi >= 0.0) & (xi <= 1.0)):
        bad = xi[~((xi >= 0.0) & (xi <= 1.0))].flat[0]
        raise ValueError(f"x_over_L must be in [0, 1] [1], got {_fmt(bad)}")
    bl = CANTILEVER_BETA1_L
    s = (math.cosh(bl) + math.cos(bl)) / (math.sinh(bl) + math.sin(bl))
    z = bl * xi
    return _as_output(0.5 * (np.cosh(z) + np.cos(z) - s * (np.sinh(z) + np.sin(z))))


def effective_loss_factor(law, root_strain_amplitude, reading="amplitude", n_points=48):
    """Effective loss factor of the specimen in its first mode at root strain amplitude eps_r [1].

    Derivation (paper's c2 = int E I g/omega N2''^T N2'' dx, g uniform through the
    thickness at a station, evaluated at the extreme-fibre strain). In the first
    mode w = q0 cos(tau) phi(x), tau = omega t, the extreme-fibre strain is
    eps(x, tau) = eps_r psi(x) cos(tau), psi = phi''/phi''(0). The dissipated
    energy per cycle is D = int_0^T int_0^L E I g/omega (d/dt w'')^2 dx dt
    = E I q0^2 int_0^L phi''^2 int_0^{2 pi} g sin^2(tau) dtau dx, the maximum
    strain energy is U = E I q0^2/2 int_0^L phi''^2 dx, and eta = D/(2 pi U):

    - "amplitude" (0): g = g(eps_r |psi(x)|) at each station, the tau integral
      is pi g and eta = int g(eps_r psi) psi^2 dx / int psi^2 dx;
    - "instantaneous" (1): g = g(eps_r |psi(x) cos tau|), and
      eta = int psi^2 int_0^{2 pi} g(eps_r |psi cos tau|) sin^2 tau dtau dx / (pi int psi^2 dx);
      the tau integrand is symmetric over the four quarter periods, so it is
      taken as 4 x int_0^{pi/2}, where it is smooth.

    A constant g gives eta = g in both readings. Gauss-Legendre on x in [0, L]
    and tau in [0, pi/2] with n_points each (the laws here converge to rounding
    from 16 points on; 48 leaves margin for sharper user laws).

    law : LossFactorLaw or callable  g(eps) [1] on an ndarray of amplitudes
    root_strain_amplitude : float or ndarray, shape (m,)  eps_r >= 0 [1]
    Returns float or ndarray, shape (m,)  [1]
    """
    eps_r = _check_amplitude(root_strain_amplitude, "root strain amplitude")
    reading = _reading_name(reading)
    if int(n_points) < 2:
        raise ValueError(f"n_points must be >= 2, got {n_points!r}")
    xg, wg = np.polynomial.legendre.leggauss(int(n_points))
    psi = np.abs(cantilever_mode_curvature(0.5 * (xg + 1.0)))
    wx = 0.5 * wg * psi**2                       # weights of int_0^1 (.) psi^2 dx
    e = eps_r.reshape(-1, 1) * psi               # shape (m, n): local amplitude
    if reading == "amplitude":
        eta = np.asarray(law(e)) @ wx
    else:
        tau = 0.25 * np.pi * (xg + 1.0)
        wt = 0.25 * np.pi * wg * np.sin(tau) ** 2  # int_0^{pi/2} (.) sin^2 dtau
        g = np.asarray(law(e[:, :, None] * np.cos(tau)))  # shape (m, n, n)
        eta = (4.0 / np.pi) * (g @ wt) @ wx
    return _as_output((eta / wx.sum()).reshape(eps_r.shape))


# ----------------------------------------------------------- identified law

def _identification_matrix(strain, reading):
    """5x3 matrix A[i, k] = eta_eff of the basis law eps^(2-k) at strain_i (columns c2, c1, c0)."""
    return np.column_stack([effective_loss_factor(lambda e, k=k: e**k, strain, reading)
                            for k in (2, 1, 0)])


def identified_local_law(table=None, reading="amplitude"):
    """Local parabola g whose first-mode effective loss factor fits Table 1 (printed averages) in least squares.

    eta_eff is linear in g's coefficients, so (c2, c1, c0) solve the linear
    least-squares problem A c = average with A from `_identification_matrix`
    (columns scaled to unit norm). The result is checked g > 0 on the
    validated range by the ParabolicLoss constructor. Since eta_eff of eps^k is
    m_k eps_r^k (m_k a mode-shape moment, times a cycle average of |cos|^k for
    the instantaneous reading), the fitted effective law is the least-squares
    parabola of the table in eps_r, the unrounded Eq. (2), in either reading.
    table : Table1 or None (the paper's)  reading : "amplitude" | "instantaneous"
    """
    if table is None:
        return _identified_paper_law(_reading_name(reading))
    reading = _reading_name(reading)
    A = _identification_matrix(table.strain, reading)
    scale = np.linalg.norm(A, axis=0)
    c, *_ = np.linalg.lstsq(A / scale, table.average, rcond=None)
    c2, c1, c0 = c / scale
    return ParabolicLoss(c2, c1, c0, name="identified")


@lru_cache(maxsize=2)
def _identified_paper_law(reading):
    """identified_local_law of the paper's Table 1, computed once per reading."""
    return identified_local_law(load_table1(), reading)


def make_law(model, linear_loss_factor=DEFAULT_LINEAR_LOSS, reading="amplitude"):
    """Loss-factor law of a damping model number (DAMPING_MODELS); reading selects the identified law."""
    if isinstance(model, bool) or model not in DAMPING_MODELS:
        choices = ", ".join(f"{k} {v}" for k, v in DAMPING_MODELS.items())
        raise ValueError(f"model must be an integer in 0..3 ({choices}), got {_fmt(model)}")
    name = DAMPING_MODELS[int(model)]
    if name == "linear":
        return ConstantLoss(_check_loss_factor(linear_loss_factor, "linear_loss_factor"))
    if name == "parabolic":
        return PAPER_PARABOLIC
    if name == "exponential":
        return PAPER_EXPONENTIAL
    return identified_local_law(reading=reading)
