"""The FMU binary outside and inside Python: input derivatives and directional derivatives forwarded
to the slave (build/export/pyfmi2_bridge.c)."""
from __future__ import annotations

import ctypes
import zipfile

import pytest

from fmu_patch import patched_fmu

# appended to a copy of resources/DcMotor.py: the slave methods the bridge forwards to, recording
# what they receive (the real slaves' methods are tested with the models, tests/test_fmu_*.py)
RECORDING_METHODS = b'''

def _record_input_derivatives(self, vrs, orders, values):
    self._seen = (list(vrs), list(orders), list(values))


def _echo_directional_derivative(self, unknown_vrs, known_vrs, seed):
    seen = getattr(self, "_seen", ([], [], []))
    return [1000.0 * u + sum(k * s for k, s in zip(known_vrs, seed)) + sum(seen[2]) + len(seen[1])
            for u in unknown_vrs]


DcMotor.set_real_input_derivatives = _record_input_derivatives
DcMotor.get_directional_derivative = _echo_directional_derivative
'''


def renamed_slave(src, dst, model: str, module: str, appended: bytes):
    """A copy of the FMU whose slave module is resources/<module>.py = resources/<model>.py + appended.

    A new module name, so that the copy's code runs even where the host has already imported the
    original slave module (which the bridge shares per process until issue 8.2's isolation).
    """
    with zipfile.ZipFile(src) as z:
        code = z.read(f"resources/{model}.py")
    return patched_fmu(src, dst, {f"resources/{module}.py": code + appended,
                                  "resources/slavemodule.txt": module.encode()})


def _without(cls_name: str, *methods: str) -> bytes:
    return ("\n\n" + "\n".join(f"if hasattr({cls_name}, {m!r}):\n    delattr({cls_name}, {m!r})"
                               for m in methods) + "\n").encode()


def test_input_and_directional_derivatives_reach_the_slave(dc_motor_fmu, tmp_path, open_fmu):
    fmu = renamed_slave(dc_motor_fmu, tmp_path / "DcMotor.fmu", "DcMotor", "DcMotorRecording", RECORDING_METHODS)
    inst = open_fmu(fmu)
    assert inst.initialize() == 0
    inst.fmu.setRealInputDerivatives([0, 1], [1, 2], [2.5, -0.5])
    vr = (ctypes.c_uint * 2)(7, 9)
    known = (ctypes.c_uint * 2)(3, 4)
    seed = (ctypes.c_double * 2)(0.25, 2.0)
    out = (ctypes.c_double * 2)()
    assert inst.call(inst.fmu.fmi2GetDirectionalDerivative, inst.fmu.component, vr, 2, known, 2, seed, out) == 0
    # 1000 u + (3 * 0.25 + 4 * 2) + (2.5 - 0.5) + 2 orders
    assert list(out) == [7000.0 + 8.75 + 2.0 + 2, 9000.0 + 8.75 + 2.0 + 2]


def test_a_slave_without_the_methods_gives_fmi2error_naming_them(fmu_paths, tmp_path, open_fmu):
    name = "ElasticLinkage"
    fmu = renamed_slave(fmu_paths[name], tmp_path / f"{name}.fmu", name, "ElasticLinkageBare",
                        _without(name, "set_real_input_derivatives", "get_directional_derivative"))
    inst = open_fmu(fmu)
    assert inst.initialize() == 0
    vr = (ctypes.c_uint * 1)(0)
    order = (ctypes.c_int * 1)(1)
    value = (ctypes.c_double * 1)(1.0)
    assert inst.call(inst.fmu.fmi2SetRealInputDerivatives, inst.fmu.component, vr, 1, order, value) == 3
    assert inst.call(inst.fmu.fmi2GetDirectionalDerivative, inst.fmu.component, vr, 1, vr, 1, value, value) == 3
    errors = inst.errors()
    assert any("has no method set_real_input_derivatives" in e for e in errors), errors
    assert any("has no method get_directional_derivative" in e for e in errors), errors
    assert inst.step(0.0, 1e-4) == 0  # the instance stays usable
