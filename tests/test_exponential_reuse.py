"""The reuse of the matrix exponential across internal steps (ReducedIntegrator(exponential_reuse=tau), the
ElasticLinkage parameter exponential_reuse_tolerance): tau = 0 is the step without it; with tau > 0 the
error against the step without reuse falls as tau falls, the compiled step agrees with its Python
reference, and the FMU state (get/set, the rollback of a refused step) continues bit for bit, since it
carries the kept exponential's key. Its accuracy against the converged model: docs/performance.md."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from linkdamp.fourbar import FourBarParameters
from linkdamp.fourbar import kernel as K
from linkdamp.fourbar.reduced import EXPONENTIAL_REUSE_MAX, ReducedFourBarModel, ReducedIntegrator
from linkdamp.kinematics import CrankMotion

from fmu_tools import initialized_slave, slave_module

SPEED = 200.0 * 2.0 * math.pi / 60.0

compiled_only = pytest.mark.skipif(K.load_library() is None, reason="no compiled kernel (no C compiler?)")


def speed_at(t: float) -> float:
    """Crank speed [rad/s]: 150 rpm rising by a quintic to 200 rpm over 0.1 s, then constant."""
    s = min(t / 0.1, 1.0)
    return SPEED * (0.75 + 0.25 * s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s))


def run(tau: float, steps: int, kernel=None, condense_above=1000.0, params=None, dt: float = 1e-3,
        host_grid: bool = False):
    """The reduced linkage stepped as the FMU does (step_with_torque, the speed's backward slope): the states
    (steps, 2 r), the outputs [coupler strain, rocker strain, crank torque] and step-mean torques, the
    integrator. host_grid: the step from t_k = 0.1 + k dt to t_(k+1), as a host computes it (fmpy:
    t_(k+1) - t_k, which varies in its last bits), else dt itself."""
    model = ReducedFourBarModel(params or FourBarParameters(), 16, kernel=kernel, condense_above=condense_above)
    integ = ReducedIntegrator(model, iteration="forcing", tol=1e-8, exponential_reuse=tau)
    z = model.quasi_static_state(0.0, CrankMotion(0.0, 0.0, speed_at(0.0), 0.0))
    theta, prev = 0.0, speed_at(0.0)
    Z, out = np.empty((steps, z.size)), np.empty((steps, 4))
    for k in range(steps):
        t = k * dt
        h = ((0.1 + (k + 1) * dt) - (0.1 + k * dt)) if host_grid else dt
        w = speed_at(t)
        alpha = (w - prev) / dt
        motion = CrankMotion(t, theta, w, alpha)
        step, mean, _ = integ.step_with_torque(z, t, h, motion)
        assert step.converged, step.message
        z = Z[k] = step.z
        o = model.outputs(t + dt, z, motion)
        out[k] = o["coupler_mid_strain"], o["rocker_mid_strain"], o["crank_torque"], mean
        theta += w * dt + 0.5 * alpha * dt * dt
        prev = w
    return Z, out, integ


def test_tolerance_zero_takes_a_new_exponential_every_step_and_keeps_no_key():
    """tau = 0 (the default): the integrator keeps no key (the compiled step gets none), every step computes
    its exponential, and the results are those of the integrator built without the argument, bit for bit."""
    Z0, out0, i0 = run(0.0, 60)
    assert i0._keys is None and i0.kept_exponential() is None
    assert i0.exponentials == 60
    model = ReducedFourBarModel(FourBarParameters(), 16, condense_above=1000.0)
    plain = ReducedIntegrator(model, iteration="forcing", tol=1e-8)
    z = model.quasi_static_state(0.0, CrankMotion(0.0, 0.0, speed_at(0.0), 0.0))
    theta, prev = 0.0, speed_at(0.0)
    for k in range(60):
        w = speed_at(k * 1e-3)
        motion = CrankMotion(k * 1e-3, theta, w, (w - prev) / 1e-3)
        z = plain.step_with_torque(z, k * 1e-3, 1e-3, motion)[0].z
        assert np.array_equal(z, Z0[k]), k
        theta += w * 1e-3 + 0.5 * motion.alpha * 1e-6
        prev = w


def test_the_error_against_the_step_without_reuse_falls_with_the_tolerance():
    """Over a speed change and steady running (0.3 s at 1 ms), the largest difference from the step
    without reuse (tau = 0) of the strains and the crank torque, relative to their largest magnitude,
    falls as tau falls, with an observed order of at least 0.5 in tau for each factor 4, and stays within
    1 % even at tau = 0.04; a larger tau takes fewer exponentials."""
    _, ref, i0 = run(0.0, 300)
    scale = np.abs(ref).max(axis=0)
    errors, exps = [], []
    for tau in (0.04, 0.01, 0.0025):
        _, out, integ = run(tau, 300)
        errors.append(float((np.abs(out - ref).max(axis=0) / scale)[:3].max()))
        exps.append(integ.exponentials)
    assert exps[0] < exps[1] < exps[2] < i0.exponentials, exps
    assert 0.0 < errors[2] < errors[1] < errors[0] < 1e-2, errors
    orders = [math.log(errors[i] / errors[i + 1]) / math.log(4.0) for i in range(2)]
    assert min(orders) >= 0.5, (orders, errors)


@compiled_only
@pytest.mark.parametrize("case", ["condensed, parabolic law", "not condensed, constant loss factor"])
def test_the_compiled_step_agrees_with_its_python_reference_with_reuse(case):
    """tau = 1e-2: the compiled step (its own key, Gamma formed, the defect's response) and the Python step
    (kernel=False) run each on its own: the same exponentials, states within 1e-12 of their largest
    magnitude and outputs within 1e-12. With a constant loss factor the step is linear: with a reused
    exponential it iterates too."""
    if case.startswith("condensed"):
        kw, steps = dict(condense_above=1000.0), 200
    else:
        kw, steps = dict(condense_above=None, params=FourBarParameters(damping_model=0)), 80
    Zc, oc, ic = run(1e-2, steps, kernel=True, **kw)
    Zp, op, ip = run(1e-2, steps, kernel=False, **kw)
    assert ic._compiled is not None and ip._compiled is None
    assert ic.exponentials == ip.exponentials < steps
    assert np.abs(Zc - Zp).max() <= 1e-12 * np.abs(Zp).max()
    assert (np.abs(oc - op).max(axis=0) <= 1e-12 * np.abs(op).max(axis=0)).all()


def test_a_step_varying_in_its_last_bits_is_the_same_step():
    """A host's communication step t_(k+1) - t_k (here t_k = 0.1 + k 1 ms, steps differing by up to some 1e-16 s)
    takes the kept exponential as the constant step does: the same exponentials, and states within 1e-12 of
    their largest magnitude (the kept dt_k's exponential for a step 1e-13 relative longer or shorter)."""
    steps = [(0.1 + (k + 1) * 1e-3) - (0.1 + k * 1e-3) for k in range(200)]
    assert len(set(steps)) > 1
    Z, _, i = run(1e-2, 200)
    Zh, _, ih = run(1e-2, 200, host_grid=True)
    Zp, _, ip = run(1e-2, 200, host_grid=True, kernel=False)
    assert ih.exponentials == i.exponentials == ip.exponentials < 100
    assert np.abs(Zh - Z).max() <= 1e-12 * np.abs(Z).max()
    assert np.abs(Zh - Zp).max() <= 1e-12 * np.abs(Zp).max()


def test_the_parameter_is_refused_outside_its_range_naming_it():
    """ReducedIntegrator(exponential_reuse=...) refuses a value outside [0, EXPONENTIAL_REUSE_MAX], a
    non-number, and tau > 0 with the paper's iteration (a new exponential in every pass); the FMU refuses
    exponential_reuse_tolerance outside its range at initialization with the parameter, range and value."""
    model = ReducedFourBarModel(FourBarParameters(), 16)
    for bad in (-1e-3, 0.2, math.nan, True, "0.01"):
        with pytest.raises(ValueError, match=r"exponential_reuse must be in \[0, 0.1\] \[1\], got"):
            ReducedIntegrator(model, iteration="forcing", exponential_reuse=bad)
    with pytest.raises(ValueError, match="needs iteration='forcing'"):
        ReducedIntegrator(model, iteration="exponential", exponential_reuse=1e-2)
    assert EXPONENTIAL_REUSE_MAX == 0.1
    module = _module()
    for bad in (-1e-3, 0.2, math.nan):
        with pytest.raises(Exception, match=r"exponential_reuse_tolerance must be in \[0.0, 0.1\] \[1\], got "
                                            + ("nan" if bad != bad else repr(bad))):
            _slave(module, exponential_reuse_tolerance=bad)
    slave = _slave(module, exponential_reuse_tolerance=0.1)   # the range's top is taken
    assert slave.do_step(0.0, 1e-3)


# ------------------------------------------------------------------ the FMU state
def _module():
    return slave_module("_elastic_linkage_reuse")


def _slave(module, **params):
    return initialized_slave(module, "reuse", crank_speed=speed_at(0.0), **params)


def _steps(slave, k0: int, k1: int, record: list):
    for k in range(k0, k1):
        slave.crank_speed = speed_at(k * 1e-3)
        assert slave.do_step(k * 1e-3, 1e-3)
        record.append(tuple(getattr(slave, v.name) for v in slave.table.outputs))


@pytest.mark.parametrize("model", [{}, dict(reduced_basis_size=8, condensation_frequency=0.0, damping_model=2)],
                         ids=["default model", "r = 8, not condensed, exponential law"])
def test_fmu_state_and_rollback_continue_bit_for_bit_with_reuse(model):
    """exponential_reuse_tolerance 1e-2: the FMU state carries the kept exponential's key (with the balancing
    it was made with: a new instance balances from its own first step), so that
    - a state taken at step 60, then 40 steps on another input, then the state set again and the run
      redone gives every output of the uninterrupted run bit for bit, in the same instance and in a new
      one from the serialized (JSON) state, which computes the kept exponential again;
    - a refused step (rolled back) leaves the key: the run continues as if it had not been tried;
    - do_step's lean path and the general path give the same outputs."""
    module = _module()
    ref = []
    a = _slave(module, exponential_reuse_tolerance=1e-2, **model)
    _steps(a, 0, 150, ref)
    assert a.model.integrator.exponentials < 100            # the reuse is on
    assert "exponential" in a.model_state()
    b, got = _slave(module, exponential_reuse_tolerance=1e-2, **model), []
    _steps(b, 0, 60, got)
    state = b._get_fmu_state()
    serialized = json.dumps(state)
    for k in range(60, 100):                                # another input: other exponentials kept
        b.crank_speed = 0.8 * speed_at(k * 1e-3)
        assert b.do_step(k * 1e-3, 1e-3)
    b._set_fmu_state(state)
    redo = got[:60]
    _steps(b, 60, 150, redo)
    assert redo == ref
    c, fresh = _slave(module, exponential_reuse_tolerance=1e-2, **model), ref[:60]
    c._set_fmu_state(json.loads(serialized))
    _steps(c, 60, 150, fresh)
    assert fresh == ref
    # a refused step at 80 (after the step's work: update_outputs fails), then on as before
    d, rolled = _slave(module, exponential_reuse_tolerance=1e-2, **model), []
    _steps(d, 0, 80, rolled)
    original = d.update_outputs

    def failing():
        original()
        raise RuntimeError("refused after the step's work")

    d.update_outputs, d.lean_step = failing, False
    d.crank_speed = 0.5 * speed_at(80e-3)
    with pytest.raises(Exception, match="refused after the step's work"):
        d.do_step(80e-3, 1e-3)
    d.update_outputs, d.lean_step = original, True
    _steps(d, 80, 150, rolled)
    assert rolled == ref
    general, out = _slave(module, exponential_reuse_tolerance=1e-2, **model), []
    general.lean_step = False
    _steps(general, 0, 150, out)
    assert out == ref


def test_a_state_with_a_malformed_key_is_refused_naming_it():
    """check_model_state refuses an "exponential" entry that is not [dt > 0, F finite of the step's size]."""
    module = _module()
    slave = _slave(module, exponential_reuse_tolerance=1e-2)
    _steps(slave, 0, 3, [])
    state = slave.model_state()
    dt, F, s = state["exponential"]
    run = slave.model
    for bad, match in (([dt, F], "exponential must be"), ([-dt, F, s], "dt must be > 0"),
                       ([dt, F[:-1], s], "state matrix F must have shape"),
                       ([dt, np.full_like(F, np.nan), s], "state matrix F must be finite"),
                       ([dt, F, [-x for x in s]], "balancing s must be > 0")):
        with pytest.raises(ValueError, match=match):
            slave.check_model_state(run, dict(state, exponential=bad), run.t)


@compiled_only
def test_a_reuse_that_does_not_converge_is_taken_again_with_the_steps_own_exponential(monkeypatch):
    """At tau = 0.1 the reused steps' defect iteration needs more passes than a step with its own exponential:
    with max_passes 4 (the steps' own need 4 or fewer here) such a step is taken again with its own
    exponential instead of being refused, compiled and in Python alike, and the run stays within its
    tolerance's reach of the run without reuse."""
    orig = ReducedIntegrator.__init__

    def four_passes(self, *args, **kwargs):
        orig(self, *args, **{**kwargs, "max_passes": 4})

    monkeypatch.setattr(ReducedIntegrator, "__init__", four_passes)
    Z0, out0, integ0 = run(0.0, 150)                  # run() asserts every step converged
    runs = [run(0.1, 150, kernel=kernel) for kernel in (None, False)]
    for Z, out, integ in runs:
        assert 0 < integ.exponentials < integ0.exponentials     # reused where it converged, retaken elsewhere
        assert np.all(np.abs(out - out0).max(axis=0) <= 1e-3 * np.abs(out0).max(axis=0))
    np.testing.assert_allclose(runs[0][0], runs[1][0], rtol=0, atol=1e-12 * np.abs(runs[1][0]).max())


def test_a_malformed_key_given_to_the_integrator_is_refused_naming_the_field():
    """ReducedIntegrator.set_kept_exponential (direct library use) refuses a key that is not one of
    kept_exponential's with a message naming the field and what it must be, and keeps the key it had."""
    _, _, integ = run(7e-3, 3, kernel=False)
    good = integ.kept_exponential()
    dt, F, s = good
    n2 = len(F)
    bad_keys = [
        ((dt, F), "expected [dt, F"),
        ((dt, [row[:-1] for row in F], s), "F must be square"),
        ((dt, [row + [0.0] for row in F] + [[0.0] * (n2 + 1)], s + [1.0]), "F must be square of an even size"),
        ((dt, F, s[:-1]), f"the balancing s must have {n2} entries"),
        ((0.0, F, s), "dt must be finite and > 0"),
        ((math.nan, F, s), "dt must be finite and > 0"),
        ((dt, [[math.inf] * n2] + F[1:], s), "F must be finite"),
        ((dt, F, [-1.0] + s[1:]), "the balancing s must be finite and > 0"),
    ]
    for key, expect in bad_keys:
        with pytest.raises(ValueError, match=expect.replace("[", r"\[")):
            integ.set_kept_exponential(key)
        assert integ.kept_exponential() == good
    integ.set_kept_exponential(good)
    assert integ.kept_exponential() == good
