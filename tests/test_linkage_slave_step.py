"""The ElasticLinkage slave's per-step shortcuts (in this process, no FMU): each gives exactly what the
general computation it replaces gives, and a refused step still leaves the slave as it was."""
import importlib.util
import math
import random
from pathlib import Path

import numpy as np

SLAVES = Path(__file__).resolve().parents[1] / "fmu_src" / "slaves"


def _module():
    spec = importlib.util.spec_from_file_location("_elastic_linkage_slave_step", SLAVES / "ElasticLinkage.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _slave(module, **params):
    slave = module.ElasticLinkage(instance_name="step", resources=".", visible=False, logger=None)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    for name, value in params.items():
        setattr(slave, name, value)
    slave.exit_initialization_mode()
    return slave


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
