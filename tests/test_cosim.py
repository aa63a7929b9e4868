"""Motor–linkage co-simulation with our master (harness.master), the monolithic reference
(harness.monolithic), the scenario (harness.cosim) and the SSP run (harness.ssp.run).

Uses the session fixture ``fmu_dir`` (tests/conftest.py builds the FMUs). The scenario runs
once in its short form: run-up of the motor as specified (no flywheel) for 0.35 s at h = 1 ms,
iterative coupling (IQN-ILS); coupling study against the physical monolithic reference of the
same motor over the first 0.04 s at h = 0.1, 0.2, 0.5, 1, 2 ms: the explicit schemes with the
crank-shaft flywheel they need (0.15 kg.m2), IQN-ILS without.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.util import read_csv

from harness.master import CosimMaster, FmiError, run

RPM = 30.0 / math.pi


@pytest.fixture(scope="module")
def cosim_short(cli_example):
    """The worked example of ``python -m harness cosim --help`` (the quick form)."""
    return cli_example("python -m harness cosim --out results --quick")[1].numbers


def _motor_start_values(fmu_dir, names=("resistance", "torque_constant", "viscous_friction", "gear_ratio",
                                         "voltage")):
    """Start values (default R, k, b, n, V) from the DcMotor FMU's modelDescription (not from our code)."""
    md = read_model_description(str(fmu_dir / "DcMotor.fmu"))
    v = {x.name: float(x.start) for x in md.modelVariables if x.start is not None and x.type == "Real"}
    return tuple(v[name] for name in names)


def _last_revolution(result):
    th = result["motor.angle"]
    return slice(int(np.searchsorted(th, th[-1] - 2 * math.pi, side="right")) - 1, None)


# ----------------------------------------------------------------------------- run-up

def test_runup_reaches_the_motor_speed_corrected_by_the_mean_load(cosim_short, fmu_dir):
    """Mean crank speed of the last revolution near 200 rpm, and equal to the DC motor's steady
    state under the mean load torque.

    Averaging the motor's equations over a period, L di/dt and J dω/dt average to zero:
    0 = V − R ī − k ω̄_m and 0 = k ī − b ω̄_m − T̄/n, so ω̄ = (V k − R T̄/n) / ((k² + R b) n)
    exactly for a periodic state. The state is not exactly periodic (the start-up vibration of
    the coupler still decays; the motor's own time constant without flywheel is 2 ms), which
    leaves J_m n Δω/Δt and L Δi/Δt over the window; with Δω ≲ 0.01 rad/s over the last
    revolution (0.05 to 0.35 s) that is ≲ 1e-4 relative: the band asserted is 5e-4 (measured 1e-5).
    """
    R, k, b, n, V = _motor_start_values(fmu_dir)
    runup = read_csv(next(f for f in cosim_short["files"] if str(f).endswith("cosim_runup.csv")))
    th, t = runup["motor.angle"], runup["time"]
    start = np.searchsorted(th, th[-1] - 2 * math.pi, side="right") - 1
    window = slice(start, None)
    mean_speed = (th[-1] - th[start]) / (t[-1] - t[start])
    mean_load = np.trapezoid(runup["linkage.crank_torque"][window], t[window]) / (t[-1] - t[start])
    no_load = V * k / ((k * k + R * b) * n)
    expected = (V * k - R * mean_load / n) / ((k * k + R * b) * n)
    assert abs(no_load * RPM - 200.0) < 0.5              # the motor is designed for 200 rpm at no load
    assert abs(mean_speed * RPM - 200.0) < 0.02 * 200.0  # "near 200 rpm": within 2 %
    assert abs(mean_speed / expected - 1.0) < 5e-4
    steady = cosim_short["steady"]
    assert steady["mean_speed_rpm"] == pytest.approx(mean_speed * RPM, rel=1e-12)


def test_speed_ripple_is_the_crank_torque_filtered_by_the_motor(cosim_short, fmu_dir):
    """The speed ripple of the last revolution is the linkage's torque through the motor's
    frequency response: from the motor equations (with the flywheel J_f on the crank shaft,
    J_m = J + J_f / n²) the crank speed answers a crank load torque with
    G(s) = −(L s + R) / (n² ((J_m s + b)(L s + R) + k²)). Each harmonic of the recorded
    torque over the last revolution (a period of the steady state) through G gives a predicted
    speed waveform: its peak-to-peak and its shape agree with the recorded speed within 5 %
    (the state is periodic only up to the decaying start-up). Without flywheel (the motor as
    specified, J_f = 0) the mechanical time constant J R / (k² + R b) = 2.1 ms is small against
    the revolution (0.3 s): the speed follows the static droop line R / (n² (k² + R b)) =
    0.46 rad/s per N.m, so the ripple is the droop times the torque swing within 5 % (measured
    1.5 %), about 7 % of the mean speed. (With the explicit schemes' flywheel of 0.15 kg.m² the
    time constant is 71 ms and the droop line overestimates the ripple three times.)"""
    R, k, b, n, L, J, Jf = _motor_start_values(fmu_dir, ("resistance", "torque_constant", "viscous_friction",
                                                          "gear_ratio", "inductance", "rotor_inertia",
                                                          "flywheel_inertia"))
    runup = read_csv(next(f for f in cosim_short["files"] if str(f).endswith("cosim_runup.csv")))
    sl = _last_revolution(runup)
    t, w, T = runup["time"][sl], runup["motor.speed"][sl], runup["linkage.crank_torque"][sl]
    period, m = t[-1] - t[0], len(t) - 1
    s_ = 2j * math.pi * np.arange(m // 2 + 1) / period
    jm = J + Jf / n ** 2
    G = -(L * s_ + R) / (n * n * ((jm * s_ + b) * (L * s_ + R) + k * k))
    predicted = np.fft.irfft(G * np.fft.rfft(T[:-1]), m)  # zero-mean part: the ripple
    recorded = w[:-1] - w[:-1].mean()
    pp = recorded.max() - recorded.min()
    assert pp == pytest.approx(predicted.max() - predicted.min(), rel=0.05)
    assert np.sqrt(np.mean((recorded - predicted) ** 2)) < 0.05 * np.sqrt(np.mean(recorded ** 2))
    assert Jf == 0.0  # the motor as specified
    droop = R / (n * n * (k * k + R * b))  # [rad/s per N.m]
    assert pp == pytest.approx(droop * (T.max() - T.min()), rel=0.05)
    s = cosim_short["steady"]
    assert s["ripple_pp_rpm"] == pytest.approx((w.max() - w.min()) * RPM, rel=1e-12)
    assert 5.0 < s["ripple_percent"] < 9.0


def test_runup_torque_matches_the_constant_speed_run(cosim_short):
    """The last revolution's crank torque against the ElasticLinkage driven alone at the mean
    speed: the torque is dominated by the rigid inertia loads, equal in both up to the speed
    ripple and the elastic vibration left from the start. Without flywheel the motor reaches
    200 rpm in about 10 ms: the start excites the links far more than the steady running (mid
    strain peak-to-peak 3–4 × the constant-speed run's in the last revolution; the coupler's
    loss factor 1e-3 gives a decay time of ~10 s), and that vibration is in the crank torque:
    asserted within 15 % of its swing (measured 10.4 %; the rigid inverse dynamics at the run's
    own speed and acceleration leave 11.6 %, so it is not the 7 % speed ripple)."""
    cmp = cosim_short["strains_vs_constant_speed"]
    assert cmp["crank_torque"]["max_diff_vs_pp"] < 0.15
    assert cmp["crank_torque"]["pp_cosim"] == pytest.approx(cmp["crank_torque"]["pp_constant_speed"], rel=0.15)
    for name in ("coupler_mid_strain", "rocker_mid_strain"):
        assert cmp[name]["pp_constant_speed"] > 1e-5
        assert cmp[name]["pp_cosim"] >= 0.9 * cmp[name]["pp_constant_speed"]


# ----------------------------------------------------------------------------- coupling error

@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_cosimulation_converges_to_the_physical_reference(cosim_short, algorithm):
    """Against the physical monolithic reference (motor and linkage in one ODE, the crank
    acceleration in the linkage's inertia loads, the algebraic loop solved exactly), over the
    first 0.04 s of the run-up at h = 0.1 … 2 ms: the errors in crank speed, crank torque and
    coupler mid strain fall strictly with the step, at an observed order in [0.7, 1.6].

    First order is what the coupling can give: the motor holds the linkage's torque over its
    step (zero-order hold, O(h)), and the linkage's crank acceleration is a one-step backward
    difference of the speeds it was handed, O(h) (Jacobi extrapolates the speed from the start
    of the step, Gauss–Seidel from the motor's speed at its end). Measured (short form): speed
    1.24 / 1.01, torque 1.41 / 0.82, strain 1.24 / 0.88 (Gauss–Seidel / Jacobi). The band allows
    for what lies around the asymptotic order on this range: above 1 (Gauss–Seidel), its
    speed-lead and torque-lag errors partly cancel at first order; below 1 (Jacobi's torque and
    strain), the lumped mass's modes at 415–810 Hz are not resolved at 1–2 ms (ω h = 3–10), so
    the error there grows slower than h. At the finest step the coupling error is small: speed
    < 1e-3 rad/s RMS, torque < 5 % and strain < 2 % of the reference's RMS (measured 0.4–1.0 %
    strain). The reference changes by < 1 % of the smallest error under tolerance refinement.
    (Before the FMU estimated the crank acceleration, the strain error stayed about 70 % at
    every step.)"""
    c = cosim_short["coupling"]
    rows = sorted((r for r in c["rows"] if r["algorithm"] == algorithm), key=lambda r: r["step"])
    assert [r["step"] for r in rows] == [1e-4, 2e-4, 5e-4, 1e-3, 2e-3]
    assert all(r["flywheel_inertia"] == 0.15 for r in rows)  # explicit coupling needs the flywheel
    check = c["reference_check"]["physical"]
    for metric in ("speed_rms", "torque_rms", "strain_rms"):
        errors = [r[f"physical.{metric}"] for r in rows]
        assert all(a < b for a, b in zip(errors, errors[1:])), (metric, errors)
        assert 0.7 <= c["orders"][algorithm][f"physical.{metric}"] <= 1.6, (metric, errors)
        assert check[metric] < 0.01 * errors[0], (metric, check[metric], errors[0])
    finest = rows[0]
    assert finest["physical.speed_rms"] < 1e-3
    assert finest["physical.torque_rms"] < 0.05
    assert finest["physical.strain_rms"] < 0.02


def test_iterated_coupling_of_the_motor_as_specified_converges_to_its_reference(cosim_short):
    """IQN-ILS with the motor as specified (no flywheel), against the physical monolithic
    reference of that motor over the first 0.04 s (the 10 ms run-up and the start-up vibration):
    every step from 0.1 to 2 ms runs (explicitly, both orderings refuse a step within 0.1 s at
    these steps), each step converged, and the errors in crank speed, torque and coupler strain
    fall strictly with the step; at 0.1 ms speed < 1e-2 rad/s RMS, torque < 5 %, strain < 2 %
    (measured 4.9e-3, 2.6 %, 0.8 %). The observed order over 0.1–2 ms is below the interface's
    2 (measured 1.6 speed, 0.8 torque and strain): the run-up drives the coupled motor–linkage
    modes at 415–810 Hz, which steps of 0.5–2 ms (ω h = 1.3–10) do not resolve; the reference
    changes by < 1 % of the smallest error under tolerance refinement."""
    c = cosim_short["coupling"]
    rows = sorted((r for r in c["rows"] if r["algorithm"] == "iqn-ils"), key=lambda r: r["step"])
    assert [r["step"] for r in rows] == [1e-4, 2e-4, 5e-4, 1e-3, 2e-3]
    assert all(r["flywheel_inertia"] == 0.0 for r in rows)
    check = c["reference_check"]["physical_no_flywheel"]
    for metric in ("speed_rms", "torque_rms", "strain_rms"):
        errors = [r[f"physical.{metric}"] for r in rows]
        assert all(a < b for a, b in zip(errors, errors[1:])), (metric, errors)
        assert check[metric] < 0.01 * errors[0], (metric, check[metric], errors[0])
    assert c["orders"]["iqn-ils"]["physical.speed_rms"] > 1.3
    finest = rows[0]
    assert finest["physical.speed_rms"] < 1e-2
    assert finest["physical.torque_rms"] < 0.05
    assert finest["physical.strain_rms"] < 0.02
    rc = cosim_short["runup_coupling"]
    assert rc["unconverged_steps"] == 0 and rc["steps"] == 350 and rc["iterations_max"] <= 10


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_crank_angle_drift_between_the_two_fmus(cosim_short, algorithm):
    """The motor integrates the crank angle exactly; the linkage as Σ (u_k h + α_k h²/2) with the
    speed u_k it was handed and α_k = (u_k − u_(k−1))/h. Gauss–Seidel hands it the motor's speed
    at the end of the step and the extrapolation runs further ahead: drift ≈ −h (ω(t) − ω(0)),
    first order, negative in a run-up. Jacobi hands it the speed at the start of the step and the
    linear extrapolation is second-order accurate: drift ≈ (5/12) h² α(t), second order,
    positive while the crank accelerates (harness.cosim.predicted_drift, from the recorded
    speeds). Asserted: the prediction within 5 %, the sign, and the observed order within 0.1."""
    c = cosim_short["coupling"]
    rows = [r for r in c["rows"] if r["algorithm"] == algorithm]
    for r in rows:
        assert r["drift_end"] == pytest.approx(r["drift_predicted"], rel=0.05)
        assert math.copysign(1.0, r["drift_end"]) == (-1.0 if algorithm == "gauss-seidel" else 1.0)
    expected_order = 1.0 if algorithm == "gauss-seidel" else 2.0
    assert c["orders"][algorithm]["drift_max"] == pytest.approx(expected_order, abs=0.1)


def test_reference_integrates_the_fmus_motor(fmu_dir, cosim_short):
    """The monolithic reference is built from the DcMotor FMU's start values (so the two
    cannot diverge); they are linkdamp.motor's defaults: the motor as specified, no flywheel,
    whose inertia at the crank (J n² = 4.5e-3 kg.m²) is below the linkage's largest rigid
    inertia (6.5e-3 kg.m²) — what makes explicit coupling diverge."""
    from dataclasses import asdict

    from harness.motor_linkage import motor_physics
    from linkdamp.motor import DcMotorParameters, crank_side_inertia

    physics = motor_physics(fmu_dir)
    assert physics == DcMotorParameters()
    J, Jf, n = _motor_start_values(fmu_dir, ("rotor_inertia", "flywheel_inertia", "gear_ratio"))
    assert asdict(physics)["flywheel_inertia"] == Jf == 0.0
    s = cosim_short["steady"]
    assert cosim_short["flywheel_inertia"] == 0.0 and cosim_short["algorithm"] == "iqn-ils"
    assert s["drive_inertia_at_crank_kgm2"] == pytest.approx(J * n * n + Jf, rel=1e-12)
    assert s["drive_inertia_at_crank_kgm2"] == pytest.approx(crank_side_inertia(physics), rel=1e-12)
    assert 0.6 < s["drive_over_max_rigid_inertia"] < 0.8


def test_linkage_extrapolates_the_crank_speed_and_keeps_the_history_in_its_state(open_fmu, fmu_dir):
    """ElasticLinkage alone, driven by a sampled speed ramp ω(t_k) = ω0 + a t_k: from the second
    step on the extrapolation ω_k + α_k (t − t_k), α_k = (ω_k − ω_(k−1)) / h_(k−1), is the ramp
    itself, so crank_angle = θ0 + ω0 t + a t²/2 − a h_0²/2 (the first step has α = 0) to
    rounding, also with variable steps. The input history is part of the FMU state: get, run
    on, set, run on again → bit-identical outputs; serialized into a fresh instance → the
    same continuation. A constant speed gives α = 0: the held-speed angle θ0 + Σ ω h."""
    path = fmu_dir / "ElasticLinkage.fmu"
    w0, a, theta0 = 15.0, 40.0, 0.2
    steps = [1e-3, 5e-4, 2e-3, 1e-3, 1e-3, 2.5e-4, 1.5e-3] * 3
    inst = open_fmu(path)
    assert inst.initialize(crank_speed=w0, initial_crank_angle=theta0) == 0
    t = 0.0
    for k, h in enumerate(steps):
        assert inst.set(crank_speed=w0 + a * t) == 0
        assert inst.step(t, h) == 0, inst.errors()
        t = math.fsum(steps[:k + 1])
        exact = theta0 + w0 * t + 0.5 * a * t * t - 0.5 * a * steps[0] ** 2
        assert inst.get("crank_angle") == pytest.approx(exact, rel=1e-13, abs=1e-13)

    def run_on(instance, t0, n=12, h=1e-3):
        out = []
        for j in range(n):
            tj = t0 + j * h
            assert instance.set(crank_speed=w0 + a * tj + 3.0 * math.sin(50.0 * tj)) == 0
            assert instance.step(tj, h) == 0, instance.errors()
            out.append(instance.get("crank_angle", "crank_torque", "coupler_mid_strain"))
        return out

    state = inst.fmu.getFMUstate()
    first = run_on(inst, t)
    inst.fmu.setFMUstate(state)
    assert run_on(inst, t) == first
    inst.fmu.setFMUstate(state)
    blob = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)
    fresh = open_fmu(path, instance_name="fresh")
    assert fresh.initialize(crank_speed=w0, initial_crank_angle=theta0) == 0
    restored = fresh.fmu.deSerializeFMUstate(blob)
    fresh.fmu.setFMUstate(restored)
    fresh.fmu.freeFMUstate(restored)
    assert run_on(fresh, t) == first

    const = open_fmu(path, instance_name="constant")
    assert const.initialize(crank_speed=w0) == 0
    theta = 0.0
    for k in range(5):
        assert const.step(k * 1e-3, 1e-3) == 0
        theta = theta + w0 * 1e-3
        assert const.get("crank_angle") == pytest.approx(theta, rel=1e-15)


def test_monolithic_reference_resolves_the_algebraic_loop_exactly():
    """The crank torque is affine in the crank acceleration at a given state; the reference
    solves T = T0 + T1 α with the motor equation, so the α it returns satisfies the motor
    equation with the torque evaluated at that α."""
    from harness.monolithic import MotorLinkageSystem

    s = MotorLinkageSystem()
    rng = np.random.default_rng(1)
    y = s.initial_state(0.7)
    y[0], y[1] = 3.0, 250.0
    y[3:] = rng.normal(size=y.size - 3) * 1e-5
    alpha, torque = s.crank_acceleration(0.0, y)
    p = s.motor
    th, w = y[2], y[1] / p.gear_ratio
    assert s.torque(0.0, th, w, alpha, y[3:]) == pytest.approx(torque, rel=1e-10)  # rounding only
    jm = p.rotor_inertia + p.flywheel_inertia / p.gear_ratio ** 2  # rotor and crank-shaft flywheel
    residual = jm * p.gear_ratio * alpha - (p.torque_constant * y[0] - p.viscous_friction * y[1]
                                            - torque / p.gear_ratio)
    assert abs(residual) < 1e-10
    # affine: a third acceleration lies on the line through two
    t0, t1, t3 = (s.torque(0.0, th, w, a, y[3:]) for a in (0.0, 1.0, -37.5))
    assert t3 == pytest.approx(t0 - 37.5 * (t1 - t0), rel=1e-10, abs=1e-12)


def test_step_study_converges_to_the_monolithic_reference_at_the_interface_order(fmu_dir):
    """A short step study (harness.cosim_studies.step_study: IQN-ILS, the motor as specified,
    steps 0.1, 0.2, 0.4 ms, the first 12 ms of the run-up from rest, where the crank reaches
    200 rpm and the drive and the linkage's lumped mass vibrate at 415–810 Hz) against the
    monolithic reference of the same motor (Radau, rtol 1e-6, atol ×100; at rtol 1e-8, atol ×1 every
    figure below is the same to three digits):

    - every step converges (none refused) and the co-simulation converges to the reference:
      its crank speed, crank torque and both mid strains get strictly closer as the step falls,
      the speed at least at first order (measured 1.27; the interface is second order for a smooth
      solution, the vibration at ω h = 0.26–2 is not);
    - energy: the work the motor did on the crank (interface_work: the linkage's step-mean torque,
      crank_torque_mean, held over each step, times the motor's angle increments) is the
      reference's ∫ T ω dt (on its finest grid) within 0.2 % at every step (measured 0.030 / 0.16 /
      0.006 %). Not monotone in the step: the work up to the window's end holds the linkage's
      vibration energy at that instant, whose phase error changes with the step. (Loaded with the
      instantaneous crank_torque, linear over the step, the figures were 0.082 / 0.29 / −0.60 %.);
    - the linkage floor (the linkage alone on the reference's own speed at the communication points,
      linear over each step): its torque error falls at the order of that linear interpolant, 2
      (measured 2.00, 2.03), and lies below the co-simulation's (measured 0.31 / 1.2 / 5.1 % against
      2.2 / 7.7 / 12 %): given exact samples of the speed, the linkage's side of the exchange is
      second order, as its interpolant; the coupled run, whose speed samples carry the coupling's
      own error, converges slower.
    """
    from harness.cosim_studies import step_study
    from harness.signals import observed_order

    s = step_study(fmu_dir=fmu_dir, steps=(1e-4, 2e-4, 4e-4), stop_time=0.012, runup_window=0.012,
                   steady_from=0.006, explicit=(), ref_rtol=1e-6, ref_atol_scale=100.0)
    rows = sorted(s["rows"], key=lambda r: r["step"])
    floor = sorted(s["interface_floor"], key=lambda r: r["step"])
    h = [r["step"] for r in rows]
    assert h == [1e-4, 2e-4, 4e-4] and [f["step"] for f in floor] == h
    for r in rows:
        assert r["stable"] and r["steps"] == round(0.012 / r["step"]) and r["unconverged_steps"] == 0
        assert r["iterations_max"] < 30
    for metric in ("speed_rms", "torque_rms", "coupler_strain_rms", "rocker_strain_rms"):
        e = [r[f"runup.{metric}"] for r in rows]
        assert all(a < b for a, b in zip(e, e[1:])), (metric, e)
    assert observed_order(h, [r["runup.speed_rms"] for r in rows]) > 1.0
    work = [abs(r["work_rel_error"]) for r in rows]
    assert max(work) < 2e-3, work
    lf = [f["runup.linkage_torque_rms"] for f in floor]
    assert 1.7 <= observed_order(h, lf) <= 2.3, lf
    assert all(f < r["runup.torque_rms"] for f, r in zip(lf, rows)), (lf, [r["runup.torque_rms"] for r in rows])


# ----------------------------------------------------------------------------- the master

def test_master_time_grid_from_the_counter_and_fmpy_agreement(fmu_dir):
    """t_k = t0 + k·h exactly (never accumulated), and one FMU alone gives what
    fmpy.simulate_fmu gives for the same communication step."""
    from fmpy import simulate_fmu

    h, t0, stop = 1e-4, 0.25, 0.25 + 300 * 1e-4
    r = run({"motor": fmu_dir / "DcMotor.fmu"}, [], h, stop, start_time=t0,
            record=["motor.speed", "motor.current"], parameters={"motor.load_torque": 0.3})
    assert r.dtype.names[0] == "time"
    assert np.array_equal(r["time"], t0 + np.arange(301) * h)
    f = simulate_fmu(str(fmu_dir / "DcMotor.fmu"), start_time=t0, stop_time=stop, output_interval=h,
                     start_values={"load_torque": 0.3}, output=["speed", "current"])
    assert f.shape == r.shape
    assert np.allclose(f["speed"], r["motor.speed"], rtol=1e-12, atol=1e-12)
    assert np.allclose(f["current"], r["motor.current"], rtol=1e-12, atol=1e-12)


def test_bad_parameter_stops_with_the_fmu_and_the_variable(fmu_dir):
    """rocker_height = −0.002: refused with fmi2Error by the first call that needs the
    parameters — in initialization mode, the master reads linkage.crank_torque to set the
    motor's connected input, so fmi2GetReal (fmi2ExitInitializationMode for an unconnected
    FMU). The FmiError names the component, its FMU, the call, the status and carries the
    FMU's log message naming the variable and the value. The instances are freed: a run
    afterwards works."""
    from harness.motor_linkage import cosimulate

    with pytest.raises(FmiError) as info:
        cosimulate(fmu_dir, 5e-4, 0.01, parameters={"linkage.rocker_height": -0.002})
    e = info.value
    assert e.component == "linkage" and e.fmu == "ElasticLinkage.fmu"
    assert e.call == "fmi2GetReal" and e.status == 3 and e.time == 0.0
    text = str(e)
    assert "rocker_height" in text and "-0.002" in text and "fmi2Error" in text
    assert any("rocker_height" in m for m in e.messages)
    ok = cosimulate(fmu_dir, 5e-4, 0.005)
    assert ok.shape == (11,) and np.all(np.isfinite(ok["motor.speed"]))


def test_bad_input_during_stepping_names_the_time(fmu_dir):
    """A NaN supply voltage set between steps: fmi2DoStep of the motor returns fmi2Error at that
    communication point; the run stops there (the linkage is not stepped)."""
    paths = {"motor": fmu_dir / "DcMotor.fmu", "linkage": fmu_dir / "ElasticLinkage.fmu"}
    conns = ["motor.speed -> linkage.crank_speed", "linkage.crank_torque -> motor.load_torque"]
    with CosimMaster(paths, conns, 5e-4, algorithm="gauss-seidel") as m:
        m.initialize()
        m.run(2.5e-3)
        m.set({"motor.voltage": float("nan")})
        with pytest.raises(FmiError) as info:
            m.do_step()
        assert m.time == pytest.approx(2.5e-3)  # the refused step did not advance the counter
        assert m.get("linkage.crank_angle") == pytest.approx(m.get("motor.angle"), abs=1e-2)
    e = info.value
    assert (e.component, e.call, e.status) == ("motor", "fmi2DoStep", 3)
    assert e.time == pytest.approx(2.5e-3)
    assert "voltage" in str(e) and "nan" in str(e)


def test_unknown_variable_is_refused_before_any_call(fmu_dir):
    with pytest.raises(FmiError) as info:
        run({"motor": fmu_dir / "DcMotor.fmu"}, [], 1e-3, 0.01, parameters={"motor.rocker_height": 0.002})
    assert info.value.status is None and "DcMotor.fmu" in str(info.value)
    assert "rocker_height" in str(info.value)
    with pytest.raises(ValueError, match="crank_sped"):
        CosimMaster({"motor": fmu_dir / "DcMotor.fmu", "linkage": fmu_dir / "ElasticLinkage.fmu"},
                    ["motor.speed -> linkage.crank_sped"], 1e-3)


# ----------------------------------------------------------------------------- SSP

@pytest.fixture(scope="module")
def ssp_default(fmu_dir, tmp_path_factory):
    from harness.ssp.run import run_ssp

    return run_ssp(tmp_path_factory.mktemp("ssp"), fmu_dir=fmu_dir, stop_time=0.05).numbers


def test_ssp_our_master_and_libcosim_agree_in_jacobi(ssp_default):
    """Same .ssp, SSD step (5e-4 s). Our reported run couples the motor as specified iteratively
    (IQN-ILS, the default); libcosim cannot iterate, so the comparison runs the configuration it
    can: Jacobi with the motor_flywheel set (0.15 kg.m²) laid over, in both masters. Agreement
    to 1e-9 relative (to each variable's range) on the aligned grids; with libcosim's
    integer-nanosecond time arithmetic our master reproduces libcosim bit for bit."""
    r = ssp_default
    assert r["step"] == 5e-4 and r["algorithm"] == "iqn-ils"
    assert r["comparison_parameters"] == {"motor.flywheel_inertia": 0.15}
    cmp = r["comparison"]
    assert cmp["rows"] == 100 and cmp["time_mismatch"] < 1e-15
    assert cmp["max_rel_overall"] <= 1e-9
    assert r["agree"]
    assert r["comparison_libcosim_time_arithmetic"]["max_rel_overall"] == 0.0
    assert r["bindings_ok"] and r["readback"]["motor.voltage"] == 24.0
    assert "motor.flywheel_inertia" not in r["bindings"]  # the reported run: the FMU's default, no flywheel
    # the bound voltage drives the crank. Without flywheel the motor's time constant is 2 ms:
    # after 0.05 s the crank runs at the no-load speed less the droop under the linkage's torque
    # (200 rpm ± 7 %); with the flywheel (71 ms) it is still in the run-up, about half of it
    # (measured 100 rpm)
    assert 185.0 < r["final"]["motor.speed"] * RPM < 215.0
    assert 80.0 < r["jacobi_final"]["motor.speed"] * RPM < 150.0
    assert "libcosim" in r["explanation"] and "t0 + k·h" in r["explanation"]
    assert "cannot iterate" in r["explanation"]


def test_ssv_set_changes_rocker_height_in_the_running_fmu(fmu_dir, ssp_default, tmp_path):
    """rocker_h2p5 laid over the SSD: the running linkage reports rocker_height = 2.5 mm (read
    back after initialization), the result changes, and libcosim with the same set (and the
    flywheel) agrees."""
    from harness.ssp.run import run_ssp

    r = run_ssp(tmp_path, ssp_path=ssp_default["ssp"], parameter_set="rocker_h2p5", stop_time=0.05).numbers
    assert r["parameter_set"] == "rocker_h2p5"
    assert ssp_default["readback"]["linkage.rocker_height"] == 0.002
    assert r["readback"]["linkage.rocker_height"] == 0.0025
    assert r["bindings_ok"] and r["agree"]
    a, b = ssp_default["final"], r["final"]
    assert abs(a["linkage.rocker_mid_strain"] - b["linkage.rocker_mid_strain"]) > 1e-7
    assert b["linkage.crank_angle"] == pytest.approx(a["linkage.crank_angle"], rel=0.02)
