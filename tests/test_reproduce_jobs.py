"""reproduce with worker processes: the same report and files as one after the other."""
import os
import re

import pytest

from harness.reproduce import run_reproduce

EXAMPLE = "python -m harness reproduce --quick --out quick --parts table1 pade"  # reproduce --help


def _without_timings(text):
    text = re.sub(r"\| (table1|pade) \| done \| [0-9.]+ \|", r"| \1 | done | |", text)
    return re.sub(r"Total [0-9.]+ s.*", "Total", text)


def test_two_processes_give_the_sequential_report(cli_example, fmu_dir, tmp_path):
    """The worked example of ``reproduce --help`` (run once per session by test_harness too; its
    parts in 2 worker processes) against the same parts one after the other in this process."""
    if (os.cpu_count() or 1) >= 2:   # --jobs defaults to 2 processes
        two_dir, two = cli_example(EXAMPLE)
    else:
        two_dir = tmp_path / "two"
        two = run_reproduce(two_dir, quick=True, progress=False, parts=["table1", "pade"], jobs=2, fmu_dir=fmu_dir)
    assert "the parts in 2 processes" in (two_dir / "report.md").read_text()
    one_dir = tmp_path / "one"
    one = run_reproduce(one_dir, quick=True, progress=False, parts=["table1", "pade"], jobs=1, fmu_dir=fmu_dir)
    assert not one.numbers["failed"] and not two.numbers["failed"]
    assert sorted(p.name for p in one_dir.iterdir()) == sorted(p.name for p in two_dir.iterdir())
    a, b = ((d / "report.md").read_text() for d in (one_dir, two_dir))
    assert _without_timings(a) == _without_timings(b)
    for f in one_dir.glob("*.csv"):
        assert f.read_bytes() == (two_dir / f.name).read_bytes(), f.name


@pytest.mark.parametrize("jobs", [0, 1.5, True])
def test_jobs_is_checked(tmp_path, jobs):
    with pytest.raises(ValueError, match=f"jobs must be an integer >= 1, got {jobs!r}"):
        run_reproduce(tmp_path, quick=True, progress=False, parts=["table1"], jobs=jobs)
