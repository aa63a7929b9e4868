"""ElasticLinkage's reduced_basis_size: the reduced model as the FMU's default, the full model on request."""
import math

import numpy as np
import pytest

from linkdamp.fourbar.reduced import DEFAULT_BASIS_SIZE, DEFAULT_CONDENSATION
from linkdamp_fmi.tables import ELASTIC_LINKAGE

NAMES = ("coupler_mid_strain", "rocker_mid_strain", "crank_torque")


def _speed(t):
    """A varying crank speed around 200 rpm [rad/s]."""
    return 20.943951023931955 + 2.0 * math.sin(40.0 * t)


def _drive(inst, n, h, t0=0.0, speed=_speed):
    rows = []
    for k in range(n):
        t = t0 + k * h
        inst.set(crank_speed=speed(t))
        assert inst.step(t, h) == 0, list(inst.messages)[-3:]
        rows.append(inst.get(*NAMES))
    return np.array(rows)


def test_the_default_is_the_reduced_model_of_the_documented_size():
    v = next(v for v in ELASTIC_LINKAGE.parameters if v.name == "reduced_basis_size")
    assert v.start == DEFAULT_BASIS_SIZE and v.type == "Integer" and (v.min, v.max) == (0, 300)
    assert "0 the full finite-element model" in v.description
    c = next(v for v in ELASTIC_LINKAGE.parameters if v.name == "condensation_frequency")
    assert c.start == DEFAULT_CONDENSATION == 1000.0 and c.unit == "Hz" and (c.min, c.max) == (0.0, 1e7)
    assert "No effect on the full model (reduced_basis_size 0)" in c.description


@pytest.mark.parametrize("value", [-1, 301])
def test_a_bad_basis_size_is_refused_naming_value_and_range(open_fmu, fmu_paths, value):
    inst = open_fmu(fmu_paths["ElasticLinkage"])
    assert inst.initialize(reduced_basis_size=value) == 3
    assert any(f"parameter reduced_basis_size must be an integer in [0, 300], got {value}" in m
               for m in inst.errors()), inst.errors()
    assert inst.call(inst.fmu.reset) == 0
    assert inst.initialize() == 0 and inst.step(0.0, 1e-3) == 0


def test_reduced_default_against_the_full_model_through_the_fmu(open_fmu, fmu_paths):
    """0.3 s at 1 ms with a varying crank speed: the default (reduced, condensed above
    DEFAULT_CONDENSATION) FMU's strains and crank torque within 1 % of their peak from the same FMU with
    reduced_basis_size 0 (the full model). The backward-difference α jumps from 0 to 80 rad/s² at the
    second step and the full model's directions up to 0.9 kHz ring after it: the default keeps them
    dynamic (condensed above 400 Hz the torque differs by 8.6 % of its peak here)."""
    runs = []
    for r in (None, 0):
        inst = open_fmu(fmu_paths["ElasticLinkage"], instance_name=f"r{r}")
        assert inst.initialize(**({} if r is None else {"reduced_basis_size": r})) == 0
        runs.append(_drive(inst, 300, 1e-3))
    red, full = runs
    scale = np.abs(full).max(axis=0)
    assert np.all(np.abs(red - full).max(axis=0) < 0.01 * scale), np.abs(red - full).max(axis=0) / scale


@pytest.mark.parametrize("r, condense", [(0, 0.0), (8, 0.0), (16, DEFAULT_CONDENSATION)])
def test_state_get_set_and_serialize_are_bit_identical_for_either_model(open_fmu, fmu_paths, r, condense):
    """The FMU state of the full model (0), of a non-default basis and of the condensed model: a restored
    state continues bit for bit, in the same instance and in a fresh one (whose basis size and
    condensation travel with the state)."""
    a = open_fmu(fmu_paths["ElasticLinkage"], instance_name="a")
    assert a.initialize(reduced_basis_size=r, condensation_frequency=condense, damping_model=2) == 0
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
    assert b.get("reduced_basis_size") == r and b.get("condensation_frequency") == condense
    assert np.array_equal(first, _drive(b, 50, 1e-3, 0.05))


# ------------------------------------------------- condensation_frequency (default DEFAULT_CONDENSATION)
def _ramp(t):
    """Quintic crank-speed ramp 100 -> 200 rpm over 0.3 s, then constant [rad/s] (zero acceleration
    at both ends: no acceleration jump for the step's held slope to ring with)."""
    s = min(t / 0.3, 1.0)
    return 20.943951023931955 * (0.5 + 0.5 * s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s))


def _drive_ramp(inst, n, h, **start):
    assert inst.initialize(crank_speed=_ramp(0.0), **start) == 0, inst.errors()
    return _drive(inst, n, h, speed=_ramp)


@pytest.mark.parametrize("condense", [DEFAULT_CONDENSATION, 400.0])
def test_the_condensed_fmu_follows_the_uncondensed_model_at_a_tenth_of_the_internal_step(open_fmu, fmu_paths, condense):
    """The default condensation and 400 Hz, at the default internal step, against the uncondensed
    reduced FMU (condensation_frequency 0) at an internal step of 0.1 ms, 0.9 s at 1 ms (the ramp and
    two revolutions at 200 rpm): mid strains within 0.1 % of their peak at every step (the reduced
    basis' own criterion), crank torque within 1 % (the criterion of the FMU's defaults); peak-to-peak
    of the last revolution within 0.1 %. (The uncondensed model's torque peak-to-peak converges from
    below: at 0.25 ms 0.09 % short of its 25 µs value, at 0.1 ms 0.013 %; docs/performance.md.)"""
    ref = _drive_ramp(open_fmu(fmu_paths["ElasticLinkage"], instance_name="ref"), 900, 1e-3,
                      internal_step=1e-4, condensation_frequency=0.0)
    fast = _drive_ramp(open_fmu(fmu_paths["ElasticLinkage"], instance_name="fast"), 900, 1e-3,
                       condensation_frequency=condense)
    err = np.abs(fast - ref).max(axis=0) / np.abs(ref).max(axis=0)
    assert np.all(err < [1e-3, 1e-3, 1e-2]), err
    last = slice(600, 900)
    pp = lambda x: x[last].max(axis=0) - x[last].min(axis=0)
    assert np.all(np.abs(pp(fast) / pp(ref) - 1.0) < 1e-3), pp(fast) / pp(ref) - 1.0


@pytest.mark.parametrize("value, expect", [
    (-1.0, "parameter condensation_frequency must be in [0.0, 10000000.0] [Hz], got -1.0"),
    (float("nan"), "parameter condensation_frequency must be in [0.0, 10000000.0] [Hz], got nan"),
])
def test_a_bad_condensation_frequency_is_refused_naming_value_and_range(open_fmu, fmu_paths, value, expect):
    inst = open_fmu(fmu_paths["ElasticLinkage"])
    assert inst.initialize(condensation_frequency=value) == 3
    assert any(expect in m for m in inst.errors()), inst.errors()
    assert inst.call(inst.fmu.reset) == 0
    assert inst.initialize() == 0 and inst.step(0.0, 1e-3) == 0


def test_condensation_has_no_effect_on_the_full_model_and_says_so(open_fmu, fmu_paths):
    """reduced_basis_size 0 with any condensation_frequency: the full model, bit for bit the same run as
    with condensation_frequency 0, and one message (fmi2OK, with logging on) naming the value and why
    it has no effect."""
    runs = []
    for condense in (0.0, 400.0):
        inst = open_fmu(fmu_paths["ElasticLinkage"], instance_name=f"full{condense:g}", logging_on=True)
        assert inst.initialize(condensation_frequency=condense, reduced_basis_size=0) == 0, inst.errors()
        said = [m for *_, m in inst.messages if "has no effect" in m]
        assert said == ([] if condense == 0.0 else [
            "condensation_frequency = 400.0 Hz has no effect: reduced_basis_size = 0 selects the full model, "
            "which is never condensed"]), said
        runs.append(_drive(inst, 20, 1e-3))
    assert np.array_equal(*runs)


def test_with_one_element_per_link_the_default_basis_is_the_whole_space(open_fmu, fmu_paths):
    """elements_per_link 1 (6 DOFs): the quasi-static deflections already span the whole space, so the
    default basis is complete (it had 6 spurious directions of rounding before, on which condensation
    failed: "leading minor ... not positive definite"); nothing lies above the default condensation
    frequency (34 ... 760 Hz), and the default FMU is the full model: outputs within 1e-9 of their peak.
    The reduced run takes a new exponential every internal step (exponential_reuse_tolerance 0), as the full
    model does: the reuse is a step-by-step approximation of its own (tests/test_exponential_reuse.py), not
    a property of the basis."""
    runs = []
    for r in (None, 0):
        inst = open_fmu(fmu_paths["ElasticLinkage"], instance_name=f"e1r{r}")
        extra = {"exponential_reuse_tolerance": 0.0} if r is None else {"reduced_basis_size": r}
        assert inst.initialize(elements_per_link=1, **extra) == 0, inst.errors()
        runs.append(_drive(inst, 50, 1e-3))
    red, full = runs
    assert np.all(np.abs(red - full).max(axis=0) <= 1e-9 * np.abs(full).max(axis=0)), \
        np.abs(red - full).max(axis=0) / np.abs(full).max(axis=0)
