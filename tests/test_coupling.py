"""Iterative coupling (harness.coupling) against exact linear models.

The DC motor of linkdamp.motor (linear, its step exact for a held load torque)
is coupled to an exact linear load: a crank shaft driving a load inertia I_L
through a torsional spring k_s and damper c_s (a stand-in for the linkage whose
first mode rides on the crank). For linear participants one iterated macro step
is an affine fixed-point problem x = a x + b in the interface torque x; a and b
follow from the participants' step matrices (computed here with scipy's expm,
independently of the code under test), so the step's monolithic solution
x* = b / (1 − a) and the number of evaluations each method needs are known in
advance:

- IQN-ILS (no reuse) and Aitken are exact after their second update: 3
  evaluations; Newton after its first, plus the one evaluation of its
  finite-difference Jacobian: 3;
- plain fixed point contracts the error by exactly a per evaluation;
- for an n-dimensional interface (Jacobi ordering: speed and torque, n = 2)
  IQN-ILS is exact after n + 1 evaluations, confirmed by evaluation n + 2.

Over many steps the co-simulation converges to the monolithic solution of the
coupled ODE (expm of the joined system) at second order (trapezoidal torque,
linearly interpolated speed).
"""
from __future__ import annotations

import math
import warnings
from typing import Sequence

import numpy as np
import pytest
from scipy.linalg import expm

from harness.coupling import METHODS, CoupledStep, CouplingError, CouplingOptions, CouplingWarning
from linkdamp.motor import DcMotorParameters, input_matrix, state_matrix


class LinearParticipant:
    """An exact linear time-invariant model z' = A z + B u, y = C z + D u.

    A : shape (n, n);  B : shape (n, m);  C : shape (p, n);  D : shape (p, m) or None (zero)
    inputs : m names;  outputs : p names;  z0 : shape (n,) (default zeros)
    interpolate : input names that accept a first derivative: u(t) = u_k + u̇ (t − t_k) over the
        step; the others are held. The step is exact for such inputs (expm of the augmented
        matrix [[A, B, 0], [0, 0, I], [0, 0, 0]], Van Loan 1978).
    """

    def __init__(self, name: str, A, B, C, D=None, inputs: Sequence[str] = (), outputs: Sequence[str] = (),
                 z0=None, interpolate: Sequence[str] = ()):
        self.name = name
        self.A, self.B, self.C = (np.atleast_2d(np.asarray(a, float)) for a in (A, B, C))
        n, m = self.B.shape
        self.D = np.zeros((self.C.shape[0], m)) if D is None else np.atleast_2d(np.asarray(D, float))
        if self.A.shape != (n, n) or self.C.shape[1] != n or self.D.shape != (self.C.shape[0], m):
            raise ValueError(f"{name}: inconsistent shapes A {self.A.shape}, B {self.B.shape}, "
                             f"C {self.C.shape}, D {self.D.shape}")
        self.inputs, self.outputs = tuple(inputs), tuple(outputs)
        if len(self.inputs) != m or len(self.outputs) != self.C.shape[0]:
            raise ValueError(f"{name}: {m} inputs and {self.C.shape[0]} outputs, got names "
                             f"{self.inputs} and {self.outputs}")
        self.z = np.zeros(n) if z0 is None else np.array(z0, float)
        self.u = np.zeros(m)
        self.du = np.zeros(m)
        self._interp = set(interpolate)
        self._cache: dict[float, tuple] = {}
        self.n_steps = 0

    def can_interpolate(self, input_name: str) -> bool:
        return input_name in self._interp

    def get_state(self):
        return (self.z.copy(), self.u.copy(), self.du.copy())

    def set_state(self, state):
        self.z, self.u, self.du = (a.copy() for a in state)

    def free_state(self, state):
        pass

    def set_inputs(self, values, derivatives):
        for k, v in values.items():
            self.u[self.inputs.index(k)] = v
        for k, v in derivatives.items():
            if k not in self._interp:
                raise ValueError(f"{self.name}.{k} does not interpolate")
            self.du[self.inputs.index(k)] = v

    def step_matrices(self, h: float):
        """(Φ, Γ0, Γ1): z(t + h) = Φ z + Γ0 u + Γ1 u̇ for u(t + s) = u + u̇ s."""
        if h not in self._cache:
            n, m = self.B.shape
            M = np.zeros((n + 2 * m, n + 2 * m))
            M[:n, :n], M[:n, n:n + m], M[n:n + m, n + m:] = self.A, self.B, np.eye(m)
            E = expm(M * h)
            self._cache[h] = (E[:n, :n], E[:n, n:n + m], E[:n, n + m:])
        return self._cache[h]

    def do_step(self, t, h):
        phi, g0, g1 = self.step_matrices(h)
        self.z = phi @ self.z + g0 @ self.u + g1 @ self.du
        self.u = self.u + self.du * h  # the input at the end of the step (for the outputs' feedthrough)
        self.n_steps += 1

    def get_outputs(self, names):
        y = self.C @ self.z + self.D @ self.u
        return [float(y[self.outputs.index(n)]) for n in names]


MOTOR = DcMotorParameters(flywheel_inertia=0.0)  # the motor as specified: no flywheel
N = MOTOR.gear_ratio
VOLTAGE = 24.0
CONNECTIONS = ("motor.speed -> load.w", "load.torque -> motor.load_torque")


def load_matrices(inertia=6e-3, frequency=150.0, zeta=0.02):
    """Torsional load z = [θ_c, φ, φ'], input ω (crank speed), output T = k_s (θ_c − φ) + c_s (ω − φ')."""
    ks = inertia * (2 * math.pi * frequency) ** 2
    cs = 2 * zeta * math.sqrt(ks * inertia)
    A = np.array([[0, 0, 0], [0, 0, 1], [ks / inertia, -ks / inertia, -cs / inertia]])
    B = np.array([[1.0], [0.0], [cs / inertia]])
    C = np.array([[ks, -ks, -cs]])
    D = np.array([[cs]])
    return A, B, C, D, ks, cs


def make_pair(motor_z0=None, load_z0=None, **load):
    A, B, C, D, _, _ = load_matrices(**load)
    motor = LinearParticipant("motor", state_matrix(MOTOR), input_matrix(MOTOR), [[0, 1 / N, 0]],
                              inputs=("voltage", "load_torque"), outputs=("speed",), z0=motor_z0)
    link = LinearParticipant("load", A, B, C, D, inputs=("w",), outputs=("torque",), z0=load_z0,
                             interpolate=("w",))
    motor.set_inputs({"voltage": VOLTAGE}, {})
    return motor, link


def affine_step(h, zm, zl, t_k, hold="mean", **load):
    """(a, b) of T_(k+1) = a x + b for one serial step from (zm, zl) with load torque T_k at t_k.

    Motor: z_m' = A_m z_m + B_m [V, T̂], T̂ = (T_k + x)/2 (mean) or x (end), exact for held inputs.
    Load: ω over the step linear from ω_k to ω_(k+1): exact through the augmented exponential.
    """
    Am, Bm = state_matrix(MOTOR), input_matrix(MOTOR)
    E = expm(np.block([[Am, Bm], [np.zeros((2, 5))]]) * h)
    phi_m, gam_m = E[:3, :3], E[:3, 3:]
    A, B, C, D, _, _ = load_matrices(**load)
    M = np.zeros((5, 5))
    M[:3, :3], M[:3, 3:4], M[3, 4] = A, B, 1.0
    El = expm(M * h)
    phi_l, g0, g1 = El[:3, :3], El[:3, 3], El[:3, 4]
    w_k = zm[1] / N
    c = 0.5 if hold == "mean" else 1.0
    # ω_(k+1) = w0 + dw x
    w0 = (phi_m @ zm + gam_m @ [VOLTAGE, (1 - c) * t_k])[1] / N
    dw = gam_m[1, 1] * c / N

    def torque(w1):
        zl1 = phi_l @ zl + g0 * w_k + g1 * (w1 - w_k) / h
        return float((C @ zl1)[0] + D[0, 0] * w1)

    b = torque(w0)
    a = torque(w0 + dw) - b
    return a, b


def start_state():
    """A generic state in the run-up: both participants from a short exact monolithic run."""
    _, _, _, _, ks, cs = load_matrices()
    J, il = MOTOR.rotor_inertia, 6e-3
    A = np.zeros((6, 6))
    A[:3, :3] = state_matrix(MOTOR)
    A[0, 5] = 1 / MOTOR.inductance
    # T = ks (θ − φ) + cs (ω_m / n − φ') on the motor; the load driven by θ, ω
    A[1, 2] += -ks / (N * J)
    A[1, 3] += ks / (N * J)
    A[1, 1] += -cs / (N * N * J)
    A[1, 4] += cs / (N * J)
    A[3, 4] = 1
    A[4, 2], A[4, 3], A[4, 1], A[4, 4] = ks / il, -ks / il, cs / (il * N), -cs / il
    return A


def monolithic(stop, h):
    """Exact solution of the joined linear ODE on the grid k h: columns crank speed, torque."""
    A = start_state()
    _, _, _, _, ks, cs = load_matrices()
    E = expm(A * h)
    z = np.zeros(6)
    z[5] = VOLTAGE
    out = []
    for _ in range(int(round(stop / h)) + 1):
        out.append((z[1] / N, ks * (z[2] - z[3]) + cs * (z[1] / N - z[4])))
        z = E @ z
    return np.array(out), z


def run_pair(h, stop, options):
    motor, link = make_pair()
    step = CoupledStep({"motor": motor, "load": link}, CONNECTIONS, options)
    step.initialize()
    out = [(motor.get_outputs(["speed"])[0], link.get_outputs(["torque"])[0])]
    for k in range(int(round(stop / h))):
        step.step(k * h, h)
        out.append((motor.get_outputs(["speed"])[0], link.get_outputs(["torque"])[0]))
    return np.array(out), step


def state_at(t):
    """(motor z [i, ω_m, θ], load z [θ_c, φ, φ'], torque) of the exact monolithic solution at t."""
    A = start_state()
    z0 = np.zeros(6)
    z0[5] = VOLTAGE
    z = expm(A * t) @ z0
    _, _, _, _, ks, cs = load_matrices()
    return z[:3], np.array([z[2], z[3], z[4]]), ks * (z[2] - z[3]) + cs * (z[1] / N - z[4])


def predicted_fixed_point_evaluations(a, b, x0, tol, relaxation=1.0):
    """Evaluations plain (relaxed) fixed point needs on x = a x + b from x0 with the scaled test."""
    x = x0
    for i in range(1, 1000):
        g = a * x + b
        r = g - x
        if abs(r) / max(abs(g), 1.0) <= tol:
            return i
        x = x + relaxation * r
    raise AssertionError("does not converge")


H = 1e-3
T_START = 0.004  # a state inside the run-up, crank accelerating


@pytest.mark.parametrize("method", METHODS)
def test_one_step_converges_to_the_monolithic_step_in_the_predicted_evaluations(method):
    zm, zl, t_k = state_at(T_START)
    a, b = affine_step(H, zm, zl, t_k)
    x_star = b / (1 - a)
    assert 0.2 < abs(a) < 1  # a real loop: fixed point converges, but slowly
    motor, link = make_pair(motor_z0=zm, load_z0=zl)
    link.u[:] = zm[1] / N  # the load's input at t_k (its feedthrough gives the torque at t_k)
    tol = 1e-10
    step = CoupledStep({"motor": motor, "load": link}, CONNECTIONS,
                       CouplingOptions(method=method, tolerance=tol, reuse=0, max_iterations=200, fd_step=1e-4))
    step.initialize()
    assert step.y_k["load.torque"] == pytest.approx(t_k, rel=1e-12)
    report = step.step(T_START, H)
    assert report.converged
    # Newton: 2 evaluations and the n = 1 extra one of its finite-difference Jacobian
    expected = {"iqn-ils": 3, "aitken": 3, "newton": 3,
                "fixed-point": predicted_fixed_point_evaluations(a, b, t_k, tol)}[method]
    assert report.iterations == expected
    assert step.y_k["load.torque"] == pytest.approx(x_star, rel=5 * tol, abs=5 * tol)
    # the motor's end state is the exact motor step with the converged torque held at its mean
    Am, Bm = state_matrix(MOTOR), input_matrix(MOTOR)
    E = expm(np.block([[Am, Bm], [np.zeros((2, 5))]]) * H)
    zm1 = E[:3, :3] @ zm + E[:3, 3:] @ [VOLTAGE, 0.5 * (t_k + x_star)]
    np.testing.assert_allclose(motor.z, zm1, rtol=1e-9, atol=1e-12)


def test_vector_interface_iqn_ils_is_exact_after_n_plus_one_evaluations():
    """Jacobi ordering iterates both speed and torque (n = 2): 4 evaluations, the same fixed point."""
    zm, zl, t_k = state_at(T_START)
    a, b = affine_step(H, zm, zl, t_k)
    results = {}
    for ordering in ("gauss-seidel", "jacobi"):
        motor, link = make_pair(motor_z0=zm, load_z0=zl)
        link.u[:] = zm[1] / N
        step = CoupledStep({"motor": motor, "load": link}, CONNECTIONS,
                           CouplingOptions(ordering=ordering, tolerance=1e-10, reuse=0))
        step.initialize()
        report = step.step(T_START, H)
        results[ordering] = (report.iterations, step.y_k["load.torque"], step.unknowns)
    assert results["gauss-seidel"][2] == ("load.torque",)
    assert results["jacobi"][2] == ("motor.speed", "load.torque")
    assert results["gauss-seidel"][0] == 3
    assert results["jacobi"][0] == 4
    for ordering in results:
        assert results[ordering][1] == pytest.approx(b / (1 - a), rel=1e-9)


def test_a_step_that_cannot_converge_is_refused_and_not_taken():
    """Hold 'end' with a stiffer load: loop gain |a| > 1, plain fixed point diverges."""
    load = {"frequency": 300.0}
    zm, zl, t_k = state_at(T_START)
    a, _ = affine_step(H, zm, zl, t_k, hold="end", **load)
    assert abs(a) > 1
    motor, link = make_pair(motor_z0=zm, load_z0=zl, **load)
    link.u[:] = zm[1] / N
    step = CoupledStep({"motor": motor, "load": link}, CONNECTIONS,
                       CouplingOptions(method="fixed-point", hold="end", max_iterations=8))
    step.initialize()
    before = (motor.z.copy(), link.z.copy(), dict(step.y_k))
    with pytest.raises(CouplingError) as info:
        step.step(T_START, H)
    err = info.value
    assert err.iterations == 8 and err.time == T_START and len(err.residuals) == 8
    assert min(err.residuals) > 1.0  # no progress (scaled by the growing iterate), and said so
    assert "refused" in str(err) and "max_iterations = 8" in str(err)
    np.testing.assert_array_equal(motor.z, before[0])  # not taken: back at t_k, bit for bit
    np.testing.assert_array_equal(link.z, before[1])
    assert step.y_k == before[2] and not step.reports
    # the same step with IQN-ILS converges: the loop is strong, not ill-posed
    assert step.options.method == "fixed-point"
    ok = CoupledStep({"motor": motor, "load": link}, CONNECTIONS, CouplingOptions(hold="end"))
    ok.initialize()
    assert ok.step(T_START, H).converged
    # on_failure="accept": the step is taken, counted and warned about (never silent)
    motor2, link2 = make_pair(motor_z0=zm, load_z0=zl, **load)
    link2.u[:] = zm[1] / N
    lax = CoupledStep({"motor": motor2, "load": link2}, CONNECTIONS,
                      CouplingOptions(method="fixed-point", hold="end", max_iterations=8, on_failure="accept"))
    lax.initialize()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        report = lax.step(T_START, H)
    assert not report.converged and len(lax.unconverged_steps) == 1
    assert any(issubclass(w.category, CouplingWarning) for w in caught)


def test_a_participant_failure_refuses_the_step():
    motor, link = make_pair()
    calls = {"n": 0}
    original = link.do_step

    def failing(t, h):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("state diverged")
        original(t, h)

    link.do_step = failing
    step = CoupledStep({"motor": motor, "load": link}, CONNECTIONS)
    step.initialize()
    with pytest.raises(CouplingError, match="state diverged"):
        step.step(0.0, H)
    np.testing.assert_array_equal(motor.z, np.zeros(3))


def test_cosimulation_converges_to_the_monolithic_solution_at_second_order():
    stop = 0.02
    steps = (5e-4, 2.5e-4, 1.25e-4)
    errors = []
    for h in steps:
        out, step = run_pair(h, stop, CouplingOptions(tolerance=1e-10))
        ref, _ = monolithic(stop, h)
        scale = np.abs(ref).max(axis=0)
        errors.append(np.max(np.abs(out - ref) / scale, axis=0))
        assert step.summary()["iterations_max"] <= 6
    errors = np.array(errors)
    order = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert np.all(order > 1.8), (errors, order)
    assert np.all(errors[-1] < 6e-3), errors


@pytest.mark.parametrize("bad", [{"method": "secant"}, {"tolerance": 0.0}, {"max_iterations": 1},
                                 {"relaxation": 3.0}, {"hold": "start"}, {"on_failure": "ignore"},
                                 {"nominal": {"load.torque": -1.0}}, {"interpolation": "quadratic"}])
def test_options_are_checked(bad):
    key = next(iter(bad))
    with pytest.raises(ValueError, match=key):
        CouplingOptions(**bad)


def test_hermite_derivatives_are_the_taylor_coefficients_of_the_cubic_through_both_ends():
    """hermite_derivatives(h, y0, y1, d0, d1): the derivatives of orders 1 to 3 at the step's start of the
    cubic through (y0, d0) and (y1, d1); its Taylor polynomial takes those values at both ends, reproduces
    a cubic exactly, and is linkdamp.kinematics.PolynomialCrankMotion.hermite's speed."""
    from harness.coupling import hermite_derivatives
    from linkdamp.kinematics import PolynomialCrankMotion

    h = 1e-3
    c = (20.0, 50.0, -3e4, 8e7)   # y(s) = c0 + c1 s + c2 s² + c3 s³

    def y(s):
        return c[0] + c[1] * s + c[2] * s * s + c[3] * s ** 3, c[1] + 2 * c[2] * s + 3 * c[3] * s * s
    (y0, d0), (y1, d1) = y(0.0), y(h)
    d = hermite_derivatives(h, y0, y1, d0, d1)
    assert d == (pytest.approx(c[1], rel=1e-12), pytest.approx(2 * c[2], rel=1e-9), pytest.approx(6 * c[3], rel=1e-9))
    m = PolynomialCrankMotion.hermite(0.0, 0.0, h, y0, y1, d0, d1)
    assert (m.alpha, m.jerk, m.jerk_rate) == pytest.approx(d, rel=1e-14)
    end = PolynomialCrankMotion.from_speed_derivatives(0.0, 0.0, y0, d).state(h)
    assert end[1:] == (pytest.approx(y1, rel=1e-14), pytest.approx(d1, rel=1e-9))


def test_fmus_without_flywheel_iterated_stable_where_explicit_fails(fmu_dir):
    """DcMotor (J_f = 0) + ElasticLinkage FMUs at h = 1 ms, 20 ms of the run-up from rest.

    Explicit Gauss–Seidel refuses a step within the window (the state diverges); the iterated
    coupling (IQN-ILS, rollback through fmi2GetFMUstate/fmi2SetFMUstate) takes every step,
    converged. Each accepted step solves the coupled step equations: the motor gets the linkage's
    torque averaged over that step, crank_torque_mean at t_(k+1), held over it (a step mean,
    CouplingOptions.step_means); replaying the motor alone (linkdamp.motor, exact for held inputs)
    with that torque taken from the recorded crank_torque_mean reproduces the recorded motor speed.
    """
    from harness.motor_linkage import CONNECTIONS, cosimulate, fmu_paths
    from harness.coupling import CouplingMaster
    from harness.fmi import FmiError
    from harness.master import CosimMaster
    from linkdamp.motor import DcMotorModel

    stop, h = 0.02, 1e-3
    # the linkage with the paper's iteration (iteration_scheme 0), not condensed: it refuses the
    # diverging explicit run's steps within the window (the default scheme converges on them, and
    # the run's oscillation stays below the strain limit within the window; the explicit runs
    # diverge all the same, later: refused at 0.084 s condensed with iteration_scheme 0, at 0.089 s
    # with the defaults, 0.090 s not condensed)
    params = {"motor.flywheel_inertia": 0.0, "linkage.iteration_scheme": 0, "linkage.condensation_frequency": 0.0}
    with pytest.raises(FmiError):
        cosimulate(fmu_dir, h, stop, "gauss-seidel", parameters=params)
    record = ("motor.speed", "motor.voltage", "linkage.crank_torque_mean")
    with CouplingMaster(fmu_paths(fmu_dir), CONNECTIONS, h, algorithm="iqn-ils", order=("motor", "linkage"),
                        parameters=params, stop_time=stop, coupling=CouplingOptions(tolerance=1e-10)) as master:
        r = master.run(stop, record=record)
        summary = master.coupling_summary()
    assert summary["steps"] == 20 and summary["unconverged_steps"] == 0
    assert summary["iterations_max"] <= 10
    # the scenario's cosimulate gives the same run, bit for bit, and the master class runs the
    # explicit orderings as CosimMaster does
    same = cosimulate(fmu_dir, h, stop, "iqn-ils", parameters=params, record=record,
                      master=lambda *a, **k: CouplingMaster(*a, coupling=CouplingOptions(tolerance=1e-10), **k))
    for name in record:
        np.testing.assert_array_equal(same[name], r[name], err_msg=name)
    explicit = {m.__name__: cosimulate(fmu_dir, h, 0.003, "jacobi", parameters=params, record=record, master=m)
                for m in (CosimMaster, CouplingMaster)}
    for name in record:
        np.testing.assert_array_equal(explicit["CouplingMaster"][name], explicit["CosimMaster"][name])
    motor = DcMotorModel(MOTOR)
    speeds = [motor.speed]
    T = r["linkage.crank_torque_mean"]
    for k in range(20):
        motor.step(r["motor.voltage"][k], T[k + 1], h, slopes=(0.0, 0.0))
        speeds.append(motor.speed)
    np.testing.assert_allclose(speeds, r["motor.speed"], rtol=1e-8, atol=1e-9)
    assert np.max(np.abs(T)) < 30.0  # bounded: the stall torque at the crank is 45 N.m


def test_fmu_participant_interpolates_the_inputs_its_fmu_declares(fmu_dir):
    """Which inputs get a slope over the step: FMI 2.0 declares canInterpolateInputs per FMU, so
    the default is every Real continuous input of an FMU that declares it (DcMotor: voltage and
    load_torque; ElasticLinkage: crank_speed) and none of one that does not (DampedCantilever);
    names can narrow it, and a name that is no Real continuous input, or any name on an FMU
    without the capability, is refused with the FMU and the names."""
    from types import SimpleNamespace

    from fmpy import read_model_description

    from harness.coupling import FmuParticipant

    def fake(model):
        path = fmu_dir / f"{model}.fmu"
        return SimpleNamespace(name=model, archive=SimpleNamespace(path=path,
                                                                   model_description=read_model_description(str(path))))

    motor = FmuParticipant(fake("DcMotor"))
    assert motor.can_interpolate("load_torque") and motor.can_interpolate("voltage")
    assert not motor.can_interpolate("speed")
    linkage = FmuParticipant(fake("ElasticLinkage"))
    assert linkage.can_interpolate("crank_speed")
    cantilever = FmuParticipant(fake("DampedCantilever"))
    assert not cantilever.can_interpolate("tip_force")
    narrowed = FmuParticipant(fake("DcMotor"), interpolate=("load_torque",))
    assert narrowed.can_interpolate("load_torque") and not narrowed.can_interpolate("voltage")
    assert not FmuParticipant(fake("DcMotor"), interpolate=False).can_interpolate("load_torque")
    with pytest.raises(ValueError, match="speed"):
        FmuParticipant(fake("DcMotor"), interpolate=("speed",))
    with pytest.raises(ValueError, match="canInterpolateInputs"):
        FmuParticipant(fake("DampedCantilever"), interpolate=("tip_force",))


# --------------------------------------------------------------------------- the quintic crank motion

class DerivativeMotor(LinearParticipant):
    """The linear motor giving its outputs' time derivatives of orders 1 and 2 at the current state and
    inputs (z' = A z + B u, z'' = A z' + B u̇: what DcMotor's fmi2GetRealOutputDerivatives gives), taking
    the load torque's first derivative."""

    def can_give_derivatives(self, order=1):
        return order <= 2

    def get_output_derivatives(self, names, order=1):
        d = self.A @ self.z + self.B @ self.u
        if order == 2:
            d = self.A @ d + self.B @ self.du
        y = self.C @ d
        return [float(y[self.outputs.index(n)]) for n in names]


class PolynomialLoad:
    """The torsional load driven by a crank speed polynomial in time over each step, w(t_k + s) = Σ w_n sⁿ/n!
    (w_0 the input, w_1 … w_5 its derivatives set for the step), stepped exactly: expm of the load with the
    integrator chain of w and the torque's integral appended. Outputs torque T = C z + D w at the current
    time, torque_mean (the mean of T over the last step; T before one) and, as its first output derivative,
    dT/dt = C (A z + B w) + D w′ (w′ the last step's speed polynomial's slope at its end)."""

    name = "load"

    def __init__(self, z0, w0, dw0, **load):
        self.A, self.B, self.C, self.D, _, _ = load_matrices(**load)
        self.z, self.w, self.dw = np.array(z0, float), float(w0), float(dw0)
        self.series = np.zeros(5)
        self.mean = None

    def can_interpolate(self, name):
        return name == "w"

    def can_give_derivatives(self, order=1):
        return order == 1

    def get_state(self):
        return self.z.copy(), self.w, self.dw, self.series.copy(), self.mean

    def set_state(self, state):
        z, self.w, self.dw, series, self.mean = state
        self.z, self.series = z.copy(), series.copy()

    def free_state(self, state):
        pass

    def set_inputs(self, values, derivatives):
        if "w" in values:
            self.w = float(values["w"])
        if "w" in derivatives:
            d = derivatives["w"]
            self.series[:] = 0.0
            self.series[:len(d)] = d

    def torque(self):
        return float((self.C @ self.z)[0] + self.D[0, 0] * self.w)

    def do_step(self, t, h):
        M = np.zeros((10, 10))
        M[:3, :3], M[:3, 4:5] = self.A, self.B
        M[3, :3], M[3, 4] = self.C[0], self.D[0, 0]
        M[4:9, 5:10] = np.eye(5)
        x = expm(M * h) @ np.concatenate((self.z, [0.0], [self.w], self.series))
        self.z, self.mean = x[:3], x[3] / h
        self.w, self.dw = x[4], x[5]
        self.series[:] = 0.0

    def get_outputs(self, names):
        values = {"torque": self.torque(), "torque_mean": self.torque() if self.mean is None else self.mean}
        return [values[n] for n in names]

    def get_output_derivatives(self, names, order=1):
        assert order == 1 and list(names) == ["torque"]
        return [float((self.C @ (self.A @ self.z + self.B[:, 0] * self.w))[0] + self.D[0, 0] * self.dw)]


def quintic_step_map(x, zm, zl, w0, dw0):
    """G(x) of one quintic iterated step from the motor state zm and load state zl at t_k (load input w0
    and its slope dw0 there), x = (T̄, T_end, dT/dt_end): the motor stepped exactly with T̄ held; its
    (ω, α, dα/dt) at the end from its equations under T_end and dT/dt_end, at the start under the load's
    T and dT/dt there; the load stepped exactly on the quintic speed through both ends (its coefficients
    from the 6 × 6 system of the end conditions); returns the load's (T̄, T, dT/dt) at the end."""
    A, B, C, D, _, _ = load_matrices()
    Am, Bm = state_matrix(MOTOR), input_matrix(MOTOR)
    E = expm(np.block([[Am, Bm], [np.zeros((2, 5))]]) * H)
    zm1 = E[:3, :3] @ zm + E[:3, 3:] @ [VOLTAGE, x[0]]

    def ends(z, T, dT):
        d1 = Am @ z + Bm @ [VOLTAGE, T]
        d2 = Am @ d1 + Bm @ [0.0, dT]
        return z[1] / N, d1[1] / N, d2[1] / N
    T0 = (C @ zl)[0] + D[0, 0] * w0
    dT0 = (C @ (A @ zl + B[:, 0] * w0))[0] + D[0, 0] * dw0
    h = H
    rows = [[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0], [1, h, h ** 2, h ** 3, h ** 4, h ** 5],
            [0, 1, 2 * h, 3 * h ** 2, 4 * h ** 3, 5 * h ** 4], [0, 0, 2, 6 * h, 12 * h ** 2, 20 * h ** 3]]
    c = np.linalg.solve(np.array(rows, float), [*ends(zm, T0, dT0), *ends(zm1, x[1], x[2])])
    load = PolynomialLoad(zl, c[0], 0.0)
    load.series[:] = c[1:] * [math.factorial(n) for n in range(1, 6)]
    load.do_step(0.0, h)
    return np.array([load.mean, load.torque(), load.get_output_derivatives(["torque"])[0]])


def test_quintic_step_converges_to_its_fixed_point_in_the_predicted_evaluations():
    """interpolation "quintic" with the exact linear models: the unknowns are the step-mean torque, its
    instantaneous companion and the companion's rate (rate_name), an affine map of dimension n = 3 whose
    fixed point x* = (I − M)⁻¹ b comes from quintic_step_map (written here from the models' equations);
    IQN-ILS without reuse reaches it after n + 1 evaluations and confirms it with evaluation n + 2."""
    from harness.coupling import rate_name

    zm, zl, _ = state_at(T_START)
    w0 = zm[1] / N
    dw0 = ((state_matrix(MOTOR) @ zm)[1] + input_matrix(MOTOR)[1, 1] * 0.0) / N   # any slope at t_k will do
    b = quintic_step_map(np.zeros(3), zm, zl, w0, dw0)
    M = np.column_stack([quintic_step_map(e, zm, zl, w0, dw0) - b for e in np.eye(3)])
    x_star = np.linalg.solve(np.eye(3) - M, b)
    motor = DerivativeMotor("motor", state_matrix(MOTOR), input_matrix(MOTOR), [[0, 1 / N, 0]],
                            inputs=("voltage", "load_torque"), outputs=("speed",), z0=zm,
                            interpolate=("load_torque",))
    motor.set_inputs({"voltage": VOLTAGE}, {})
    load = PolynomialLoad(zl, w0, dw0)
    options = CouplingOptions(interpolation="quintic", point_values={"load.torque_mean": "load.torque"},
                              step_means=("torque_mean",), tolerance=1e-11, reuse=0)
    connections = ("motor.speed -> load.w", "load.torque_mean -> motor.load_torque")
    step = CoupledStep({"motor": motor, "load": load}, connections, options)
    assert step.unknowns == ("load.torque_mean", "load.torque", rate_name("load.torque"))
    step.initialize()
    report = step.step(T_START, H)
    assert report.converged and report.iterations == 5
    got = [step.y_k[q] for q in step.unknowns]
    np.testing.assert_allclose(got, x_star, rtol=1e-9)
    # a motor that cannot take the load torque's rate cannot be handed it
    plain = LinearParticipant("motor", state_matrix(MOTOR), input_matrix(MOTOR), [[0, 1 / N, 0]],
                              inputs=("voltage", "load_torque"), outputs=("speed",), z0=zm)
    plain.can_give_derivatives = lambda order=1: True
    with pytest.raises(ValueError, match="takes no input derivative, so it cannot be handed the rate of load.torque"):
        CoupledStep({"motor": plain, "load": PolynomialLoad(zl, w0, dw0)}, connections, options)
