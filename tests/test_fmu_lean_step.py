"""The FMU's binary takes ElasticLinkage's lean step itself (build/export/pyfmi2_bridge.c, linkage_lean_step): only
where the slave's lean path applies, and then with every output, the state and the log bit for bit those of the
general path (the slave in this process, lean_step False)."""
import json
import math
import random
import sys

import numpy as np

from fmu_tools import fmu_state, initialized_slave, patched_fmu, slave_module
from harness.fmi import FmiError, Instance

OUTPUTS = ("coupler_mid_strain", "rocker_mid_strain", "coupler_mid_strain_axial", "coupler_mid_strain_bending",
           "rocker_mid_strain_axial", "rocker_mid_strain_bending", "coupler_mid_deflection", "rocker_mid_deflection",
           "crank_angle", "rocker_angle", "crank_torque", "crank_torque_mean")


def _c_steps() -> int:
    return sys.modules["_linkdamp_fmu_import_1"].lean_steps()


def _speed(t):
    return 35.0 * min(1.0, t / 0.25) ** 2 + 2.0 * math.sin(50.0 * t)


def _twins(module):
    """(general, lean): the slave on the general path alone, and the slave as the FMU runs it in Python."""
    general = initialized_slave(module, "general", crank_speed=0.0)
    general.lean_step = False
    lean = initialized_slave(module, "lean", crank_speed=0.0)
    return general, lean


def _model_state(slave):
    state = slave.model_state()
    state["z"] = state["z"].tolist()
    return state


def test_the_binarys_lean_step_is_the_general_paths_and_is_taken_only_where_the_lean_path_applies(fmu_paths):
    """A ramp of irregular steps (several internal steps, a history base before the newest sample, steps
    after a shorter one), input derivatives of orders 1 and 2 for some steps, a refused step, an FMU state
    taken and set again, crank_torque_mean read at some steps: after every step every output and the
    physics' state equal the general path's; the binary took the step itself only where the slave's lean
    path took it, and most of those."""
    module = slave_module("_elastic_linkage_fmu_lean_step")
    general, lean = _twins(module)
    lean_steps = [0]
    original = lean._general_step

    def counted(*args):
        lean_steps[0] -= 1
        return original(*args)

    lean._general_step = counted
    rng = random.Random(17)
    fmu = fmu_paths["ElasticLinkage"]
    taken = both = 0
    with Instance(fmu, "binary") as inst:
        inst.initialize(0.0, 5.0, crank_speed=0.0)
        write = inst.real_writer(["crank_speed"])
        read = inst.real_reader(list(OUTPUTS))
        strains = inst.real_reader(["coupler_mid_strain", "rocker_mid_strain"])
        vr = inst.variable("crank_speed").valueReference
        t, saved = 0.0, None
        for k in range(700):
            h = rng.choice((1e-3,) * 12 + (5e-4, 2.5e-3, 2e-3, 3e-4))
            speed = _speed(t)
            derivative = None
            if k % 53 == 7:
                derivative = ([1], [120.0])
            elif k % 61 == 11:
                derivative = ([1, 2], [80.0, -2e3])
            if k == 300:   # refused everywhere: the state as it was
                for s in (general, lean):
                    s.crank_speed = math.nan
                    try:
                        s.do_step(t, h)
                    except Exception as e:
                        assert "crank_speed" in str(e)
                write([math.nan])
                try:
                    inst.step(t, h)
                except FmiError as e:
                    assert "crank_speed" in str(e)
                else:
                    raise AssertionError("not refused")
            for s in (general, lean):
                s.crank_speed = speed
                if derivative is not None:
                    s.set_real_input_derivatives([vr] * len(derivative[0]), *derivative)
            write([speed])
            if derivative is not None:
                inst.call(inst.fmu.setRealInputDerivatives, [vr] * len(derivative[0]), *derivative)
            before_c, before_lean = _c_steps(), lean_steps[0]
            lean_steps[0] += 1
            assert general.do_step(t, h) and lean.do_step(t, h)
            inst.step(t, h)
            took_c, took_lean = _c_steps() - before_c, lean_steps[0] - before_lean
            assert took_c in (0, 1) and took_lean in (0, 1)
            assert took_c <= took_lean, k   # only where the lean path applies
            taken += took_c
            both += took_lean
            t += h
            if k % 4 == 0:   # every output (crank_torque_mean computed with the next step)
                assert read() == [getattr(general, name) for name in OUTPUTS], k
            else:
                assert strains() == [general.coupler_mid_strain, general.rocker_mid_strain], k
            if k % 50 == 25:
                doc = fmu_state(inst)
                assert doc["model_state"] is not None
                ref = json.loads(json.dumps({"t": general.model.t, "theta": general.model.theta}))
                assert doc["model_state"]["t"] == ref["t"] and doc["model_state"]["theta"] == ref["theta"], k
                assert np.array_equal(np.array(doc["model_state"]["z"]["__ndarray__"]), general.model.z), k
                assert doc["values"]["crank_torque_mean"] == general.crank_torque_mean, k
                assert doc["model_state"]["history"] == general.model.history, k   # KeptHistory's samples
                assert len(general.model.history) == 64 or k < 64, k
            if k == 400:
                saved = (inst.get_state(), general._get_fmu_state(), lean._get_fmu_state(), t)
            if k == 450:   # back to k = 400
                inst.set_state(saved[0])
                general._set_fmu_state(saved[1])
                lean._set_fmu_state(saved[2])
                t = saved[3]
                inst.free_state(saved[0])
    assert both > 500 and taken > 0.9 * both, (taken, both)


def test_a_step_the_binarys_check_refuses_is_taken_by_the_general_path(fmu_paths, tmp_path):
    """With the lean step's strain limit made small (a patched FMU), the binary's compiled check refuses the
    steps whose strains are beyond it, and the general path (whose range is the table's) takes them: every
    output as the general path's in this process, and the binary's lean step still taken for the others."""
    module = slave_module("_elastic_linkage_fmu_lean_check")
    general, _ = _twins(module)
    old = b"lean.run, lean.integrator, lean.advance, lean.strain_limit = run, integrator, advance, lim\n"

    def small(text: bytes) -> bytes:
        assert text.count(old) == 1
        return text.replace(old, old.replace(b"advance, lim\n", b"advance, 2e-5\n"))

    fmu = patched_fmu(fmu_paths["ElasticLinkage"], tmp_path / "ElasticLinkage.fmu",
                      {"resources/ElasticLinkage.py": small})
    refused = 0
    with Instance(fmu, "binary") as inst:
        inst.initialize(0.0, 1.0, crank_speed=0.0)
        write, read = inst.real_writer(["crank_speed"]), inst.real_reader(list(OUTPUTS))
        for k in range(300):
            t = k * 1e-3
            general.crank_speed = _speed(t)
            assert general.do_step(t, 1e-3)
            write([_speed(t)])
            before = _c_steps()
            inst.step(t, 1e-3)
            refused += _c_steps() == before
            assert read() == [getattr(general, name) for name in OUTPUTS], k
    assert 50 < refused < 290, refused
