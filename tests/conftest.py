"""Shared fixtures: the FMUs are built once per test session, into a temporary folder.

The build runs `build/build.py --out <tmp>` in its own process (as a user runs
it), so that pythonfmu's build-time imports do not enter the test process.
"""
from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

# First, before any test module imports numpy: harness sets a single-threaded BLAS (as
# `python -m harness` runs), so that results computed in this process equal those of the
# reproduce workers, which import harness first (tests/test_reproduce_jobs.py).
import harness  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]
#: One FMU per slave script (fmu_src/slaves/<Model>.py).
MODELS = tuple(sorted(p.stem for p in (ROOT / "fmu_src" / "slaves").glob("*.py")))


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """Folder with every FMU (one per slave script), built by build/build.py."""
    out = tmp_path_factory.mktemp("fmus")
    ssp = out.parent / "LinkageDrive.ssp"  # build.py also packs the SSP: keep it out of the source tree
    run = subprocess.run([sys.executable, str(ROOT / "build" / "build.py"), "--out", str(out), "--ssp", str(ssp)],
                         capture_output=True, text=True)
    if run.returncode != 0:
        pytest.fail(f"build/build.py failed (exit {run.returncode}):\n{run.stdout}\n{run.stderr}")
    return out


@pytest.fixture(scope="session")
def fmu_paths(fmu_dir) -> dict[str, Path]:
    """{model name: FMU path} for every built FMU."""
    paths = {name: fmu_dir / f"{name}.fmu" for name in MODELS}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    assert not missing, f"not built: {missing}"
    return paths


@pytest.fixture(scope="session")
def dc_motor_fmu(fmu_paths) -> Path:
    return fmu_paths["DcMotor"]


@pytest.fixture(scope="session")
def read_reference():
    """read_reference(fmu) -> structured array of documentation/<Model>_ref.csv inside the FMU."""
    import tempfile

    from fmpy.util import read_csv

    def read(fmu: Path):
        with zipfile.ZipFile(fmu) as z, tempfile.TemporaryDirectory() as tmp:
            return read_csv(z.extract(f"documentation/{fmu.stem}_ref.csv", tmp))
    return read


@pytest.fixture(scope="session")
def cli_example(fmu_dir, tmp_path_factory):
    """cli_example(text) -> (out_dir, Result): a worked example printed by ``python -m harness
    <subcommand> --help``, run once per session in this process, its --out inside a temporary
    folder, on the FMUs of the fmu_dir fixture."""
    import shlex

    from harness.__main__ import run

    cache = {}

    def run_example(text):
        if text not in cache:
            argv = shlex.split(text)
            assert argv[:3] == ["python", "-m", "harness"] and "--out" in argv, text
            argv = argv[3:]
            i = argv.index("--out") + 1
            argv[i] = str(tmp_path_factory.mktemp(argv[0]) / argv[i])
            if argv[0] != "table1" and "--fmu-dir" not in argv:
                argv += ["--fmu-dir", str(fmu_dir)]
            cache[text] = (Path(argv[i]), run(argv + ["--quiet"])[1])
        return cache[text]
    return run_example


@pytest.fixture
def open_fmu():
    """open_fmu(path, instance_name="test", logging_on=False) -> harness.fmi.Instance with
    strict=False (calls return their FMI status); every instance is freed at teardown."""
    from harness.fmi import Instance

    instances = []

    def open_(path, instance_name="test", logging_on=False):
        instances.append(Instance(path, instance_name, logging_on=logging_on, strict=False))
        return instances[-1]
    yield open_
    for instance in instances:
        instance.close()


@pytest.fixture(scope="session")
def rss_over_cycles():
    """rss_over_cycles(fmu_path, model_identifier) -> (RSS after 10 warm-up cycles, after 100 more) [MB].

    A cycle: instantiate, setupExperiment, initialization mode, one doStep of
    1 ms, terminate, freeInstance (harness.fmi.Instance on one extraction).
    """
    import ctypes
    import gc
    import os

    from harness.fmi import Archive, Instance

    try:      # glibc keeps freed heap pages mapped (RSS then rises to a plateau that depends on what
        # ran before: ~23 MB for the linkage when this test runs alone, none after the whole suite);
        # malloc_trim returns them, so that what remains is what the cycles keep
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):
        trim = None

    def rss_mb():
        if trim is not None:
            trim(0)
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6

    def measure(fmu_path, model_identifier):
        archive = Archive.load(fmu_path)
        assert archive.model_description.coSimulation.modelIdentifier == model_identifier
        samples = []
        for k in range(110):
            with Instance(archive, f"c{k}") as fmu:
                fmu.initialize()
                fmu.step(0.0, 1e-3)
            if k in (9, 109):
                gc.collect()
                samples.append(rss_mb())
        return samples[0], samples[1]

    return measure
