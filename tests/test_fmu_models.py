"""ElasticLinkage.fmu and DampedCantilever.fmu as artefacts, and the cross-FMU cases.

Validity and the declared interface, the shipped reference results, three
masters (fmpy.simulate_fmu, fmpy.fmi2.FMU2Slave, libcosim), several FMUs in one
process, communication steps and time, FMU state, bad input, lifetime and
isolation from the source tree. Simulated times are kept short (0.01-0.2 s).

"Relative" differences are taken per variable against the largest magnitude of
that variable over the run (max |a - b| / max |b|): a pointwise ratio means
nothing at the zero crossings of an oscillating strain.
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from fmu_tools import fmu_state
from linkdamp_fmi.tables import DAMPED_CANTILEVER, ELASTIC_LINKAGE, STRAIN_LIMIT

ROOT = Path(__file__).resolve().parents[1]
TABLES = {"ElasticLinkage": ELASTIC_LINKAGE, "DampedCantilever": DAMPED_CANTILEVER}
MODELS = tuple(TABLES)
OUTPUTS = {name: tuple(v.name for v in table.outputs) for name, table in TABLES.items()}
STEP = {name: table.default_experiment[2] for name, table in TABLES.items()}  # 1e-3 s, 2e-3 s


@pytest.fixture(scope="module")
def linkage_fmu(fmu_paths) -> Path:
    return fmu_paths["ElasticLinkage"]


@pytest.fixture(scope="module")
def cantilever_fmu(fmu_paths) -> Path:
    return fmu_paths["DampedCantilever"]


# ---------------------------------------------------------------- helpers
def steps_between(points) -> list[tuple[float, float]]:
    """doStep arguments (t_k, t_(k+1) - t_k) through the communication points."""
    return [(t, t_next - t) for t, t_next in zip(points[:-1], points[1:])]


def grid(n: int, h: float, t0: float = 0.0) -> list[tuple[float, float]]:
    """n steps as fmpy.simulate_fmu makes them: t_k = t0 + k h, step t_(k+1) - t_k."""
    return steps_between([t0 + k * h for k in range(n + 1)])


def constant(n: int, h: float, t0: float = 0.0) -> list[tuple[float, float]]:
    """n steps t_k = t0 + k h of exactly h (the internal grid of a longer step, bit for bit)."""
    return [(t0 + k * h, h) for k in range(n)]


def drive(inst, steps, names, inputs=None) -> np.ndarray:
    """Outputs before and after each doStep(t_k, h_k) of `steps`; shape (len(steps) + 1, len(names)).

    inputs(k, t_k) -> dict of inputs set before step k (optional).
    """
    rows = [inst.get(*names)]
    for k, (t, h) in enumerate(steps):
        if inputs is not None:
            inst.set(**inputs(k, t))
        status = inst.step(t, h)
        assert status == 0, (k, t, list(inst.messages)[-3:])
        rows.append(inst.get(*names))
    return np.array(rows, dtype=float)


STEP_MEANS = ("crank_torque_mean",)   # means over the communication step: they depend on the grid


def grid_free(names) -> list[int]:
    """Columns of `names` that are no mean over the communication step."""
    return [i for i, name in enumerate(names) if name not in STEP_MEANS]


def assert_step_means(long_rows, fine_rows, names, per: int):
    """Each STEP_MEANS column of long_rows (communication steps of `per` fine steps) is the mean of
    the fine steps' values over the same step, to 1e-12."""
    for name in STEP_MEANS:
        if name in names:
            j = names.index(name)
            means = fine_rows[1:, j].reshape(-1, per).mean(axis=1)
            assert rel_diff(long_rows[1:, j], means) <= 1e-12, name


def rel_diff(a, b) -> float:
    """max over columns of max |a - b| / max |b| (0 where b is identically 0 and a equals it)."""
    a, b = np.atleast_2d(np.asarray(a, float)), np.atleast_2d(np.asarray(b, float))
    scale = np.max(np.abs(b), axis=0)
    diff = np.max(np.abs(a - b), axis=0)
    return float(np.max(np.where(scale > 0, diff / np.where(scale > 0, scale, 1.0), diff)))


def as_columns(result, names) -> np.ndarray:
    return np.column_stack([result[n] for n in names])


def crank_speed_profile(k, t):
    """A varying crank speed around 200 rpm [rad/s] (the state tests must carry the input history)."""
    return {"crank_speed": 20.943951023931955 + 2.0 * math.sin(40.0 * t)}


def tip_force_profile(k, t):
    return {"tip_force": 0.3 * math.sin(300.0 * t)}


PROFILE = {"ElasticLinkage": crank_speed_profile, "DampedCantilever": tip_force_profile}


# ---------------------------------------------------------------- 1. artefact
# The specified interface, written out here (not read from tables.py): name -> (causality, type).
ISSUE_3 = {
    "ElasticLinkage": {
        "crank_speed": ("input", "Real"),
        **{name: ("output", "Real") for name in (
            "coupler_mid_strain", "rocker_mid_strain", "coupler_mid_strain_axial",
            "coupler_mid_strain_bending", "rocker_mid_strain_axial", "rocker_mid_strain_bending",
            "coupler_mid_deflection", "rocker_mid_deflection", "crank_angle", "rocker_angle",
            "crank_torque", "crank_torque_mean")},
        "damping_model": ("parameter", "Integer"), "damping_reading": ("parameter", "Integer"),
        "elements_per_link": ("parameter", "Integer"), "axial_force_stiffening": ("parameter", "Boolean"),
        "reduced_basis_size": ("parameter", "Integer"),  # issue 10: the reduced model (0: the full one)
        **{name: ("parameter", "Real") for name in (
            "linear_loss_factor", "coupler_loss_factor", "crank_length", "frame_length", "coupler_length",
            "rocker_length", "link_width", "coupler_height", "rocker_height", "lumped_mass",
            "coupler_youngs_modulus", "coupler_density", "rocker_youngs_modulus", "rocker_density",
            "internal_step", "iteration_tolerance", "pade_tolerance", "initial_crank_angle",
            "condensation_frequency",  # issue 10: static condensation of the reduced model (0: none)
            "exponential_reuse_tolerance")},  # the exponential's reuse across internal steps (0: none)
        "iteration_scheme": ("parameter", "Integer"),
    },
    "DampedCantilever": {
        "tip_force": ("input", "Real"),
        "root_strain": ("output", "Real"), "tip_displacement": ("output", "Real"),
        "damping_model": ("parameter", "Integer"), "damping_reading": ("parameter", "Integer"),
        "elements": ("parameter", "Integer"),
        **{name: ("parameter", "Real") for name in (
            "linear_loss_factor", "length", "width", "height", "youngs_modulus", "density",
            "internal_step", "iteration_tolerance", "pade_tolerance", "initial_tip_force")},
        "iteration_scheme": ("parameter", "Integer"), "ritz_vectors": ("parameter", "Integer"),
    },
}
SPECIFIED_UNITS = {  # the units the interface specifies
    "crank_speed": "rad/s", "coupler_mid_strain": "1", "rocker_mid_strain_bending": "1",
    "coupler_mid_deflection": "m", "rocker_mid_deflection": "m", "crank_angle": "rad",
    "rocker_angle": "rad", "crank_torque": "N.m", "crank_torque_mean": "N.m", "internal_step": "s", "initial_crank_angle": "rad",
    "tip_force": "N", "root_strain": "1", "tip_displacement": "m", "initial_tip_force": "N",
}


@pytest.mark.parametrize("model", MODELS)
def test_validates_with_fmpy_and_fmutool(fmu_paths, model):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu_paths[model])) == []
    run = subprocess.run([sys.executable, "-m", "fmu_manipulation_toolbox.cli.fmutool", "-input",
                          str(fmu_paths[model]), "-check"], capture_output=True, text=True)
    assert run.returncode == 0 and "No semantic error" in run.stdout, run.stdout + run.stderr


@pytest.mark.parametrize("model", MODELS)
def test_model_description_has_the_interface_of_issue_3(fmu_paths, model):
    from fmpy import read_model_description

    md = read_model_description(str(fmu_paths[model]))
    table = TABLES[model]
    variables = {v.name: v for v in md.modelVariables}
    assert {n: (v.causality, v.type) for n, v in variables.items()} == ISSUE_3[model]
    units = {u.name for u in md.unitDefinitions}
    for name, v in variables.items():
        assert v.description, name
        if v.type == "Real":  # FMI 2.0 gives only Real variables a unit
            assert v.unit and v.unit in units and v.declaredType is not None, name
            assert v.unit == SPECIFIED_UNITS.get(name, v.unit), name
        if v.causality == "parameter" and v.type in ("Real", "Integer"):
            assert v.min is not None and v.max is not None, name
            assert float(v.min) <= float(v.start) <= float(v.max), name
            assert (float(v.min), float(v.max)) == (table[name].min, table[name].max), name
        if v.causality != "output":
            assert v.start is not None, name
    # the strain outputs declare their validity range (refused beyond it: bad-input tests)
    for name in ISSUE_3[model]:
        if name.endswith("strain") or "_strain_" in name:
            assert (float(variables[name].min), float(variables[name].max)) == (-STRAIN_LIMIT, STRAIN_LIMIT)
    # no direct feedthrough; initial unknowns listed; state and variable steps offered
    assert {o.variable.name for o in md.outputs} == set(OUTPUTS[model])
    assert all(o.dependencies == [] for o in md.outputs)
    assert {u.variable.name for u in md.initialUnknowns} == set(OUTPUTS[model])
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and cs.canHandleVariableCommunicationStepSize
    de = md.defaultExperiment
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == table.default_experiment
    assert {c.name for c in md.logCategories} >= {"logStatusError", "logAll"}


def test_start_values_of_issue_3(linkage_fmu, cantilever_fmu):
    from fmpy import read_model_description

    link = {v.name: v.start for v in read_model_description(str(linkage_fmu)).modelVariables}
    assert float(link["crank_speed"]) == pytest.approx(200 * 2 * math.pi / 60, rel=1e-15)
    assert float(link["rocker_height"]) == 0.002
    assert (int(link["damping_model"]), int(link["damping_reading"])) == (1, 0)
    assert link["axial_force_stiffening"] in ("true", True)
    cant = {v.name: v.start for v in read_model_description(str(cantilever_fmu)).modelVariables}
    assert float(cant["tip_force"]) == 0.0 and float(cant["initial_tip_force"]) == 1.6  # release test


# ---------------------------------------------------------------- 2. reference results
@pytest.mark.parametrize("model", MODELS)
def test_reference_result_is_reproduced_by_fmpy(fmu_paths, read_reference, model):
    from fmpy import simulate_fmu

    ref = read_reference(fmu_paths[model])
    t0, t1, h = TABLES[model].default_experiment
    assert ref["time"][0] == t0 and ref["time"][-1] == pytest.approx(t1, abs=1e-12)
    assert list(ref.dtype.names) == ["time", *OUTPUTS[model]]
    result = simulate_fmu(str(fmu_paths[model]), output_interval=h)
    assert len(result) == len(ref)
    assert np.array_equal(result["time"], ref["time"])
    names = OUTPUTS[model]
    assert rel_diff(as_columns(result, names), as_columns(ref, names)) <= 1e-9
    # the reference is not trivial: the strains move
    strain = ref["coupler_mid_strain" if model == "ElasticLinkage" else "root_strain"]
    assert np.ptp(strain) > 1e-5


# ---------------------------------------------------------------- 3. masters
def test_three_masters_agree(linkage_fmu, open_fmu):
    """ElasticLinkage with rocker_height = 2.5 mm, 0.05 s at h = 1 ms: simulate_fmu, FMU2Slave, libcosim.

    fmpy.simulate_fmu and FMU2Slave driven with fmpy's time arithmetic
    (t_k = t0 + k h, h_k = t_(k+1) - t_k) agree bit for bit. libcosim counts
    integer nanoseconds (t_k = k h_ns / 1e9): FMU2Slave driven with those
    arguments reproduces libcosim bit for bit, and the two time arithmetics
    differ by < 1e-12 relative (an ulp of some t_k, carried by the crank angle).
    """
    from fmpy import simulate_fmu
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    names, h, n = OUTPUTS["ElasticLinkage"], 1e-3, 50
    start = {"rocker_height": 0.0025}  # a parameter every master must hand over
    fmpy_rows = as_columns(simulate_fmu(str(linkage_fmu), stop_time=n * h, output_interval=h, output=names,
                                        start_values=start), names)

    direct = open_fmu(linkage_fmu, instance_name="direct")
    assert direct.initialize(**start) == 0
    direct_rows = drive(direct, grid(n, h), names)

    h_ns = round(h * 1e9)
    ticks = open_fmu(linkage_fmu, instance_name="ticks")
    assert ticks.initialize(**start) == 0
    tick_rows = drive(ticks, steps_between([k * h_ns / 1e9 for k in range(n + 1)]), names)

    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_step_size(h_ns)
    try:
        index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(linkage_fmu), instance_name="cosim"))
        refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
        assert execution.real_initial_value(index, refs["rocker_height"], start["rocker_height"])
        observer = CosimObserver.create_last_value()
        execution.add_observer(observer)
        cosim_rows = []
        for _ in range(n):
            assert execution.step()
            cosim_rows.append(observer.last_real_values(index, [refs[name] for name in names]))
        clock = execution.status().current_time
    finally:
        del execution  # libcosim: delete the execution explicitly, or the interpreter may crash at exit
    cosim_rows = np.array(cosim_rows)
    assert clock == n * h_ns

    assert np.array_equal(fmpy_rows, direct_rows)
    assert np.array_equal(tick_rows[1:], cosim_rows)  # libcosim has no row at t0
    assert rel_diff(cosim_rows, fmpy_rows[1:]) <= 1e-12
    assert np.ptp(fmpy_rows[:, names.index("crank_torque")]) > 0.1  # a real run, not a constant


class _Extracted:
    """One FMU extracted once: every FMU2Slave made by `slave` loads the same binary."""

    def __init__(self, path: Path):
        from fmpy import extract, read_model_description

        self.md = read_model_description(str(path))
        self.unzip = extract(str(path))
        self.refs = {v.name: v.valueReference for v in self.md.modelVariables}

    def slave(self, instance_name: str):
        from fmpy.fmi2 import FMU2Slave

        return FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                         modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)


def test_two_linkages_a_motor_and_a_cantilever_in_one_process(fmu_paths):
    """Rocker heights 1.5 and 2.5 mm (one binary, two instances), a DcMotor and a DampedCantilever,
    stepped interleaved: bit-identical to each run alone (no shared state in the one interpreter)."""
    h, n = 1e-3, 40
    specs = {  # instance -> (model, real start values, recorded outputs)
        "thin": ("ElasticLinkage", {"rocker_height": 0.0015}, ("rocker_mid_strain", "crank_torque")),
        "thick": ("ElasticLinkage", {"rocker_height": 0.0025}, ("rocker_mid_strain", "crank_torque")),
        "motor": ("DcMotor", {}, ("speed", "current")),
        "beam": ("DampedCantilever", {}, ("root_strain", "tip_displacement")),
    }
    fmus = {model: _Extracted(fmu_paths[model]) for model in {spec[0] for spec in specs.values()}}

    def start(name):
        model, values, _ = specs[name]
        slave = fmus[model].slave(name)
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        for var, value in values.items():
            slave.setReal([fmus[model].refs[var]], [value])
        slave.exitInitializationMode()
        return slave

    def record(name, slave):
        model, _, outputs = specs[name]
        return slave.getReal([fmus[model].refs[v] for v in outputs])

    def finish(slave):
        slave.terminate()
        slave.freeInstance()

    try:
        together = {name: [] for name in specs}
        slaves = {name: start(name) for name in specs}
        for k in range(n):
            for name, slave in slaves.items():
                slave.doStep(k * h, h)
                together[name].append(record(name, slave))
        for slave in slaves.values():
            finish(slave)
        for name in specs:  # each alone, in the same process, after the others
            slave = start(name)
            alone = []
            for k in range(n):
                slave.doStep(k * h, h)
                alone.append(record(name, slave))
            finish(slave)
            assert np.array_equal(np.array(together[name]), np.array(alone)), name
    finally:
        for fmu in fmus.values():
            shutil.rmtree(fmu.unzip, ignore_errors=True)
    thin, thick = np.array(together["thin"]), np.array(together["thick"])
    # the parameters did reach their instances: the thicker rocker strains differently
    assert rel_diff(thin[:, 0], thick[:, 0]) > 0.05


# ---------------------------------------------------------------- 5. steps and time
def test_variable_communication_steps_are_accepted(open_fmu, linkage_fmu):
    """Steps of 0.1 ... 2.5 ms in random order; a constant crank speed integrates exactly."""
    rng = np.random.default_rng(3)
    steps = list(rng.choice([1e-4, 3e-4, 1e-3, 2.5e-3], size=40))
    points = [0.0] + [math.fsum(steps[:k + 1]) for k in range(len(steps))]  # the master's clock
    inst = open_fmu(linkage_fmu)
    assert inst.initialize(crank_speed=21.0, initial_crank_angle=0.25) == 0
    rows = drive(inst, steps_between(points), ("crank_angle", "coupler_mid_strain", "crank_torque"))
    assert np.all(np.isfinite(rows))
    assert rows[-1, 0] == pytest.approx(0.25 + 21.0 * points[-1], rel=1e-14)
    assert fmu_state(inst)["time"] == points[-1]  # the end of the last step, as the master passed it


@pytest.mark.parametrize("model", MODELS)
def test_a_long_step_takes_several_internal_steps(open_fmu, fmu_paths, model):
    """doSteps of 10 internal steps against 10 times as many doSteps of one, on the same internal
    grid (steps of exactly h / 10): equal to 1e-12 (the cantilever bit for bit; the linkage's crank
    angle sees the last bit of the internal t_j). One internal step per doStep is a different,
    coarser integration. (On fmpy's grid, h_k = t_(k+1) - t_k, the steps differ in their last bit,
    and so do the cantilever's results, by ~1e-11: the rounding of its stiff exponential.)"""
    names = OUTPUTS[model]
    internal = 1e-3 if model == "ElasticLinkage" else 1e-4
    n, long_h = 5, 10 * internal

    def run(internal_step, steps):
        inst = open_fmu(fmu_paths[model])
        assert inst.initialize(internal_step=internal_step) == 0
        return drive(inst, steps, names)

    long_steps = run(internal, constant(n, long_h))
    short_all = run(internal, constant(10 * n, internal))
    short_steps = short_all[::10]
    coarse = run(long_h, constant(n, long_h))
    same = grid_free(names)
    assert rel_diff(long_steps[:, same], short_steps[:, same]) <= 1e-12
    assert_step_means(long_steps, short_all, names, 10)
    if model == "DampedCantilever":
        assert np.array_equal(long_steps, short_steps)
    assert rel_diff(coarse, short_steps) > 1e-6  # the subdivision is real


@pytest.mark.parametrize("model", MODELS)
def test_time_is_never_accumulated(open_fmu, fmu_paths, model):
    """1000 steps t_k = k 0.1 ms of 0.1 ms land on t = 0.1 s exactly (summing them gives
    0.10000000000000184) and give the outputs of 10 steps of 10 ms, internal_step = 0.1 ms
    dividing both, to 1e-12. The FMU's clock is always the last currentCommunicationPoint plus
    its step, whatever master arithmetic that is."""
    names = OUTPUTS[model]
    fine = open_fmu(fmu_paths[model], instance_name="fine")
    assert fine.initialize(internal_step=1e-4) == 0
    rows_fine = drive(fine, constant(1000, 1e-4), names)
    state = fmu_state(fine)
    assert state["time"] == 0.1 and state["model_state"]["t"] == 0.1
    assert sum([1e-4] * 1000) != 0.1  # what accumulating the steps gives

    coarse = open_fmu(fmu_paths[model], instance_name="coarse")
    assert coarse.initialize(internal_step=1e-4) == 0
    rows_coarse = drive(coarse, constant(10, 1e-2), names)
    assert fmu_state(coarse)["time"] == 9 * 1e-2 + 1e-2  # = 0.09999999999999999, as the master asked
    same = grid_free(names)
    assert rel_diff(rows_fine[::100][:, same], rows_coarse[:, same]) <= 1e-12
    assert_step_means(rows_coarse, rows_fine, names, 100)

    on_grid = open_fmu(fmu_paths[model], instance_name="grid")  # fmpy's arithmetic
    assert on_grid.initialize(internal_step=1e-4) == 0
    drive(on_grid, grid(10, 1e-2), names)
    assert fmu_state(on_grid)["time"] == 0.1


# ---------------------------------------------------------------- 6. state
STATE_RUN = {"ElasticLinkage": (1e-3, 100), "DampedCantilever": (5e-4, 200)}  # h, steps: 0.1 s each
# Constant steps (t_k = k h, step h): with fmpy's h_k = t_(k+1) - t_k the step changes in its last
# bit now and then, which defeats the integrator's reuse of its last exponential, and a state
# missing that cache could pass by luck.


@pytest.mark.parametrize("model, start", [
    ("ElasticLinkage", {}),
    ("ElasticLinkage", {"damping_model": 2, "damping_reading": 1}),
    ("DampedCantilever", {}),
    ("DampedCantilever", {"damping_model": 0}),  # LTI: every step reuses the integrator's exponential
])
def test_state_get_set_and_serialize_give_bit_identical_continuations(open_fmu, fmu_paths, model, start):
    h, n = STATE_RUN[model]
    names, profile = OUTPUTS[model], PROFILE[model]
    a = open_fmu(fmu_paths[model], instance_name="a")
    assert a.initialize(**start) == 0
    drive(a, constant(n, h), names, profile)                                   # 0 -> 0.1 s
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    shifted = lambda k, t: profile(n + k, t)
    first = drive(a, constant(n, h, n * h), names, shifted)                    # 0.1 -> 0.2 s
    a.fmu.setFMUstate(state)
    a.fmu.freeFMUstate(state)
    second = drive(a, constant(n, h, n * h), names, shifted)                   # 0.1 -> 0.2 s again
    assert np.array_equal(first, second)

    b = open_fmu(fmu_paths[model], instance_name="b")  # fresh, default parameters
    restored = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(restored)
    b.fmu.freeFMUstate(restored)
    for name, value in start.items():
        assert b.get(name) == value  # the parameters travel with the state
    third = drive(b, constant(n, h, n * h), names, shifted)
    assert np.array_equal(first, third)
    assert b'"__ndarray__"' in bytes(blob)
    assert np.ptp(first[:, 0]) > 0  # it moved


def test_linkage_state_with_a_resting_crank_continues_bit_identically(open_fmu, linkage_fmu):
    names = OUTPUTS["ElasticLinkage"]
    a = open_fmu(linkage_fmu, instance_name="a")
    assert a.initialize(damping_model=0) == 0
    resting = lambda k, t: {"crank_speed": 0.0}  # the linkage rings with constant matrices
    drive(a, constant(30, 1e-3), names, resting)
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    a.fmu.freeFMUstate(state)
    first = drive(a, constant(30, 1e-3, 0.03), names, resting)
    b = open_fmu(linkage_fmu, instance_name="b")
    restored = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(restored)
    b.fmu.freeFMUstate(restored)
    assert np.array_equal(first, drive(b, constant(30, 1e-3, 0.03), names, resting))


# ---------------------------------------------------------------- 7. bad input
@dataclass(frozen=True)
class Bad:
    """One bad case. At "init": `start` is refused at fmi2ExitInitializationMode. At "step": after
    initialization with `start` and (if `warmup`) one good step, `inputs` are set and doStep(t, h) is repeated (at
    most `steps` times) until refused. `expect`: substrings of the logged error message."""

    id: str
    model: str
    at: str
    expect: tuple[str, ...]
    start: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)
    h: float | None = None
    steps: int = 1
    min_good_steps: int = 0  # a divergence: refused only after this many accepted steps
    warmup: bool = True  # one good step before the bad one (False: the first step may be refused)
    status: int = 3  # fmi2Error; 2 (fmi2Discard): the numerics failed, the instance is intact


def _param(model, name, value, expect):
    return Bad(f"{model[:4]}-{name}={value!r}", model, "init", (f"parameter {name} must be {expect}, got {value!r}",),
               start={name: value})


L_, C_ = "ElasticLinkage", "DampedCantilever"
M_RANGE, PA, KGM3 = "in [1e-06, 10.0] [m]", "in [1000.0, 10000000000000.0] [Pa]", "in [1.0, 100000.0] [kg/m3]"
GEOMETRY = "crank_length, frame_length, coupler_length, rocker_length"
BAD = [
    # --- ElasticLinkage parameters
    _param(L_, "crank_length", 0.0, M_RANGE),
    _param(L_, "rocker_length", -0.27, M_RANGE),
    _param(L_, "coupler_height", 0.0, "in [1e-06, 1.0] [m]"),
    _param(L_, "rocker_height", -0.002, "in [1e-06, 1.0] [m]"),
    _param(L_, "link_width", 0.0, "in [1e-06, 1.0] [m]"),
    _param(L_, "coupler_youngs_modulus", 0.0, PA),
    _param(L_, "rocker_youngs_modulus", -6.9e10, PA),
    _param(L_, "coupler_density", 0.0, KGM3),
    _param(L_, "rocker_density", -2700.0, KGM3),
    _param(L_, "lumped_mass", -1.05, "in [0.0, 1000.0] [kg]"),
    _param(L_, "damping_model", -1, "an integer in [0, 3]"),
    _param(L_, "damping_model", 4, "an integer in [0, 3]"),
    _param(L_, "damping_reading", 2, "an integer in [0, 1]"),
    _param(L_, "elements_per_link", 0, "an integer in [1, 50]"),
    _param(L_, "elements_per_link", 10 ** 6, "an integer in [1, 50]"),
    _param(L_, "internal_step", 0.0, "in [1e-07, 0.1] [s]"),
    _param(L_, "internal_step", -1e-3, "in [1e-07, 0.1] [s]"),
    _param(L_, "iteration_tolerance", 0.0, "in [1e-09, 0.1] [1]"),
    _param(L_, "iteration_tolerance", 1e-300, "in [1e-09, 0.1] [1]"),
    # below the iteration's rounding floor (it stalls near 1e-10 relative): refused
    _param(L_, "iteration_tolerance", 1e-15, "in [1e-09, 0.1] [1]"),
    _param(L_, "pade_tolerance", 0.0, "in [1e-30, 0.1] [1]"),
    _param(L_, "pade_tolerance", 1.0, "in [1e-30, 0.1] [1]"),
    _param(L_, "linear_loss_factor", 0.0, "in [1e-09, 0.999] [1]"),
    _param(L_, "linear_loss_factor", 1.5, "in [1e-09, 0.999] [1]"),
    _param(L_, "coupler_loss_factor", 1.0, "in [0.0, 0.999] [1]"),
    _param(L_, "initial_crank_angle", math.inf, "in [-1000.0, 1000.0] [rad]"),
    # assembles over part of a revolution only (shortest link the coupler) / nowhere / not a crank-rocker
    Bad("Elas-coupler_length=0.05", L_, "init", (GEOMETRY, "crank must be the shortest link of a crank-rocker",
                                               "coupler = 0.05 m", "shortest is the coupler"),
        start={"coupler_length": 0.05}),
    Bad("Elas-coupler_length=0.8", L_, "init", (GEOMETRY, "Grashof condition s + l <= p + q violated",
                                              "coupler = 0.8 m"), start={"coupler_length": 0.8}),
    Bad("Elas-crank_length=0.3", L_, "init", (GEOMETRY, "crank must be the shortest link of a crank-rocker",
                                            "crank = 0.3 m", "shortest is the rocker"),
        start={"crank_length": 0.3}),
    Bad("Elas-crank_speed=nan-at-init", L_, "init",
        ("input crank_speed must be finite [rad/s], got nan at initialization",), start={"crank_speed": math.nan}),
    # 100 rad/s: the quasi-static start is already beyond buckling (strain ~1.7)
    Bad("Elas-crank_speed=100-at-init", L_, "init", (
        "left the range where the model holds", "must be in [-0.01, 0.01] [1], got", "at initialization",
        "Euler load"), start={"crank_speed": 100.0}),
    # --- ElasticLinkage inputs and steps
    Bad("Elas-crank_speed=nan", L_, "step", ("input crank_speed must be finite [rad/s], got nan at t = 0.001 s",),
        inputs={"crank_speed": math.nan}, h=1e-3),
    Bad("Elas-crank_speed=+inf", L_, "step", ("input crank_speed must be finite [rad/s], got inf at t = 0.001 s",),
        inputs={"crank_speed": math.inf}, h=1e-3),
    Bad("Elas-crank_speed=-inf", L_, "step", ("input crank_speed must be finite [rad/s], got -inf at t = 0.001 s",),
        inputs={"crank_speed": -math.inf}, h=1e-3),
    Bad("Elas-h=0", L_, "step", ("communicationStepSize must be > 0 and finite [s], got 0.0",), h=0.0),
    Bad("Elas-h=-1e-3", L_, "step", ("communicationStepSize must be > 0 and finite [s], got -0.001",), h=-1e-3),
    Bad("Elas-h=nan", L_, "step", ("communicationStepSize must be > 0 and finite [s], got nan",), h=math.nan),
    # --- ElasticLinkage: a state that overflows and a state that diverges
    # 3000 rad/s from 200 rpm in one step: the inertia loads blow the integration up (overflow to a
    # non-finite state, or a fixed point that runs away, depending on the crank acceleration);
    # the numerics failed with valid inputs and the instance is intact: fmi2Discard
    Bad("Elas-crank_speed=3000", L_, "step", (
        "the integrator failed in the internal step from t = 0.001 s", "crank_speed = 3000.0 [rad/s]",
        "retry from there with a smaller communication step"),
        inputs={"crank_speed": 3000.0}, h=1e-3, status=2),
    # 50 rad/s, linear damping: the coupler buckles under its inertia loads and the vibration
    # grows for ~0.1 s (before the output range check the FMU returned strains of 1e18, finite)
    Bad("Elas-buckling-diverges", L_, "step", (
        "the state diverged", "output coupler_mid_strain must be in [-0.01, 0.01] [1], got",
        "the coupler's largest compressive axial force", "Euler load pi^2 E I / L^2 = 126.6 N (above it: "
        "the link buckles)", "crank_speed = 50.0 [rad/s]"),
        start={"damping_model": 0}, inputs={"crank_speed": 50.0}, h=1e-3, steps=300, min_good_steps=50),
    # --- DampedCantilever parameters
    _param(C_, "length", 0.0, M_RANGE),
    _param(C_, "width", -0.0125, "in [1e-06, 1.0] [m]"),
    _param(C_, "height", 0.0, "in [1e-06, 1.0] [m]"),
    _param(C_, "youngs_modulus", 0.0, PA),
    _param(C_, "density", -2700.0, KGM3),
    _param(C_, "elements", 0, "an integer in [1, 200]"),
    _param(C_, "elements", 10 ** 6, "an integer in [1, 200]"),
    _param(C_, "damping_model", 4, "an integer in [0, 3]"),
    _param(C_, "damping_reading", -1, "an integer in [0, 1]"),
    _param(C_, "internal_step", 0.0, "in [1e-07, 0.1] [s]"),
    _param(C_, "iteration_tolerance", -1e-9, "in [1e-09, 0.1] [1]"),
    _param(C_, "iteration_tolerance", 1e-14, "in [1e-09, 0.1] [1]"),
    _param(C_, "pade_tolerance", 1.0, "in [1e-30, 0.1] [1]"),
    _param(C_, "linear_loss_factor", 1.5, "in [1e-09, 0.999] [1]"),
    _param(C_, "initial_tip_force", math.nan, "in [-10000.0, 10000.0] [N]"),
    Bad("Damp-initial_tip_force=100", C_, "init", (
        "left the range where the model holds", "output root_strain must be in [-0.01, 0.01] [1], got",
        "at initialization"), start={"initial_tip_force": 100.0}),
    # --- DampedCantilever inputs and steps
    Bad("Damp-tip_force=nan", C_, "step", ("input tip_force must be finite [N], got nan at t = 0.002 s",),
        inputs={"tip_force": math.nan}, h=5e-4),
    Bad("Damp-tip_force=+inf", C_, "step", ("input tip_force must be finite [N], got inf at t = 0.002 s",),
        inputs={"tip_force": math.inf}, h=5e-4),
    Bad("Damp-tip_force=-inf", C_, "step", ("input tip_force must be finite [N], got -inf at t = 0.002 s",),
        inputs={"tip_force": -math.inf}, h=5e-4),
    Bad("Damp-h=0", C_, "step", ("communicationStepSize must be > 0 and finite [s], got 0.0",), h=0.0),
    Bad("Damp-h=-1e-3", C_, "step", ("communicationStepSize must be > 0 and finite [s], got -0.001",), h=-1e-3),
    # --- DampedCantilever: an iteration that does not converge (fmi2Discard), a state out of range
    # 100 N: the parabolic law's loss factor at ~3 % strain is ~5, the fixed point of the paper's
    # iteration (iteration_scheme 0) runs away
    Bad("Damp-tip_force=100", C_, "step", (
        "not converged in 30 passes", "tip_force = 100.0 [N]", "retry from there with a smaller communication step"),
        start={"iteration_scheme": 0}, inputs={"tip_force": 100.0}, h=5e-4, status=2),
    Bad("Damp-tip_force=1e6-linear", C_, "step", (
        "the state diverged", "output root_strain must be in [-0.01, 0.01] [1], got", "tip_force = 1000000.0 [N]"),
        start={"damping_model": 0}, inputs={"tip_force": 1e6}, h=5e-4),
]


def test_there_are_at_least_30_distinct_bad_cases():
    assert len({case.id for case in BAD}) == len(BAD) >= 30


def _works_after_reset(inst, model, read_reference, path):
    """fmi2Reset; the parameters are back at their defaults and a short good run gives the reference."""
    assert inst.call(inst.fmu.reset) == 0
    table = TABLES[model]
    for v in table.parameters:
        assert inst.get(v.name) == v.start, v.name
    assert inst.initialize() == 0
    n = 10
    rows = drive(inst, grid(n, STEP[model]), OUTPUTS[model])
    ref = as_columns(read_reference(path)[:n + 1], OUTPUTS[model])
    assert np.array_equal(rows, ref)


@pytest.mark.parametrize("case", BAD, ids=[case.id for case in BAD])
def test_bad_input_is_refused_with_a_message_and_reset_recovers(open_fmu, fmu_paths, read_reference, case):
    path = fmu_paths[case.model]
    names = OUTPUTS[case.model]
    inst = open_fmu(path)
    status = inst.initialize(**case.start)
    if case.at == "init":
        assert status == 3, inst.messages  # fmi2Error
    else:
        assert status == 0, inst.messages
        t0 = 0.0
        if case.warmup:
            assert inst.step(0.0, STEP[case.model]) == 0
            t0 = STEP[case.model]
        inst.set(**case.inputs)
        good = 0
        for k in range(case.steps):
            before = inst.get(*names)
            status = inst.step(t0 + k * case.h, case.h)
            if status != 0:
                break
            good += 1
        assert status == case.status, (good, list(inst.messages)[-2:])  # refused or discarded, never fmi2Fatal
        assert good >= case.min_good_steps
        after = inst.get(*names)
        assert after == before and all(math.isfinite(x) for x in after)  # rolled back, no NaN
        if case.min_good_steps:  # a divergence: the accepted states grew far beyond normal running
            assert max(abs(x) for x in before[:2]) > 30 * 4e-5
    errors = [text for status, _, text in inst.messages if status >= 2]  # discarded or refused
    assert errors, inst.messages
    assert all(expected in errors[-1] for expected in case.expect), errors[-1]
    assert all(status < 4 for status, _, _ in inst.messages)
    _works_after_reset(inst, case.model, read_reference, path)


def test_protocol_errors_of_the_linkage(open_fmu, linkage_fmu, read_reference):
    inst = open_fmu(linkage_fmu)
    assert inst.step(0.0, 1e-3) == 3
    assert any("call fmi2ExitInitializationMode first" in m for m in inst.errors())
    assert inst.initialize() == 0
    assert inst.set(rocker_height=0.003) == 3
    assert any("parameter rocker_height is fixed" in m for m in inst.errors())
    assert inst.set(crank_torque=1.0) == 3
    assert any("output crank_torque cannot be set" in m for m in inst.errors())
    assert inst.step(0.5, 1e-3) == 3
    assert any("currentCommunicationPoint must be the end of the previous step, 0.0 [s], got 0.5" in m
               for m in inst.errors())
    _works_after_reset(inst, "ElasticLinkage", read_reference, linkage_fmu)


# ---------------------------------------------------------------- 8. lifetime
def test_hundred_instantiate_free_cycles_of_the_linkage_do_not_grow_memory(linkage_fmu, rss_over_cycles):
    """100 instantiate/initialize/step/free cycles after 10 of warm-up: resident memory grows by
    less than 2 MB (measured here: about 0.5 MB, mostly caches that settle)."""
    before, after = rss_over_cycles(linkage_fmu, "ElasticLinkage")
    assert after - before < 2.0, f"RSS {before:.1f} MB -> {after:.1f} MB over 100 cycles"


# ---------------------------------------------------------------- 9. isolation
ISOLATED = r"""
import importlib.util, json, sys
from pathlib import Path
source = Path(sys.argv[1]).resolve()  # fmu_src, and the editable install's finder below
sys.path[:] = [p for p in sys.path if p and not Path(p).resolve().is_relative_to(source)]
sys.meta_path[:] = [f for f in sys.meta_path if not getattr(f, "__module__", "").startswith("__editable__")]
assert importlib.util.find_spec("linkdamp") is None, "the source tree is still importable"
assert importlib.util.find_spec("linkdamp_fmi") is None
from fmpy import simulate_fmu
out = {}
for fmu, output, stop, h in json.loads(sys.argv[2]):
    out[output] = simulate_fmu(fmu, stop_time=stop, output_interval=h, output=[output])[output].tolist()
assert "linkdamp" not in sys.modules and "linkdamp_fmi" not in sys.modules  # each FMU's code stays its own
codes = list(sys.modules["_linkdamp_fmu_import_1"]._loaded.values())  # build/export/fmu_import.py
assert len(codes) == 2
for code in codes:  # the last one's paths are reported; the loop checks that each has its own
    linkdamp, linkdamp_fmi = code.modules["linkdamp"], code.modules["linkdamp_fmi"]
assert codes[0].modules["linkdamp"] is not codes[1].modules["linkdamp"]
out.update(linkdamp=linkdamp.__file__, linkdamp_fmi=linkdamp_fmi.__file__, cwd=str(Path.cwd()))
print(json.dumps(out))
"""


def test_runs_where_the_source_tree_is_invisible(fmu_paths, tmp_path, read_reference):
    """Both FMUs in one isolated process (-I, cwd elsewhere, fmu_src off sys.path): they import their
    bundled linkdamp and reproduce the first 20 reference rows."""
    script = tmp_path / "isolated.py"
    script.write_text(ISOLATED)
    jobs = [(str(fmu_paths["ElasticLinkage"]), "crank_torque", 0.02, 1e-3),
            (str(fmu_paths["DampedCantilever"]), "root_strain", 0.04, 2e-3)]
    run = subprocess.run([sys.executable, "-I", str(script), str(ROOT / "fmu_src"), json.dumps(jobs)],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    seen = json.loads(run.stdout.strip().splitlines()[-1])
    assert Path(seen["cwd"]) == tmp_path.resolve()
    for module in ("linkdamp", "linkdamp_fmi"):
        path = Path(seen[module])
        assert not path.is_relative_to(ROOT) and path.parts[-3] == "resources", seen
    for fmu, output, _, _ in jobs:
        ref = read_reference(Path(fmu))[output]
        assert seen[output] == ref[:len(seen[output])].tolist() and len(seen[output]) == 21
