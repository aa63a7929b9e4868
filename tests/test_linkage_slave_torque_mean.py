"""crank_torque_mean after a lean step of ElasticLinkage.do_step: computed when it is read (the step leaves it
pending), and then, bit for bit, the number the step computes at once (ldk_advance's mean torque, the general
path's), whenever and however it is read: fmi2GetReal, the FMU state, a rolled-back step, after fmi2Reset. A
mean that turns out not finite is refused when read, naming the output, never returned as NaN."""
import json
import math
import random

import numpy as np

from fmu_tools import initialized_slave, patched_fmu, slave_module
from harness.fmi import FmiError, Instance
from linkdamp_fmi.base import decode_state, encode_state


def _module():
    return slave_module("_elastic_linkage_slave_torque_mean")


def _pair(module, **params):
    """(lazy, eager): the default slave, and its twin on the general path (lean_step False: the mean torque
    computed with the step, in ldk_advance's call)."""
    lazy = initialized_slave(module, "lazy", crank_speed=0.0, **params)
    eager = initialized_slave(module, "eager", crank_speed=0.0, **params)
    eager.lean_step = False
    return lazy, eager


def _speed(t):
    return 40.0 * min(1.0, t / 0.3) ** 2 + 1.5 * math.sin(60.0 * t)


class _Steps:
    """steps(n): n steps of 1 ms of the slaves together along _speed, from steps.t (0 at first)."""

    def __init__(self, *slaves):
        self.slaves, self.t = slaves, 0.0

    def __call__(self, n: int) -> None:
        for _ in range(n):
            for s in self.slaves:
                s.crank_speed = _speed(self.t)
                assert s.do_step(self.t, 1e-3)
            self.t += 1e-3


def _pending(slave) -> bool:
    return type(slave._crank_torque_mean) is tuple


def _outputs(slave):
    return {v.name: getattr(slave, v.name) for v in slave.table.outputs}


def _same_state(a, b):
    sa, sb = a.model_state(), b.model_state()
    assert np.array_equal(sa.pop("z"), sb.pop("z")) and sa == sb


def test_the_lazy_mean_torque_is_the_eager_one_at_every_step_of_a_ramp():
    """Along a ramp of 400 steps (1 ms, some 0.5 ms), crank_torque_mean read at every step, at some steps only,
    or first through the run's torque_mean or the FMU state: a lean step after one whose mean was not read
    leaves its mean pending, one after a read computes it with the step; either way it is the eager twin's,
    bit for bit, as are every other output and the state."""
    module = _module()
    rng = random.Random(11)
    for pattern in ("every", "some", "state first", "never"):
        lazy, eager = _pair(module)
        t, pending, general, general_step = 0.0, 0, [0], lazy._general_step

        def counted(*args):
            general[0] += 1
            return general_step(*args)

        lazy._general_step = counted
        for k in range(400):
            h = 5e-4 if k % 9 == 4 else 1e-3
            for s in (lazy, eager):
                s.crank_speed = _speed(t)
                assert s.do_step(t, h)
            t += h
            pending += _pending(lazy)
            assert not _pending(eager)
            if pattern == "every" or (pattern != "never" and rng.random() < 0.2):
                if pattern == "state first":
                    assert lazy.model.torque_mean == eager.model.torque_mean, k
                    assert lazy._get_fmu_state()["values"]["crank_torque_mean"] == eager.crank_torque_mean, k
                assert lazy.crank_torque_mean == eager.crank_torque_mean, k
                assert not _pending(lazy)
                _same_state(lazy, eager)
                assert _outputs(lazy) == _outputs(eager), k
        # lean: every step but the first (which makes the compiled step) and those after a 0.5 ms step (whose
        # history base is not the newest sample)
        assert general[0] == 1 + 44, pattern
        lean = 400 - general[0]
        assert pending == {"every": 0, "never": lean}.get(pattern, pending), pattern
        assert pattern in ("every", "never") or 0.6 * lean < pending < 0.9 * lean, (pattern, pending)
        _same_state(lazy, eager)
        assert lazy.crank_torque_mean == eager.crank_torque_mean


def test_the_pending_mean_survives_get_and_set_state_and_serialization():
    """An FMU state taken after a lean step carries the step's mean (computed for it); set again, alone or
    decoded from its JSON, after further steps, it gives the eager twin's mean at that point, and the run goes
    on as the twin's, bit for bit."""
    module = _module()
    lazy, eager = _pair(module)
    steps = _Steps(lazy, eager)
    steps(120)
    assert _pending(lazy)
    state, twin_state, t_state = lazy._get_fmu_state(), eager._get_fmu_state(), steps.t
    assert state["values"]["crank_torque_mean"] == eager.crank_torque_mean
    assert state["model_state"]["torque_mean"] == eager.model.torque_mean
    assert json.dumps(state) == json.dumps(twin_state)   # the same document
    steps(30)
    assert _pending(lazy) and lazy.crank_torque_mean == eager.crank_torque_mean
    for restored in (state, json.loads(json.dumps(state))):
        lazy._set_fmu_state(restored)
        eager._set_fmu_state(twin_state)
        steps.t = t_state
        assert lazy.crank_torque_mean == eager.crank_torque_mean
        _same_state(lazy, eager)
        steps(40)   # unread: left pending, then read
        assert _pending(lazy)
        assert lazy.crank_torque_mean == eager.crank_torque_mean
        _same_state(lazy, eager)
        assert _outputs(lazy) == _outputs(eager)
    # a state's model part through the encoding of the FMU state (ndarrays as tagged lists)
    steps(3)
    model_state = decode_state(json.loads(json.dumps(encode_state(lazy.model_state()))))
    assert model_state["torque_mean"] == eager.model.torque_mean


def test_a_refused_step_after_a_lean_one_keeps_its_pending_mean():
    """A step refused after the rollback snapshot (an output beyond its range: the general path takes it and
    rolls it back) and one refused before it (a crank_speed that is not finite) leave the last lean step's mean
    pending, not computed, and it is then the eager twin's; the run goes on as the twin's."""
    module = _module()
    lazy, eager = _pair(module)
    t = 0.0
    for k in range(60):
        for s in (lazy, eager):
            s.crank_speed = _speed(t)
            assert s.do_step(t, 1e-3)
        t += 1e-3
    assert _pending(lazy)
    original = lazy.update_outputs

    def diverged():
        original()
        lazy.coupler_mid_strain = 0.5   # beyond the strains' validity range

    for refusal in ("rollback", "input"):
        pending = lazy._crank_torque_mean
        if refusal == "rollback":
            # the lean path's compiled outputs refused -> the general path, whose update_outputs diverges
            lazy.update_outputs = diverged
            lazy._lean.strain_limit = 0.0
            lazy.crank_speed = _speed(t)
        else:
            lazy.crank_speed = math.nan
        try:
            lazy.do_step(t, 1e-3)
        except Exception as e:
            assert type(e).__name__ == "SlaveError", repr(e)
            assert ("coupler_mid_strain" if refusal == "rollback" else "crank_speed") in str(e), str(e)
        else:
            raise AssertionError("not refused")
        vars(lazy).pop("update_outputs", None)
        lazy._lean = None   # made again by the next general step (its strain limit the table's)
        assert lazy._crank_torque_mean is pending   # as before: the first time pending, then as read
        assert refusal == "input" or lazy.model._torque_mean is pending
        _same_state(lazy, eager)
        assert lazy.crank_torque_mean == eager.crank_torque_mean
    for k in range(20):
        for s in (lazy, eager):
            s.crank_speed = _speed(t)
            assert s.do_step(t, 1e-3)
        t += 1e-3
        # the first step after the refusals general (it remakes _lean); read at odd steps: pending after an
        # unread one, else computed with the step (the value held, compared without reading it)
        assert _pending(lazy) == (k % 2 == 1 and k > 1), k
        if k % 2:
            assert lazy.crank_torque_mean == eager.crank_torque_mean
        else:
            assert lazy._crank_torque_mean == eager.crank_torque_mean
    _same_state(lazy, eager)


def test_a_mean_that_is_not_finite_is_refused_when_read_naming_it():
    """Where the pending mean comes out not finite (here forced: the compiled step-mean torque failing, the
    Python one then giving inf or NaN), reading it (the attribute fmi2GetReal reads, get_real, the FMU state,
    the run's torque_mean) raises SlaveError naming crank_torque_mean, each time; the step had been taken, and
    the next steps are taken and read as usual."""
    module = _module()
    lazy, eager = _pair(module)
    steps = _Steps(lazy, eager)
    steps(30)
    vr = next(vr for vr, v in lazy._by_vr.items() if v.name == "crank_torque_mean")
    compiled, python = lazy._lean.mean_torque, module.step_mean_crank_torque
    lazy._lean.mean_torque = lambda *args: None   # the compiled mean of the next step fails
    steps(1)
    lazy._lean.mean_torque = compiled
    assert _pending(lazy)
    for bad in (math.inf, math.nan):
        module.step_mean_crank_torque = lambda *args: bad
        try:
            for read in (lambda: lazy.crank_torque_mean, lambda: lazy.get_real([vr]), lazy._get_fmu_state,
                         lambda: lazy.model.torque_mean):
                try:
                    read()
                except Exception as e:
                    assert type(e).__name__ == "SlaveError", repr(e)
                    assert "crank_torque_mean" in str(e) and "not finite" in str(e) and repr(bad) in str(e), str(e)
                else:
                    raise AssertionError("read without refusal")
        finally:
            module.step_mean_crank_torque = python
    assert _pending(lazy)
    assert lazy.crank_torque_mean == eager.crank_torque_mean   # the Python fallback's (the compiled one again)
    for k in range(5):
        steps(1)
        assert lazy.crank_torque_mean == eager.crank_torque_mean


def _fmu_run(inst, n, t0, read_mean, speed=_speed):
    """n steps of 1 ms from t0: [(strains, crank_torque_mean or None)] per step."""
    write = inst.real_writer(["crank_speed"])
    strains = inst.real_reader(["coupler_mid_strain", "rocker_mid_strain"])
    mean = inst.real_reader(["crank_torque_mean"])
    rows = []
    for k in range(n):
        t = t0 + k * 1e-3
        write([speed(t)])
        inst.step(t, 1e-3)
        rows.append((tuple(strains()), mean()[0] if read_mean(k) else None))
    return rows


def test_through_the_fmu_the_lazy_mean_is_the_eager_one_after_state_rollback_and_reset(fmu_paths, tmp_path):
    """The FMU (its binary reading the outputs directly): crank_torque_mean read at some steps only, through
    fmi2GetFMUstate/fmi2SetFMUstate, after a refused step and after fmi2Reset equals, bit for bit, the eager
    slave's at the same step (this process, the general path); a mean forced not finite fails fmi2GetReal
    with fmi2Error naming crank_torque_mean, and the instance steps on."""
    module = _module()
    fmu = fmu_paths["ElasticLinkage"]
    rng = random.Random(5)
    eager = initialized_slave(module, "eager", crank_speed=0.0)
    eager.lean_step = False
    eager_means = []
    for k in range(200):
        eager.crank_speed = _speed(k * 1e-3)
        assert eager.do_step(k * 1e-3, 1e-3)
        eager_means.append(eager.crank_torque_mean)
    with Instance(fmu, "lazy") as inst:
        inst.initialize(0.0, 1.0, crank_speed=0.0)
        rows = _fmu_run(inst, 120, 0.0, lambda k: rng.random() < 0.3)
        assert any(m is not None for _, m in rows)
        for k, (_, m) in enumerate(rows):
            assert m is None or m == eager_means[k], k
        state = inst.get_state()    # after an unread lean step
        rows = _fmu_run(inst, 20, 0.12, lambda k: False)
        inst.set_state(state)
        assert inst.get("crank_torque_mean") == eager_means[119]
        rows = _fmu_run(inst, 10, 0.12, lambda k: k == 9)
        assert rows[-1][1] == eager_means[129]
        # a refused step (crank_speed not finite): the last mean unchanged, pending
        inst.set({"crank_speed": math.nan})
        try:
            inst.step(0.13, 1e-3)
        except FmiError as e:
            assert "crank_speed" in str(e)
        else:
            raise AssertionError("not refused")
        assert inst.get("crank_torque_mean") == eager_means[129]
        inst.free_state(state)
        inst.reset()
        inst.initialize(0.0, 1.0, crank_speed=0.0)
        rows = _fmu_run(inst, 50, 0.0, lambda k: k % 7 == 6 or k == 49)
        for k, (_, m) in enumerate(rows):
            assert m is None or m == eager_means[k], k
    # a mean forced not finite: from t = 0.05 s the slave's step-mean torque is inf
    script = "resources/ElasticLinkage.py"

    def forced(text: bytes) -> bytes:
        old = b"torque = mean_torque(z0, z1, t + 0.0, h, motion)"
        assert text.count(old) == 1
        return text.replace(old, b"torque = math.inf if t >= 0.05 else mean_torque(z0, z1, t + 0.0, h, motion)")

    broken = patched_fmu(fmu, tmp_path / "ElasticLinkage.fmu", {script: forced})
    with Instance(broken, "broken") as inst:
        inst.initialize(0.0, 1.0, crank_speed=0.0)
        rows = _fmu_run(inst, 50, 0.0, lambda k: k < 49)
        assert [m for _, m in rows] == eager_means[:49] + [None]
        rows = _fmu_run(inst, 1, 0.05, lambda k: False)   # the step taken, its mean left pending (the last unread)
        read = inst.real_reader(["crank_torque_mean"])
        for attempt in range(2):   # refused at each read
            try:
                read()
            except FmiError as e:
                assert "crank_torque_mean" in str(e) and "not finite" in str(e) and "inf" in str(e), str(e)
            else:
                raise AssertionError("read without an error")
        assert [m for _, m in _fmu_run(inst, 3, 0.051, lambda k: False)] == [None] * 3   # steps on
