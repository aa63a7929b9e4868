"""Speed and design sweep (harness/sweep.py): resume after an interruption, FMU and core rows, refinement."""
from __future__ import annotations

import csv
import math

import pytest

pytest.importorskip("dask.distributed")

from harness import sweep  # noqa: E402

#: 300 and 400 rpm stable, 500 unstable (the coupler buckles near 430 rpm): one boundary to refine.
GRID = dict(rpm_min=300.0, rpm_max=500.0, rpm_step=100.0, heights=(0.002,), models=((0, 0), (1, 0)),
            stiffening=(True,), continuous_heights=(), continuous_models=(), steps_per_rev=60,
            refine_rounds=2, boundary_resolution=30.0, peak_resolution=100.0)


@pytest.fixture(scope="module")
def cluster():
    from dask.distributed import LocalCluster
    c = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None)
    yield c
    c.close()


def _table(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r.pop("seconds")
    return rows


def test_interrupted_sweep_resumes_to_the_same_table(tmp_path, cluster):
    addr = cluster.scheduler_address           # the --scheduler path: an existing cluster
    full = sweep.run_sweep(tmp_path / "a", GRID, scheduler=addr, figures=False, progress=False)
    part = sweep.run_sweep(tmp_path / "b", GRID, scheduler=addr, figures=False, progress=False, max_points=5)
    assert part["interrupted"] and part["rows"] == 5
    rest = sweep.run_sweep(tmp_path / "b", GRID, scheduler=addr, figures=False, progress=False)
    assert rest["computed"] == full["rows"] - 5 and not rest["interrupted"]
    a, b = _table(full["table"]), _table(rest["table"])
    assert a == b
    # refinement: round 1 bisects 400..500 at 450 (unstable), round 2 at 425
    rpms = sorted({float(r["rpm"]) for r in a})
    assert rpms == [300.0, 400.0, 425.0, 450.0, 500.0]
    by = {(float(r["rpm"]), r["damping_model"]): r for r in a}
    assert by[(500.0, "0")]["stable"] == "False" and math.isnan(float(by[(500.0, "0")]["p2p_coupler"]))
    assert by[(400.0, "1")]["stable"] == "True" and float(by[(400.0, "1")]["p2p_coupler"]) > 0
    # the unstable row says why: a coupler mode, the largest multiplier > 1
    assert by[(450.0, "0")]["mode_link"] == "coupler" and float(by[(450.0, "0")]["max_multiplier"]) > 1


def test_fmu_and_core_give_the_same_row(fmu_dir):
    # Damping raised so that the FMU's march from its quasi-static start settles in 12 revolutions.
    point = dict(rpm=400.0, rocker_height=0.002, stiffening=True, damping_model=0, damping_reading=0,
                 steps_per_rev=90, extra={"linear_loss_factor": 0.05, "coupler_loss_factor": 0.05})
    core = sweep.compute_point(point, "core")
    fmu = sweep.compute_point(point, "fmu", fmu_dir=fmu_dir, fmu_revolutions=12)
    assert core["stable"] and fmu["stable"]
    for col in ("p2p_coupler", "p2p_rocker", "torque_min", "torque_max", "max_strain_coupler",
                "max_strain_rocker"):
        assert fmu[col] == pytest.approx(core[col], rel=0.005), col
    # |mu| from the decay of the revolution-to-revolution change of the march
    assert fmu["max_multiplier"] == pytest.approx(core["max_multiplier"], rel=0.02)
