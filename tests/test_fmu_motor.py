"""DcMotor.fmu as an artefact: validity, analytic solutions, steps, state, bad input, isolation."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmu_tools import last_message
from linkdamp.motor import EXPLICIT_COUPLING_FLYWHEEL_INERTIA, DcMotorParameters, no_load_crank_speed, steady_state
from linkdamp_fmi.tables import DC_MOTOR

ROOT = Path(__file__).resolve().parents[1]
P = DcMotorParameters()


# ---------------------------------------------------------------- analytic
def expm_2x2(m: np.ndarray, t: float) -> np.ndarray:
    """exp(m t) of a 2x2 matrix in closed form (Cayley-Hamilton), independent of scipy."""
    sigma = 0.5 * np.trace(m)
    delta = sigma * sigma - np.linalg.det(m)
    shifted = m - sigma * np.eye(2)
    if delta < 0:
        w = math.sqrt(-delta)
        c, s = math.cos(w * t), math.sin(w * t) / w
    elif delta > 0:
        w = math.sqrt(delta)
        c, s = math.cosh(w * t), math.sinh(w * t) / w
    else:
        c, s = 1.0, t
    return math.exp(sigma * t) * (c * np.eye(2) + s * shifted)


def armature_rotor_matrices(p: DcMotorParameters, voltage: float, load: float) -> tuple[np.ndarray, np.ndarray]:
    """x' = a x + b of x = [i, omega_m], written here from the equations (not from linkdamp.motor):
    L i' = V - R i - k omega_m;  (J + J_f / n^2) omega_m' = k i - b omega_m - T_load / n."""
    R, L, k, b, n = p.resistance, p.inductance, p.torque_constant, p.viscous_friction, p.gear_ratio
    jm = p.rotor_inertia + p.flywheel_inertia / n ** 2  # the flywheel turns with the crank
    a = np.array([[-R / L, -k / L], [k / jm, -b / jm]])
    return a, np.array([voltage / L, -load / (n * jm)])


def analytic(p: DcMotorParameters, t: np.ndarray, voltage: float, load: float, i0: float, speed0: float,
             angle0: float) -> dict[str, np.ndarray]:
    """Exact solution of the 2x2 armature/rotor ODE for constant inputs, and its integral (angle)."""
    a, b = armature_rotor_matrices(p, voltage, load)
    x_ss = -np.linalg.solve(a, b)
    x0 = np.array([i0, speed0 * p.gear_ratio])
    out = {"current": [], "speed": [], "angle": [], "motor_torque": []}
    for tk in t:
        e = expm_2x2(a, tk)
        x = x_ss + e @ (x0 - x_ss)
        integral = x_ss * tk + np.linalg.solve(a, (e - np.eye(2)) @ (x0 - x_ss))
        out["current"].append(x[0])
        out["speed"].append(x[1] / p.gear_ratio)
        out["angle"].append(angle0 + integral[1] / p.gear_ratio)
        out["motor_torque"].append(p.torque_constant * x[0])
    return {k: np.array(v) for k, v in out.items()}


def run_steps(inst, steps, t0=0.0, inputs=None):
    """Step through `steps` [s] from t0 (t_k summed only for the master's bookkeeping via fsum)."""
    names = ["speed", "angle", "current", "motor_torque"]
    rows = [inst.get(*names)]
    t = t0
    times = [t0]
    for k, h in enumerate(steps):
        if inputs is not None:
            inst.set(**inputs(k))
        assert inst.step(t, h) == 0, inst.messages
        t = t0 + math.fsum(steps[:k + 1])
        times.append(t)
        rows.append(inst.get(*names))
    data = np.array(rows)
    return np.array(times), {n: data[:, i] for i, n in enumerate(names)}


def assert_close(fmu, exact, tol, what):
    scale = np.maximum(1.0, np.abs(exact))
    err = np.max(np.abs(fmu - exact) / scale)
    assert err <= tol, f"{what}: max error {err:.3e} > {tol:.0e}"


# ---------------------------------------------------------------- artefact
def test_validates_with_fmpy_and_fmutool(dc_motor_fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(dc_motor_fmu)) == []
    run = subprocess.run([sys.executable, "-m", "fmu_manipulation_toolbox.cli.fmutool", "-input",
                          str(dc_motor_fmu), "-check"], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "No semantic error" in run.stdout


def test_model_description_follows_table(dc_motor_fmu):
    from fmpy import read_model_description

    md = read_model_description(str(dc_motor_fmu))
    units = {u.name for u in md.unitDefinitions}
    by_name = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables] == [v.name for v in DC_MOTOR.variables]
    for v in DC_MOTOR.variables:
        mv = by_name[v.name]
        assert mv.description == v.description and mv.causality == v.causality
        assert mv.unit == v.unit and v.unit in units and mv.declaredType.name == v.declared_type
        if v.causality == "parameter":
            assert float(mv.min) == v.min and float(mv.max) == v.max and float(mv.start) == v.start
    # no direct feedthrough: every output is a function of the state
    assert {o.variable.name: o.dependencies for o in md.outputs} == {
        "speed": [], "angle": [], "current": [], "motor_torque": []}
    initial = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.initialUnknowns}
    assert initial == {"speed": ["initial_speed"], "angle": ["initial_angle"],
                       "current": ["initial_current"], "motor_torque": ["initial_current", "torque_constant"]}
    de = md.defaultExperiment
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == DC_MOTOR.default_experiment
    assert {c.name for c in md.logCategories} >= {"logStatusError", "logAll"}
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and cs.canHandleVariableCommunicationStepSize
    assert int(cs.maxOutputDerivativeOrder) == 2   # fmi2GetRealOutputDerivatives of orders 1 and 2


def test_ships_documentation_and_the_rebuilt_binary(dc_motor_fmu):
    from importlib.metadata import distribution

    with zipfile.ZipFile(dc_motor_fmu) as z:
        names = set(z.namelist())
        page = z.read("documentation/index.html").decode()
        binary = z.read("binaries/linux64/DcMotor.so")
        bundled = {n for n in names if n.startswith("resources/linkdamp/")}
    assert {"documentation/DcMotor_ref.csv", "resources/requirements.txt", "resources/DcMotor.py",
            "resources/linkdamp_fmi/base.py", "resources/linkdamp/motor.py"} <= names
    assert {f"resources/linkdamp/{p.name}" for p in (ROOT / "fmu_src" / "linkdamp").glob("*.py")} <= bundled
    for v in DC_MOTOR.variables:
        assert f"<code>{v.name}</code>" in page
    # the installed distribution's file (an FMU loaded earlier may have put its bundled copy in sys.modules)
    original = Path(distribution("pythonfmu").locate_file(
        "pythonfmu/resources/binaries/linux64/libpythonfmu-export.so"))
    assert binary != original.read_bytes()
    assert b"finalizePythonInterpreter" not in binary


def test_reference_result(dc_motor_fmu, read_reference):
    from fmpy import simulate_fmu

    ref = read_reference(dc_motor_fmu)
    result = simulate_fmu(str(dc_motor_fmu), output_interval=DC_MOTOR.default_experiment[2])
    assert len(result) == len(ref)
    for name in ref.dtype.names:
        assert_close(result[name], ref[name], 1e-12, name)


# ---------------------------------------------------------------- physics
def test_no_load_and_loaded_steady_speed(open_fmu, dc_motor_fmu):
    """3 s from rest: the slow time constant is about 2 ms without flywheel (the default), so the
    transient has decayed and the state is the DC steady state to rounding."""
    for load in (0.0, 1.5):
        inst = open_fmu(dc_motor_fmu)
        assert inst.initialize(load_torque=load) == 0
        for k in range(60):
            assert inst.step(k * 0.05, 0.05) == 0
        current, speed = steady_state(P, 24.0, load)
        if load == 0.0:
            k_, r, b, n = P.torque_constant, P.resistance, P.viscous_friction, P.gear_ratio
            assert speed == pytest.approx(24.0 * k_ / (k_ ** 2 + r * b) / n, rel=1e-15)
            assert no_load_crank_speed(P, 24.0) * 30 / math.pi == pytest.approx(200.0, abs=0.5)
        assert inst.get("speed") == pytest.approx(speed, rel=1e-9)
        assert inst.get("current") == pytest.approx(current, rel=1e-9)


@pytest.mark.parametrize("flywheel", [None, 0.15, 0.5])
def test_step_response_matches_analytic_solution(open_fmu, dc_motor_fmu, flywheel):
    """Default (no flywheel), the explicit schemes' flywheel and a large one: the exact 2x2 solution each time."""
    inst = open_fmu(dc_motor_fmu)
    start = dict(initial_current=1.0, initial_speed=5.0, initial_angle=0.3)
    extra = {} if flywheel is None else {"flywheel_inertia": flywheel}
    p = P if flywheel is None else DcMotorParameters(flywheel_inertia=flywheel)
    assert inst.initialize(voltage=12.0, load_torque=0.5, **start, **extra) == 0
    times, got = run_steps(inst, [1e-4] * 400)
    exact = analytic(p, times, 12.0, 0.5, 1.0, 5.0, 0.3)
    for name in exact:
        assert_close(got[name], exact[name], 1e-9, name)


def test_flywheel_sets_the_mechanical_time_constant_not_the_no_load_speed(open_fmu, dc_motor_fmu):
    """The flywheel on the crank shaft turns with the crank: it adds J_f / n^2 to the rotor
    inertia. A motor with flywheel_inertia = J_f gives what a motor without flywheel and rotor
    inertia J + J_f / n^2 gives (to rounding); the slow eigenvalue of the 2x2 system, the
    mechanical time constant, grows from about 2 ms (the default, no flywheel) to about 70 ms
    with the explicit schemes' flywheel of 0.15 kg.m^2, and the no-load speed
    (V k / ((k^2 + R b) n), 200 rpm) does not change."""
    assert P.flywheel_inertia == 0.0  # the motor as specified
    F = DcMotorParameters(flywheel_inertia=EXPLICIT_COUPLING_FLYWHEEL_INERTIA)
    n = P.gear_ratio
    a = open_fmu(dc_motor_fmu, instance_name="flywheel")
    b = open_fmu(dc_motor_fmu, instance_name="equivalent_rotor")
    assert a.initialize(flywheel_inertia=F.flywheel_inertia) == 0
    assert b.initialize(flywheel_inertia=0.0, rotor_inertia=P.rotor_inertia + F.flywheel_inertia / n ** 2) == 0
    _, ga = run_steps(a, [1e-3] * 300)
    _, gb = run_steps(b, [1e-3] * 300)
    for name in ga:
        np.testing.assert_allclose(ga[name], gb[name], rtol=1e-10, atol=1e-12, err_msg=name)

    def slow_time_constant(p):
        lam = np.linalg.eigvals(armature_rotor_matrices(p, 0.0, 0.0)[0])
        return 1.0 / min(-lam.real)

    tau, tau0 = slow_time_constant(F), slow_time_constant(P)
    assert 0.06 < tau < 0.08 and 0.0015 < tau0 < 0.003
    # the speed after one time constant from rest: 1 - 1/e of the no-load speed, within the
    # fast (electrical, ~1 ms) part of the response
    k_tau = int(round(tau / 1e-3))
    assert ga["speed"][k_tau] / no_load_crank_speed(P, 24.0) == pytest.approx(1 - math.exp(-1), abs=0.02)
    for fly in (0.0, F.flywheel_inertia, 3.0):
        q = DcMotorParameters(flywheel_inertia=fly)
        assert no_load_crank_speed(q, 24.0) == no_load_crank_speed(P, 24.0)


def test_linear_inputs_through_input_derivatives_are_integrated_exactly(open_fmu, dc_motor_fmu):
    """First-order hold: with der(voltage) and der(load_torque) set for each step
    (fmi2SetRealInputDerivatives, canInterpolateInputs), the FMU integrates inputs linear over
    the step: sampled ramps V = 12 + 300 t, T = 0.5 − 40 t (set to their values at t_k with their
    slopes, variable steps) give scipy's solution of the same linear ODE with the ramps as
    functions of time (Radau, rtol 1e-12) to 1e-9. Held inputs (no derivative) lag the ramp by
    half a step and miss it by far more; a derivative applies to the next step only."""
    from scipy.integrate import solve_ivp

    V = lambda t: 12.0 + 300.0 * t  # noqa: E731
    T = lambda t: 0.5 - 40.0 * t  # noqa: E731
    p = P
    a, _ = armature_rotor_matrices(p, 0.0, 0.0)
    n, jm = p.gear_ratio, p.rotor_inertia + p.flywheel_inertia / p.gear_ratio ** 2

    def rhs(t, x):
        dx = a @ x[:2] + [V(t) / p.inductance, -T(t) / (n * jm)]
        return [dx[0], dx[1], x[1] / n]

    steps = [1e-4, 7e-4, 2.5e-3, 1e-3, 3e-4, 2e-3] * 4
    times = np.concatenate(([0.0], np.cumsum(steps)))
    ref = solve_ivp(rhs, (0.0, times[-1]), [0.0, 0.0, 0.0], method="Radau", t_eval=times, rtol=1e-12,
                    atol=1e-13).y
    inst = open_fmu(dc_motor_fmu)
    held = open_fmu(dc_motor_fmu, instance_name="held")
    for i in (inst, held):
        assert i.initialize(voltage=V(0.0), load_torque=T(0.0)) == 0
    vr = [inst.variables[name].valueReference for name in ("voltage", "load_torque")]
    got, got_held = [inst.get("speed", "current", "angle")], [held.get("speed", "current", "angle")]
    for k, h in enumerate(steps):
        t = float(times[k])
        for i in (inst, held):
            assert i.set(voltage=V(t), load_torque=T(t)) == 0
        assert inst.call(inst.fmu.setRealInputDerivatives, vr, [1, 1], [300.0, -40.0]) == 0
        for i in (inst, held):
            assert i.step(t, h) == 0, i.messages
        got.append(inst.get("speed", "current", "angle"))
        got_held.append(held.get("speed", "current", "angle"))
    got, got_held = np.array(got), np.array(got_held)
    exact = np.column_stack((ref[1] / n, ref[0], ref[2]))
    for j, name in enumerate(("speed", "current", "angle")):
        scale = np.max(np.abs(exact[:, j]))
        assert np.max(np.abs(got[:, j] - exact[:, j])) <= 1e-9 * scale, name
        assert np.max(np.abs(got_held[:, j] - exact[:, j])) > 1e-4 * scale, name
    # the derivative applied to its step only: the next step without one is the step with slope 0
    t = float(times[-1])
    state = inst.fmu.getFMUstate()
    assert inst.step(t, 1e-3) == 0
    without = inst.get("speed", "current", "angle")
    inst.fmu.setFMUstate(state)
    inst.fmu.freeFMUstate(state)
    assert inst.call(inst.fmu.setRealInputDerivatives, vr, [1, 1], [0.0, 0.0]) == 0
    assert inst.step(t, 1e-3) == 0
    assert inst.get("speed", "current", "angle") == without


def _output_derivatives(inst, names, orders):
    """fmi2GetRealOutputDerivatives of (name, order) pairs: (status, values)."""
    from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference

    n = len(names)
    vr = (fmi2ValueReference * n)(*[inst.variables[x].valueReference for x in names])
    buf = (fmi2Real * n)()
    status = inst.call("fmi2GetRealOutputDerivatives", vr, n, (fmi2Integer * n)(*orders), buf)
    return status, list(buf)


def test_output_derivatives_are_the_time_derivatives_of_the_trajectory(open_fmu, dc_motor_fmu):
    """fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder 2) gives each output's first and second time
    derivative at the current time from the state and the inputs as set now (with their derivatives set
    for the next step): the motor equations' right-hand side (crank side, (J n² + J_f) dω/dt = n k i −
    b n² ω − T_load, under the load set after the step, not the one it was stepped with), and the slopes
    of the trajectory that follows with those inputs: (y(t + δ) − y(t)) / δ − δ y″ / 2 and the second
    difference, δ = 1e-6 s (the Taylor remainders ~δ² y‴ and δ y‴ are below the tolerances), with the
    load linear (der(load_torque) set) in the second derivative of speed."""
    inst = open_fmu(dc_motor_fmu)
    assert inst.initialize(load_torque=0.3) == 0
    for k in range(4):
        assert inst.step(k * 1e-3, 1e-3) == 0
    assert inst.set(load_torque=1.1) == 0   # the load at the point (e.g. the linkage's instantaneous torque)
    vr_T = inst.variables["load_torque"].valueReference
    assert inst.call(inst.fmu.setRealInputDerivatives, [vr_T], [1], [-250.0]) == 0
    names = ("speed", "angle", "current", "motor_torque")
    status, d1 = _output_derivatives(inst, names, [1] * 4)
    assert status == 0
    status, d2 = _output_derivatives(inst, names, [2] * 4)
    assert status == 0
    i, w = inst.get("current", "speed")
    p, n = P, P.gear_ratio
    jc = p.rotor_inertia * n * n + p.flywheel_inertia
    assert d1[0] == pytest.approx((n * p.torque_constant * i - p.viscous_friction * n * n * w - 1.1) / jc, rel=1e-12)
    assert d1[1] == pytest.approx(w, rel=1e-15)
    di = (24.0 - p.resistance * i - p.torque_constant * n * w) / p.inductance
    assert d1[2] == pytest.approx(di, rel=1e-12) and d1[3] == pytest.approx(p.torque_constant * di, rel=1e-12)
    assert d2[0] == pytest.approx((n * p.torque_constant * di - p.viscous_friction * n * n * d1[0] + 250.0) / jc,
                                  rel=1e-12)
    assert d2[1] == pytest.approx(d1[0], rel=1e-15)
    y0 = np.array(inst.get(*names))
    state = inst.fmu.getFMUstate()
    ys = []
    for delta in (1e-6, 2e-6):
        inst.fmu.setFMUstate(state)
        assert inst.call(inst.fmu.setRealInputDerivatives, [vr_T], [1], [-250.0]) == 0
        assert inst.step(4e-3, delta) == 0
        ys.append(np.array(inst.get(*names)))
    inst.fmu.freeFMUstate(state)
    delta = 1e-6
    slope = (ys[0] - y0) / delta - delta / 2 * np.array(d2)
    curvature = (ys[1] - 2 * ys[0] + y0) / delta ** 2
    for j, name in enumerate(names):
        assert slope[j] == pytest.approx(d1[j], rel=1e-6), name
        assert curvature[j] == pytest.approx(d2[j], rel=1e-2), name


@pytest.mark.parametrize("name, order, expect", [
    ("speed", 3, "output speed: derivative order must be in [1, 2] (maxOutputDerivativeOrder = 2), got 3"),
    ("speed", 0, "output speed: derivative order must be in [1, 2] (maxOutputDerivativeOrder = 2), got 0"),
    ("load_torque", 1, "valueReference 1 (input load_torque) is no output: fmi2GetRealOutputDerivatives gives "
                       "the derivatives of speed, angle, current, motor_torque"),
])
def test_bad_output_derivative_requests_are_refused_and_change_nothing(open_fmu, dc_motor_fmu, name, order, expect):
    inst = open_fmu(dc_motor_fmu)
    ref = open_fmu(dc_motor_fmu, instance_name="ref")
    for i in (inst, ref):
        assert i.initialize() == 0
    assert _output_derivatives(inst, [name], [order])[0] == 3
    assert expect in last_message(inst, 3)
    for i in (inst, ref):
        assert i.step(0.0, 1e-3) == 0
    assert inst.get("speed", "current") == ref.get("speed", "current")


def test_output_derivatives_need_an_initialized_instance_and_inputs_in_range(open_fmu, dc_motor_fmu):
    inst = open_fmu(dc_motor_fmu)
    assert inst.setup() == 0 and inst.enter_initialization() == 0
    assert _output_derivatives(inst, ["speed"], [1])[0] == 3
    assert "allowed after fmi2ExitInitializationMode" in last_message(inst, 3)
    assert inst.exit_initialization() == 0
    assert inst.set(load_torque=math.nan) == 0
    assert _output_derivatives(inst, ["speed"], [1])[0] == 3
    assert "load_torque" in last_message(inst, 3)
    assert inst.set(load_torque=0.0) == 0
    assert _output_derivatives(inst, ["speed"], [1]) == (0, [0.0])   # at rest, no current: no acceleration


def test_variable_communication_steps(open_fmu, dc_motor_fmu):
    rng = np.random.default_rng(7)
    steps = list(rng.choice([1e-5, 3e-4, 1e-3, 2.7e-3, 0.0137], size=60))  # 0.0137 s: 14 internal steps
    inst = open_fmu(dc_motor_fmu)
    assert inst.initialize(voltage=20.0, load_torque=-0.2) == 0
    times, got = run_steps(inst, steps)
    exact = analytic(P, times, 20.0, -0.2, 0.0, 0.0, 0.0)
    for name in exact:
        assert_close(got[name], exact[name], 1e-9, name)
    # the same end time on a uniform grid: the same state to rounding
    uniform = open_fmu(dc_motor_fmu)
    assert uniform.initialize(voltage=20.0, load_torque=-0.2) == 0
    n = 100
    _, grid = run_steps(uniform, [times[-1] / n] * n)
    for name in got:
        assert grid[name][-1] == pytest.approx(got[name][-1], rel=1e-12, abs=1e-12)


# ---------------------------------------------------------------- state
def _voltage(k):
    return {"voltage": 24.0 + 3.0 * math.sin(0.01 * k), "load_torque": 0.5 * math.cos(0.02 * k)}


def test_get_set_state_gives_bit_identical_continuation(open_fmu, dc_motor_fmu):
    h = 1e-3
    inst = open_fmu(dc_motor_fmu)
    assert inst.initialize() == 0
    run_steps(inst, [h] * 1000, inputs=_voltage)  # 0 -> 1 s
    state = inst.fmu.getFMUstate()
    _, first = run_steps(inst, [h] * 1000, t0=1.0, inputs=lambda k: _voltage(1000 + k))
    inst.fmu.setFMUstate(state)
    _, second = run_steps(inst, [h] * 1000, t0=1.0, inputs=lambda k: _voltage(1000 + k))
    inst.fmu.freeFMUstate(state)
    for name in first:
        assert np.array_equal(first[name], second[name]), name


def test_serialized_state_continues_in_a_fresh_instance(open_fmu, dc_motor_fmu):
    h = 1e-3
    a = open_fmu(dc_motor_fmu, instance_name="a")
    assert a.initialize(resistance=0.8, initial_speed=3.0) == 0
    run_steps(a, [h] * 1000, inputs=_voltage)
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    a.fmu.freeFMUstate(state)
    assert b'"__ndarray__"' in bytes(blob)  # the physics' numpy state travels too
    _, first = run_steps(a, [h] * 500, t0=1.0, inputs=lambda k: _voltage(1000 + k))

    b = open_fmu(dc_motor_fmu, instance_name="b")
    assert b.initialize() == 0  # default parameters: the state brings resistance=0.8 back
    restored = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(restored)
    b.fmu.freeFMUstate(restored)
    assert b.get("resistance") == 0.8
    _, second = run_steps(b, [h] * 500, t0=1.0, inputs=lambda k: _voltage(1000 + k))
    for name in first:
        assert np.array_equal(first[name], second[name]), name


# ---------------------------------------------------------------- bad input
BAD_PARAMETERS = [
    ("rotor_inertia", -1e-5, "[1e-12, 100.0] [kg.m2], got -1e-05"),
    ("resistance", 0.0, "[1e-06, 1000.0] [Ohm], got 0.0"),
    ("inductance", math.inf, "[1e-09, 10.0] [H], got inf"),
    ("gear_ratio", math.nan, "[0.001, 10000.0] [1], got nan"),
    ("viscous_friction", -1.0, "[0.0, 100.0] [N.m.s/rad], got -1.0"),
    ("flywheel_inertia", -0.1, "[0.0, 100.0] [kg.m2], got -0.1"),
    ("flywheel_inertia", math.inf, "[0.0, 100.0] [kg.m2], got inf"),
    ("internal_step", 0.0, "[1e-09, 10.0] [s], got 0.0"),
]


@pytest.mark.parametrize("name, value, expected", BAD_PARAMETERS)
def test_bad_parameter_refused_at_exit_initialization(open_fmu, dc_motor_fmu, name, value, expected):
    inst = open_fmu(dc_motor_fmu)
    assert inst.initialize(**{name: value}) == 3  # fmi2Error
    assert any(f"parameter {name} must be in {expected}" in m for m in inst.errors()), inst.messages
    _works_after_reset(inst)


BAD_STEPS = [
    ("voltage", math.nan, 1e-3, "input voltage must be in [-1000.0, 1000.0] [V], got nan"),
    ("load_torque", math.inf, 1e-3, "input load_torque must be in [-10000.0, 10000.0] [N.m], got inf"),
    ("voltage", -math.inf, 1e-3, "input voltage must be in [-1000.0, 1000.0] [V], got -inf"),
    ("voltage", 1e9, 1e-3, "input voltage must be in [-1000.0, 1000.0] [V], got 1000000000.0"),
    (None, None, 0.0, "communicationStepSize must be > 0 and finite [s], got 0.0"),
    (None, None, -1e-3, "communicationStepSize must be > 0 and finite [s], got -0.001"),
    (None, None, math.nan, "communicationStepSize must be > 0 and finite [s], got nan"),
]


@pytest.mark.parametrize("name, value, h, expected", BAD_STEPS)
def test_bad_input_or_step_refused_at_do_step(open_fmu, dc_motor_fmu, name, value, h, expected):
    inst = open_fmu(dc_motor_fmu)
    assert inst.initialize() == 0
    assert inst.step(0.0, 1e-3) == 0
    before = inst.get("speed", "angle", "current")
    if name is not None:
        inst.set(**{name: value})
    assert inst.step(1e-3, h) == 3
    assert any(expected in m for m in inst.errors()), inst.messages
    assert inst.get("speed", "angle", "current") == before  # a refused step changes nothing
    inst.set(voltage=24.0, load_torque=0.0)
    assert inst.step(1e-3, 1e-3) == 0  # and the master may go on with good input
    _works_after_reset(inst)


def test_protocol_errors(open_fmu, dc_motor_fmu):
    inst = open_fmu(dc_motor_fmu)
    assert inst.step(0.0, 1e-3) == 3  # before initialization
    assert any("call fmi2ExitInitializationMode first" in m for m in inst.errors())
    assert inst.initialize() == 0
    assert inst.set(resistance=1.0) == 3  # fixed parameter after initialization
    assert any("parameter resistance is fixed" in m for m in inst.errors())
    assert inst.set(speed=1.0) == 3
    assert any("output speed cannot be set" in m for m in inst.errors())
    assert inst.step(0.5, 1e-3) == 3  # not the end of the previous step
    assert any("currentCommunicationPoint must be the end of the previous step, 0.0 [s], got 0.5" in m
               for m in inst.errors())
    _works_after_reset(inst)


def _works_after_reset(inst):
    assert inst.call(inst.fmu.reset) == 0
    assert inst.get("resistance") == DC_MOTOR["resistance"].start  # parameters back to defaults
    assert inst.initialize() == 0
    for k in range(10):
        assert inst.step(k * 1e-3, 1e-3) == 0
    assert 0.0 < inst.get("speed") < 2 * no_load_crank_speed(P, 24.0)  # spinning up (underdamped)


# ---------------------------------------------------------------- isolation
ISOLATED = r"""
import importlib.util, json, sys
from pathlib import Path
source = Path(sys.argv[2]).resolve()  # fmu_src: what the editable install puts on sys.path
sys.path[:] = [p for p in sys.path if p and not Path(p).resolve().is_relative_to(source)]
sys.meta_path[:] = [f for f in sys.meta_path if not getattr(f, "__module__", "").startswith("__editable__")]
assert importlib.util.find_spec("linkdamp") is None, "the source tree is still importable"
assert importlib.util.find_spec("linkdamp_fmi") is None
from fmpy import simulate_fmu
result = simulate_fmu(sys.argv[1], output_interval=1e-3)
assert "linkdamp" not in sys.modules and "linkdamp_fmi" not in sys.modules  # the FMU's code stays its own
(code,) = sys.modules["_linkdamp_fmu_import_1"]._loaded.values()  # build/export/fmu_import.py
linkdamp, linkdamp_fmi = code.modules["linkdamp"], code.modules["linkdamp_fmi"]
print(json.dumps({"linkdamp": linkdamp.__file__, "linkdamp_fmi": linkdamp_fmi.__file__,
                  "speed": float(result["speed"][-1]), "cwd": str(Path.cwd())}))
"""


def test_runs_where_the_source_tree_is_invisible(dc_motor_fmu, tmp_path, read_reference):
    script = tmp_path / "isolated.py"
    script.write_text(ISOLATED)
    run = subprocess.run([sys.executable, "-I", str(script), str(dc_motor_fmu), str(ROOT / "fmu_src")],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    seen = json.loads(run.stdout.strip().splitlines()[-1])
    for module in ("linkdamp", "linkdamp_fmi"):
        path = Path(seen[module])
        assert not path.is_relative_to(ROOT) and path.parts[-3] == "resources", seen
    assert seen["speed"] == read_reference(dc_motor_fmu)["speed"][-1]


# ---------------------------------------------------------------- lifetime
def test_hundred_instantiate_free_cycles_do_not_grow_memory(dc_motor_fmu, rss_over_cycles):
    """100 instantiate/initialize/step/free cycles: resident memory grows by less than 2 MB after warm-up."""
    before, after = rss_over_cycles(dc_motor_fmu, "DcMotor")
    assert after - before < 2.0, f"RSS {before:.1f} MB -> {after:.1f} MB over 100 cycles"
