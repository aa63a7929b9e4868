"""Start-up tables of the reduced four-bar (linkdamp.fourbar.startup): a model built from the tables is the
model built without them, bit for bit; any other parameter set, a damaged file or a table of the wrong shape
computes its own; the FMU carries the tables of its default model, and an instance with the defaults takes
them."""
import dataclasses
import io
import zipfile

import numpy as np
import pytest

from fmu_tools import initialized_slave, slave_module
from linkdamp.fourbar import FourBarParameters, startup
from linkdamp.fourbar.reduced import DEFAULT_BASIS_SIZE, DEFAULT_CONDENSATION, ReducedFourBarModel, ReducedIntegrator
from linkdamp.kinematics import CrankMotion

#: the arrays construction makes from the tables, and some it makes from those
ARRAYS = ("basis", "basis_frequencies", "_omega_nodes", "_axial_fourier", "_harmonics", "_TM", "_TK", "_TG", "_Tp",
          "_SP", "_T_mkc", "_mkc0")


@pytest.fixture
def tables_file(tmp_path, monkeypatch):
    """Point startup at a table file of the test's own (written by the test), forgotten afterwards."""
    path = tmp_path / startup.TABLES_NAME
    monkeypatch.setattr(startup, "tables_path", lambda: path)
    startup.reset()
    yield path
    startup.reset()


def _built(**kwargs):
    """(model, the tables its construction computed)."""
    with startup.record() as computed:
        model = ReducedFourBarModel(**kwargs)
    return model, computed


def _steps(model, n=40, dt=1e-3):
    """States and outputs of n steps of a ramp from rest (the FMU's fast iteration)."""
    integ = ReducedIntegrator(model, iteration="forcing")
    motion = CrankMotion(0.0, 0.0, 0.0, 0.0)
    z, rows = model.quasi_static_state(0.0, motion), []
    theta = 0.0
    for k in range(n):
        w0, w1 = 200.0 * k * dt, 200.0 * (k + 1) * dt
        motion = CrankMotion(k * dt, theta, w0, (w1 - w0) / dt)
        step = integ.step(z, k * dt, dt, motion)
        assert step.converged
        z = step.z
        rows.append(np.concatenate((z, list(model.outputs((k + 1) * dt, z, motion).values()))))
        theta += w0 * dt + 0.5 * motion.alpha * dt * dt
    return np.array(rows)


@pytest.mark.parametrize("condense", [DEFAULT_CONDENSATION, None])
def test_model_from_tables_is_the_computed_one(tables_file, condense):
    computed_model, tables = _built(condense_above=condense)
    # the basis (and its frequencies), omega's grid, the axial forces, the two links' output tensors
    assert len(tables) == (6 if condense else 5)
    startup.write(tables_file, tables)
    startup.reset()
    model, computed = _built(condense_above=condense)
    assert computed == {}, "a table was computed although the file holds it"
    for name in ARRAYS:
        a, b = getattr(model, name), getattr(computed_model, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert all(np.array_equal(a, b) for a, b in zip(model._out, computed_model._out)) and len(model._out) == 2
    assert model.condensed == computed_model.condensed and model.n_dof == computed_model.n_dof
    assert model.full._omega_nodes == computed_model.full._omega_nodes   # the full model's grid: the same values
    assert np.array_equal(_steps(model), _steps(computed_model))


def test_other_parameters_compute_their_own(tables_file):
    _, tables = _built(condense_above=DEFAULT_CONDENSATION)
    startup.write(tables_file, tables)
    startup.reset()
    p = FourBarParameters()
    nudged = dataclasses.replace(p, rocker_height=np.nextafter(p.rocker_height, 1.0))   # its last bit
    model, computed = _built(params=nudged, condense_above=DEFAULT_CONDENSATION)
    assert len(computed) == 6 and not set(computed) & set(tables)
    fresh = ReducedFourBarModel(nudged, condense_above=DEFAULT_CONDENSATION, startup_tables=False)
    assert np.array_equal(model.basis, fresh.basis) and np.array_equal(model._axial_fourier, fresh._axial_fourier)
    # another basis size or no condensation: the basis and the output tensors are other tables; omega and the
    # axial forces the same
    _, computed = _built(r=DEFAULT_BASIS_SIZE - 2, condense_above=DEFAULT_CONDENSATION)
    assert len(computed) == 4
    _, computed = _built(condense_above=None)
    assert len(computed) == 3


def test_damaged_file_or_table_computes(tables_file):
    reference, tables = _built(condense_above=DEFAULT_CONDENSATION)
    tables_file.write_bytes(b"not an npz file")
    startup.reset()
    model, computed = _built(condense_above=DEFAULT_CONDENSATION)
    assert len(computed) == 6 and np.array_equal(model.basis, reference.basis)
    # tables of the wrong shape under the right keys: computed
    startup.write(tables_file, {k: np.zeros(3) for k in tables})
    startup.reset()
    model, computed = _built(condense_above=DEFAULT_CONDENSATION)
    assert len(computed) == 6 and np.array_equal(model._omega_nodes, reference._omega_nodes)


def test_arguments_checked_with_tables(tables_file):
    _, tables = _built(condense_above=DEFAULT_CONDENSATION)
    startup.write(tables_file, tables)
    startup.reset()
    # the key takes numbers by value (16.0 is 16's key): the argument checks apply all the same
    with pytest.raises(ValueError, match="the basis size r must be an integer"):
        ReducedFourBarModel(r=16.0, condense_above=DEFAULT_CONDENSATION)
    with pytest.raises(ValueError, match="angles must be an integer"):
        ReducedFourBarModel(angles=8.0, condense_above=DEFAULT_CONDENSATION)
    with pytest.raises(ValueError, match="condense_above must be None"):
        ReducedFourBarModel(condense_above=-1.0)


def test_fmu_carries_its_default_models_tables(fmu_paths, tables_file):
    with zipfile.ZipFile(fmu_paths["ElasticLinkage"]) as z:
        data = z.read(f"resources/linkdamp/fourbar/{startup.TABLES_NAME}")
        names = z.namelist()
    with np.load(io.BytesIO(data), allow_pickle=False) as f:
        shipped = {k: f[k] for k in f.files}
    # the default instance's model, driven directly: it computes exactly the shipped tables
    with startup.record() as computed:
        slave = initialized_slave(slave_module("startup_tables_default"), "default")
    assert set(computed) == set(shipped) and len(shipped) == 6
    for k, v in computed.items():
        assert np.array_equal(v, shipped[k])
    # with the shipped file, an instance with the defaults computes none
    tables_file.write_bytes(data)
    startup.reset()
    with startup.record() as computed:
        again = initialized_slave(slave_module("startup_tables_again"), "again")
    assert computed == {}
    for s in (slave, again):
        assert s.do_step(0.0, 1e-3)
    assert again.coupler_mid_strain == slave.coupler_mid_strain and again.crank_torque == slave.crank_torque
    # the other FMUs carry the package without tables (their reference runs build no four-bar)
    assert not any(n.endswith(startup.TABLES_NAME) for n in zipfile.ZipFile(fmu_paths["DcMotor"]).namelist())
    assert f"resources/linkdamp/fourbar/{startup.TABLES_NAME}" in names


def test_nested_recordings(tables_file):
    """Nested recordings each keep what was computed inside them and close in any state (even when equal)."""
    with startup.record() as outer:
        with startup.record() as empty:
            pass
        with startup.record() as inner:
            ReducedFourBarModel(condense_above=DEFAULT_CONDENSATION)
        ReducedFourBarModel(r=DEFAULT_BASIS_SIZE - 2, condense_above=DEFAULT_CONDENSATION)
    assert empty == {} and len(inner) == 6 and len(outer) == 10 and set(inner) < set(outer)
    assert startup._recorded == []
