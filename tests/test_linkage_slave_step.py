"""The ElasticLinkage slave's per-step shortcuts (in this process, no FMU): each gives exactly what the
general computation it replaces gives, and a refused step still leaves the slave as it was."""
import math
import random

import numpy as np

from fmu_tools import initialized_slave, slave_module


def _module():
    return slave_module("_elastic_linkage_slave_step")


def _slave(module, **params):
    return initialized_slave(module, "step", **params)


def test_history_thinning_drops_the_interior_sample_with_the_closest_neighbours():
    """record keeps at most HISTORY_MAX samples: the one dropped is, by the definition, the interior
    sample outside the newest HISTORY_RECENT whose neighbours are closest, the oldest of equal gaps
    (irregular steps, with ties on a regular grid)."""
    module = _module()
    rng = random.Random(7)
    for grid in ("irregular", "regular"):
        history, t = [[0.0, 0.0]], 0.0
        for k in range(300):
            h = 1e-3 if grid == "regular" else rng.choice((1e-6, 1e-4, 1e-3, 2e-3, 5e-3))
            t += h
            expected = [list(s) for s in history] + [[t, float(k)]]
            if len(expected) > module.HISTORY_MAX:
                n = len(expected)
                best = None
                for i in range(1, n - module.HISTORY_RECENT):
                    gap = expected[i + 1][0] - expected[i - 1][0]
                    if best is None or gap < best[0]:
                        best = (gap, i)
                del expected[best[1]]
            module.record(history, t, float(k))
            assert history == expected, (grid, k)
        assert len(history) == module.HISTORY_MAX and history[0] == [0.0, 0.0]


def test_the_warning_amplitude_is_the_rocker_strain_amplitude_of_the_state():
    """step_warnings reads the rocker's strain amplitude from the geometry the outputs computed:
    equal, bit for bit, to ReducedFourBarModel.rocker_strain_amplitude at the same state, along a
    run with a changing crank speed."""
    module = _module()
    slave = _slave(module)
    run, w0 = slave.model, slave.crank_speed
    for k in range(40):
        t = k * 1e-3
        slave.crank_speed = w0 * (1.0 + 0.05 * math.sin(40.0 * t))
        assert slave.do_step(t, 1e-3)
        theta = run.motion.state(run.t)[0]
        direct = run.model.rocker_strain_amplitude(theta, run.z, "instantaneous")
        assert direct > 0.0
        assert run.model.rocker_strain_amplitude_at(run.t, run.z, run.motion) == direct


def test_a_refused_step_restores_the_state_from_the_rollback_snapshot_exactly():
    """The rollback snapshot (no deep copy) after a full history: a step refused in the middle of
    the model's work leaves the physics' state, the history and the outputs as they were."""
    module = _module()
    slave = _slave(module)
    for k in range(80):            # more steps than HISTORY_MAX: the history is thinned
        slave.crank_speed = 20.0 + 0.1 * k
        assert slave.do_step(k * 1e-3, 1e-3)
    before = slave.model_state()
    outputs = {v.name: getattr(slave, v.name) for v in slave.table.outputs}
    original = slave.update_outputs

    def failing():
        original()
        raise RuntimeError("refused after the state moved on")

    slave.update_outputs = failing
    slave.lean_step = False   # update_outputs is the general path's (the lean path's refusals: test_the_lean_step_*)
    slave.crank_speed = 25.0
    try:
        slave.do_step(80e-3, 1e-3)
    except Exception as e:     # the slave's SlaveError
        assert "refused after the state moved on" in str(e)
    else:
        raise AssertionError("the step was not refused")
    after = slave.model_state()
    assert np.array_equal(after["z"], before["z"])
    assert {k: v for k, v in after.items() if k != "z"} == {k: v for k, v in before.items() if k != "z"}
    assert {v.name: getattr(slave, v.name) for v in slave.table.outputs} == outputs


def test_the_amplitude_bound_never_hides_a_warning_and_the_warning_comes_at_the_same_step():
    """step_warnings skips the exact rocker strain amplitude when _AmplitudeBound says it is within the
    top of Table 1's range, from its own evaluation or from the compiled kernel's (computed with the
    step's outputs). Along a ramp whose amplitude crosses that top (45 rad/s over 0.5 s), at every step:
    each refuses any limit below the exact amplitude (rocker_strain_amplitude, the crank kinematics
    again) and accepts one 1e-5 of that top above it (it decides, not just defers); the table1 warning is
    logged at the first step whose exact amplitude is above the range, with that value."""
    module = _module()
    slave = _slave(module, crank_speed=0.0)
    logs = []
    slave.log = lambda message, status=None, **kw: logs.append((slave._time, message))
    run, hi = slave.model, module.TABLE1_STRAIN_RANGE[1]
    bound = run.bound
    first, compiled = None, 0
    for k in range(560):
        t = k * 1e-3
        slave.crank_speed = 45.0 * min(1.0, t / 0.5)
        assert slave.do_step(t, 1e-3)
        exact = run.model.rocker_strain_amplitude(run.motion.state(run.t)[0], run.z, "instantaneous")
        below = float(np.nextafter(exact, 0.0))
        if k > 0:
            assert not bound.at_most(run.z, slave.rocker_angle, below), k
            assert bound.at_most(run.z, slave.rocker_angle, exact + 1e-5 * hi), k
        if run.extra is not None:
            compiled += 1
            amp, q_norm = run.extra[11], run.extra[12]
            assert not bound.estimate_at_most(amp, q_norm, below), k
            assert bound.estimate_at_most(amp, q_norm, exact + 1e-5 * hi), k
        if first is None and exact > hi:
            first = (run.t, f"{exact:.4g}")
    assert first is not None and first[0] > 0.1     # crossed during the ramp, not at the start
    assert compiled >= 500 or slave.model.model._kernel is None
    table1 = [(t, m) for t, m in logs if "Table 1" in m]
    assert len(table1) == 1 and table1[0][0] == first[0] and f"amplitude {first[1]} [1]" in table1[0][1]


def test_the_kept_history_keeps_the_samples_of_record():
    """KeptHistory.record (the slave's per-step record: the sample dropped from a full history found from
    the smallest gap of the older candidates and the gap of the second newest, kept between records) leaves the
    same samples as record at every step, and what it keeps of a full history are those gaps and the smallest's
    first place: irregular steps, a regular grid (ties), samples replaced at the same time, a history restored
    full; the newest candidate dropped without a search on the regular grid."""
    module = _module()
    rng = random.Random(13)

    class _Counted(module.KeptHistory):
        finds = 0   # calls of _find

        def _find(self, history):
            self.finds += 1
            super()._find(history)

    newest = module.HISTORY_MAX - module.HISTORY_RECENT
    for grid in ("irregular", "regular", "replaced", "restored", "mixed"):
        reference, t, short = [[0.0, 0.0]], 0.0, 0
        if grid == "restored":   # a state's history: full, irregular
            for k in range(90):
                t += rng.choice((1e-4, 1e-3, 3e-3))
                module.record(reference, t, float(k))
        history = [list(s) for s in reference]
        kept = _Counted(history)
        for k in range(1500):
            if grid == "replaced" and k % 3 == 2:
                pass   # the same t again: the newest sample is replaced
            elif grid in ("regular", "replaced") or (grid == "mixed" and (k // 100) % 2 == 0):
                t += 1e-3
            else:
                t += rng.choice((1e-6, 1e-4, 1e-3, 2e-3, 5e-3))
            module.record(reference, t, float(k))
            finds = kept.finds
            kept.record(history, t, float(k))
            short += k >= 100 and kept.finds == finds   # dropped without a search (_find)
            assert history == reference, (grid, k)
            if len(history) == module.HISTORY_MAX:
                gaps = module.interior_gaps(history)   # gaps[i - 1]: that of sample i
                older = gaps[:newest - 2]
                assert kept.low == min(older) and kept.low_at == 1 + older.index(min(older)), (grid, k)
                assert kept.last == gaps[newest - 2], (grid, k)
            else:
                assert kept.low is None, (grid, k)
        assert len(history) == module.HISTORY_MAX
        if grid in ("regular", "mixed"):
            assert short > 1000 if grid == "regular" else short > 0, (grid, short)


def _vr(slave, name):
    return next(vr for vr, v in slave._by_vr.items() if v.name == name)


def _general_path(slave):
    """The slave made to take every step through the general loop of internal steps (internal_steps)."""
    slave.fast_path = False
    return slave


def _outputs(slave):
    return {v.name: getattr(slave, v.name) for v in slave.table.outputs}


def test_the_one_internal_step_path_equals_the_general_path_bit_for_bit():
    """ElasticLinkage.advance's path for one internal step (fused_step) and do_step's lean path give, bit for
    bit, the state, history and every output of the general loop (internal_steps) along a ramp with irregular
    communication steps, input derivatives set for some steps, and steps at the internal step exactly; a step
    longer than internal_step takes the general path in all three."""
    module = _module()
    lean, fast = _slave(module, crank_speed=0.0), _slave(module, crank_speed=0.0)
    general = _general_path(_slave(module, crank_speed=0.0))
    fast.lean_step = False
    rng = random.Random(3)
    t, taken = 0.0, {"fast": 0, "general": 0}
    original, general_step = fast.fused_step, lean._general_step

    def counted(*args):
        taken["fast"] += 1
        return original(*args)

    def counted_general(*args):
        taken["general"] += 1
        return general_step(*args)

    fast.fused_step, lean._general_step = counted, counted_general
    for k in range(300):
        h = rng.choice((1e-3, 1e-3, 2e-3, 5e-4, 3e-4, 2.5e-3))
        speed = 30.0 * min(1.0, t / 0.2) + 2.0 * math.sin(50.0 * t)
        for slave in (lean, fast, general):
            slave.crank_speed = speed
            if k % 7 == 3:
                slave.set_real_input_derivatives([_vr(slave, "crank_speed")], [1], [150.0])
            assert slave.do_step(t, h)
        a, b, c = lean.model_state(), fast.model_state(), general.model_state()
        za, zb, zc = a.pop("z"), b.pop("z"), c.pop("z")
        assert np.array_equal(zb, zc) and b == c, k
        assert np.array_equal(za, zc) and a == c, k
        assert _outputs(fast) == _outputs(general) == _outputs(lean), k
        t += h
    assert 0 < taken["fast"] < 300       # both paths taken by the fast slave
    assert 0 < taken["general"] < 300    # the lean path and the general one taken by the lean slave


def _refused(call, *args):
    try:
        call(*args)
    except Exception as e:
        assert type(e).__name__ == "SlaveError", repr(e)
        return str(e)
    raise AssertionError(f"{call.__name__}{args} was not refused")


def test_values_refused_on_the_per_step_paths_leave_the_slave_as_its_twin():
    """The per-step shortcuts refuse what the general checks refuse, with their messages, and leave the
    slave usable: a set_real of a list set before (its cached names) with a value that is not a number, a
    crank_speed out of range at doStep, an output out of its range after the one-internal-step path (the
    outputs' one-pass check). After each, the slave steps on exactly as a twin that never saw them."""
    module = _module()
    slave, twin = _slave(module, crank_speed=0.0), _slave(module, crank_speed=0.0)
    vr = [_vr(slave, "crank_speed")]
    t = 0.0

    def step_both(speed):
        nonlocal t
        for s in (slave, twin):
            s.set_real(vr, [speed])
            assert s.do_step(t, 1e-3)
        t += 1e-3
        a, b = slave.model_state(), twin.model_state()
        assert np.array_equal(a.pop("z"), b.pop("z")) and a == b
        assert _outputs(slave) == _outputs(twin)

    def refused_step(speed):
        """The refusal text of a step from t at `speed`; the slave's state and outputs unchanged by it."""
        before, outputs = slave.model_state(), _outputs(slave)
        slave.set_real(vr, [speed])
        text = _refused(slave.do_step, t, 1e-3)
        after = slave.model_state()
        assert np.array_equal(after.pop("z"), before.pop("z")) and after == before and _outputs(slave) == outputs
        return text

    for k in range(70):
        step_both(0.3 * k)
    speed = slave.crank_speed
    text = _refused(slave.set_real, vr, ["fast"])
    assert "crank_speed" in text and "'fast'" in text and "nothing of this call was set" in text
    assert slave.crank_speed == speed
    step_both(21.5)

    for bad in (math.nan, math.inf, -math.inf):   # crank_speed: any finite number
        text = refused_step(bad)
        assert "crank_speed" in text and repr(bad) in text, text
    step_both(22.0)

    original = slave.update_outputs

    def diverged():
        original()
        slave.coupler_mid_strain = 0.5   # beyond the strains' validity range (tables.STRAIN_LIMIT)

    slave.update_outputs = diverged
    slave.lean_step = False   # update_outputs is the general path's; the lean path's own check: below
    text = refused_step(22.5)
    assert "coupler_mid_strain" in text and "0.5" in text and "diverged" in text, text
    slave.update_outputs = original
    slave.lean_step = True
    for k in range(5):
        step_both(22.5 + 0.1 * k)

    # the lean path's check of the outputs (the compiled step's): the same refusal, the slave unchanged
    compiled = _Compiled(slave)
    compiled.mode = "diverged"
    text = refused_step(23.0)
    assert "coupler_mid_strain" in text and "0.5" in text and "diverged" in text, text
    compiled.mode = "pass"
    for k in range(5):
        step_both(23.0 + 0.1 * k)
    assert compiled.calls["lean"] >= 5


def test_the_binary_is_offered_direct_access_only_where_the_slaves_call_does_no_check():
    """fmi_plain_names: the names of a set_real list of Real inputs only, of any get_real list of Real
    variables; None for a list with a parameter or output to set, an unknown reference, and for a slave
    class with its own set_real or get_real (its call is what the binary must make)."""
    module = _module()
    slave = _slave(module)
    by_name = {v.name: vr for vr, v in slave._by_vr.items()}
    speed, strain, param = by_name["crank_speed"], by_name["coupler_mid_strain"], by_name["internal_step"]
    assert slave.fmi_plain_names("set_real", (speed,)) == ("crank_speed",)
    assert slave.fmi_plain_names("get_real", (strain, speed, param)) == ("coupler_mid_strain", "crank_speed",
                                                                         "internal_step")
    assert slave.fmi_plain_names("set_real", (speed, strain)) is None
    assert slave.fmi_plain_names("set_real", (param,)) is None
    assert slave.fmi_plain_names("get_real", (10 ** 6,)) is None
    assert slave.fmi_plain_names("get_integer", (strain,)) is None

    class Own(module.ElasticLinkage):
        def set_real(self, vrs, values):
            super().set_real(vrs, values)

    own = Own(instance_name="own", resources=".", visible=False, logger=None)
    assert own.fmi_plain_names("set_real", (speed,)) is None
    assert own.fmi_plain_names("get_real", (strain,)) == ("coupler_mid_strain",)


def _lean_check(v, dt, limit):
    """The lean step's check of its results v (ReducedKernel.advancer's lean_step, ldk_advance_block) as
    ElasticLinkage.do_step made it in Python: the outputs computed, the six strains within ±limit (NaN not),
    sum(the 13 floats of extra, the mean torque's work / dt or 0.0) finite."""
    strains = v[6:12]
    start = (0.0 + dt * v[5]) / dt if v[3] else 0.0
    return bool(v[4]) and all(-limit <= x <= limit for x in strains) and math.isfinite(sum(v[6:19], start))


class _Compiled:
    """A slave's compiled step (its ReducedIntegrator's advance, and the lean path's lean_step) wrapped: mode
    "pass" (as it is; the lean step's check then asserted equal to _lean_check's), "diverged" (coupler_mid_strain
    0.5, beyond its range), "nan" (a NaN coupler_mid_strain_bending), "inf" (an infinite crank_torque),
    "not_converged" (the kernel's status of an iteration that did not converge), "raise" (a RuntimeError); the
    lean step's check of a changed result is _lean_check's; the calls counted per path."""

    def __init__(self, slave):
        run = slave.model
        original, lean_step = run.integrator._advance, slave._lean.step
        assert original is not None and slave._lean is not None and slave._lean.advance is original
        assert lean_step is original.lean_step
        self.mode, self.calls = "pass", {"lean": 0, "general": 0}

        def changed(extra):
            if self.mode == "diverged":
                return [0.5] + extra[1:]
            if self.mode == "nan":   # a strain (not the first) not a number
                return extra[:3] + [math.nan] + extra[4:]
            if self.mode == "inf":   # crank_torque, an output without a range
                return extra[:10] + [math.inf] + extra[11:]
            return extra

        def advance(z0, t0, dt, motion, t_out, mean=True):
            self.calls["general"] += 1
            if self.mode == "raise":
                raise RuntimeError("the compiled step failed")
            status, z, passes, change, exps, mean, extra = original(z0, t0, dt, motion, t_out, mean)
            if self.mode == "not_converged":
                status = 1
            elif extra is not None:
                extra = changed(extra)
            return status, z, passes, change, exps, mean, extra

        def step(z0, t0, dt, m_t0, theta0, omega0, alpha, t_out, mean, limit):
            self.calls["lean"] += 1
            if self.mode == "raise":
                raise RuntimeError("the compiled step failed")
            z, v = lean_step(z0, t0, dt, m_t0, theta0, omega0, alpha, t_out, mean, limit)
            assert (z is not None) == bool(v[19]) == _lean_check(v, dt, limit)
            if self.mode == "not_converged":
                return None, v[:19] + [0.0]
            if self.mode != "pass":
                v = v[:6] + changed(v[6:19]) + [v[19]]
                if not _lean_check(v, dt, limit):
                    return None, v[:19] + [0.0]
            return z, v

        run.integrator._advance = advance
        slave._lean.advance, slave._lean.step = advance, step


def test_the_lean_steps_compiled_check_is_the_check_it_replaces_at_its_bounds():
    """The lean step's check in the compiled call (ldk_advance_block) accepts the step exactly where
    do_step's check in Python did (_lean_check): at a strain limit equal to the largest of the six strains'
    magnitudes, and not at the next float below; with and without the mean torque; and the step it accepts
    is advance's, bit for bit."""
    module = _module()
    slave = _slave(module, crank_speed=0.0)
    for k in range(60):
        slave.crank_speed = 30.0 * min(1.0, k / 40.0)
        assert slave.do_step(k * 1e-3, 1e-3)
    lean, run = slave._lean, slave.model
    t, theta, speed = slave._time, run.theta, 31.0
    alpha = (speed - run.history[-1][1]) / (t - run.history[-1][0])
    motion = module.CrankMotion(t, theta, speed, alpha)
    status, z_ref, _, _, _, mean_ref, extra = lean.advance(run.z, t, 1e-3, motion, t + 1e-3)
    assert status == 0 and extra is not None
    top = max(abs(x) for x in extra[:6])
    for mean in (True, False):
        for limit, accepted in ((top, True), (math.nextafter(top, 0.0), False), (1.0, True)):
            z0 = run.z.copy()   # not the buffer's: copied in
            z, v = lean.step(z0, t, 1e-3, t, theta, speed, alpha, t + 1e-3, mean, limit)
            assert (z is not None) == accepted == bool(v[19]) == _lean_check(v, 1e-3, limit), (mean, limit)
            assert v[6:19] == extra and (v[5] == mean_ref if mean else not v[3])
            if accepted:
                assert np.array_equal(z, z_ref)
                # from the array it returned (its values in the buffer already, not copied): from z_ref's values
                z, v = lean.step(z, t, 1e-3, t, theta, speed, alpha, t + 1e-3, mean, 1.0)
                z_next = lean.advance(z_ref, t, 1e-3, motion, t + 1e-3)[1]
                assert np.array_equal(z, z_next)


def test_the_lean_step_leaves_every_other_step_to_the_general_path_with_the_same_result():
    """do_step's lean path is taken for the common step only, and every other one behaves as with the general
    path alone (a twin with lean_step False): an input derivative set, a step of several internal steps, a step
    whose history base is not the newest sample, a communication point that is not the clock's (one within
    rounding of it: the lean path, taken from that point as the general path takes it), a step the
    compiled kernel did not converge (fmi2Discard: False, the message logged), a compiled step that raises, an
    output beyond its range, a NaN or infinite output, an input that is not finite (refused, with the general path's message). After
    each, both are equal: return value or refusal, state, outputs, log; the lean path was taken exactly where
    it applies."""
    module = _module()
    lean, twin = _slave(module, crank_speed=5.0), _slave(module, crank_speed=5.0)
    twin.lean_step = False
    logs = {id(lean): [], id(twin): []}
    for s in (lean, twin):
        s.log = (lambda key: lambda message, status=None, **kw: logs[key].append((message, status)))(id(s))
    general, general_step = [0], lean._general_step

    def counted(*args):
        general[0] += 1
        return general_step(*args)

    lean._general_step = counted
    vr = [_vr(lean, "crank_speed")]
    t, compiled = 0.0, None

    def step(h, speed, *, derivative=None, order=1, offset=0.0, mode="pass", lean_expected):
        nonlocal t
        before = general[0]
        results = []
        for s in (lean, twin):
            if compiled is not None:
                compiled[id(s)].mode = mode
            s.set_real(vr, [speed])
            if derivative is not None:
                s.set_real_input_derivatives(vr, [order], [derivative])
            try:
                results.append(s.do_step(t + offset, h))
            except Exception as e:
                assert type(e).__name__ == "SlaveError", repr(e)
                results.append(str(e))
        assert results[0] == results[1], results
        a, b = lean.model_state(), twin.model_state()
        assert np.array_equal(a.pop("z"), b.pop("z")) and a == b
        assert _outputs(lean) == _outputs(twin)
        assert logs[id(lean)] == logs[id(twin)]
        assert (general[0] == before) == lean_expected, (h, speed, derivative, offset, mode)
        if results[0] is True:
            t = lean._time
        return results[0]

    step(1e-3, 5.0, lean_expected=False)            # the first step makes the compiled step
    compiled = {id(s): _Compiled(s) for s in (lean, twin)}
    for k in range(10):
        assert step(1e-3, 5.0 + 0.5 * k, lean_expected=True) is True
    assert step(1e-3, 10.0, derivative=200.0, lean_expected=False) is True
    assert step(1e-3, 10.1, derivative=-3e3, order=2, lean_expected=False) is True   # the speed polynomial's
    assert step(1e-3, 10.2, lean_expected=True) is True
    assert step(2.5e-3, 10.4, lean_expected=False) is True      # three internal steps
    assert step(1e-3, 10.6, lean_expected=True) is True
    assert step(2e-3, 10.8, lean_expected=False) is True        # t - h before the newest sample
    assert step(2e-3, 11.0, lean_expected=True) is True         # now on it
    assert step(3e-4, 11.2, lean_expected=True) is True
    assert step(1e-3, 11.4, lean_expected=False) is True        # after a shorter step
    assert step(1e-3, 11.6, offset=1e-15, lean_expected=True) is True    # within rounding of the clock
    assert step(1e-3, 11.6, offset=1e-3, lean_expected=False).startswith("currentCommunicationPoint")
    assert step(1e-3, 11.8, mode="not_converged", lean_expected=False) is False
    assert "discarded" in logs[id(lean)][-1][0]
    assert step(1e-3, 11.8, mode="raise", lean_expected=False).endswith(
        "RuntimeError: the compiled step failed (inputs held over the step: crank_speed = 11.8 [rad/s])")
    text = step(1e-3, 11.8, mode="diverged", lean_expected=False)
    assert "coupler_mid_strain" in text and "0.5" in text
    text = step(1e-3, 11.8, mode="nan", lean_expected=False)
    assert "coupler_mid_strain_bending" in text and "nan" in text
    text = step(1e-3, 11.8, mode="inf", lean_expected=False)
    assert "crank_torque" in text and "inf" in text
    for bad in (math.nan, math.inf):
        assert "crank_speed" in step(1e-3, bad, lean_expected=False)
    for k in range(5):
        assert step(1e-3, 11.8 + 0.1 * k, lean_expected=True) is True
    assert compiled[id(lean)].calls["lean"] >= 20 and compiled[id(twin)].calls["lean"] == 0


def test_the_lean_step_is_not_taken_where_a_method_it_stands_in_for_is_replaced():
    """A subclass's own update_outputs, step_warnings or advance, and an update_outputs set on the instance
    before its first step, are called at every step: the lean path (which does their work itself) is then
    never taken, and the results are those of the replaced method."""
    module = _module()

    class Offset(module.ElasticLinkage):
        def update_outputs(self):
            super().update_outputs()
            self.crank_torque += 1.0

    class Warns(module.ElasticLinkage):
        def step_warnings(self):
            return super().step_warnings() + [("own", "a warning of its own")]

    class Advances(module.ElasticLinkage):
        calls = 0

        def advance(self, t, h):
            Advances.calls += 1
            super().advance(t, h)

    def slave_of(cls):
        slave = cls(instance_name="own", resources=".", visible=False, logger=None)
        slave.setup_experiment(0.0)
        slave.enter_initialization_mode()
        slave.crank_speed = 10.0
        slave.exit_initialization_mode()
        return slave

    plain, offset, warns, advances = (slave_of(c) for c in (module.ElasticLinkage, Offset, Warns, Advances))
    patched = slave_of(module.ElasticLinkage)
    original = patched.update_outputs

    def own():
        original()
        patched.crank_torque += 2.0

    patched.update_outputs = own
    logs = []
    warns.log = lambda message, status=None, **kw: logs.append(message)
    for k in range(5):
        for s in (plain, offset, warns, advances, patched):
            assert s.do_step(k * 1e-3, 1e-3)
        assert offset.crank_torque == plain.crank_torque + 1.0 and patched.crank_torque == plain.crank_torque + 2.0
    assert plain._lean is not None
    assert offset._lean is warns._lean is advances._lean is patched._lean is None
    assert Advances.calls == 5 and sum("a warning of its own" in m for m in logs) == 1


def test_the_lean_steps_longest_step_is_the_last_of_one_internal_step():
    """_one_step_max(internal_step): the longest communication step that substep_count gives one internal step,
    the next float two, for internal steps whose boundary falls between floats in different ways."""
    module = _module()
    count = module.ElasticLinkage.substep_count
    for internal in (1e-3, 2e-3, 5e-4, 1e-4 / 3, 0.1, 7.3e-5, 1.0):
        h = module._one_step_max(internal)
        assert count(h, internal) == 1 and count(math.nextafter(h, math.inf), internal) == 2, internal
        assert internal <= h < internal * (1.0 + 2e-12), internal


def test_a_subclass_overriding_do_step_takes_no_lean_path():
    """A subclass whose do_step wraps ElasticLinkage's gets no lean path (the FMU's bridge, which takes the lean
    step in C, would pass its override by): every step through the general path, the same numbers."""
    module = slave_module("_elastic_linkage_do_step_override")

    class Wrapped(module.ElasticLinkage):
        calls = 0

        def do_step(self, current_time, step_size):
            Wrapped.calls += 1
            return super().do_step(current_time, step_size)

    plain = initialized_slave(module, "plain", crank_speed=0.0)
    wrapped = Wrapped(instance_name="wrapped", resources=".", visible=False, logger=None)
    wrapped.setup_experiment(0.0)
    wrapped.enter_initialization_mode()
    wrapped.crank_speed = 0.0
    wrapped.exit_initialization_mode()
    for k in range(20):
        for s in (plain, wrapped):
            s.crank_speed = 10.0 * k * 1e-3 * 50.0
            assert s.do_step(k * 1e-3, 1e-3)
        assert wrapped.coupler_mid_strain == plain.coupler_mid_strain
        assert wrapped.crank_torque_mean == plain.crank_torque_mean
    assert Wrapped.calls == 20 and wrapped._lean is None and plain._lean is not None
