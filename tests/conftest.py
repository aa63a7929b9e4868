"""Shared fixtures: the FMUs are built once per test session, into a temporary folder; the slowest
references are computed in a second process while the suite runs.

The build runs `build/build.py --out <tmp>` in its own process (as a user runs
it), so that pythonfmu's build-time imports do not enter the test process. It
starts with the session and runs beside the first tests.

A test marked ``@pytest.mark.background.with_args(f, ..., name=value)`` gets ``f(**arguments)``
from the fixture ``background`` (``background(f)``): the marker's keywords and the test's
parameters that f names. Every such job of the selected tests is known when the session starts;
one worker process computes them, from the last test's end, while this process runs the tests in
order and computes itself a job that the worker has not started. The function and its arguments
are the same either way: only the process differs. ``LINKDAMP_TEST_WORKER=0`` (or a single CPU)
computes every job in the test's own process.
"""
from __future__ import annotations

import concurrent.futures
import inspect
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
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


class _Build:
    """build/build.py --out <tmp> in its own process, started once."""

    def __init__(self, tmp_path_factory):
        self.out = tmp_path_factory.mktemp("fmus")
        ssp = self.out.parent / "LinkageDrive.ssp"  # build.py also packs the SSP: keep it out of the source tree
        self.log = self.out.parent / "build.log"
        with open(self.log, "w") as log:
            self.process = subprocess.Popen([sys.executable, str(ROOT / "build" / "build.py"), "--out",
                                             str(self.out), "--ssp", str(ssp)], stdout=log, stderr=subprocess.STDOUT)

    def wait(self) -> Path:
        if self.process.wait() != 0:
            pytest.fail(f"build/build.py failed (exit {self.process.returncode}):\n{self.log.read_text()}")
        return self.out


class _Job:
    def __init__(self, function, kwargs):
        self.function, self.kwargs, self.state, self.value, self.error = function, kwargs, "queued", None, None


def _job_key(function, item):
    """(key, kwargs) of a function of the item's background markers: its keyword arguments are the
    marker's keywords and the item's parameters that the function names."""
    params = dict(item.callspec.params) if hasattr(item, "callspec") else {}
    for marker in item.iter_markers("background"):
        if function in marker.args:
            params.update(marker.kwargs)
    kwargs = {name: params[name] for name in inspect.signature(function).parameters if name in params}
    return (function.__module__, function.__qualname__, tuple(kwargs.items())), kwargs


class _Background:
    """The jobs of the session's marked tests, in test order, and the thread that hands them one at a
    time (the last queued first) to a single worker process."""

    def __init__(self, items):
        self.jobs: dict = {}
        for item in items:
            for marker in item.iter_markers("background"):
                for function in marker.args:
                    key, kwargs = _job_key(function, item)
                    self.jobs.setdefault(key, _Job(function, kwargs))
        self.cond = threading.Condition()
        self.pool = self.thread = self.worker_pid = None
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        if self.jobs and cpus >= 2 and os.environ.get("LINKDAMP_TEST_WORKER", "1") != "0":
            self.pool = concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
            self.thread = threading.Thread(target=self._feed, name="background-jobs", daemon=True)
            self.thread.start()

    def _feed(self):
        try:
            pid = self.pool.submit(os.getpid).result()   # the worker's, for close() to stop a running job
        except BaseException:  # noqa: BLE001 (no worker: the tests compute their jobs themselves)
            pid = None
        with self.cond:
            self.worker_pid = pid
        while True:
            with self.cond:
                queued = [job for job in self.jobs.values() if job.state == "queued"]
                if not queued or self.pool is None:
                    return
                job = queued[-1]
                job.state = "worker"
                pool = self.pool
            try:
                value, error = pool.submit(job.function, **job.kwargs).result(), None
            except BaseException as exc:  # noqa: BLE001 (the test that needs it raises it)
                value, error = None, exc
            with self.cond:
                job.value, job.error, job.state = value, error, "done"
                self.cond.notify_all()

    def result(self, function, item):
        key, kwargs = _job_key(function, item)
        with self.cond:
            job = self.jobs.setdefault(key, _Job(function, kwargs))
            here = job.state == "queued"
            if here:
                job.state = "here"
            while not here and job.state != "done":
                self.cond.wait()
        if here:
            try:
                job.value = function(**kwargs)
            except BaseException as exc:  # noqa: BLE001
                job.error = exc
            job.state = "done"
        if job.error is not None:
            raise job.error
        return job.value

    def close(self):
        with self.cond:
            pool, self.pool = self.pool, None
        if pool is not None:
            busy = any(job.state == "worker" for job in self.jobs.values())
            if busy and self.worker_pid is not None:   # a job still running: stop it
                try:
                    os.kill(self.worker_pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
            pool.shutdown(wait=True, cancel_futures=True)
            self.thread.join()


@pytest.fixture(scope="session", autouse=True)
def _session_start(request, tmp_path_factory):
    """Start the FMU build (if a selected test needs the FMUs) and the background jobs."""
    items = request.session.items
    build = _Build(tmp_path_factory) if any("fmu_dir" in item.fixturenames for item in items) else None
    jobs = _Background(items)
    yield build, jobs
    jobs.close()
    if build is not None and build.process.poll() is None:
        build.process.kill()
        build.process.wait()


@pytest.fixture
def background(request, _session_start):
    """background(f) -> f(**its arguments) (module docstring), computed by the worker or here."""
    return lambda function: _session_start[1].result(function, request.node)


@pytest.fixture(scope="session")
def fmu_dir(_session_start, tmp_path_factory) -> Path:
    """Folder with every FMU (one per slave script), built by build/build.py."""
    return (_session_start[0] or _Build(tmp_path_factory)).wait()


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
