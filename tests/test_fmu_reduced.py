"""ElasticLinkage's reduced_basis_size: the reduced model as the FMU's default, the full model on request."""
import math

import numpy as np
import pytest

from linkdamp.fourbar.reduced import DEFAULT_BASIS_SIZE
from linkdamp_fmi.tables import ELASTIC_LINKAGE

NAMES = ("coupler_mid_strain", "rocker_mid_strain", "crank_torque")


def _speed(t):
    """A varying crank speed around 200 rpm [rad/s]."""
    return 20.943951023931955 + 2.0 * math.sin(40.0 * t)


def _drive(inst, n, h, t0=0.0):
    rows = []
    for k in range(n):
        t = t0 + k * h
        inst.set(crank_speed=_speed(t))
        assert inst.step(t, h) == 0, list(inst.messages)[-3:]
        rows.append(inst.get(*NAMES))
    return np.array(rows)


def test_the_default_is_the_reduced_model_of_the_documented_size():
    v = next(v for v in ELASTIC_LINKAGE.parameters if v.name == "reduced_basis_size")
    assert v.start == DEFAULT_BASIS_SIZE and v.type == "Integer" and (v.min, v.max) == (0, 300)
    assert "0 the full finite-element model" in v.description


@pytest.mark.parametrize("value", [-1, 301])
def test_a_bad_basis_size_is_refused_naming_value_and_range(open_fmu, fmu_paths, value):
    inst = open_fmu(fmu_paths["ElasticLinkage"])
    assert inst.initialize(reduced_basis_size=value) == 3
    assert any(f"parameter reduced_basis_size must be an integer in [0, 300], got {value}" in m
               for m in inst.errors()), inst.errors()
    assert inst.call(inst.fmu.reset) == 0
    assert inst.initialize() == 0 and inst.step(0.0, 1e-3) == 0


def test_reduced_default_against_the_full_model_through_the_fmu(open_fmu, fmu_paths):
    """0.3 s at 1 ms with a varying crank speed: the default (reduced) FMU's strains and crank torque
    within 1 % of their peak from the same FMU with reduced_basis_size 0 (the full model)."""
    runs = []
    for r in (None, 0):
        inst = open_fmu(fmu_paths["ElasticLinkage"], instance_name=f"r{r}")
        assert inst.initialize(**({} if r is None else {"reduced_basis_size": r})) == 0
        runs.append(_drive(inst, 300, 1e-3))
    red, full = runs
    scale = np.abs(full).max(axis=0)
    assert np.all(np.abs(red - full).max(axis=0) < 0.01 * scale), np.abs(red - full).max(axis=0) / scale


@pytest.mark.parametrize("r", [0, 8])
def test_state_get_set_and_serialize_are_bit_identical_for_either_model(open_fmu, fmu_paths, r):
    """The FMU state of the full model (0) and of a non-default basis: a restored state continues bit
    for bit, in the same instance and in a fresh one (whose basis size travels with the state)."""
    a = open_fmu(fmu_paths["ElasticLinkage"], instance_name="a")
    assert a.initialize(reduced_basis_size=r, damping_model=2) == 0
    _drive(a, 50, 1e-3)
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    first = _drive(a, 50, 1e-3, 0.05)
    a.fmu.setFMUstate(state)
    a.fmu.freeFMUstate(state)
    assert np.array_equal(first, _drive(a, 50, 1e-3, 0.05))
    b = open_fmu(fmu_paths["ElasticLinkage"], instance_name="b")
    restored = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(restored)
    b.fmu.freeFMUstate(restored)
    assert b.get("reduced_basis_size") == r
    assert np.array_equal(first, _drive(b, 50, 1e-3, 0.05))
