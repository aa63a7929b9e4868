"""Test helpers: an FMU state as its JSON document; patched copies of a built FMU; the C host tests/fmi_host.c
(fixtures c_host, extracted)."""
from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import zipfile
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
import pytest


def fmu_state(inst) -> dict:
    """The FMU's complete state as the FMU serializes it (JSON) of a harness.fmi.Instance, e.g. its clock."""
    state = inst.fmu.getFMUstate()
    try:
        return json.loads(bytes(inst.fmu.serializeFMUstate(state)).decode())
    finally:
        inst.fmu.freeFMUstate(state)


def last_message(inst, min_status=2) -> str:
    """The newest message the instance logged with a status of at least min_status (2 warning, 3 error), or ""."""
    texts = [text for status, _, text in inst.messages if status >= min_status]
    return texts[-1] if texts else ""


def set_state_json(inst, doc) -> int:
    """fmi2DeSerializeFMUstate + fmi2SetFMUstate of a (possibly forged) JSON state; the status of the set."""
    state = inst.fmu.deSerializeFMUstate(json.dumps(doc).encode())
    try:
        return inst.call(inst.fmu.setFMUstate, state)
    finally:
        inst.fmu.freeFMUstate(state)


def patched_fmu(src: Path, dst: Path, edits: Mapping[str, Callable[[bytes], bytes] | bytes | None]) -> Path:
    """Write dst: src with the archive members of `edits` changed.

    A callable receives the member's bytes (b"" for a new member) and returns the new ones; bytes
    replace the member; None removes it.
    """
    dst.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        names = zin.namelist()
        for info in zin.infolist():
            edit = edits.get(info.filename, ...)
            if edit is ...:
                zout.writestr(info, zin.read(info))
            elif edit is not None:
                zout.writestr(info, edit(zin.read(info)) if callable(edit) else edit)
        for name, edit in edits.items():
            if name not in names and edit is not None:
                zout.writestr(name, edit(b"") if callable(edit) else edit)
    return dst


HOST_SOURCE = Path(__file__).resolve().parent / "fmi_host.c"


@pytest.fixture(scope="session")
def c_host(tmp_path_factory) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler")
    exe = tmp_path_factory.mktemp("host") / "fmi_host"
    subprocess.run([cc, "-std=c11", "-O2", "-pthread", str(HOST_SOURCE), "-o", str(exe), "-ldl"], check=True)
    return exe


@pytest.fixture(scope="session")
def extracted(fmu_paths, tmp_path_factory) -> dict[str, Path]:
    """{model: folder} with each FMU extracted whole."""
    root = tmp_path_factory.mktemp("extracted")
    out = {}
    for name, path in fmu_paths.items():
        with zipfile.ZipFile(path) as z:
            z.extractall(root / name)
        out[name] = root / name
    return out


def read_md(folder: Path):
    from fmpy import read_model_description

    return read_model_description(str(folder / "modelDescription.xml"))


def vr_of(md, name: str) -> int:
    return next(v.valueReference for v in md.modelVariables if v.name == name)


def real_outputs(md) -> list[int]:
    return [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]


def blas_settings() -> dict[str, str]:
    """This process's OpenBLAS settings (OPENBLAS_CORETYPE, ...): an OpenBLAS that picks another core's
    kernels rounds differently (1e-11 of the outputs' peaks), so a host compared with fmpy in this process
    gets them too; nothing of Python's environment."""
    return {k: v for k, v in os.environ.items() if k.startswith("OPENBLAS_")}


def run_host(c_host, tmp_path, lines, env=None, timeout=120):
    """Run the C host on the config `lines` with the environment env (default: empty) and this process's
    OpenBLAS settings (blas_settings)."""
    cfg = tmp_path / f"host{len(list(tmp_path.glob('host*.cfg')))}.cfg"
    cfg.write_text("\n".join(lines) + "\n")
    return subprocess.run([str(c_host), str(cfg)], capture_output=True, text=True,
                          env={**blas_settings(), **(env or {})}, timeout=timeout)


def host_rows(run) -> np.ndarray:
    return np.array([[float(x) for x in line.split()[3:]] for line in run.stdout.splitlines()
                     if line.startswith("step ")])


def fmu_line(folder: Path, guid: str | None = None) -> str:
    md = read_md(folder)
    return f"fmu {folder} {md.coSimulation.modelIdentifier} {guid or md.guid}"


SLAVES = Path(__file__).resolve().parents[1] / "fmu_src" / "slaves"


def slave_module(tag: str):
    """fmu_src/slaves/ElasticLinkage.py loaded as a module of its own name tag (its slave driven directly,
    without an FMU)."""
    spec = importlib.util.spec_from_file_location(tag, SLAVES / "ElasticLinkage.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def initialized_slave(module, instance_name: str, **values):
    """module's ElasticLinkage set up at t = 0 with values (inputs and parameters, set in their order) in
    initialization mode, then in step mode."""
    slave = module.ElasticLinkage(instance_name=instance_name, resources=".", visible=False, logger=None)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    for name, value in values.items():
        setattr(slave, name, value)
    slave.exit_initialization_mode()
    return slave
