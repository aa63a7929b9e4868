"""Static condensation of the reduced four-bar's stiff directions (ReducedFourBarModel(condense_above=...)):
the basis rotated to the modes of its mean (K_e, M), the directions above the frequency following the
others quasi-statically (Guyan: their inertia and damping neglected), against the step-converged full
model. (Compiled against Python: test_reduced_kernel.py.)

Why a step-converged reference and not the full model at the same step: the exponential step holds the
load at its midpoint value over the step, which makes the stiff axial directions (7.9-27 kHz) ring at
each step; the crank torque, which carries the coupler's axial force, shows it: the full model's
peak-to-peak torque at 1 ms is 0.08-0.17 % from its converged value, at 2 ms up to 5 % (rocker
2.5 mm). The condensed directions cannot ring, so the condensed model is closer to the converged
solution at a given step than the full model (README, Performance)."""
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
    frequency of the mean (K_e, M); 400 Hz (DEFAULT_CONDENSATION) condenses the 11 directions above 544 Hz at
    rocker 2.0 mm (the 5 axial ones at 7.9-27 kHz among them), leaving 5 dynamic ones (31 ... 288 Hz);
    a frequency below every direction's leaves the slowest one dynamic."""
    plain, cond = ReducedFourBarModel(), ReducedFourBarModel(condense_above=DEFAULT_CONDENSATION)
    assert DEFAULT_CONDENSATION == 400.0 and cond.condense_above == 400.0
    assert plain.condensed == 0 and cond.condensed == 11
    assert ReducedFourBarModel(condense_above=1.0).condensed == 15
    f = cond.basis_frequencies
    assert np.all(np.diff(f) > 0) and f[4] < 400.0 < f[5]
    assert 7.8e3 < f[11] and f[-1] < 2.8e4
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
    run = second_revolution(ReducedFourBarModel(FourBarParameters(rocker_height=height),
                                                condense_above=DEFAULT_CONDENSATION)
                            .simulate(2 * REV, dt, iteration="forcing"))
    ref = converged[height]
    for key in KEYS:
        assert run[key][0] == pytest.approx(ref[key][0], rel=1e-3), key
        assert run[key][1] == pytest.approx(ref[key][1], rel=1e-2), key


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
