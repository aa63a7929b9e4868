"""DampedCantilever's ritz_vectors: the reduced model by default, the full model selectable (0),
refused out of range with a message naming the value and the range, FMU states bit-exact."""
from __future__ import annotations

import json

import numpy as np
import pytest

from linkdamp.cantilever import (DEFAULT_RITZ_VECTORS, CantileverModel, CantileverParameters,
                                 ReducedCantilever)
from linkdamp_fmi.tables import DAMPED_CANTILEVER

OK, ERROR = 0, 3
H = DAMPED_CANTILEVER.default_experiment[2]


@pytest.fixture(scope="module")
def cantilever_fmu(fmu_paths):
    return fmu_paths["DampedCantilever"]


def last_error(inst) -> str:
    return [text for status, _, text in inst.messages if status >= 2][-1]


def release(inst, n, **start):
    """Release from 1.6 N (the default), n steps of the default step: root strains at t_0 .. t_n."""
    assert inst.initialize(**start) == OK, inst.messages
    out = [inst.get("root_strain")]
    for k in range(n):
        assert inst.step(k * H, H) == OK, inst.messages
        out.append(inst.get("root_strain"))
    return np.array(out)


def test_default_experiment_steps_at_the_internal_step():
    d = DAMPED_CANTILEVER.defaults()
    assert H == d["internal_step"] and d["ritz_vectors"] == DEFAULT_RITZ_VECTORS >= 1


@pytest.mark.parametrize("start, expect", [
    ({"ritz_vectors": -1}, "parameter ritz_vectors must be an integer in [0, 400], got -1"),
    ({"ritz_vectors": 401}, "parameter ritz_vectors must be an integer in [0, 400], got 401"),
    ({"ritz_vectors": 21}, "parameter ritz_vectors must be 0 (the full model) or an integer in [1, 20] "
                           "(2 x elements, elements = 10), got 21"),
    ({"elements": 3, "ritz_vectors": 7}, "parameter ritz_vectors must be 0 (the full model) or an integer "
                                         "in [1, 6] (2 x elements, elements = 3), got 7"),
])
def test_out_of_range_is_refused_and_reset_recovers(open_fmu, cantilever_fmu, start, expect):
    inst = open_fmu(cantilever_fmu)
    assert inst.initialize(**start) == ERROR
    assert expect in last_error(inst)
    assert inst.call(inst.fmu.reset) == OK
    assert inst.get("ritz_vectors") == DEFAULT_RITZ_VECTORS
    assert release(inst, 3)[-1] != 0.0


@pytest.mark.parametrize("r", [0, DEFAULT_RITZ_VECTORS, 2])
def test_the_fmu_steps_the_models_equations(open_fmu, cantilever_fmu, r):
    """ritz_vectors 0: CantileverModel with the fast iteration; r >= 1: ReducedCantilever with its
    stepper; the FMU's outputs are those of the model stepped directly (to rounding)."""
    d = DAMPED_CANTILEVER.defaults()
    full = CantileverModel(CantileverParameters(damping_model=1))
    n = 25
    if r:
        ref = ReducedCantilever(full, r).simulate(n * H, H, 1.6, tol=d["iteration_tolerance"])
    else:
        ref = full.simulate(n * H, H, 1.6, tol=d["iteration_tolerance"], iteration="forcing")
    got = release(open_fmu(cantilever_fmu), n, ritz_vectors=r)
    assert np.abs(got - ref["root_strain"]).max() <= 1e-12 * np.abs(ref["root_strain"]).max()


@pytest.mark.parametrize("start", [{}, {"ritz_vectors": 0}, {"ritz_vectors": 4, "iteration_scheme": 0}])
def test_fmu_state_set_and_serialized_is_bit_exact(open_fmu, cantilever_fmu, start):
    """Get the state after 5 steps, run 5 more; set it back (and deserialize it into a second
    instance): the same 5 steps give the same bits."""
    inst = open_fmu(cantilever_fmu)
    release(inst, 5, **start)
    state = inst.get_state()
    data = inst.serialize_state(state)
    assert json.loads(data.decode())["model_state"] is not None

    def five(instance):
        out = []
        for k in range(5, 10):
            assert instance.step(k * H, H) == OK
            out.append(instance.get("root_strain", "tip_displacement"))
        return out

    first = five(inst)
    assert inst.set_state(state) == OK
    assert five(inst) == first
    other = open_fmu(cantilever_fmu, instance_name="other")
    assert other.initialize(**start) == OK
    restored = other.deserialize_state(data)
    assert other.set_state(restored) == OK
    assert five(other) == first
    inst.free_state(state)
    other.free_state(restored)
