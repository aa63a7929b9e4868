"""The FMU binaries outside and inside Python (build/export: fmi2_loader.c, pyfmi2_bridge.c).

- Inside Python (fmpy): input derivatives and directional derivatives are forwarded to the slave.
- Outside Python: a C host (tests/fmi_host.c) started with an empty environment (but for the OpenBLAS
  settings of the test process, fmu_tools.blas_settings) runs every FMU and
  the motor-linkage co-simulation, from one thread and from a thread per FMU, with the results of
  fmpy to 1e-12; every way fmi2Instantiate can fail is a message, NULL, and a host that goes on.
"""
from __future__ import annotations

import ctypes
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmu_tools import (read_md, real_outputs, vr_of, c_host, extracted, fmu_line, host_rows,  # noqa: F401 (fixtures)
                       patched_fmu, run_host)

import importlib.util  # noqa: E402

_spec = importlib.util.spec_from_file_location("native", Path(__file__).resolve().parents[1] / "build" / "native.py")
native = importlib.util.module_from_spec(_spec)  # build/native.py (build/ is not a package)
_spec.loader.exec_module(native)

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
    original slave module (which the bridge shares per process until each FMU got its own modules).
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


# ------------------------------------------------------------------ a C host without Python
# tests/fmi_host.c: dlopen, no Python linked, run with an empty environment (env -i), as a desktop
# launcher starts an FMI tool. Exit status 3 = fmi2Instantiate returned NULL (the host survived it).
STEPS, STATE_AT = 100, 50


def fmpy_jacobi(folders, connections, outputs, h, steps=STEPS, sets=()) -> np.ndarray:
    """The same schedule as fmi_host.c, through fmpy in this process."""
    from fmpy.fmi2 import FMU2Slave

    fmus = []
    for k, folder in enumerate(folders):
        md = read_md(folder)
        f = FMU2Slave(guid=md.guid, unzipDirectory=str(folder), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=f"fmpy{k}")
        f.instantiate()
        f.setupExperiment(None, 0.0)
        f.enterInitializationMode()
        fmus.append(f)
    for i, vr, value in sets:
        fmus[i].setReal([vr], [value])
    for f in fmus:
        f.exitInitializationMode()
    rows = []
    for k in range(1, steps + 1):
        values = [fmus[i].getReal([vr])[0] for i, vr, _, _ in connections]
        for (_, _, j, vr2), v in zip(connections, values):
            fmus[j].setReal([vr2], [v])
        for f in fmus:
            f.doStep((k - 1) * h, h)
        rows.append([fmus[i].getReal([vr])[0] for i, vr in outputs])
    for f in fmus:
        f.terminate()
        f.freeInstance()
    return np.array(rows)


def assert_rows_close(got, want, rtol=1e-12):
    assert got.shape == want.shape, (got.shape, want.shape)
    scale = np.maximum(np.max(np.abs(want), axis=0), 1e-300)
    worst = np.max(np.abs(got - want) / scale)
    assert worst <= rtol, f"largest difference {worst:.3e} of the column's peak (tolerance {rtol})"


@pytest.mark.parametrize("model", ["ElasticLinkage", "DampedCantilever", "DcMotor"])
def test_each_fmu_runs_in_a_c_host_with_an_empty_environment(model, c_host, extracted, tmp_path):
    folder = extracted[model]
    md = read_md(folder)
    h = float(md.defaultExperiment.stepSize)
    outs = real_outputs(md)
    run = run_host(c_host, tmp_path, [fmu_line(folder), *[f"output 0 {vr}" for vr in outs],
                                      f"steps {STEPS} {h!r}", f"state {STATE_AT}"])
    assert run.returncode == 0, run.stdout + run.stderr
    assert "rerun identical" in run.stdout and run.stdout.rstrip().endswith("done")
    got = host_rows(run)
    assert np.all(np.isfinite(got)) and np.ptp(got[:, 0]) > 0
    assert_rows_close(got, fmpy_jacobi([folder], [], [(0, vr) for vr in outs], h))


@pytest.mark.parametrize("threads", [False, True], ids=["one thread", "a thread per FMU"])
def test_motor_and_linkage_cosimulate_in_one_c_process(threads, c_host, extracted, tmp_path):
    motor, linkage = extracted["DcMotor"], extracted["ElasticLinkage"]
    mm, ml = read_md(motor), read_md(linkage)
    connections = [(0, vr_of(mm, "speed"), 1, vr_of(ml, "crank_speed")),
                   (1, vr_of(ml, "crank_torque"), 0, vr_of(mm, "load_torque"))]
    outputs = [(0, vr_of(mm, "speed")), (0, vr_of(mm, "current")), (1, vr_of(ml, "crank_torque")),
               (1, vr_of(ml, "rocker_mid_strain"))]
    h = 1e-3
    # the linkage starts with the motor, at rest; explicit (Jacobi) coupling needs the motor's flywheel
    sets = [(1, vr_of(ml, "crank_speed"), 0.0), (0, vr_of(mm, "flywheel_inertia"), 0.15)]
    run = run_host(c_host, tmp_path, [fmu_line(motor), fmu_line(linkage), *[f"set {i} {vr} {v!r}" for i, vr, v in sets],
                                      *[f"connect {i} {a} {j} {b}" for i, a, j, b in connections],
                                      *[f"output {i} {vr}" for i, vr in outputs], f"steps {STEPS} {h!r}",
                                      f"state {STATE_AT}", *(["threads"] if threads else [])])
    assert run.returncode == 0, run.stdout + run.stderr
    assert "rerun identical" in run.stdout
    got = host_rows(run)
    assert got[-1, 0] > 1.0 and np.ptp(got[:, 2]) > 0  # the motor turned the linkage, which loaded it
    assert_rows_close(got, fmpy_jacobi([motor, linkage], connections, outputs, h, sets=sets))


# ------------------------------------------------------------------ failure paths: message, NULL, host survives
def _copy(folder: Path, dst: Path) -> Path:
    shutil.copytree(folder, dst)
    return dst


def _edit_record(folder: Path, **values) -> None:
    record = folder / "resources" / native.RECORD_NAME
    lines = [line for line in record.read_text().splitlines() if line.split("=")[0] not in values]
    record.write_text("\n".join([*lines, *(f"{k}={v}" for k, v in values.items())]) + "\n")


def _failed(run) -> str:
    assert run.returncode == 3, f"exit {run.returncode}:\n{run.stdout}\n{run.stderr}"
    assert "fmi2Instantiate of" in run.stdout and "returned NULL" in run.stdout
    return run.stderr


def test_a_wrong_libpython_path_is_named_with_the_variable_to_set(c_host, extracted, tmp_path):
    folder = _copy(extracted["DcMotor"], tmp_path / "m")
    _edit_record(folder, libpython="/nonexistent/lib/libpython3.11.so.1.0")
    log = _failed(run_host(c_host, tmp_path, [fmu_line(folder), "steps 1 0.001"]))
    assert "libpython /nonexistent/lib/libpython3.11.so.1.0" in log and "cannot be opened" in log, log
    assert str(folder / "resources" / native.RECORD_NAME) in log and native.ENV_VAR in log, log


def test_a_python_without_shared_libpython_or_of_another_version_is_refused(c_host, extracted, tmp_path):
    static = _copy(extracted["DcMotor"], tmp_path / "static")
    _edit_record(static, libpython="")
    log = _failed(run_host(c_host, tmp_path, [fmu_line(static), "steps 1 0.001"]))
    assert "has no shared libpython" in log and native.ENV_VAR in log, log
    other = _copy(extracted["DcMotor"], tmp_path / "other")
    _edit_record(other, version="3.99")
    log = _failed(run_host(c_host, tmp_path, [fmu_line(other), "steps 1 0.001"]))
    assert "but the record says 3.99" in log, log


def test_the_variable_naming_a_python_without_numpy_names_package_and_interpreter(c_host, extracted, tmp_path):
    bare = tmp_path / "bare-venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(bare)], check=True)
    log = _failed(run_host(c_host, tmp_path, [fmu_line(extracted["DcMotor"]), "steps 1 0.001"],
                           env={native.ENV_VAR: str(bare)}))
    assert "needs the Python package numpy" in log and str(bare / "bin" / "python") in log, log
    # the variable naming nothing usable
    log = _failed(run_host(c_host, tmp_path, [fmu_line(extracted["DcMotor"]), "steps 1 0.001"],
                           env={native.ENV_VAR: str(tmp_path / "nothing")}))
    assert f"{native.ENV_VAR}={tmp_path / 'nothing'} is neither an executable python" in log, log


def test_the_variable_naming_a_complete_venv_runs_the_fmu(c_host, extracted, tmp_path):
    run = run_host(c_host, tmp_path, [fmu_line(extracted["DcMotor"]), "output 0 2", "steps 5 0.001"],
                   env={native.ENV_VAR: sys.prefix})
    assert run.returncode == 0, run.stdout + run.stderr
    assert host_rows(run).shape == (5, 1)


def test_a_wrong_guid_is_refused(c_host, extracted, tmp_path):
    log = _failed(run_host(c_host, tmp_path, [fmu_line(extracted["DcMotor"], guid="not-the-guid"), "steps 1 0.001"]))
    assert "fmuGUID not-the-guid does not match the guid" in log, log


def test_a_slave_raising_at_construction_is_reported_whole(c_host, extracted, tmp_path):
    folder = _copy(extracted["DcMotor"], tmp_path / "m")
    script = folder / "resources" / "DcMotor.py"
    long_text = "x" * 5000 + " END OF A LONG MESSAGE"
    script.write_text(script.read_text() + f"\n\ndef _raise(self, **kw):\n    raise RuntimeError({long_text!r})\n\n"
                      "DcMotor.__init__ = _raise\n")
    log = _failed(run_host(c_host, tmp_path, [fmu_line(folder), "steps 1 0.001"]))
    assert "RuntimeError: " + long_text in log, log[-500:]


def test_each_fmu_documents_how_it_finds_python_and_ships_no_win64_binary(fmu_paths):
    for name, path in fmu_paths.items():
        with zipfile.ZipFile(path) as z:
            page = z.read("documentation/index.html").decode()
            names = z.namelist()
            record = z.read(f"resources/{native.RECORD_NAME}").decode()
        assert native.ENV_VAR in page and native.RECORD_NAME in page, name
        assert not [n for n in names if n.startswith("binaries/win64/")], name
        assert {f"binaries/linux64/{name}.so", f"binaries/linux64/{native.BRIDGE_NAME}"} <= set(names)
        assert f"version={sys.version_info[0]}.{sys.version_info[1]}" in record.splitlines()
