"""Sec. 2 of the paper: Table 1, Eq. (2)/(3), Table 2, loss-factor laws and the specimen's first mode."""
import math
import re

import numpy as np
import pytest
from scipy.integrate import dblquad, quad

from linkdamp import damping as d

TABLE = d.load_table1()


# ------------------------------------------------------------------ Table 1

def test_table1_shapes_and_units():
    assert TABLE.load.shape == (5,) and TABLE.trials.shape == (5, 5)
    assert TABLE.load[0] == 0.8 and TABLE.load[-1] == 1.6
    assert TABLE.trials[0, 0] == pytest.approx(0.2469e-2, abs=1e-15)  # percent -> fraction
    assert TABLE.average[0] == pytest.approx(0.2499e-2, abs=1e-15)
    assert TABLE.strain[0] == pytest.approx(0.1809e-3, abs=1e-15)


def test_strain_column_is_the_root_strain_of_the_tip_load():
    # eps = P L (h/2) / (E I), L = 130 mm, b = 12.5 mm, h = 2 mm, E = 0.69e11 Pa
    eps = d.specimen_root_strain(TABLE.load)
    assert [f"{e:.4g}" for e in eps] == [f"{e:.4g}" for e in TABLE.strain]


def test_row4_printed_average_is_not_the_trial_mean():
    # row 4: (0.2552 + 0.2693 + 0.2565 + 0.2622 + 0.2654) / 5 = 0.26172 %, printed 0.2611 %
    assert TABLE.trial_mean[3] == pytest.approx(0.26172e-2, abs=1e-12)
    assert TABLE.average[3] == pytest.approx(0.2611e-2, abs=1e-15)
    # every other row agrees with its mean within one unit of the last printed digit (1e-6)
    off = np.abs(TABLE.trial_mean - TABLE.average) > 1e-6
    assert off.tolist() == [False, False, False, True, False]


# ------------------------------------------------------- Eq. (2), (3), Table 2

def test_eq2_parabolic_fit_reproduces_printed_digits_and_table2():
    (c2, c1, c0), delta = d.fit_parabolic(TABLE.strain, TABLE.average)
    assert round(c2, 1) == 5104.4
    assert round(c1, 2) == -1.68
    assert round(c0, 5) == 0.00266
    assert f"{delta:.4g}" == "6.705e-05"  # Table 2


def test_eq3_exponential_fit_and_reported_table2_discrepancy():
    (a, b), delta = d.fit_exponential(TABLE.strain, TABLE.average)
    assert round(a, 6) == 0.002318
    assert round(b, 2) == 421.14
    assert 7.6e-5 <= delta <= 7.75e-5
    # Table 2 prints 7.810e-5: the measured delta is 1-3 % below it (reported, not tuned)
    assert 0.01 <= (7.81e-5 - delta) / 7.81e-5 <= 0.03


def test_fit_delta_is_root_sum_of_squares():
    law = d.ConstantLoss(0.0026)
    assert d.fit_delta(law, TABLE.strain, TABLE.average) == pytest.approx(
        math.sqrt(sum((0.0026 - v) ** 2 for v in TABLE.average)), rel=1e-12)


def test_parabolic_fit_beats_exponential_as_the_paper_says():
    assert d.fit_parabolic(TABLE.strain, TABLE.average)[1] < d.fit_exponential(TABLE.strain, TABLE.average)[1]


# ------------------------------------------------------------------- laws

def test_paper_laws_and_default_linear_loss():
    assert d.PAPER_PARABOLIC.coefficients == (5104.4, -1.68, 0.00266)
    assert d.PAPER_EXPONENTIAL.coefficients == (0.002318, 421.14)
    # mean of the printed averages (0.2499 + 0.2591 + 0.2560 + 0.2611 + 0.2735) / 5 %
    assert d.DEFAULT_LINEAR_LOSS == pytest.approx(0.25992e-2, rel=1e-12)
    assert d.PAPER_PARABOLIC(0.0) == pytest.approx(0.00266)
    assert d.PAPER_EXPONENTIAL(0.0) == pytest.approx(0.002318)


@pytest.mark.parametrize("law", [d.ConstantLoss(0.003), d.PAPER_PARABOLIC, d.PAPER_EXPONENTIAL,
                                 d.ParabolicLoss(-10.0, 0.1, 0.002)])
def test_law_shapes_derivative_and_positivity(law):
    eps = np.linspace(0.0, d.VALIDATED_MAX_AMPLITUDE, 101).reshape(1, 101)
    g = law(eps)
    assert g.shape == eps.shape and np.all(g > 0.0)
    assert isinstance(law(1e-4), float)
    h = 1e-7
    x = np.array([1e-4, 3e-4, 5e-3])
    fd = (law(x + h) - law(x - h)) / (2 * h)
    np.testing.assert_allclose(law.derivative(x), fd, rtol=1e-6, atol=1e-9)


def test_user_coefficients_work_through_the_constructors():
    assert d.ParabolicLoss(1000.0, -0.5, 0.003)(1e-3) == pytest.approx(1000e-6 - 0.5e-3 + 0.003)
    assert d.ExponentialLoss(0.002, 100.0)(1e-3) == pytest.approx(0.002 * math.exp(0.1))
    assert d.ConstantLoss(0.01)(np.zeros(3)).tolist() == [0.01] * 3


def test_laws_non_positive_on_the_validated_range_are_rejected():
    with pytest.raises(ValueError, match=r"> 0 \[1\] on strain amplitudes \[0, 0.01\]"):
        d.ParabolicLoss(0.0, -1.0, 0.001)       # g(0.01) = -0.009
    with pytest.raises(ValueError, match=r"> 0 \[1\]"):
        d.ParabolicLoss(40.0, -0.1, 6e-5)       # dips to -2.5e-6 at eps = 1.25e-3
    with pytest.raises(ValueError, match=r"a must be > 0 \[1\], got -1"):
        d.ExponentialLoss(-1.0, 0.0)
    law = d.ParabolicLoss(-10.0, 0.1, 0.002)    # > 0 on [0, 0.01], negative beyond 0.02
    with pytest.raises(ValueError, match=r"loss factor must be > 0 \[1\], got -0.004"):
        law(0.03)                               # never returned silently


# -------------------------------------------------- first mode of the specimen

def test_mode_curvature_boundary_conditions():
    psi = d.cantilever_mode_curvature
    bl = d.CANTILEVER_BETA1_L
    assert math.cos(bl) * math.cosh(bl) == pytest.approx(-1.0, abs=1e-14)
    assert psi(0.0) == pytest.approx(1.0, abs=1e-14)
    assert psi(1.0) == pytest.approx(0.0, abs=1e-13)            # no moment at the free end
    h = 1e-4                                                  # second-order one-sided
    dpsi1 = (3 * psi(1.0) - 4 * psi(1.0 - h) + psi(1.0 - 2 * h)) / (2 * h)
    assert dpsi1 == pytest.approx(0.0, abs=1e-6)              # no shear at the free end
    # psi'''' = (beta L)^4 psi (Euler-Bernoulli), central difference at mid-span
    h = 1e-2
    x = 0.5
    d4 = (psi(x - 2 * h) - 4 * psi(x - h) + 6 * psi(x) - 4 * psi(x + h) + psi(x + 2 * h)) / h**4
    assert d4 == pytest.approx(bl**4 * psi(x), rel=1e-4)
    # classical normalisation int_0^L phi^2 = L gives int_0^1 psi^2 = 1/4
    assert quad(lambda s: psi(s) ** 2, 0.0, 1.0)[0] == pytest.approx(0.25, rel=1e-12)


@pytest.mark.parametrize("reading", ["amplitude", "instantaneous", 0, 1])
def test_effective_loss_factor_of_a_constant_law_is_the_constant(reading):
    eta = d.effective_loss_factor(d.ConstantLoss(0.0031), TABLE.strain, reading)
    np.testing.assert_allclose(eta, 0.0031, rtol=1e-13)


def test_instantaneous_over_amplitude_is_the_time_average_of_cos_powers():
    # g = eps^k: the instantaneous reading weighs |cos t|^k sin^2 t over a cycle:
    # (1/pi) int_0^2pi |cos t| sin^2 t dt = 4/(3 pi), (1/pi) int_0^2pi cos^2 t sin^2 t dt = 1/4
    for k, ratio in [(1, 4.0 / (3.0 * math.pi)), (2, 0.25)]:
        g = lambda e, k=k: e**k
        amp = d.effective_loss_factor(g, 3e-4, "amplitude")
        ins = d.effective_loss_factor(g, 3e-4, "instantaneous")
        assert ins / amp == pytest.approx(ratio, rel=1e-12)


def test_effective_loss_factor_quadrature_against_adaptive():
    law, eps_r = d.PAPER_EXPONENTIAL, 0.3e-3
    psi = d.cantilever_mode_curvature
    amp = quad(lambda s: law(eps_r * psi(s)) * psi(s) ** 2, 0, 1, epsabs=1e-14)[0] / 0.25
    ins = dblquad(lambda t, s: law(eps_r * abs(psi(s) * math.cos(t))) * math.sin(t) ** 2 * psi(s) ** 2,
                  0, 1, 0, 2 * math.pi, epsabs=1e-14)[0] / (math.pi * 0.25)
    assert d.effective_loss_factor(law, eps_r, "amplitude") == pytest.approx(amp, abs=1e-10)
    assert d.effective_loss_factor(law, eps_r, "instantaneous") == pytest.approx(ins, abs=1e-10)


def test_eq2_applied_pointwise_dilutes_or_flattens_table1():
    # first-mode-shape estimates (Eq. (2) applied pointwise): amplitude 0.00253 -> 0.00260, instantaneous flat 0.00257-0.00259
    amp = d.effective_loss_factor(d.PAPER_PARABOLIC, TABLE.strain, "amplitude")
    ins = d.effective_loss_factor(d.PAPER_PARABOLIC, TABLE.strain, "instantaneous")
    assert amp[0] == pytest.approx(0.00253, abs=2e-5)
    assert amp[-1] == pytest.approx(0.00260, abs=2e-5)
    assert np.all((ins > 0.00257 - 2e-5) & (ins < 0.00259 + 2e-5))
    assert np.ptp(ins) < 3e-5
    # both well below Table 1's rise 0.00250 -> 0.00274
    assert amp[-1] - amp[0] < 0.5 * (TABLE.average[-1] - TABLE.average[0])


# --------------------------------------------------------- identified law

@pytest.mark.parametrize("reading", ["amplitude", "instantaneous"])
def test_identified_law_reproduces_table1_within_its_scatter(reading):
    law = d.identified_local_law(reading=reading)
    assert isinstance(law, d.ParabolicLoss)
    assert np.all(law(np.linspace(0.0, d.VALIDATED_MAX_AMPLITUDE, 2001)) > 0.0)
    eta = d.effective_loss_factor(law, TABLE.strain, reading)
    assert np.all(np.abs(eta - TABLE.average) <= TABLE.trials.std(axis=1, ddof=1))
    # same 3-parameter polynomial space in eps_r as Eq. (2): same residual as Table 2's parabola
    delta = d.fit_delta(lambda e: d.effective_loss_factor(law, e, reading), TABLE.strain, TABLE.average)
    assert f"{delta:.4g}" == "6.705e-05"


def test_identified_law_with_a_user_table():
    t = d.Table1(TABLE.load, TABLE.trials, TABLE.trial_mean, TABLE.strain)
    law = d.identified_local_law(t)
    eta = d.effective_loss_factor(law, t.strain)
    assert np.all(np.abs(eta - t.average) <= t.trial_std)


# ---------------------------------------------------------------- make_law

def test_make_law_models():
    assert d.DAMPING_MODELS == {0: "linear", 1: "parabolic", 2: "exponential", 3: "identified"}
    assert d.DAMPING_READINGS == {0: "amplitude", 1: "instantaneous"}
    assert d.make_law(0)(1e-4) == pytest.approx(d.DEFAULT_LINEAR_LOSS)
    assert d.make_law(0, 0.004)(1e-4) == 0.004
    assert d.make_law(1) is d.PAPER_PARABOLIC
    assert d.make_law(2) is d.PAPER_EXPONENTIAL
    assert d.make_law(3) == d.identified_local_law()
    assert d.make_law(3, reading=1) == d.identified_local_law(reading="instantaneous")


# -------------------------------------------------------------- bad inputs

@pytest.mark.parametrize("call, message", [
    (lambda: d.PAPER_PARABOLIC(-1e-4), "strain amplitude must be finite and >= 0 [1], got -0.0001"),
    (lambda: d.PAPER_EXPONENTIAL(np.array([1e-4, np.nan])), "strain amplitude must be finite and >= 0 [1], got nan"),
    (lambda: d.PAPER_PARABOLIC.derivative(-1.0), "strain amplitude must be finite and >= 0 [1], got -1.0"),
    (lambda: d.effective_loss_factor(d.PAPER_PARABOLIC, -2e-4),
     "root strain amplitude must be finite and >= 0 [1], got -0.0002"),
    (lambda: d.effective_loss_factor(d.PAPER_PARABOLIC, 1e-4, "peak"),
     "reading must be one of 0 'amplitude', 1 'instantaneous', got 'peak'"),
    (lambda: d.make_law(7),
     "model must be an integer in 0..3 (0 linear, 1 parabolic, 2 exponential, 3 identified), got 7"),
    (lambda: d.make_law(0, 0.0), "linear_loss_factor must be in (0, 1) [1], got 0.0"),
    (lambda: d.make_law(0, -1), "linear_loss_factor must be in (0, 1) [1], got -1"),
    (lambda: d.ConstantLoss(0.0), "eta must be in (0, 1) [1], got 0.0"),
    (lambda: d.specimen_root_strain(1.0, height=-0.002), "height must be > 0 [m], got -0.002"),
    (lambda: d.cantilever_mode_curvature(1.5), "x_over_L must be in [0, 1] [1], got 1.5"),
])
def test_bad_inputs_raise_with_name_range_and_value(call, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        call()
