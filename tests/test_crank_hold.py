"""The crank motion a linkage step is handed within a communication step: the cubic crank speed
(linkdamp.kinematics.PolynomialCrankMotion) and the model-level study of the holds
(harness.cosim_studies.crank_hold_study) against the monolithic reference of the motor as specified.

Uses the session fixture ``fmu_dir`` (the study reads the ElasticLinkage and DcMotor FMUs' start values).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from linkdamp.fourbar import FourBarParameters
from linkdamp.fourbar.reduced import ReducedFourBarModel, ReducedIntegrator
from linkdamp.kinematics import CrankMotion, PolynomialCrankMotion

W200 = 200.0 * math.pi / 30.0


# ----------------------------------------------------------------------------- the cubic crank speed

def test_polynomial_motion_is_the_angle_polynomial_and_its_derivatives():
    """state(t) is (θ, θ', θ'') of θ0 + ω0 s + α s²/2 + j s³/6 + σ s⁴/24: the central differences of
    a quartic and of a cubic over ±d are the derivative plus d²/6 times the third derivative, exactly
    (of θ: j + σ s; of ω: σ); here to rounding."""
    j, sig = -4.0e5, 2.0e8
    m = PolynomialCrankMotion(0.3, 1.2, 20.0, 350.0, j, sig)
    d = 1e-5
    for t in (0.3, 0.3004, 0.301):
        th, w, al = m.state(t)
        thp, wp, _ = m.state(t + d)
        thm, wm, _ = m.state(t - d)
        assert w + d * d / 6 * (j + sig * (t - 0.3)) == pytest.approx((thp - thm) / (2 * d), rel=1e-9)
        assert al + d * d / 6 * sig == pytest.approx((wp - wm) / (2 * d), rel=1e-9)
    s = 1e-3
    assert m.state(0.3 + s)[0] == pytest.approx(1.2 + 20 * s + 175 * s ** 2 - 4e5 / 6 * s ** 3 + 2e8 / 24 * s ** 4,
                                                rel=1e-15)
    # without the jerk terms it is the CrankMotion of the same four numbers
    for t in (0.0, 0.25, 1.0):
        assert PolynomialCrankMotion(0.1, 0.5, 20.0, 4.0).state(t) == pytest.approx(
            CrankMotion(0.1, 0.5, 20.0, 4.0).state(t), rel=1e-15)


def test_hermite_motion_interpolates_the_ends_and_reproduces_a_cubic_speed():
    """The cubic Hermite speed through (ω0, α0) at t0 and (ω1, α1) at t0 + h: those values at the ends,
    the angle advance h (ω0 + ω1)/2 + h² (α0 − α1)/12 (the corrected trapezoidal rule, exact for a
    cubic), and a speed that is itself cubic in time is reproduced exactly from its end values."""
    t0, h = 0.25, 1e-3
    m = PolynomialCrankMotion.hermite(t0, 0.7, h, 20.0, 20.6, 300.0, 900.0)
    assert m.state(t0) == (0.7, 20.0, 300.0)
    th1, w1, a1 = m.state(t0 + h)
    assert (w1, a1) == (pytest.approx(20.6, rel=1e-14), pytest.approx(900.0, rel=1e-10))
    assert th1 == pytest.approx(0.7 + h * (20.0 + 20.6) / 2 + h * h * (300.0 - 900.0) / 12, rel=1e-14)

    def cubic(s):   # ω(s) = 20 + 50 s − 3e4 s² + 8e7 s³ and its derivative
        return 20 + 50 * s - 3e4 * s * s + 8e7 * s ** 3, 50 - 6e4 * s + 2.4e8 * s * s
    (w0_, a0_), (w1_, a1_) = cubic(0.0), cubic(h)
    m = PolynomialCrankMotion.hermite(t0, 0.0, h, w0_, w1_, a0_, a1_)
    for s in (0.2e-3, 0.5e-3, 0.9e-3):
        _, w, al = m.state(t0 + s)
        assert (w, al) == (pytest.approx(cubic(s)[0], rel=1e-13), pytest.approx(cubic(s)[1], rel=1e-9))


@pytest.mark.parametrize("field, value", [("jerk", math.nan), ("jerk_rate", math.inf), ("jerk", "1")])
def test_polynomial_motion_refuses_a_bad_coefficient_naming_it(field, value):
    with pytest.raises(ValueError, match=f"crank motion {field} must be a finite number, got"):
        PolynomialCrankMotion(0.0, 0.0, W200, 0.0, **{field: value})


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan])
def test_hermite_motion_refuses_a_step_that_is_not_positive(h):
    with pytest.raises(ValueError, match=r"the Hermite step h must be > 0 \[s\], got"):
        PolynomialCrankMotion.hermite(0.0, 0.0, h, W200, W200, 0.0, 0.0)


def test_reduced_model_steps_a_polynomial_motion_as_its_crank_state():
    """The compiled kernel takes a motion as (t0, θ0, ω0, α): a PolynomialCrankMotion never reaches it
    (it would drop the jerk terms) but takes the Python step, which reads ``state`` alone. Without jerk
    terms that step gives the CrankMotion's step (compiled where available; to rounding), with them a
    different one (the terms enter); the outputs at a time read the motion's state there and nothing
    else."""
    model = ReducedFourBarModel(FourBarParameters(), condense_above=1000.0)   # compiled where available
    integ = ReducedIntegrator(model, tol=1e-9)
    z0 = model.quasi_static_state(0.0, CrankMotion(0.0, 0.3, W200, 0.0))
    plain = integ.step(z0, 0.0, 1e-3, CrankMotion(0.0, 0.3, W200, 40.0))
    poly = integ.step(z0, 0.0, 1e-3, PolynomialCrankMotion(0.0, 0.3, W200, 40.0))
    assert plain.converged and poly.converged
    assert np.allclose(poly.z, plain.z, rtol=0, atol=1e-10 * np.max(np.abs(plain.z)))
    jerky = integ.step(z0, 0.0, 1e-3, PolynomialCrankMotion(0.0, 0.3, W200, 40.0, 2e5, -1e8))
    assert np.max(np.abs(jerky.z - plain.z)) > 1e-4 * np.max(np.abs(plain.z))   # the jerk terms do enter
    m = PolynomialCrankMotion(0.0, 0.3, W200, 40.0, 2e5, -1e8)
    t = 7e-4
    a = model.outputs(t, jerky.z, m)
    b = model.outputs(t, jerky.z, CrankMotion(t, *m.state(t)))
    assert a == pytest.approx(b, rel=1e-12, abs=1e-18)


# ----------------------------------------------------------------------------- the model-level study

@pytest.fixture(scope="module")
def hold_study(fmu_dir):
    """crank_hold_study over the first 20 ms of the run-up from rest (where the crank reaches 200 rpm and
    the drive and the lumped mass vibrate at 415–810 Hz) at 0.5 and 1 ms, the linkage's own step and
    substeps of h/4 (and h/2, h/8 at 0.5 ms); reference Radau rtol 1e-6, atol ×100 (at rtol 1e-8, atol ×1
    every figure below is the same to three digits)."""
    from harness.cosim_studies import crank_hold_study
    from harness.monolithic import simulate_monolithic
    from harness.motor_linkage import motor_physics

    motor = replace(motor_physics(fmu_dir), flywheel_inertia=0.0)
    ref = simulate_monolithic(0.02, 1e-4 * np.arange(201), motor=motor, rtol=1e-6, atol_scale=100.0)
    s = crank_hold_study(ref, steps=(5e-4, 1e-3), internal_steps=(None, 2.5e-4, 1.25e-4),
                         windows={"runup": (0.0, 0.02)}, fmu_dir=fmu_dir, motor=motor)
    return {(r["hold"], r["step"], r["substeps"]): r["runup.torque_rms"] for r in s["rows"]}


def test_exact_crank_motion_the_linkage_step_converges_at_second_order(hold_study):
    """Handed the reference's own crank motion (no interface error), the linkage's run-up torque error
    is its own time step's: at its default (one step per 1 ms exchange) as large as the first-order
    hold's (measured 27.7 % against 26.6 %), falling with the internal step at second order, the
    order of the frozen-load step of Eq. (14) (measured 1.94 between 0.25 and 0.125 ms)."""
    from harness.signals import observed_order

    e = hold_study
    assert e[("exact", 1e-3, 1)] > 0.9 * e[("linear", 1e-3, 1)]
    order = observed_order([2.5e-4, 1.25e-4], [e[("exact", 5e-4, 2)], e[("exact", 5e-4, 4)]])
    assert 1.6 <= order <= 2.4, order
    assert e[("exact", 1e-3, 8)] < 0.01


def test_cubic_hermite_speed_helps_only_with_internal_substeps_and_the_true_acceleration(hold_study):
    """The cubic Hermite crank speed through the reference's (ω, α) at the points, against the speed
    linear over each step:

    - at the linkage's own step (one per exchange) no better: the frozen-load step sees the motion only
      at its midpoint and end, where the secant's α, the mean over the step, is the better constant
      (measured 27.5 / 11.4 % against 26.6 / 7.97 % at 1 / 0.5 ms);
    - with substeps of h/4 at least twice as close (10.6 / 1.26 % against 26.0 / 7.95 %); the linear
      speed gains nothing from them (its own interpolation error is the floor: 26.6 → 26.0 %);
    - with α at the points from the motor's equation under the step-mean load it is held at (what a
      motor FMU knows of its slope), no better than linear at 1 ms (29.9 % with substeps).
    """
    e = hold_study
    n4 = 4   # substeps of h/4
    for h in (1e-3, 5e-4):
        assert e[("hermite", h, 1)] > 0.9 * e[("linear", h, 1)], h
        assert e[("hermite", h, n4)] < 0.5 * e[("linear", h, n4)], h
        assert abs(e[("linear", h, n4)] - e[("linear", h, 1)]) < 0.05 * e[("linear", h, 1)], h
    assert e[("hermite_motor", 1e-3, 4)] > 0.9 * e[("linear", 1e-3, 4)]


def test_quintic_speed_through_two_derivatives_is_closer_still(hold_study):
    """The quintic Hermite speed through (ω, α, dα/dt) of the reference at both points, in substeps of
    h/4: at 1 ms at least three times closer than the cubic (measured 2.14 % against 10.6 %), still
    above the exact motion's 1.73 % (the same substeps) and far above 0.1 %."""
    e = hold_study
    assert e[("quintic", 1e-3, 4)] < e[("hermite", 1e-3, 4)] / 3
    assert e[("exact", 1e-3, 4)] < e[("quintic", 1e-3, 4)]
    assert e[("quintic", 1e-3, 4)] > 0.01


def test_quintic_hermite_reproduces_a_quintic_speed():
    """harness.cosim_studies' quintic Hermite speed from the value and two derivatives at both ends of a
    speed that is itself quintic in time is that speed; the angle is its integral."""
    from harness.cosim_studies import _SpeedPolynomial

    c = np.array([20.0, 300.0, -2e5, 4e7, 3e10, -2e13])
    h, t0 = 1e-3, 0.2

    def at(s):
        return (np.polynomial.polynomial.polyval(s, c), np.polynomial.polynomial.polyval(s, c[1:] * np.arange(1, 6)),
                np.polynomial.polynomial.polyval(s, c[2:] * np.arange(2, 6) * np.arange(1, 5)))
    m = _SpeedPolynomial.quintic_hermite(t0, 0.5, h, at(0.0), at(h))
    for s in (0.0, 0.3e-3, 0.7e-3, h):
        _, w, al = m.state(t0 + s)
        assert (w, al) == (pytest.approx(at(s)[0], rel=1e-12), pytest.approx(at(s)[1], rel=1e-8, abs=1e-6))
    angle = 0.5 + np.polynomial.polynomial.polyval(h, np.concatenate(([0.0], c / np.arange(1, 7))))
    assert m.state(t0 + h)[0] == pytest.approx(angle, rel=1e-14)
