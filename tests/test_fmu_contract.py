"""The FMU contract under hostile use (acceleration from the input, states, status codes, ranges; input derivatives).

FMU level, through fmpy's FMU2Slave (harness.fmi.Instance, strict=False: every
call returns its FMI status). Each case failed before the fix:

- 8.1  a short step followed by an input change gave a wrong answer with fmi2OK;
       irregular grids (1e-6 s steps, input changes) against a fine regular grid
- 11.2 fmi2SetRealInputDerivatives: the first derivative of crank_speed for the next step
- 8.3  a refused fmi2SetFMUstate leaves the instance untouched
- 8.4  states that are well formed but wrong are refused when set
- 8.5  a step whose iteration did not converge returns fmi2Discard, the instance intact
- 8.6  iteration_tolerance: the declared range can be met, the default has a margin
- 8.7  DcMotor: input ranges, outputs before initialization, setReal all or nothing
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fmu_tools import fmu_state, last_message, set_state_json
from linkdamp_fmi.tables import DC_MOTOR, ELASTIC_LINKAGE

W = 20.943951023931955  # 200 rpm [rad/s]
OK, DISCARD, ERROR = 0, 2, 3
LINKAGE_OUT = ("crank_angle", "coupler_mid_strain", "rocker_mid_strain", "crank_torque")


@pytest.fixture(scope="module")
def linkage_fmu(fmu_paths):
    return fmu_paths["ElasticLinkage"]


@pytest.fixture(scope="module")
def cantilever_fmu(fmu_paths):
    return fmu_paths["DampedCantilever"]


def vr(inst, name) -> int:
    return inst.variables[name].valueReference


def set_derivative(inst, name, value, order=1) -> int:
    return inst.call(inst.fmu.setRealInputDerivatives, [vr(inst, name)], [order], [value])


def run(inst, points, speed, names=LINKAGE_OUT):
    """doStep through the communication points with crank_speed = speed(t_k); outputs at each point."""
    rows = [inst.get(*names)]
    for t, t_next in zip(points[:-1], points[1:]):
        assert inst.set(crank_speed=speed(t)) == OK
        status = inst.step(t, t_next - t)
        assert status == OK, (t, last_message(inst))
        rows.append(inst.get(*names))
    return np.array(rows)


# ---------------------------------------------------------------- 8.1 crank acceleration
def test_a_short_step_before_an_input_change_does_not_amplify_it(open_fmu, linkage_fmu):
    """The short-step sequence: 20 steps of 1 ms, one of 1 us, then crank_speed + 0.1 rad/s for
    1 ms. The slope over the step's own length, (0.1 rad/s) / (1 ms), gives the crank angle
    W t + 0.1 h + 0.05 h exactly; the old estimate, (0.1 rad/s) / (1 us), added 0.05 rad and a rocker
    strain 20 times its normal peak, with fmi2OK."""
    inst = open_fmu(linkage_fmu)
    assert inst.initialize() == OK
    points = [k * 1e-3 for k in range(21)] + [0.020001, 0.021001]
    rows = run(inst, points, lambda t: W + 0.1 if t > 0.0200005 else W)
    h = 1e-3
    expected = W * 0.020001 + (W + 0.1) * h + 0.5 * (0.1 / h) * h * h
    assert rows[-1, 0] == pytest.approx(expected, abs=1e-12)
    normal_peak = np.max(np.abs(rows[:-1, 2]))
    assert abs(rows[-1, 2]) < 2 * normal_peak, (rows[-1, 2], normal_peak)


JUMP_TICKS = (150, 300)  # the input's jumps at 15 ms and 30 ms, in 0.1 ms ticks


def signal(t: float) -> float:
    """The input signal of the variable-step test: a smooth speed variation and two jumps [rad/s]."""
    return W + 2.0 * math.sin(60.0 * t) + (0.3 if t >= 0.0150 - 1e-12 else 0.0) - \
        (0.2 if t >= 0.0300 - 1e-12 else 0.0)


def irregular_points(seed: int) -> list[float]:
    """A communication grid over 0.04 s: steps of 0.1 ... 1 ms between 0.1 ms ticks in random order,
    a 1 us step to some ticks (30 %) and always to the jumps of the input; after the first jump
    the next step is a long one (the short-step case), after the second a 1 us step again."""
    rng = np.random.default_rng(seed)
    tick, points = 0, [0.0]
    while tick < 400:
        n = min(int(rng.choice([1, 2, 3, 5, 10])), 400 - tick)
        for jump in JUMP_TICKS:  # land on the jump
            if tick < jump < tick + n:
                n = jump - tick
        tick += n
        end = tick * 1e-4
        if tick in JUMP_TICKS or rng.random() < 0.3:
            points.append(end - 1e-6)  # a 1 us step to the point (an event the master located)
        points.append(end)
        if tick == JUMP_TICKS[1]:
            points.append(end + 1e-6)  # and one right after the second jump (the first: a long one)
    return points


def test_irregular_grids_agree_with_a_fine_regular_grid(open_fmu, linkage_fmu):
    """Two irregular communication grids (steps 1e-6 ... 1e-3 s: 1 us steps before and after the
    input's jumps and at random) against a regular grid of 0.1 ms, the same input signal sampled
    at the communication points, internal_step 0.1 ms for all. At the common points (the 0.1 ms
    ticks): the crank angle agrees to 2.5e-4 rad (each jump is spread over the step after it, at
    most 1 ms: 0.5 (0.3 + 0.2) rad/s x 1 ms), and the strains and the torque stay in the error
    band of the regular grid of the irregular grids' largest step, 1 ms: their largest error
    relative to the peak-to-peak is at most twice the regular grid's (measured: 13-28 % for the
    regular 1 ms grid, 12-28 % and 24-31 % for the irregular ones; the second jump, followed by
    a 1 us step, is seen by that step and again by the next one, whose base reaches back past
    it). The old estimate (the previous step's slope) turned the 0.3 rad/s jump after a 1 us step
    into 3e5 rad/s^2 over the following 1 ms step: the iteration failed there (fmi2Error at the
    default tolerance) or, with a smaller jump, returned a wrong answer with fmi2OK."""
    def rows_at_ticks(points, name):
        inst = open_fmu(linkage_fmu, instance_name=name)
        assert inst.initialize(internal_step=1e-4) == OK
        rows = run(inst, points, signal)
        keep = [i for i, t in enumerate(points) if abs(t * 1e4 - round(t * 1e4)) < 1e-9]
        return rows[keep], [round(points[i] * 1e4) for i in keep]

    ref, _ = rows_at_ticks([k * 1e-4 for k in range(401)], "fine")
    scale = np.ptp(ref[:, 1:], axis=0)
    assert np.all(scale > 0)

    def errors(points, name):
        rows, ticks = rows_at_ticks(points, name)
        b = ref[ticks]
        return np.max(np.abs(rows[:, 0] - b[:, 0])), np.max(np.abs(rows[:, 1:] - b[:, 1:]), axis=0) / scale

    _, regular = errors([k * 1e-3 for k in range(41)], "regular")
    for seed in (1, 2):
        points = irregular_points(seed)
        steps = np.diff(points)
        assert steps.min() < 2e-6 and steps.max() > 9e-4 and np.sum(steps < 2e-6) >= 6
        angle, rel = errors(points, f"irregular{seed}")
        assert angle < 2.5e-4, angle
        assert np.max(rel) <= 2.0 * np.max(regular), (rel, regular)


def test_a_regular_grid_keeps_the_backward_difference(open_fmu, linkage_fmu):
    """On a regular grid the slope is (w_k - w_(k-1)) / h: a ramp w = W + a t sampled every 1 ms
    gives, after the first step, the crank angle of the exact ramp plus the first step's lag
    (its slope comes from the input at initialization, W, as before the start)."""
    a, h, n = 40.0, 1e-3, 30
    inst = open_fmu(linkage_fmu)
    assert inst.initialize() == OK
    points = [k * h for k in range(n + 1)]
    rows = run(inst, points, lambda t: W + a * t)
    t = np.array(points)
    # first step: slope (W - W) / h = 0, so the angle lags by a h^2 / 2 from then on
    exact = W * t + 0.5 * a * t * t - np.where(t > 0, 0.5 * a * h * h, 0.0)
    assert np.max(np.abs(rows[:, 0] - exact)) < 1e-12


# ---------------------------------------------------------------- 11.2 input derivatives
def test_model_description_declares_can_interpolate_inputs(fmu_paths):
    from fmpy import read_model_description

    flags = {name: read_model_description(str(path)).coSimulation.canInterpolateInputs
             for name, path in fmu_paths.items()}
    assert flags == {"ElasticLinkage": True, "DampedCantilever": False, "DcMotor": True}


def test_input_derivative_sets_the_crank_acceleration_of_the_next_step_only(open_fmu, linkage_fmu):
    """With der(crank_speed) = a passed for a step, the crank angle advances by W h + a h^2 / 2
    exactly; the next step without a derivative uses the input history (constant input: a = 0)."""
    h, a = 1e-3, 500.0
    inst = open_fmu(linkage_fmu)
    assert inst.initialize() == OK
    assert inst.step(0.0, h) == OK
    theta1 = inst.get("crank_angle")
    assert set_derivative(inst, "crank_speed", a) == OK
    assert inst.step(h, h) == OK
    theta2 = inst.get("crank_angle")
    assert theta2 - theta1 == pytest.approx(W * h + 0.5 * a * h * h, abs=1e-14)
    assert inst.step(2 * h, h) == OK  # the derivative applied to one step
    assert inst.get("crank_angle") - theta2 == pytest.approx(W * h, abs=1e-14)


def test_a_ramp_with_its_derivative_is_exact_on_any_grid(open_fmu, linkage_fmu):
    """w = W + a t with der(w) = a passed at every step: the crank angle is W t + a t^2 / 2 at every
    point of an irregular grid, and the strains equal those of a fine regular grid with the same
    derivative to the integrator's precision (same crank motion, internal_step 0.1 ms)."""
    a = 60.0
    coarse_points = [0.0, 1e-3, 1.001e-3, 3e-3, 3.5e-3, 3.501e-3, 5e-3, 6e-3]
    fine_points = [k * 1e-4 for k in range(61)]

    def drive(points, name):
        inst = open_fmu(linkage_fmu, instance_name=name)
        assert inst.initialize(internal_step=1e-4) == OK
        rows = [inst.get(*LINKAGE_OUT)]
        for t, t_next in zip(points[:-1], points[1:]):
            assert inst.set(crank_speed=W + a * t) == OK
            assert set_derivative(inst, "crank_speed", a) == OK
            assert inst.step(t, t_next - t) == OK, last_message(inst)
            rows.append(inst.get(*LINKAGE_OUT))
        return np.array(rows)

    coarse, fine = drive(coarse_points, "coarse"), drive(fine_points, "fine")
    t = np.array(coarse_points)
    assert np.max(np.abs(coarse[:, 0] - (W * t + 0.5 * a * t * t))) < 1e-13
    ends = [0, 10, 30, 50, 60]  # 0, 1, 3, 5, 6 ms on both grids
    c = coarse[[0, 1, 3, 6, 7]]
    f = fine[ends]
    scale = np.ptp(fine[:, 1:], axis=0)
    assert np.all(np.max(np.abs(c[:, 1:] - f[:, 1:]), axis=0) <= 1e-3 * scale)


@pytest.mark.parametrize("name, order, value, expect", [
    ("crank_speed", 6, 1.0, "derivative order must be 1 to 5 (the speed polynomial of the step), got 6"),
    ("crank_speed", 0, 1.0, "derivative order must be 1 to 5 (the speed polynomial of the step), got 0"),
    ("crank_speed", 1, math.nan, "first derivative of input crank_speed must be in [-1000000.0, 1000000.0] "
                                 "[rad/s2], got nan"),
    ("crank_speed", 1, 2e6, "first derivative of input crank_speed must be in [-1000000.0, 1000000.0] "
                            "[rad/s2], got 2000000.0"),
    ("crank_torque", 1, 1.0, "takes no input derivative: ElasticLinkage accepts the derivatives of orders 1 to 5 of "
                             "crank_speed only"),
    ("rocker_height", 1, 1.0, "takes no input derivative"),
])
def test_bad_input_derivatives_are_refused_and_change_nothing(open_fmu, linkage_fmu, name, order, value,
                                                              expect):
    inst = open_fmu(linkage_fmu)
    assert inst.initialize() == OK
    assert set_derivative(inst, name, value, order) == ERROR
    assert expect in last_message(inst, 3)
    assert inst.step(0.0, 1e-3) == OK
    assert inst.get("crank_angle") == pytest.approx(W * 1e-3, abs=1e-15)  # no derivative was kept


def test_other_fmus_refuse_input_derivatives(open_fmu, fmu_paths):
    for model, name in (("DampedCantilever", "tip_force"),):
        inst = open_fmu(fmu_paths[model])
        assert inst.initialize() == OK
        assert set_derivative(inst, name, 1.0) == ERROR
        assert "set_real_input_derivatives" in last_message(inst, 3)  # the binary: no such method


def test_a_pending_derivative_travels_with_the_fmu_state(open_fmu, linkage_fmu):
    inst = open_fmu(linkage_fmu)
    assert inst.initialize() == OK
    assert set_derivative(inst, "crank_speed", 300.0) == OK
    doc = fmu_state(inst)
    assert doc["input_derivatives"] == {"crank_speed": 300.0}
    other = open_fmu(linkage_fmu, instance_name="other")
    assert set_state_json(other, doc) == OK
    assert other.step(0.0, 1e-3) == OK
    assert other.get("crank_angle") == pytest.approx(W * 1e-3 + 0.5 * 300.0 * 1e-6, abs=1e-15)


# ---------------------------------------------------------------- 8.3 / 8.4 FMU states
def _running(open_fmu, path, name, **start):
    inst = open_fmu(path, instance_name=name)
    assert inst.initialize(**start) == OK
    run(inst, [k * 1e-3 for k in range(11)], lambda t: W + 2.0 * math.sin(40.0 * t))
    return inst


def _continuation(inst, t0=0.01, n=10):
    return run(inst, [t0 + k * 1e-3 for k in range(n + 1)], lambda t: W + 2.0 * math.sin(40.0 * t))


def _forge(doc, path, value):
    """A copy of the JSON state with doc[path...] replaced (value None-sentinel "DELETE": removed)."""
    doc = json.loads(json.dumps(doc))
    node = doc
    for key in path[:-1]:
        node = node[key]
    if value == "DELETE":
        del node[path[-1]]
    else:
        node[path[-1]] = value(node[path[-1]]) if callable(value) else value
    return doc


FORGED = [  # (id, path in the JSON state, new value, expected text in the message)
    ("z-three-short", ("model_state", "z"), lambda z: {**z, "__ndarray__": z["__ndarray__"][:-3],
                                                       "shape": [z["shape"][0] - 3]},
     f"z (the {2 * ELASTIC_LINKAGE.defaults()['reduced_basis_size']} "),  # the default model's [q; q']
    ("z-nan", ("model_state", "z", "__ndarray__"), lambda z: [math.nan] + z[1:], "must be finite"),
    ("z-shape-lie", ("model_state", "z", "shape"), lambda s: [s[0] - 3], "cannot reshape"),
    ("mode-bogus", ("mode",), "bogus", "mode must be one of"),
    ("time-abc", ("time",), "abc", "time must be a finite number, got 'abc'"),
    ("time-nan", ("time",), math.nan, "time must be a finite number, got nan"),
    ("time-mismatch", ("time",), lambda t: t + 0.5, "is not the FMU's time"),
    ("steps-negative", ("steps",), -1, "steps must be an integer >= 0"),
    ("dirty-text", ("dirty",), "no", "dirty must be a Boolean"),
    ("values-missing", ("values", "rocker_height"), "DELETE", "values must hold exactly the variables"),
    ("parameter-type", ("values", "elements_per_link"), 2.5, "parameter elements_per_link must be"),
    ("parameter-range", ("values", "rocker_height"), -5.0, "parameter rocker_height must be in"),
    ("output-nan", ("values", "crank_torque"), math.nan, "output crank_torque must be"),
    ("theta-text", ("model_state", "theta"), "x", "theta must be a finite number"),
    ("history-order", ("model_state", "history"), lambda h: h[::-1], "history times must increase"),
    ("history-empty", ("model_state", "history"), [], "history must be 1 to 64 samples"),
    ("motion-short", ("model_state", "motion"), [0.0, 1.0], "motion must be [t0, theta0, omega0, alpha]"),
    ("derivative-range", ("input_derivatives",), {"crank_speed": 1e9}, "first derivative of input crank_speed"),
    ("model-missing", ("model_state",), "DELETE", "missing entries ['model_state']"),
    ("format-old", ("format",), 1, "wrong model or format"),
]


@pytest.mark.parametrize("case", FORGED, ids=[c[0] for c in FORGED])
def test_a_wrong_state_is_refused_whole_and_the_instance_continues_unchanged(open_fmu, linkage_fmu, case):
    """A state from an instance with rocker_height 1.8 mm, forged in one entry, set into an
    instance running with the default 2 mm: fmi2Error naming the problem, and the instance is
    exactly as before (its parameter, its clock, its continuation bit for bit, against a twin)."""
    _, path, value, expect = case
    donor = _running(open_fmu, linkage_fmu, "donor", rocker_height=0.0018)
    doc = _forge(fmu_state(donor), path, value)
    inst = _running(open_fmu, linkage_fmu, "target")
    twin = _running(open_fmu, linkage_fmu, "twin")
    before = fmu_state(inst)
    assert set_state_json(inst, doc) == ERROR
    message = last_message(inst, 3)
    assert "fmi2SetFMUstate refused, the instance is unchanged" in message and expect in message, message
    assert inst.get("rocker_height") == 0.002
    assert fmu_state(inst) == before
    assert np.array_equal(_continuation(inst), _continuation(twin))


def test_a_good_state_from_another_parameter_set_is_applied_whole(open_fmu, linkage_fmu):
    donor = _running(open_fmu, linkage_fmu, "donor", rocker_height=0.0018)
    doc = fmu_state(donor)
    inst = _running(open_fmu, linkage_fmu, "target")
    assert set_state_json(inst, doc) == OK
    assert inst.get("rocker_height") == 0.0018
    assert np.array_equal(_continuation(inst), _continuation(donor))


# ---------------------------------------------------------------- 8.5 Discard
def test_a_step_that_does_not_converge_is_discarded_and_the_instance_carries_on(open_fmu, linkage_fmu):
    """A 0 -> 200 rpm jump of the crank with the identified damping law (damping_model 3): the
    paper's iteration (iteration_scheme 0) stalls in the ringing after it (relative change 1.6e-8 >
    the tolerance 1e-8; the default scheme converges there). The
    step is fmi2Discard (was fmi2Error, after which a master may only reset or free), with
    fmi2Terminated false and the last successful time the step's start, a message saying to retry
    with a smaller step, and the instance unchanged: the master carries on without a reset (here
    it rolls back to before the jump with fmi2SetFMUstate and runs up gently instead)."""
    inst = open_fmu(linkage_fmu)
    assert inst.initialize(crank_speed=0.0, damping_model=3, iteration_scheme=0) == OK
    h, discarded, target = 1e-3, 0, W
    saved = {}
    k = 0
    while k < 20:
        t = k * h
        saved[k] = inst.fmu.getFMUstate()
        assert inst.set(crank_speed=min(target, target * k / 5 if target < W else (W if k >= 1 else 0.0))) == OK
        before = fmu_state(inst)
        status = inst.step(t, h)
        if status == DISCARD:
            discarded += 1
            assert "retry from there with a smaller communication step" in last_message(inst)
            assert inst.fmu.getBooleanStatus(3) is False  # fmi2Terminated
            assert inst.fmu.getRealStatus(2) == t  # fmi2LastSuccessfulTime
            assert fmu_state(inst) == before
            assert discarded == 1
            assert inst.call(inst.fmu.setFMUstate, saved[0]) == OK
            target, k = W / 2, 0  # a gentler run-up from the start: a ramp over 5 ms
            continue
        assert status == OK, last_message(inst)
        k += 1
    for state in saved.values():
        inst.fmu.freeFMUstate(state)
    assert discarded == 1
    assert all(s < 3 for s, _, _ in inst.messages)


# ---------------------------------------------------------------- 8.6 iteration_tolerance
@pytest.mark.parametrize("model, h, n, start", [
    ("ElasticLinkage", 1e-3, 150, {"damping_model": 3, "damping_reading": 1}),
    ("ElasticLinkage", 1e-3, 150, {}),
    ("DampedCantilever", 5e-4, 300, {"damping_model": 3}),
    ("DampedCantilever", 5e-4, 300, {"damping_reading": 1}),
])
def test_the_declared_minimum_iteration_tolerance_is_met(open_fmu, fmu_paths, model, h, n, start):
    """At the declared minimum (1e-9) the default experiments run (their first 0.15 s) with every
    law that stalled above 1e-10 (the cantilever's identified law failed at 1e-10 at 0.114 s, the old
    minimum 1e-15 on the first step)."""
    from linkdamp_fmi.tables import TABLES

    v = TABLES[model]["iteration_tolerance"]
    assert v.min == 1e-9 and v.start / v.min >= 9.999
    inst = open_fmu(fmu_paths[model])
    assert inst.initialize(iteration_tolerance=v.min, **start) == OK
    for k in range(n):
        assert inst.step(k * h, h) == OK, (k, last_message(inst))


def test_the_default_tolerance_takes_a_jump_of_the_crank_speed(open_fmu, linkage_fmu):
    """0 -> 200 rpm in one step (default parameters): at the old default 1e-9 the step after it
    failed (the iteration contracts slowly, to 8.4e-9); the default 1e-8 takes it."""
    inst = open_fmu(linkage_fmu)
    assert inst.initialize(crank_speed=0.0) == OK
    run(inst, [k * 1e-3 for k in range(31)], lambda t: W if t >= 1e-3 - 1e-12 else 0.0)


# ---------------------------------------------------------------- 8.7 DcMotor
def test_motor_declares_plausible_input_ranges(open_fmu, dc_motor_fmu):
    assert (DC_MOTOR["voltage"].min, DC_MOTOR["voltage"].max) == (-1e3, 1e3)
    for name, value, expect in (("voltage", 1e9, "input voltage must be in [-1000.0, 1000.0] [V], got 1000000000.0"),
                                ("load_torque", -1e9, "input load_torque must be in [-10000.0, 10000.0] [N.m]")):
        inst = open_fmu(dc_motor_fmu, instance_name=name)
        assert inst.initialize() == OK
        assert inst.set(**{name: value}) == OK  # inputs are checked when they are used
        assert inst.step(0.0, 1e-3) == ERROR
        assert expect in last_message(inst, 3)


def test_motor_refuses_a_current_no_motor_carries(open_fmu, dc_motor_fmu):
    """1 kV on 1 uOhm and 1 uH: the current would reach 1e6 A in 1 ms; the step is refused, nothing
    changed (before: accepted with fmi2OK)."""
    inst = open_fmu(dc_motor_fmu)  # L / R = 1 s, no back-EMF to speak of: i = V t / L
    assert inst.initialize(resistance=1e-6, inductance=1e-6, torque_constant=1e-6) == OK
    assert inst.set(voltage=1000.0) == OK
    before = inst.get("current", "speed")
    assert inst.step(0.0, 1e-3) == ERROR
    assert "output current must be in [-100000.0, 100000.0] [A]" in last_message(inst, 3)
    assert inst.get("current", "speed") == before


@pytest.mark.parametrize("model", ["DcMotor", "ElasticLinkage", "DampedCantilever"])
def test_outputs_cannot_be_read_before_initialization(open_fmu, fmu_paths, model):
    inst = open_fmu(fmu_paths[model])
    from linkdamp_fmi.tables import TABLES

    output = TABLES[model].outputs[0].name
    status = inst.call(inst.fmu.getReal, [vr(inst, output)])
    assert status == ERROR
    assert f"output {output} is calculated from the parameters at initialization" in last_message(inst, 3)
    assert inst.initialize() == OK and math.isfinite(inst.get(output))


def test_a_set_real_that_fails_partway_sets_nothing(open_fmu, dc_motor_fmu, linkage_fmu):
    motor = open_fmu(dc_motor_fmu)
    assert motor.initialize() == OK
    status = motor.call(motor.fmu.setReal, [vr(motor, "voltage"), vr(motor, "speed")], [12.0, 1.0])
    assert status == ERROR and "output speed cannot be set (nothing of this call was set)" in last_message(motor, 3)
    assert motor.get("voltage") == 24.0
    link = open_fmu(linkage_fmu, instance_name="link")
    assert link.initialize() == OK
    status = link.call(link.fmu.setReal, [vr(link, "crank_speed"), vr(link, "rocker_height")], [5.0, 0.003])
    assert status == ERROR and "parameter rocker_height is fixed" in last_message(link, 3)
    assert link.get("crank_speed") == ELASTIC_LINKAGE["crank_speed"].start


# ---------------------------------------------------------------- warnings: where the model's assumptions stop holding
def _warnings(inst):
    return [text for status, _, text in inst.messages if status == 1]


def test_strain_beyond_table1_warns_once_and_an_ordinary_run_not(open_fmu, linkage_fmu):
    """A jump of the crank speed (200 rpm -> 40 rad/s within one 1 ms step) rings the rocker: its strain
    amplitude leaves the range Table 1 covers. Exactly one fmi2Warning names it, the range and the value
    (logged with status fmi2Warning; the steps return fmi2OK); 200 rpm at constant speed, none."""
    from linkdamp.damping import load_table1

    lo, hi = float(load_table1().strain.min()), float(load_table1().strain.max())
    ordinary = open_fmu(linkage_fmu, "ordinary")
    ordinary.initialize(0.0, crank_speed=W)
    assert [ordinary.step(0.001 * k, 0.001) for k in range(30)] == [OK] * 30
    assert _warnings(ordinary) == []

    inst = open_fmu(linkage_fmu, "jump")
    inst.initialize(0.0, crank_speed=W)
    statuses = []
    for k in range(30):
        if k == 1:
            inst.set(crank_speed=40.0)
        statuses.append(inst.step(0.001 * k, 0.001))
    warnings = _warnings(inst)
    assert len(warnings) == 1, warnings
    assert statuses == [OK] * 30
    text = warnings[0]
    assert "rocker's strain amplitude" in text and f"[{lo:.4g}, {hi:.4g}] [1]" in text
    value = float(text.split("strain amplitude ")[1].split(" ")[0])
    assert value > hi


def test_a_strain_beyond_the_elastic_limit_is_named_with_its_limit():
    """The slave's check itself (in this process, no FMU): a coupler mid strain of 2e-3 is beyond
    235 MPa / E of the default steel coupler; the warning names the output, the value and the limit."""
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "fmu_src" / "slaves" / "ElasticLinkage.py"
    spec = importlib.util.spec_from_file_location("_elastic_linkage_slave", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    slave = module.ElasticLinkage(instance_name="check", resources=".", visible=False, logger=None)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    assert slave.step_warnings() == []           # the quasi-static start at 200 rpm
    slave.coupler_mid_strain = 2e-3
    (cause, text), = slave.step_warnings()
    limit = 235e6 / ELASTIC_LINKAGE["coupler_youngs_modulus"].start
    assert cause == "elastic_coupler" and "coupler_mid_strain = 0.002 [1]" in text and f"{limit:.4g} [1]" in text


# ---- the bridge's direct fmi2SetReal / fmi2GetReal (TableSlave.fmi_plain_names)
_SLAVE_CALLS = b'''

# set_real and get_real of the subclass itself: the FMU's binary always calls them (no direct path)
ElasticLinkage.set_real = lambda self, vrs, values: TableSlave.set_real(self, vrs, values)
ElasticLinkage.get_real = lambda self, vrs: TableSlave.get_real(self, vrs)
'''


def _slave_calls_only(src, dst):
    """A copy of ElasticLinkage.fmu whose slave overrides set_real and get_real (module renamed, so that its
    own code runs in this process)."""
    from fmu_tools import patched_fmu
    import zipfile

    with zipfile.ZipFile(src) as z:
        code = z.read("resources/ElasticLinkage.py")
    return patched_fmu(src, dst, {"resources/ElasticLinkageSlaveCalls.py": code + _SLAVE_CALLS,
                                  "resources/slavemodule.txt": b"ElasticLinkageSlaveCalls"})


def test_the_binarys_direct_set_and_get_give_what_the_slaves_calls_give(linkage_fmu, tmp_path, open_fmu):
    """fmi2SetReal of inputs and fmi2GetReal in step mode, which the bridge does directly on the slave's
    attributes for the lists fmi_plain_names names, give bit for bit what set_real and get_real give (a
    copy whose slave overrides them, which the bridge then always calls): every Real variable over a ramp
    with a refused step (crank_speed NaN: fmi2Error naming it, the FMU usable after it); and what only
    the slave's call checks stays checked: outputs read before initialization after fmi2Reset."""
    names = [v.name for v in ELASTIC_LINKAGE.variables if v.type == "Real"]
    runs, logs = [], []
    for path in (linkage_fmu, _slave_calls_only(linkage_fmu, tmp_path / "ElasticLinkage.fmu")):
        inst = open_fmu(path)
        assert inst.initialize(0.0, crank_speed=0.0) == OK
        write, read = inst.real_writer(["crank_speed"]), inst.real_reader(names)
        rows = []
        for k in range(120):
            write([W * min(1.0, k / 100)])
            if k == 60:
                write([math.nan])
                assert inst.step(k * 1e-3, 1e-3) == ERROR
                logs.append([e for e in inst.errors() if "crank_speed" in e and "nan" in e])
                write([W * min(1.0, k / 100)])
            assert inst.step(k * 1e-3, 1e-3) == OK
            rows.append(read())
        runs.append(np.array(rows))
        assert inst.reset() == OK
        vr, out = inst._reals(list(LINKAGE_OUT), "fmi2GetReal")
        assert inst.call("fmi2GetReal", vr, len(LINKAGE_OUT), out) == ERROR
        assert any("can be read from fmi2EnterInitializationMode on" in e for e in inst.errors())
    assert np.array_equal(runs[0], runs[1]) and np.all(np.isfinite(runs[0]))
    assert all(len(found) == 1 for found in logs), logs


# ---- the bridge's call_pointers (linkdamp.fourbar.kernel.prepared_call)
def test_the_binarys_call_pointers_makes_the_ctypes_call(open_fmu, linkage_fmu, monkeypatch):
    """With an FMU of ours loaded, the compiled kernel's step goes through the binary's call_pointers instead
    of ctypes (prepared_call): the same C call, so a slave stepped so (in this process, the source tree's code)
    gives bit for bit what one stepped through ctypes gives, over a ramp; call_pointers passes its pointers in
    order (a C library function) and refuses a call it cannot make, with a Python exception."""
    import ctypes
    import importlib.util
    import sys
    from pathlib import Path

    from linkdamp.fourbar import kernel

    inst = open_fmu(linkage_fmu)   # the binary makes the module with call_pointers
    assert inst.initialize(0.0, crank_speed=0.0) == OK
    direct = sys.modules["_linkdamp_fmu_import_1"].call_pointers
    libc = ctypes.CDLL(None)
    a, b = ctypes.create_string_buffer(b"abd"), ctypes.create_string_buffer(b"abc")
    pointers = (ctypes.c_void_p(ctypes.addressof(a)), ctypes.c_void_p(ctypes.addressof(b)))
    call = kernel.prepared_call(libc.strcmp, pointers)
    assert call.func is direct and call() == libc.strcmp(a, b) > 0
    assert kernel.prepared_call(libc.strcmp, pointers[::-1])() == libc.strcmp(b, a) < 0
    for bad, error in [((), TypeError), ((ctypes.cast(libc.strcmp, ctypes.c_void_p).value,), TypeError),
                       ((0, 1), ValueError), ((1,) * 8, TypeError), (("f", 1), TypeError)]:
        with pytest.raises(error):
            direct(*bad)

    script = Path(__file__).resolve().parents[1] / "fmu_src" / "slaves" / "ElasticLinkage.py"
    spec = importlib.util.spec_from_file_location("_elastic_linkage_call_pointers", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    runs = []
    for through_ctypes in (False, True):
        if through_ctypes:
            monkeypatch.delitem(sys.modules, "_linkdamp_fmu_import_1")
        slave = module.ElasticLinkage(instance_name="calls", resources=".", visible=False, logger=None)
        slave.setup_experiment(0.0)
        slave.enter_initialization_mode()
        slave.crank_speed = 0.0
        slave.exit_initialization_mode()
        rows = []
        for k in range(60):
            slave.crank_speed = W * min(1.0, k / 40)
            assert slave.do_step(k * 1e-3, 1e-3)
            rows.append([getattr(slave, v.name) for v in ELASTIC_LINKAGE.outputs])
        call = slave.model.integrator._advance.__closure__   # the advancer's cells: its prepared call among them
        funcs = [c.cell_contents.func for c in call if hasattr(c.cell_contents, "func")]
        assert funcs == [slave.model.model._kernel.lib.ldk_advance_block if through_ctypes else direct], funcs
        state = slave.model_state()
        runs.append((rows, state.pop("z").tolist(), state))
    assert runs[0] == runs[1] and np.all(np.isfinite(runs[0][0]))


# ---- the per-step range checks of TableSlave (linkdamp_fmi.base._all_within)
def test_the_per_step_range_check_passes_exactly_the_values_that_need_no_check_one_by_one():
    """_all_within(bounds)(slave) is True exactly when every variable holds a float within its (lo, hi) of
    _bounds, the values that pass the slave's checks without v.in_range: every output and input bound of the
    three tables, against floats at and beyond the bounds, NaN, infinities, ints, bools and a numpy float."""
    import random
    import types

    from linkdamp_fmi import base
    from linkdamp_fmi.tables import DAMPED_CANTILEVER

    rng = random.Random(5)
    for table in (DC_MOTOR, ELASTIC_LINKAGE, DAMPED_CANTILEVER):
        for group in (table.outputs, table.inputs):
            bounds = tuple(base._bounds(v) for v in group)
            within = base._all_within(bounds)
            for _ in range(300):
                values = {}
                for v, lo, hi in bounds:
                    big = 1e300 if lo < -1e300 else 0.0
                    values[v.name] = rng.choice([lo, hi, math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf),
                                                 0.5 * (lo + hi) if not big else 1.5, math.nan, math.inf, -math.inf,
                                                 1, True, np.float64(0.0), rng.uniform(-2.0, 2.0)])
                slave = types.SimpleNamespace(**values)
                expected = all(type(x) is float and lo <= x <= hi for (v, lo, hi), x in zip(bounds, values.values()))
                assert within(slave) is expected, (table.model_name, values)
            # every value in range passes; any one value out of range, not finite or not a float fails
            inside = {v.name: (lo if k % 3 == 0 else hi if k % 3 == 1 else
                               (0.5 * (lo + hi) if lo > -1e300 else 1.5)) for k, (v, lo, hi) in enumerate(bounds)}
            assert within(types.SimpleNamespace(**inside)) is True, (table.model_name, inside)
            for v, lo, hi in bounds:
                for bad in (math.nan, math.inf, -math.inf, math.nextafter(hi, math.inf),
                            math.nextafter(lo, -math.inf), 1, True, np.float64(0.5 * (lo + hi))):
                    if type(bad) is float and lo <= bad <= hi:
                        continue     # an unbounded side: not out of range
                    one = types.SimpleNamespace(**{**inside, v.name: bad})
                    assert within(one) is False, (table.model_name, v.name, bad)
