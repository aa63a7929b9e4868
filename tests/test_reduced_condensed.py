"""Static condensation of the reduced four-bar's stiff directions (ReducedFourBarModel(condense_above=...)):
the basis rotated to the modes of its mean (K_e, M), the directions above the frequency following the
others quasi-statically (Guyan: their inertia and damping neglected), against the step-converged full
model. (Compiled against Python: test_reduced_kernel.py.)

Why a step-converged reference and not the full model at the same step: the exponential step holds the
load at its midpoint value over the step, which makes the directions it keeps dynamic ring a little at
each step; the crank torque, which carries the coupler's axial force, shows it: the full model's
peak-to-peak torque at 1 ms is 0.08-0.17 % from its converged value, at 2 ms up to 5 % (rocker
2.5 mm). Condensed directions cannot ring: condensed above 400 Hz the model is within 0.1 % at 2 ms
too; condensed above DEFAULT_CONDENSATION (1000 Hz, the FMU's default) it is within 0.1 % at 1 ms and
misses the torque's peak-to-peak at 2 ms like the full model, so the 2 ms ringing is of the directions
between 400 and 1000 Hz (near 1/h = 500 Hz), not of the stiff axial ones (docs/performance.md)."""
import math

import numpy as np
import pytest

from linkdamp.fourbar import FourBarModel, FourBarParameters
from linkdamp.fourbar.reduced import DEFAULT_CONDENSATION, ReducedFourBarModel

W200 = 200.0 * 2.0 * math.pi / 60.0
REV = 2.0 * math.pi / W200
KEYS = ("coupler_mid_strain", "rocker_mid_strain", "crank_torque")


def second_revolution(run):
    m = run["time"] >= REV - 1e-12
    return {k: (np.ptp(run[k][m]), np.abs(run[k][m]).max()) for k in KEYS}


@pytest.mark.parametrize("kw, message", [
    (dict(condense_above=0.0), "condense_above must be None (no condensation) or a frequency > 0 [Hz], got 0.0"),
    (dict(condense_above=float("nan")), "frequency > 0 [Hz], got nan"),
    (dict(condense_above=True), "frequency > 0 [Hz], got True"),
    (dict(condense_above="400"), "frequency > 0 [Hz], got '400'"),
    (dict(condense_above=400.0, axial_force="elastic"), "needs a stiffness of the crank state alone")])
def test_bad_condensation_arguments_raise_naming_them(kw, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
                       .replace("]", r"\]")):
        ReducedFourBarModel(**kw)


def test_the_condensed_directions_are_the_basis_stiff_modes():
    """The rotated basis spans the same space, is mass-orthonormal for the mean M and ordered by the
    frequency of the mean (K_e, M); at rocker 2.0 mm 400 Hz condenses the 11 directions above 544 Hz
    (the 5 axial ones at 7.9-27 kHz among them), leaving 5 dynamic ones (31 ... 288 Hz), and the
    default DEFAULT_CONDENSATION = 1000 Hz the 7 from 1.69 kHz, in the spectrum's gap (the 9th
    direction at 776 Hz; at 2.5 mm at 897 Hz); a frequency below every direction's leaves the slowest
    one dynamic."""
    plain, cond = ReducedFourBarModel(), ReducedFourBarModel(condense_above=400.0)
    default = ReducedFourBarModel(condense_above=DEFAULT_CONDENSATION)
    assert DEFAULT_CONDENSATION == 1000.0 and default.condense_above == 1000.0 and default.condensed == 7
    assert plain.condensed == 0 and cond.condensed == 11
    assert ReducedFourBarModel(condense_above=1.0).condensed == 15
    f = cond.basis_frequencies
    assert np.all(np.diff(f) > 0) and f[4] < 400.0 < f[5]
    assert 7.8e3 < f[11] and f[-1] < 2.8e4
    assert np.array_equal(default.basis_frequencies, f) and 700.0 < f[8] < 1000.0 < 1.5e3 < f[9]
    for h in (0.0015, 0.0025):   # the gap at the other rocker heights of the studies
        g = ReducedFourBarModel(FourBarParameters(rocker_height=h), condense_above=DEFAULT_CONDENSATION)
        assert g.condensed == 7 and g.basis_frequencies[8] < 950.0 and g.basis_frequencies[9] > 1.5e3
    V = np.linalg.lstsq(plain.basis, cond.basis, rcond=None)[0]
    assert np.abs(plain.basis @ V - cond.basis).max() < 1e-12 * np.abs(cond.basis).max()
    full = plain.full
    m_mean = sum(full._build_config(t).M for t in 2 * np.pi * np.arange(8) / 8) / 8
    assert np.abs(cond.basis.T @ m_mean @ cond.basis - np.eye(16)).max() < 1e-10


def test_a_quasi_static_state_stays_quasi_static_without_excitation():
    """Zero crank speed: the quasi-static state (gravity-free: zero) and a static deflection of the
    condensed model's own stiffness is an equilibrium; the step keeps the condensed directions on
    f = G s + h exactly (their static solution)."""
    from linkdamp.kinematics import CrankMotion

    m = ReducedFourBarModel(FourBarParameters(damping_model=0), condense_above=400.0)
    motion = CrankMotion(0.0, 0.7, W200, 0.0)
    z = m.quasi_static_state(0.0, motion)
    integ = m.integrator_class(m)
    for k in range(5):
        z = integ.step(z, k * 1e-3, 1e-3, motion).z
    G, h = m.static_part(5e-3, motion)
    ns = 16 - m.condensed
    assert np.abs(z[ns:16] - (G @ z[:ns] + h)).max() <= 1e-14 * np.abs(z[:16]).max()
    assert np.abs(z[16 + ns:] - G @ z[16:16 + ns]).max() <= 1e-14 * np.abs(z[16:]).max()


@pytest.fixture(scope="module")
def converged():
    """Step-converged references of the second revolution at 200 rpm, rocker 1.5 / 2.0 / 2.5 mm: the
    full model in the coordinates of its complete basis (r = n_dof = 24: the full model's steps to
    1e-7, test_reduced_fourbar.py::test_error_falls_as_the_basis_grows), not condensed, at 0.1 ms
    (within 0.035 % of the same at 25 us with the paper's iteration in every quantity below)."""
    return {h: second_revolution(ReducedFourBarModel(FourBarParameters(rocker_height=h), 24, modes_per_angle=24,
                                                     condense_above=None).simulate(2 * REV, 1e-4, iteration="forcing"))
            for h in (0.0015, 0.002, 0.0025)}


@pytest.mark.parametrize("height", [0.0015, 0.002, 0.0025])
@pytest.mark.parametrize("dt", [1e-3, 2e-3])
def test_condensed_model_within_a_tenth_of_a_percent_of_the_converged_full_model(converged, height, dt):
    """The default basis (r = 16) condensed above 400 Hz (5 dynamic coordinates), fast iteration, at the
    FMU's 2 ms step and at 1 ms: peak-to-peak mid strains and crank torque within 0.1 % of the
    converged full model, peak |mid strain| and torque within 1 % (measured: p-p <= 0.07 %, peaks
    <= 0.10 %)."""
    run = second_revolution(ReducedFourBarModel(FourBarParameters(rocker_height=height), condense_above=400.0)
                            .simulate(2 * REV, dt, iteration="forcing"))
    ref = converged[height]
    for key in KEYS:
        assert run[key][0] == pytest.approx(ref[key][0], rel=1e-3), key
        assert run[key][1] == pytest.approx(ref[key][1], rel=1e-2), key


@pytest.mark.parametrize("height", [0.0015, 0.002, 0.0025])
@pytest.mark.parametrize("dt", [1e-3, 2e-3])
def test_the_default_condensation_keeps_peak_strains_within_1_percent_at_1_and_2_ms(converged, height, dt):
    """Condensed above the default 1000 Hz (9 dynamic coordinates), fast iteration, at 1 ms and at the
    FMU's default internal step of 2 ms: peak |mid strain| and the strains' peak-to-peak within 1 % of
    the converged full model (the FMU defaults' criterion), at 1 ms the strains' peak-to-peak within
    0.1 % and the torque's peak-to-peak and peak within 1 %. Measured against the 25 µs solution
    (docs/performance.md): at 1 ms strains p-p <= 0.030 %, peaks <= 0.050 %, torque p-p +0.058 /
    +0.069 / +0.092 % (the uncondensed model -0.17 / -0.13 / -0.08 %); at 2 ms strains p-p <= 0.87 %,
    peaks <= 0.80 % (the full model <= 0.74 % / 0.81 %), torque p-p up to 5.6 % at 2.5 mm, as the
    full model's 5.1 % (the next test)."""
    run = second_revolution(ReducedFourBarModel(FourBarParameters(rocker_height=height),
                                                condense_above=DEFAULT_CONDENSATION)
                            .simulate(2 * REV, dt, iteration="forcing"))
    ref = converged[height]
    for key in KEYS[:2]:
        assert run[key][0] == pytest.approx(ref[key][0], rel=1e-3 if dt == 1e-3 else 1e-2), key
        assert run[key][1] == pytest.approx(ref[key][1], rel=1e-2), key
    if dt == 1e-3:
        assert run["crank_torque"][0] == pytest.approx(ref["crank_torque"][0], rel=1e-2)
        assert run["crank_torque"][1] == pytest.approx(ref["crank_torque"][1], rel=1e-2)


def test_the_reference_is_the_full_model_and_the_full_model_rings_at_2_ms(converged):
    """The reference against the full model (FourBarModel, the paper's iteration) at 0.5 ms: mid strains
    within 0.1 %; the full model at 2 ms misses the torque's peak-to-peak by more than 1 % at 2.5 mm
    (the stiff directions' ringing), where the condensed model is within 0.1 % (the test above)."""
    p = FourBarParameters(rocker_height=0.0025)
    fine = second_revolution(FourBarModel(p).simulate(2 * REV, 5e-4))
    coarse = second_revolution(FourBarModel(p).simulate(2 * REV, 2e-3))
    ref = converged[0.0025]
    for key in KEYS[:2]:
        assert fine[key][0] == pytest.approx(ref[key][0], rel=1e-3), key
    assert abs(coarse["crank_torque"][0] / ref["crank_torque"][0] - 1.0) > 0.01


def test_a_basis_whose_statics_span_the_space_has_no_spurious_directions():
    """One element per link (6 DOFs): the Ritz basis is 6 mass-orthonormal vectors, not 12 (the modes'
    remainders after the statics' span are rounding), and the condensed model builds on it."""
    from linkdamp.fourbar.reduced import ritz_basis

    full = FourBarModel(FourBarParameters(elements_per_link=1))
    phi = ritz_basis(full, 16)
    m_mean = sum(full._build_config(t).M for t in 2 * np.pi * np.arange(8) / 8) / 8
    assert phi.shape == (6, 6) and np.abs(phi.T @ m_mean @ phi - np.eye(6)).max() < 1e-10
    assert ReducedFourBarModel(FourBarParameters(elements_per_link=1), condense_above=DEFAULT_CONDENSATION).n_dof == 6
