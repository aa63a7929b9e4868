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

from fmu_tools import last_message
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
    """A PolynomialCrankMotion without jerk terms gives the CrankMotion's step, with them a different
    one (the terms enter); the outputs at a time read the motion's state there and nothing else."""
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


def test_speed_derivatives_give_the_taylor_polynomial_and_without_higher_orders_the_linear_motion():
    """from_speed_derivatives(t0, θ0, ω0, (ω′, ω″, ω‴)) is the motion whose speed is the Taylor polynomial
    ω0 + ω′ s + ω″ s²/2 + ω‴ s³/6 (its angle the integral, its acceleration the derivative), compared
    with the polynomial summed term by term; without orders 2 and 3 it is the CrankMotion (same type and
    numbers), and with zero jerk terms a PolynomialCrankMotion's state is CrankMotion's bit for bit."""
    d1, d2, d3 = 450.0, -3.2e6, 7.5e9
    m = PolynomialCrankMotion.from_speed_derivatives(0.2, 0.4, 19.0, (d1, d2, d3))
    assert type(m) is PolynomialCrankMotion
    for s in (0.0, 1e-4, 4e-4, 1e-3):
        th, w, al = m.state(0.2 + s)
        assert w == pytest.approx(19.0 + d1 * s + d2 * s ** 2 / 2 + d3 * s ** 3 / 6, rel=1e-14)
        assert al == pytest.approx(d1 + d2 * s + d3 * s ** 2 / 2, rel=1e-13, abs=1e-9)
        assert th == pytest.approx(0.4 + 19.0 * s + d1 * s ** 2 / 2 + d2 * s ** 3 / 6 + d3 * s ** 4 / 24, rel=1e-14)
    only_second = PolynomialCrankMotion.from_speed_derivatives(0.2, 0.4, 19.0, (d1, d2))
    assert (only_second.jerk, only_second.jerk_rate) == (d2, 0.0)
    linear = PolynomialCrankMotion.from_speed_derivatives(0.2, 0.4, 19.0, (d1,))
    assert type(linear) is CrankMotion and linear == CrankMotion(0.2, 0.4, 19.0, d1)
    for t in (0.2, 0.2003, 0.21, 1.7):
        assert PolynomialCrankMotion(0.2, 0.4, 19.0, d1).state(t) == CrankMotion(0.2, 0.4, 19.0, d1).state(t)


@pytest.mark.parametrize("condense, fifth", [(None, False), (1000.0, False), (1000.0, True)])
def test_compiled_polynomial_step_equals_the_python_step(condense, fifth):
    """The compiled kernel evaluates a PolynomialCrankMotion at the step's points with ``state``'s
    arithmetic: its step, step-mean torque and outputs equal the Python code's (kernel=False) to
    rounding (1e-12 of their size; the kernel's documented agreement for the linear motion is ~1e-13),
    over internal steps inside the polynomial's span, with and without static condensation, for a cubic
    and a quintic speed (fifth)."""
    from linkdamp.fourbar.kernel import load_library

    if load_library() is None:
        pytest.skip("no compiled kernel on this machine")
    compiled = ReducedFourBarModel(FourBarParameters(), condense_above=condense)
    python = ReducedFourBarModel(FourBarParameters(), condense_above=condense, kernel=False)
    assert compiled._kernel is not None and python._kernel is None
    ic, ip = ReducedIntegrator(compiled, tol=1e-10), ReducedIntegrator(python, tol=1e-10)
    m = PolynomialCrankMotion(0.0, 0.3, W200, 800.0, -3e6, 5e9, *((4e13, -6e16) if fifth else ()))
    zc = zp = compiled.quasi_static_state(0.0, CrankMotion(0.0, 0.3, W200, 800.0))
    for j in range(4):   # four internal steps of 0.25 ms: the first builds the compiled step
        t0 = j * 2.5e-4
        sc, tc, ec = ic.step_with_torque(zc, t0, 2.5e-4, m, t0 + 2.5e-4)
        sp, tp, _ = ip.step_with_torque(zp, t0, 2.5e-4, m, t0 + 2.5e-4)
        assert sc.converged and sp.converged
        assert np.max(np.abs(sc.z - sp.z)) <= 1e-12 * np.max(np.abs(sp.z)), j
        assert tc == pytest.approx(tp, rel=1e-12), j
        zc, zp = sc.z, sp.z
    assert ec is not None   # the last one ran compiled with its outputs
    oc, op = compiled.outputs(1e-3, zc, m), python.outputs(1e-3, zc, m)
    for key in op:
        assert oc[key] == pytest.approx(op[key], rel=1e-12, abs=1e-12 * max(abs(v) for v in op.values())), key
    # a CrankMotion after the polynomial ones: its compiled step has no jerk left (the Python step's), and
    # the polynomial's differs
    plain = CrankMotion(1e-3, *m.state(1e-3))
    lin = ic.step_with_torque(zc, 1e-3, 2.5e-4, plain, 1.25e-3)[0]
    assert np.max(np.abs(lin.z - ip.step_with_torque(zc, 1e-3, 2.5e-4, plain, 1.25e-3)[0].z)) <= 1e-12 * np.max(np.abs(lin.z))
    assert np.max(np.abs(lin.z - ic.step_with_torque(zc, 1e-3, 2.5e-4, m, 1.25e-3)[0].z)) > 1e-6 * np.max(np.abs(lin.z))


# ----------------------------------------------------------------------------- the FMU's input derivatives

def _set_derivatives(inst, orders, values, name="crank_speed"):
    vr = inst.variables[name].valueReference
    return inst.call(inst.fmu.setRealInputDerivatives, [vr] * len(orders), list(orders), list(values))


def _cubic(s, w0=W200, d=(600.0, -2.4e6, 4.0e9)):
    """ω and its derivatives of orders 1 to 3 at s [s] of the cubic speed ω0 + d1 s + d2 s²/2 + d3 s³/6."""
    return (w0 + d[0] * s + d[1] * s * s / 2 + d[2] * s ** 3 / 6, d[0] + d[1] * s + d[2] * s * s / 2,
            d[1] + d[2] * s, d[2])


def test_fmu_internal_steps_follow_the_speed_polynomial_of_the_input_derivatives(open_fmu, fmu_paths):
    """One 1 ms communication step of ElasticLinkage with der(crank_speed) of orders 1 to 3 (a cubic
    speed) and internal_step 0.1 ms equals ten 0.1 ms communication steps handed the same cubic's Taylor
    polynomial at each of their starts (the same motion at every internal step's points): to 1e-9 of
    each output's size at the end (rounding of the re-expanded polynomials), while ten steps handed only
    the cubic's slope at their start (a piecewise-linear speed) miss by more than 1e-4 of it. The
    crank angle is the polynomial's integral to 1e-14 rad."""
    out = ("crank_angle", "coupler_mid_strain", "rocker_mid_strain", "crank_torque", "crank_torque_mean")
    path = fmu_paths["ElasticLinkage"]

    def fmu(name):
        inst = open_fmu(path, instance_name=name)
        assert inst.initialize(internal_step=1e-4, crank_speed=W200) == 0
        return inst

    one = fmu("one")
    assert _set_derivatives(one, (1, 2, 3), _cubic(0.0)[1:]) == 0
    assert one.step(0.0, 1e-3) == 0, one.messages
    a = np.array(one.get(*out))
    d1, d2, d3 = _cubic(0.0)[1:]
    assert a[0] == pytest.approx(W200 * 1e-3 + d1 * 1e-6 / 2 + d2 * 1e-9 / 6 + d3 * 1e-12 / 24, abs=1e-14)
    ends = {}
    for label, orders in (("taylor", (1, 2, 3)), ("slope", (1,))):
        inst = fmu(label)
        for k in range(10):
            t = k * 1e-4
            w, *ds = _cubic(t)
            assert inst.set(crank_speed=w) == 0
            assert _set_derivatives(inst, orders, ds[:len(orders)]) == 0
            assert inst.step(t, 1e-4) == 0, inst.messages
        ends[label] = np.array(inst.get(*out))
    scale = np.abs(a[1:4])
    assert np.all(np.abs(ends["taylor"][1:4] - a[1:4]) <= 1e-9 * scale), (ends["taylor"] - a) / np.append(1, np.abs(a[1:]))
    assert ends["taylor"][0] == pytest.approx(a[0], abs=1e-14)
    assert np.max(np.abs(ends["slope"][1:4] - a[1:4]) / scale) > 1e-4


def test_fmu_zero_higher_derivatives_give_the_linear_step_bit_for_bit(open_fmu, fmu_paths):
    """der(crank_speed) of orders 2 to 5 set to 0 (a PolynomialCrankMotion without jerk terms, its
    compiled and Python evaluation CrankMotion's arithmetic) gives the outputs of the step with the
    first derivative alone, bit for bit, at the FMU's own step and in substeps; so do orders 4 and 5 set
    to 0 with a cubic speed (orders 1 to 3 alone)."""
    out = ("crank_angle", "coupler_mid_strain", "rocker_mid_strain", "crank_torque", "crank_torque_mean",
           "rocker_angle")
    for sub in (None, 2.5e-4):
        rows = {}
        for name, orders, values in (("first", (1,), (500.0,)), ("zeros", (1, 2, 3, 4, 5), (500.0,) + (0.0,) * 4),
                                     ("cubic", (1, 2, 3), (500.0, 3e5, -2e8)),
                                     ("cubic0", (1, 2, 3, 4, 5), (500.0, 3e5, -2e8, 0.0, 0.0))):
            inst = open_fmu(fmu_paths["ElasticLinkage"], instance_name=name)
            assert inst.initialize(**({"internal_step": sub} if sub else {})) == 0
            got = []
            for k in range(3):
                assert inst.set(crank_speed=W200 + 0.5 * k) == 0
                assert _set_derivatives(inst, orders, values) == 0
                assert inst.step(k * 1e-3, 1e-3) == 0
                got.append(inst.get(*out))
            rows[name] = got
        assert rows["first"] == rows["zeros"], sub
        assert rows["cubic"] == rows["cubic0"] != rows["first"], sub


@pytest.mark.parametrize("orders, values, expect", [
    ((2,), (math.nan,), "second derivative of input crank_speed must be in [-10000000000.0, 10000000000.0] "
                        "[rad/s3], got nan"),
    ((3,), (math.inf,), "third derivative of input crank_speed must be in [-1000000000000000.0, 1000000000000000.0] [rad/s4], got inf"),
    ((2,), (-2e10,), "second derivative of input crank_speed must be in [-10000000000.0, 10000000000.0] "
                     "[rad/s3], got -20000000000.0"),
    ((1, 3), (100.0, 3e15), "third derivative of input crank_speed must be in [-1000000000000000.0, 1000000000000000.0] [rad/s4], "
                            "got 3000000000000000.0"),
    ((5,), (-2e25,), "fifth derivative of input crank_speed must be in [-1e+25, 1e+25] [rad/s6], got -2e+25"),
    ((1, 4), (100.0, math.nan), "fourth derivative of input crank_speed must be in [-1e+20, 1e+20] [rad/s5], got nan"),
    ((6,), (1.0,), "input crank_speed: derivative order must be 1 to 5 (the speed polynomial of the step), got 6"),
    ((0,), (1.0,), "input crank_speed: derivative order must be 1 to 5 (the speed polynomial of the step), got 0"),
])
def test_fmu_refuses_a_bad_speed_derivative_naming_it_and_stays_usable(open_fmu, fmu_paths, orders, values,
                                                                       expect):
    """A bad derivative of crank_speed (not finite, out of its declared range, a wrong order) is refused
    with fmi2Error and a message naming the input, the order, the range and the value; nothing of the
    call is kept (all or nothing: a good first derivative in the same call is dropped too) and the next
    step is the plain step of a constant speed (crank angle W h)."""
    inst = open_fmu(fmu_paths["ElasticLinkage"])
    assert inst.initialize() == 0
    assert _set_derivatives(inst, orders, values) == 3
    assert expect in last_message(inst, 3)
    assert inst.step(0.0, 1e-3) == 0
    assert inst.get("crank_angle") == pytest.approx(W200 * 1e-3, abs=1e-15)


def test_fmu_pending_higher_derivatives_travel_with_the_fmu_state(open_fmu, fmu_paths):
    """Orders 2 and 3 set for the next step are part of the FMU state: a state taken after setting them
    and set in another instance gives that instance the polynomial step (its crank angle the
    polynomial's integral); a state with a malformed entry is refused naming it."""
    import json

    from fmu_tools import fmu_state, set_state_json

    inst = open_fmu(fmu_paths["ElasticLinkage"])
    assert inst.initialize() == 0
    assert _set_derivatives(inst, (1, 2, 3), _cubic(0.0)[1:]) == 0
    doc = fmu_state(inst)
    assert doc["model_state"]["speed_derivatives"] == [-2.4e6, 4.0e9, None, None]
    other = open_fmu(fmu_paths["ElasticLinkage"], instance_name="other")

    bad = json.loads(json.dumps(doc))
    bad["model_state"]["speed_derivatives"] = [1e20, None]
    assert set_state_json(other, bad) == 3 and "speed_derivatives" in last_message(other, 3)
    assert set_state_json(other, doc) == 0
    assert other.step(0.0, 1e-3) == 0
    d1, d2, d3 = _cubic(0.0)[1:]
    assert other.get("crank_angle") == pytest.approx(W200 * 1e-3 + d1 * 1e-6 / 2 + d2 * 1e-9 / 6 + d3 * 1e-12 / 24,
                                                     abs=1e-14)
    assert other.step(1e-3, 1e-3) == 0   # they applied to one step: the next is the history's
    assert "speed_derivatives" not in fmu_state(other)["model_state"]


# ----------------------------------------------------------------------------- the quintic crank speed

_QUINTIC = np.array([20.0, 300.0, -2e5, 4e7, 3e10, -2e13])   # ω(s) = Σ c_i s^i [rad/s]


def _quintic_at(s, c=_QUINTIC):
    """(ω, α, dα/dt) at s [s] of the speed Σ c_i s^i."""
    poly = np.polynomial.polynomial
    return (poly.polyval(s, c), poly.polyval(s, c[1:] * np.arange(1, 6)),
            poly.polyval(s, c[2:] * np.arange(2, 6) * np.arange(1, 5)))


def test_quintic_motion_is_the_quintic_speed_through_both_ends():
    """PolynomialCrankMotion.quintic through (ω, α, dα/dt) at both ends of a speed that is itself quintic
    in time (summed here with numpy's polyval) is that speed, its angle the integral; its Taylor
    coefficients are the speed's derivatives at the start (c_n n!), which harness.coupling's
    quintic_derivatives hands over; from_speed_derivatives of five orders is the same motion."""
    from harness.coupling import quintic_derivatives

    h, t0 = 1e-3, 0.2
    m = PolynomialCrankMotion.quintic(t0, 0.5, h, _quintic_at(0.0), _quintic_at(h))
    for s in (0.0, 0.3e-3, 0.7e-3, h):
        _, w, al = m.state(t0 + s)
        assert (w, al) == (pytest.approx(_quintic_at(s)[0], rel=1e-12), pytest.approx(_quintic_at(s)[1], rel=1e-8))
    angle = 0.5 + np.polynomial.polynomial.polyval(h, np.concatenate(([0.0], _QUINTIC / np.arange(1, 7))))
    assert m.state(t0 + h)[0] == pytest.approx(angle, rel=1e-14)
    taylor = _QUINTIC[1:] * np.array([math.factorial(n) for n in range(1, 6)])
    d = quintic_derivatives(h, _quintic_at(0.0), _quintic_at(h))
    np.testing.assert_allclose(d, taylor, rtol=1e-8)
    np.testing.assert_allclose((m.alpha, m.jerk, m.jerk_rate, m.crackle, m.pop), taylor, rtol=1e-8)
    same = PolynomialCrankMotion.from_speed_derivatives(t0, 0.5, _QUINTIC[0], d)
    assert same == m
    with pytest.raises(ValueError, match="orders 1 to 5 only, got 6"):
        PolynomialCrankMotion.from_speed_derivatives(t0, 0.5, 20.0, (1.0,) * 6)
    with pytest.raises(ValueError, match=r"crank motion pop must be a finite number, got nan"):
        PolynomialCrankMotion(0.0, 0.0, W200, 0.0, pop=math.nan)


def test_fmu_quintic_input_derivatives_are_the_callable_quintic_motion(open_fmu, fmu_paths, fmu_dir):
    """ElasticLinkage handed der(crank_speed) of orders 1 to 5 (the quintic Hermite's Taylor coefficients)
    over 1 ms communication steps in 4 internal substeps equals the FMU's own model stepped in Python on the
    same quintic motion as a callable (harness.cosim_studies._SpeedPolynomial: coefficients from a linear
    solve, evaluated by numpy; the model's Python path, not the compiled crank motion): every output to
    1e-9 of its size after 3 steps; the crank angle is the polynomial's integral."""
    from harness.cosim_studies import _SpeedPolynomial, _linkage_model
    from harness.coupling import quintic_derivatives

    model, integrator, _ = _linkage_model(fmu_dir)
    ends = [(W200 + 0.4 * k, 300.0 - 80.0 * k, 2e5 * (-1) ** k) for k in range(4)]
    out = ("crank_angle", "coupler_mid_strain", "rocker_mid_strain", "crank_torque", "crank_torque_mean")
    inst = open_fmu(fmu_paths["ElasticLinkage"])
    assert inst.initialize(internal_step=2.5e-4, crank_speed=W200) == 0
    z = model.quasi_static_state(0.0, CrankMotion(0.0, 0.0, W200, 0.0))
    theta = 0.0
    for k in range(3):
        t, h = k * 1e-3, 1e-3
        assert inst.set(crank_speed=ends[k][0]) == 0
        assert _set_derivatives(inst, (1, 2, 3, 4, 5), quintic_derivatives(h, ends[k], ends[k + 1])) == 0
        assert inst.step(t, h) == 0, inst.messages
        m = _SpeedPolynomial.quintic_hermite(t, theta, h, ends[k], ends[k + 1])
        work = 0.0
        for j in range(4):
            step, mean, _ = integrator.step_with_torque(z, t + j * 2.5e-4, 2.5e-4, m)
            z, work = step.z, work + mean * 2.5e-4
        theta = m.state(t + h)[0]
    got = dict(zip(out, inst.get(*out)))
    want = {**model.outputs(3e-3, z, m), "crank_torque_mean": work / 1e-3}
    for name in out:
        assert got[name] == pytest.approx(want[name], rel=1e-9, abs=1e-9 * abs(want[name]) + 1e-15), name


def _rates(inst, names):
    from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference

    n = len(names)
    vr = (fmi2ValueReference * n)(*[inst.variables[x].valueReference for x in names])
    buf = (fmi2Real * n)()
    status = inst.call("fmi2GetRealOutputDerivatives", vr, n, (fmi2Integer * n)(*[1] * n), buf)
    return status, list(buf)


@pytest.mark.parametrize("condense, deltas, tol", [(None, (2e-6, 1e-6), 1e-5), (0.0, (5e-7, 2.5e-7), 5e-4)])
def test_fmu_output_rates_are_the_slopes_of_a_refined_run(open_fmu, fmu_paths, condense, deltas, tol):
    """fmi2GetRealOutputDerivatives (order 1) of ElasticLinkage after quintic steps of the run-up kind (the
    speed rising towards 200 rpm with a 600 Hz ripple): the slope of each output over a refined run of the
    FMU itself from that state, the crank motion of the last step continued (its Taylor polynomial there),
    taken by the second-order forward difference (−3 y0 + 4 y(δ) − y(2 δ)) / (2 δ): its error falls at second
    order in δ (ratio 3 to 5 from δ to δ/2, measured 3.5–4.0); at the FMU's default condensation (the
    condensed coordinates set from the slow ones) below 1e-5 of the rate at δ = 1 µs (measured at most
    7.2e-6, the torque's 4.2e-6); not condensed (the links' axial modes at 8–27 kHz in the state) below
    5e-4 at 0.25 µs (measured at most 1.6e-4, the torque's 2.0e-5). The crank angle's is the speed,
    exactly."""
    from harness.coupling import quintic_derivatives

    def speed(t):   # (ω, α, dα/dt)
        e, f = math.exp(-t / 0.01), 2 * math.pi * 600
        return (W200 * (1 - e) + 0.3 * math.sin(f * t), W200 / 0.01 * e + 0.3 * f * math.cos(f * t),
                -W200 / 1e-4 * e - 0.3 * f * f * math.sin(f * t))
    names = ["crank_torque", "coupler_mid_strain", "rocker_mid_strain", "coupler_mid_deflection", "rocker_angle"]
    inst = open_fmu(fmu_paths["ElasticLinkage"])
    settings = {} if condense is None else {"condensation_frequency": condense}
    assert inst.initialize(internal_step=2.5e-4, **settings) == 0
    h = 1e-3
    for k in range(12):
        assert inst.set(crank_speed=speed(k * h)[0]) == 0
        assert _set_derivatives(inst, (1, 2, 3, 4, 5), quintic_derivatives(h, speed(k * h), speed(k * h + h))) == 0
        assert inst.step(k * h, h) == 0
    t = 12 * h
    status, rate = _rates(inst, names + ["crank_angle"])
    assert status == 0
    last = PolynomialCrankMotion.quintic(t - h, 0.0, h, speed(t - h), speed(t))
    assert rate[-1] == pytest.approx(speed(t)[0], rel=1e-12)   # the Hermite's end value: the motion's speed
    c = (last.omega0, last.alpha, last.jerk, last.jerk_rate, last.crackle, last.pop)   # the speed's derivatives
    taylor = [sum(c[j] * h ** (j - n) / math.factorial(j - n) for j in range(n, 6)) for n in range(6)]   # at t
    y0 = np.array(inst.get(*names))
    state = inst.fmu.getFMUstate()
    errors = []
    for delta in deltas:
        ys = []
        for m in (1, 2):
            inst.fmu.setFMUstate(state)
            assert inst.set(crank_speed=taylor[0]) == 0
            assert _set_derivatives(inst, (1, 2, 3, 4, 5), taylor[1:]) == 0
            assert inst.step(t, m * delta) == 0
            ys.append(np.array(inst.get(*names)))
        slope = (-3 * y0 + 4 * ys[0] - ys[1]) / (2 * delta)
        errors.append(np.abs(slope - rate[:-1]) / np.abs(rate[:-1]))
    inst.fmu.freeFMUstate(state)
    assert np.all(errors[1] < tol), errors
    ratio = errors[0] / errors[1]
    assert np.all((ratio > 3) & (ratio < 5)), ratio


@pytest.mark.parametrize("name, order, expect", [
    ("crank_torque_mean", 1, "output crank_torque_mean has no time derivative: a mean over the communication step"),
    ("crank_torque", 2, "output crank_torque: derivative order must be in [1] (maxOutputDerivativeOrder = 1), got 2"),
    ("crank_speed", 1, "valueReference 0 (input crank_speed) is no output: fmi2GetRealOutputDerivatives gives the "
                       "derivatives of coupler_mid_strain"),
])
def test_fmu_refuses_an_output_derivative_it_cannot_give(open_fmu, fmu_paths, name, order, expect):
    """A derivative of the step mean, of an order above 1 or of no output is refused with fmi2Error naming
    it, before fmi2ExitInitializationMode too; the instance steps on as before."""
    from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference

    inst = open_fmu(fmu_paths["ElasticLinkage"])
    vr = (fmi2ValueReference * 1)(inst.variables[name].valueReference)
    buf = (fmi2Real * 1)()
    assert inst.setup() == 0 and inst.enter_initialization() == 0
    assert inst.call("fmi2GetRealOutputDerivatives", vr, 1, (fmi2Integer * 1)(1), buf) == 3
    assert "allowed after fmi2ExitInitializationMode" in last_message(inst, 3)
    assert inst.exit_initialization() == 0
    assert inst.call("fmi2GetRealOutputDerivatives", vr, 1, (fmi2Integer * 1)(order), buf) == 3
    assert expect in last_message(inst, 3)
    assert inst.step(0.0, 1e-3) == 0
    assert _rates(inst, ["crank_torque"])[0] == 0


# ----------------------------------------------------------------------------- the model-level study

@pytest.fixture(scope="module")
def runup_reference(fmu_dir):
    """The monolithic reference of the motor as specified over the first 20 ms of the run-up from rest
    (where the crank reaches 200 rpm and the drive and the lumped mass vibrate at 415–810 Hz), 0.1 ms
    grid, Radau rtol 1e-6, atol ×100 (at rtol 1e-8, atol ×1 every figure below is the same to three
    digits): (motor parameters, reference rows)."""
    from harness.monolithic import simulate_monolithic
    from harness.motor_linkage import motor_physics

    motor = replace(motor_physics(fmu_dir), flywheel_inertia=0.0)
    return motor, simulate_monolithic(0.02, 1e-4 * np.arange(201), motor=motor, rtol=1e-6, atol_scale=100.0)


@pytest.fixture(scope="module")
def coupled_runup(fmu_dir, runup_reference):
    """The FMUs coupled by IQN-ILS over the same 20 ms, the crank speed handed linear ("linear") or as the
    cubic Hermite through ω and the motor's α under the linkage's instantaneous torque at both points
    ("hermite", harness.motor_linkage.crank_motion_coupling) or the quintic through dα/dt too ("quintic"),
    at 0.5 and 1 ms with the linkage's own step (None) or internal substeps: {(crank motion, h, substeps):
    (run-up errors, coupling summary)}."""
    from harness.coupling import CouplingMaster
    from harness.cosim_studies import window_errors
    from harness.motor_linkage import cosimulate, crank_motion_coupling

    _, ref = runup_reference
    out = {}
    for h, cases in ((1e-3, (("linear", 1), ("hermite", 1), ("hermite", 4), ("quintic", 4))),
                     (5e-4, (("linear", 1), ("hermite", 2), ("hermite", 4), ("hermite", 8), ("quintic", 4)))):
        for motion, n in cases:
            params = {"motor.flywheel_inertia": 0.0}
            if n > 1:
                params["linkage.internal_step"] = h / n
            run, summary = cosimulate(fmu_dir, h, 0.02, "iqn-ils", parameters=params, summary=True,
                                      master=CouplingMaster, coupling=crank_motion_coupling(motion))
            rows = ref[np.rint(run["time"] / 1e-4).astype(int)]
            out[(motion, h, n)] = (window_errors(run, rows, 0.0, 0.02), summary)
    return out


def test_coupled_cubic_crank_speed_with_substeps_halves_the_runup_error(coupled_runup):
    """The FMU chain (DcMotor's speed derivative under the instantaneous torque, ElasticLinkage's input
    derivatives of orders 1 to 3 in internal substeps, the master's Hermite interpolation) against the
    linear speed, run-up torque RMS error relative to the reference's over the first 20 ms, every step
    converged:

    - at the linkage's own step the cubic gains nothing (measured 32.7 % against 30.3 % at 1 ms);
    - at 1 ms with substeps of h/4 half the linear error (15.5 %), the strains too (coupler 4.5 against
      8.6 %, rocker 2.9 against 7.8 %);
    - at 0.5 ms the error falls with the substeps, h/2, h/4, h/8: 5.5, 3.6, 2.9 % against the linear
      8.4 % (towards the cubic's own floor: a cubic over the step cannot carry the 415–810 Hz drive
      vibration, which is why 1 ms stays far above 0.1 %)."""
    e = {k: v[0] for k, v in coupled_runup.items()}
    for _, summary in coupled_runup.values():
        assert summary["unconverged_steps"] == 0
    T = {k: v["torque_rms"] for k, v in e.items()}
    assert T[("hermite", 1e-3, 1)] > 0.9 * T[("linear", 1e-3, 1)]
    assert T[("hermite", 1e-3, 4)] < 0.6 * T[("linear", 1e-3, 1)]
    for strain in ("coupler_strain_rms", "rocker_strain_rms"):
        assert e[("hermite", 1e-3, 4)][strain] < 0.7 * e[("linear", 1e-3, 1)][strain], strain
    assert T[("hermite", 5e-4, 8)] < T[("hermite", 5e-4, 4)] < T[("hermite", 5e-4, 2)] < 0.7 * T[("linear", 5e-4, 1)]
    assert T[("hermite", 5e-4, 4)] < 0.5 * T[("linear", 5e-4, 1)]



def test_coupled_quintic_crank_speed_is_closer_than_the_cubic(coupled_runup):
    """The quintic Hermite crank speed through ω, α and dα/dt at both points (dα/dt the motor's under the
    linkage's instantaneous torque and its rate, fmi2GetRealOutputDerivatives of both FMUs), in substeps of
    h/4, against the cubic in the same substeps over the first 20 ms, every step converged: at 1 ms the
    torque error at most 0.65 of the cubic's (measured 8.45 against 15.5 %), at 0.5 ms at most half
    (1.28 against 3.57 %); the strains closer too (1 ms: coupler 3.06 against 4.53 %, rocker 1.58 against
    2.89 %)."""
    e = {k: v[0] for k, v in coupled_runup.items()}
    T = {k: v["torque_rms"] for k, v in e.items()}
    assert T[("quintic", 1e-3, 4)] < 0.65 * T[("hermite", 1e-3, 4)]
    assert T[("quintic", 5e-4, 4)] < 0.5 * T[("hermite", 5e-4, 4)]
    for h in (1e-3, 5e-4):
        for strain in ("coupler_strain_rms", "rocker_strain_rms"):
            assert e[("quintic", h, 4)][strain] < e[("hermite", h, 4)][strain], (h, strain)

@pytest.fixture(scope="module")
def hold_study(fmu_dir, runup_reference):
    """crank_hold_study over the first 20 ms of the run-up from rest (runup_reference) at 0.5 and 1 ms,
    the linkage's own step and substeps of h/4 (and h/2, h/8 at 0.5 ms)."""
    from harness.cosim_studies import crank_hold_study

    motor, ref = runup_reference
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


def test_polynomial_load_experiment_with_the_midpoint_load_is_the_linkage_step(fmu_dir):
    """harness.cosim_studies._PolynomialLoadStep (the experiment of a load polynomial in time within the step,
    scipy's expm of the augmented system): with the load held at its midpoint it is the FMU's own step
    (ReducedIntegrator, compiled) to the passes' tolerance; with the load linear or quadratic in time it
    differs from it by the load's change within the step (over 1 ms of a crank speeding up at 2000 rad/s²
    more than 1e-3 of the state)."""
    from harness.cosim_studies import _PolynomialLoadStep, _linkage_model

    model, integrator, _ = _linkage_model(fmu_dir)
    z0 = model.quasi_static_state(0.0, CrankMotion(0.0, 0.3, 10.0, 2000.0))
    m = CrankMotion(0.0, 0.3, 10.0, 2000.0)
    ref = integrator.step(z0, 0.0, 1e-3, m)
    mid = _PolynomialLoadStep(integrator, "midpoint").step(z0, 0.0, 1e-3, m)
    assert ref.converged and mid.converged
    scale = np.max(np.abs(ref.z))
    assert np.max(np.abs(mid.z - ref.z)) <= 1e-7 * scale
    for load in ("linear", "quadratic"):
        other = _PolynomialLoadStep(integrator, load).step(z0, 0.0, 1e-3, m)
        assert other.converged and np.max(np.abs(other.z - ref.z)) > 1e-3 * scale, load


def test_fmu_output_rates_after_initialization_a_refused_step_and_a_restored_state(open_fmu, fmu_paths):
    """The output rates are those of the FMU's current state: finite right after initialization (the
    initial state, at constant speed), unchanged by a refused doStep (the step never happened), and after
    fmi2SetFMUstate bit for bit those of the state when it was saved."""
    names = ["crank_torque", "coupler_mid_strain", "rocker_mid_strain", "coupler_mid_deflection"]
    inst = open_fmu(fmu_paths["ElasticLinkage"])
    assert inst.initialize(crank_speed=0.5 * W200) == 0
    status, first = _rates(inst, names)
    assert status == 0 and np.all(np.isfinite(first)), first
    h = 1e-3
    for k in range(5):
        assert inst.set(crank_speed=0.5 * W200 + 1.0 * k) == 0 and inst.step(k * h, h) == 0
    status, saved = _rates(inst, names)
    assert status == 0 and saved != first
    state = inst.fmu.getFMUstate()
    try:
        assert inst.step(1.0, h) != 0          # not the FMU's time: refused
        assert _rates(inst, names) == (0, saved)
        for k in range(5, 8):
            assert inst.set(crank_speed=0.5 * W200 + 1.0 * k) == 0 and inst.step(k * h, h) == 0
        assert _rates(inst, names)[1] != saved
        assert inst.call(inst.fmu.setFMUstate, state) == 0
        assert _rates(inst, names) == (0, saved)
    finally:
        inst.fmu.freeFMUstate(state)
