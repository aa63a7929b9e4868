"""reproduce with worker processes: the same report and files as one after the other."""
import re

import pytest

from harness.reproduce import run_reproduce


def _without_timings(text):
    text = re.sub(r"\| (table1|pade) \| done \| [0-9.]+ \|", r"| \1 | done | |", text)
    return re.sub(r"Total [0-9.]+ s.*", "Total", text)


def test_two_processes_give_the_sequential_report(tmp_path):
    one = run_reproduce(tmp_path / "one", quick=True, progress=False, parts=["table1", "pade"], jobs=1)
    two = run_reproduce(tmp_path / "two", quick=True, progress=False, parts=["table1", "pade"], jobs=2)
    assert not one.numbers["failed"] and not two.numbers["failed"]
    assert sorted(p.name for p in (tmp_path / "one").iterdir()) == sorted(p.name for p in (tmp_path / "two").iterdir())
    for name in ("report.md",):
        a, b = ((tmp_path / d / name).read_text() for d in ("one", "two"))
        assert _without_timings(a) == _without_timings(b)
    for f in (tmp_path / "one").glob("*.csv"):
        assert f.read_bytes() == (tmp_path / "two" / f.name).read_bytes(), f.name


@pytest.mark.parametrize("jobs", [0, 1.5, True])
def test_jobs_is_checked(tmp_path, jobs):
    with pytest.raises(ValueError, match=f"jobs must be an integer >= 1, got {jobs!r}"):
        run_reproduce(tmp_path, quick=True, progress=False, parts=["table1"], jobs=jobs)
