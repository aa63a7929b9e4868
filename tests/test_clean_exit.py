"""The FMUs let a finished process exit cleanly (pythonfmu's binary did not: build/export/README.md).

A user's script — simulate every FMU a few times with fmpy, then do numpy
work — must exit 0, every time; so must a C host without Python
(tests/fmi_host.c, empty environment) that co-simulates two FMUs, with the
interpreter the FMU binary started itself. The scripts run in a subprocess only
so that their exit status can be measured; nothing here hides an exit status.

Opt-in comparison with pythonfmu's original binary (no assertion on it, the
abort is random): LINKDAMP_MEASURE_ORIGINAL=100 pytest -s tests/test_clean_exit.py
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from fmu_tools import c_host, extracted, fmu_line, read_md, run_host, vr_of  # noqa: F401 (fixtures)

ROOT = Path(__file__).resolve().parents[1]

HARNESS = r'''
import sys
import numpy as np
from fmpy import read_model_description, simulate_fmu

repeat = int(sys.argv[1])
for path in sys.argv[2:]:
    experiment = read_model_description(path).defaultExperiment
    start, step = float(experiment.startTime), float(experiment.stepSize)
    for _ in range(repeat):
        result = simulate_fmu(path, start_time=start, stop_time=start + 3 * step, output_interval=step)
        assert len(result) == 4 and np.all(np.isfinite(result[result.dtype.names[-1]]))
a = np.random.default_rng(1).normal(size=(300, 40))
x, *_ = np.linalg.lstsq(a, a @ np.arange(40.0), rcond=None)
spectrum = np.fft.rfft(a[:, 0])
assert np.allclose(x, np.arange(40.0)) and np.isfinite(spectrum).all()
print("harness finished")
'''


def pinned(k: int) -> tuple[str, ...]:
    """Prefix running a process on one CPU (the k-th allowed one), if taskset exists.

    On one CPU, pythonfmu's interpreter thread and the main thread interleave so
    that its exit-time heap corruption aborts far more often (43 of 100 runs of
    one script, against about 1 in 100 unpinned): the harshest condition for a
    clean exit.
    """
    cpus = sorted(os.sched_getaffinity(0))
    return ("taskset", "-c", str(cpus[k % len(cpus)])) if shutil.which("taskset") else ()


def run_harness(script: Path, fmus, repeat: int = 3, prefix=(), env=None, timeout=300):
    return subprocess.run([*prefix, sys.executable, str(script), str(repeat), *map(str, fmus)],
                          capture_output=True, text=True, env=env, timeout=timeout)


@pytest.fixture(scope="module")
def harness(tmp_path_factory) -> Path:
    script = tmp_path_factory.mktemp("clean_exit") / "clean_exit_harness.py"
    script.write_text(HARNESS)
    return script


def test_twenty_of_twenty_runs_exit_zero(harness, fmu_paths):
    with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:  # independent processes
        runs = list(pool.map(lambda k: run_harness(harness, fmu_paths.values(), prefix=pinned(k)), range(20)))
    codes = [run.returncode for run in runs]
    bad = [run for run in runs if run.returncode != 0]
    assert codes == [0] * 20, f"exit codes {Counter(codes)}; first failure:\n{bad[0].stderr[-2000:]}"
    assert all("harness finished" in run.stdout for run in runs)


def _valgrind_records(valgrind_log: str, start: str) -> list[list[str]]:
    """The records of a valgrind log whose first line matches the regex `start`, each a list of lines."""
    records, current = [], None
    for line in valgrind_log.splitlines():
        body = re.sub(r"^==\d+== ?", "", line)
        if re.match(start, body):
            current = [body]
            records.append(current)
        elif current is not None:
            if body.strip() == "":
                current = None
            else:
                current.append(body)
    return records


def _invalid_accesses(valgrind_log: str) -> list[str]:
    """The 'Invalid read/write/free' records of a valgrind log, one string each."""
    return ["\n".join(r) for r in _valgrind_records(valgrind_log, r"Invalid (read|write|free)")]


def _reports_of_the_fmu_binary(valgrind_log: str) -> tuple[list[str], list[str]]:
    """(invalid accesses with an FMU binary in their stack, other reports that are the FMU binary's).

    A report other than an invalid access (e.g. an uninitialised value) counts as the binary's if its
    error site (the `at` frame) is in the binary, or if that site is seen only in reports whose stack
    passes through the binary: the interpreter's own reports (CPython without valgrind support makes
    some) appear with the same site from Python's own stacks as well.
    """
    records = _valgrind_records(valgrind_log, r"(Invalid (read|write|free)|Use of uninitialised|Conditional jump|"
                                              r"Syscall param|Mismatched free|Source and destination overlap)")
    def ours(r):
        return any("/binaries/linux64/" in line for line in r)
    def site(r):
        return re.sub(r"0x[0-9A-F]+", "", r[1]).strip() if len(r) > 1 else r[0]
    invalid = ["\n".join(r) for r in records if r[0].startswith("Invalid") and ours(r)]
    elsewhere = {site(r) for r in records if not ours(r)}
    other = ["\n".join(r) for r in records if not r[0].startswith("Invalid") and ours(r)
             and ("/binaries/linux64/" in r[1] or site(r) not in elsewhere)]
    return invalid, other


def test_every_fmu_ships_the_same_binary(fmu_paths):
    binaries = {}
    for name, path in fmu_paths.items():
        with zipfile.ZipFile(path) as z:
            binaries[name] = z.read(f"binaries/linux64/{name}.so")
    assert len(set(binaries.values())) == 1, "the FMUs ship different linux64 binaries"


def _valgrind_python_host(harness, fmu_paths, folder):
    """The user's script under valgrind: one run (valgrind is slow) with the cheapest model, as every
    FMU ships the same binary (test_every_fmu_ships_the_same_binary) and what is checked is that
    binary's behaviour at process exit. (the run, valgrind's log)"""
    log = folder / "valgrind_python.log"
    env = dict(os.environ, PYTHONMALLOC="malloc")  # plain malloc: valgrind sees every Python block
    run = run_harness(harness, [fmu_paths["DcMotor"]], repeat=2, env=env, timeout=900,
                      prefix=("valgrind", "--error-exitcode=0", f"--log-file={log}"))
    return run, log.read_text() if log.exists() else ""


def _valgrind_c_host(c_host, extracted, folder):
    """The C host's co-simulation (2 steps) under valgrind, with an empty environment. (the run, the log)"""
    log = folder / "valgrind_c_host.log"
    cfg = folder / "cosim.cfg"
    cfg.write_text("\n".join(_cosim_config(extracted, steps=2)) + "\n")
    run = subprocess.run(["valgrind", "--error-exitcode=0", f"--log-file={log}", str(c_host), str(cfg)],
                         capture_output=True, text=True, env={}, timeout=900)
    return run, log.read_text() if log.exists() else ""


@pytest.fixture(scope="module")
def valgrind_runs(harness, fmu_paths, c_host, extracted, tmp_path_factory):
    """Both valgrind runs, started together (independent processes, one per CPU): {"python", "c_host"}
    -> a future of (the run, valgrind's log)."""
    folder = tmp_path_factory.mktemp("valgrind")
    with ThreadPoolExecutor(max_workers=2) as pool:
        yield {"python": pool.submit(_valgrind_python_host, harness, fmu_paths, folder),
               "c_host": pool.submit(_valgrind_c_host, c_host, extracted, folder)}


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_valgrind_sees_no_invalid_access_in_the_fmu_binary(valgrind_runs):
    run, text = valgrind_runs["python"].result()
    assert run.returncode == 0, run.stderr[-2000:]
    assert "harness finished" in run.stdout
    assert "ERROR SUMMARY" in text
    records = _invalid_accesses(text)
    in_fmu = [r for r in records if "/binaries/linux64/" in r or "finalizePythonInterpreter" in r]
    assert in_fmu == [], "invalid accesses in the FMU binary:\n\n" + "\n\n".join(in_fmu)
    # nor any other valgrind report of the binary (uninitialised values, ...)
    invalid, other = _reports_of_the_fmu_binary(text)
    assert invalid == [] and other == [], "valgrind reports of the FMU binary:\n\n" + "\n\n".join(other)
    others = sorted({r.splitlines()[1].strip() if len(r.splitlines()) > 1 else r for r in records})
    print(f"\nvalgrind: {len(records)} invalid accesses, none in the FMU binary; elsewhere at: {others}")


@pytest.mark.skipif(not os.environ.get("LINKDAMP_MEASURE_ORIGINAL"),
                    reason="opt-in: LINKDAMP_MEASURE_ORIGINAL=<runs>")
def test_measure_pythonfmu_original_binary(harness, fmu_paths, tmp_path):
    runs = int(os.environ["LINKDAMP_MEASURE_ORIGINAL"])
    out = tmp_path / "original"
    build = subprocess.run([sys.executable, str(ROOT / "build" / "build.py"), "--out", str(out),
                            "--keep-pythonfmu-binary"], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    original = [out / p.name for p in fmu_paths.values()]
    counts = {"original": Counter(), "fixed": Counter()}
    for k in range(runs):
        counts["original"][run_harness(harness, original, prefix=pinned(k)).returncode] += 1
        counts["fixed"][run_harness(harness, fmu_paths.values(), prefix=pinned(k)).returncode] += 1
    print(f"\nexit codes over {runs} runs each: {dict(counts['original'])} with pythonfmu's binary, "
          f"{dict(counts['fixed'])} with ours")
    assert counts["fixed"] == Counter({0: runs})


# ------------------------------------------------------------------ a C host without Python
def _cosim_config(extracted, steps: int) -> list[str]:
    motor, linkage = extracted["DcMotor"], extracted["ElasticLinkage"]
    mm, ml = read_md(motor), read_md(linkage)
    return [fmu_line(motor), fmu_line(linkage), f"set 1 {vr_of(ml, 'crank_speed')} 0.0",  # both at rest
            f"connect 0 {vr_of(mm, 'speed')} 1 {vr_of(ml, 'crank_speed')}",
            f"connect 1 {vr_of(ml, 'crank_torque')} 0 {vr_of(mm, 'load_torque')}", f"output 0 {vr_of(mm, 'speed')}",
            f"steps {steps} 0.001", "state 1", "threads"]


def test_a_c_host_exits_zero_twenty_of_twenty_times(c_host, extracted, tmp_path):
    lines = _cosim_config(extracted, steps=5)
    with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:  # independent processes
        runs = list(pool.map(lambda k: run_host(c_host, tmp_path / f"run{k}", lines),
                             [(tmp_path / f"run{k}").mkdir() or k for k in range(20)]))
    codes = [run.returncode for run in runs]
    bad = [run for run in runs if run.returncode != 0]
    assert codes == [0] * 20, f"exit codes {Counter(codes)}; first failure:\n{bad[0].stdout}{bad[0].stderr[-2000:]}"
    assert all(run.stdout.rstrip().endswith("done") for run in runs)


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_valgrind_sees_nothing_of_the_fmu_binary_in_a_c_host(valgrind_runs):
    """The loader's path: libpython loaded and the interpreter started by the FMU binary, two FMUs,
    a thread per FMU, FMU states, then exit without finalizing the interpreter."""
    run, text = valgrind_runs["c_host"].result()
    assert run.returncode == 0, run.stdout + run.stderr[-2000:]
    assert run.stdout.rstrip().endswith("done")
    assert "ERROR SUMMARY" in text
    invalid, other = _reports_of_the_fmu_binary(text)
    assert invalid == [], "invalid accesses in the FMU binary:\n\n" + "\n\n".join(invalid)
    assert other == [], "valgrind reports of the FMU binary:\n\n" + "\n\n".join(other)
