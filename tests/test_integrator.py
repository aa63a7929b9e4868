"""Exponential integrator (Sec. 4/5, Eq. (12)-(16)): closed forms, the specimen's decay, energy, solve_ivp."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp, trapezoid
from scipy.signal import find_peaks

from linkdamp.cantilever import CantileverModel, CantileverParameters
from linkdamp.integrator import ExponentialIntegrator, StepResult


class LinearSystem:
    """M u'' + C u' + K u = p with constant matrices."""

    state_dependent = False

    def __init__(self, M, C, K, p):
        self.M, self.C, self.K = (np.atleast_2d(np.asarray(a, float)) for a in (M, C, K))
        self.p = np.atleast_1d(np.asarray(p, float))
        self.n_dof = len(self.p)

    def matrices(self, t, u, udot, inputs=None):
        return self.M, self.C, self.K, self.p


class NonlinearOscillator:
    """m x'' + c0 (1 + (x/x0)^2) x' + k x = 0: a state-dependent 1-DOF system."""

    state_dependent = True
    n_dof = 1
    m, c0, k, x0 = 1.0, 0.8, 400.0, 0.05

    def matrices(self, t, u, udot, inputs=None):
        c = self.c0 * (1.0 + (u[0] / self.x0) ** 2)
        return np.eye(1) * self.m, np.eye(1) * c, np.eye(1) * self.k, np.zeros(1)

    def rhs(self, t, z):
        c = self.c0 * (1.0 + (z[0] / self.x0) ** 2)
        return [z[1], -(c * z[1] + self.k * z[0]) / self.m]


class NanSystem(NonlinearOscillator):
    """Produces a NaN damping coefficient as soon as the displacement exceeds x0."""

    def matrices(self, t, u, udot, inputs=None):
        M, C, K, p = super().matrices(t, u, udot)
        return M, C * (np.nan if abs(u[0]) > self.x0 else 1.0), K, p


def oscillator_exact(m, c, k, p, x0, v0, t):
    """Closed form of m x'' + c x' + k x = p (underdamped): x(t), x'(t)."""
    wn, zeta = math.sqrt(k / m), c / (2 * math.sqrt(k * m))
    sigma, wd = zeta * wn, wn * math.sqrt(1 - zeta**2)
    xs = p / k
    a = x0 - xs
    b = (v0 + sigma * a) / wd
    e, cs, sn = np.exp(-sigma * t), np.cos(wd * t), np.sin(wd * t)
    return xs + e * (a * cs + b * sn), e * ((wd * b - sigma * a) * cs - (sigma * b + wd * a) * sn)


def run(integ, z0, dt, n_steps, t0=0.0):
    zs = [np.asarray(z0, float)]
    for k in range(n_steps):
        res = integ.step(zs[-1], t0 + k * dt, dt)
        assert res.converged, res.message
        zs.append(res.z)
    return np.array(zs)


def rel_error(z, z_ref):
    """max |z - z_ref| per component, relative to that component's largest |z_ref| over the run."""
    return float(np.max(np.abs(z - z_ref) / np.max(np.abs(z_ref), axis=0)))


# ------------------------------------------------------------- closed forms
@pytest.mark.parametrize("dt", [1e-4, 1e-2, 0.5])
def test_one_dof_oscillator_exact(dt):
    m, c, k, p = 2.0, 0.3, 50.0, 1.5
    integ = ExponentialIntegrator(LinearSystem(m, c, k, p))
    z = run(integ, [0.1, -0.4], dt, 20)
    x, v = oscillator_exact(m, c, k, p, 0.1, -0.4, dt * np.arange(21))
    assert rel_error(z, np.column_stack((x, v))) <= 1e-12


@pytest.mark.parametrize("dt", [1e-4, 1e-2, 0.5])
def test_two_dof_nonproportional_damping_exact(dt):
    M = np.array([[2.0, 0.3], [0.3, 1.0]])
    K = np.array([[300.0, -120.0], [-120.0, 150.0]])
    C = np.array([[0.9, -0.1], [-0.1, 0.05]])                      # not a combination of M and K
    p = np.array([1.0, -2.0])
    integ = ExponentialIntegrator(LinearSystem(M, C, K, p))
    z0 = np.array([0.01, -0.02, 0.3, 0.1])
    z = run(integ, z0, dt, 20)
    # closed form through the eigen-decomposition of the state matrix (independent of Padé)
    Minv = np.linalg.inv(M)
    F = np.block([[np.zeros((2, 2)), np.eye(2)], [-Minv @ K, -Minv @ C]])
    lam, V = np.linalg.eig(F)
    zs = np.concatenate((np.linalg.solve(K, p), np.zeros(2)))
    coef = np.linalg.solve(V, z0 - zs)
    t = dt * np.arange(21)
    z_ref = zs + ((V * coef) @ np.exp(np.outer(lam, t))).T.real
    assert rel_error(z, z_ref) <= 1e-12


def test_lti_takes_one_pass_and_reuses_the_exponential():
    integ = ExponentialIntegrator(LinearSystem(1.0, 0.1, 10.0, 0.0))
    res = integ.step(np.array([1.0, 0.0]), 0.0, 0.1)
    assert isinstance(res, StepResult) and res.converged and res.passes == 1 and res.change == 0.0
    assert integ.exponentials == 1
    again = integ.step(res.z, 0.1, 0.1)
    assert integ.exponentials == 1
    fresh = ExponentialIntegrator(LinearSystem(1.0, 0.1, 10.0, 0.0)).step(res.z, 0.1, 0.1)
    assert np.array_equal(again.z, fresh.z)          # a reused exponential == a recomputed one


def test_iteration_is_second_order_for_state_dependent_damping():
    """Midpoint freezing (pass k at (z0 + z_{k-1})/2): global error O(dt^2) against DOP853."""
    sys_ = NonlinearOscillator()
    z0, t_end = np.array([0.1, 0.0]), 0.3
    ref = solve_ivp(sys_.rhs, (0, t_end), z0, method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
    errs = []
    for n in (100, 200, 400):
        z = run(ExponentialIntegrator(sys_, tol=1e-12), z0, t_end / n, n)[-1]
        errs.append(np.max(np.abs(z - ref) / np.abs(z0).max()))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 1.9) & (orders < 2.1)), orders


def test_forcing_iteration_agrees_with_the_papers_and_is_second_order():
    """iteration="forcing" (one exponential per step, the change of C as load) converges to the same
    solution as the paper's iteration: O(dt^2) against DOP853, one exponential per step."""
    sys_ = NonlinearOscillator()
    z0, t_end = np.array([0.1, 0.0]), 0.3
    ref = solve_ivp(sys_.rhs, (0, t_end), z0, method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
    errs = []
    for n in (100, 200, 400):
        integ = ExponentialIntegrator(sys_, tol=1e-12, iteration="forcing")
        z = run(integ, z0, t_end / n, n)
        assert integ.exponentials == n
        paper = run(ExponentialIntegrator(sys_, tol=1e-12), z0, t_end / n, n)
        assert np.abs(z - paper).max() <= 1e-3 * np.abs(z0).max()
        errs.append(np.max(np.abs(z[-1] - ref) / np.abs(z0).max()))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 1.9) & (orders < 2.1)), orders


def test_forcing_iteration_on_the_cantilever_matches_the_papers():
    """Parabolic damping, release from 1.6 N: the fast iteration within 0.1 % of the peak root strain
    (measured 3.8e-4: the O(dt^2 dC) difference of the two fixed points on the excited high modes)."""
    model = CantileverModel(CantileverParameters(damping_model=1))
    paper = model.simulate(0.01, 1e-4, initial_tip_force=1.6)
    fast = model.simulate(0.01, 1e-4, initial_tip_force=1.6, iteration="forcing")
    assert fast["converged"].all()
    peak = np.abs(paper["root_strain"]).max()
    assert np.abs(fast["root_strain"] - paper["root_strain"]).max() <= 1e-3 * peak


# ------------------------------------------------------ failures and arguments
def test_non_convergence_is_reported():
    model = CantileverModel(CantileverParameters(damping_model=1))
    res = ExponentialIntegrator(model, max_passes=1).step(model.static_state(1.0), 0.0, 1e-4)
    assert not res.converged and res.passes == 1 and "max_passes" in res.message
    assert np.all(np.isfinite(res.z))
    res = ExponentialIntegrator(model, max_passes=2, tol=1e-15).step(model.static_state(1.0), 0.0, 1e-4)
    assert not res.converged and res.change > 1e-15 and "not converged in 2 passes" in res.message


def test_non_finite_system_is_reported_not_raised():
    integ = ExponentialIntegrator(NanSystem())
    res = integ.step(np.array([0.1, 0.0]), 0.0, 1e-3)             # |x| > x0: NaN damping
    assert not res.converged and "non-finite" in res.message
    singular = ExponentialIntegrator(LinearSystem(0.0, 0.1, 1.0, 0.0))
    res = singular.step(np.array([1.0, 0.0]), 0.0, 1e-3)
    assert not res.converged and "failed" in res.message


def test_bad_arguments_raise():
    sys_ = LinearSystem(1.0, 0.1, 10.0, 0.0)
    with pytest.raises(ValueError, match="tol"):
        ExponentialIntegrator(sys_, tol=0.0)
    with pytest.raises(ValueError, match="max_passes"):
        ExponentialIntegrator(sys_, max_passes=0)
    integ = ExponentialIntegrator(sys_)
    for dt in (0.0, -1e-3, math.nan):
        with pytest.raises(ValueError, match="dt"):
            integ.step(np.zeros(2), 0.0, dt)
    with pytest.raises(ValueError, match="z0"):
        integ.step(np.array([np.nan, 0.0]), 0.0, 1e-3)
    with pytest.raises(ValueError, match="shape"):
        integ.step(np.zeros(3), 0.0, 1e-3)


# ---------------------------------------------------------------- the specimen
def interpolated_peaks(t, y):
    """Positive local maxima of a sampled signal (scipy.signal.find_peaks), refined by a parabola through 3 samples."""
    i, _ = find_peaks(y, height=0.0)
    a, b, c = y[i - 1], y[i], y[i + 1]
    den = a - 2 * b + c
    return t[i] + 0.5 * (a - c) / den * (t[1] - t[0]), b - 0.125 * (a - c) ** 2 / den


def test_free_decay_constant_loss_factor_log_decrement():
    """Release from a static tip load; constant eta: log decrement of root-strain peaks = pi eta.

    C = (eta/omega1) K gives mode 1 the damping ratio eta/2, decrement 2 pi zeta/sqrt(1 - zeta^2)
    = pi eta (1 + 1e-6). Higher modes are damped in proportion to their frequency (mode 2: amplitude
    e-folds in 32 ms), so peaks are taken after 0.3 s where the root strain is mode 1 alone.
    """
    eta = 0.0026
    model = CantileverModel(CantileverParameters(damping_model=0, linear_loss_factor=eta))
    out = model.simulate(1.0, 1e-4, initial_tip_force=1.6)
    assert np.all(out["passes"][1:] == 1)
    tp, peaks = interpolated_peaks(out["time"], out["root_strain"])
    peaks = peaks[tp > 0.3]
    decrements = np.log(peaks[:-1] / peaks[1:])
    assert len(decrements) > 60
    assert np.all(np.abs(decrements / (math.pi * eta) - 1) < 0.01)
    assert abs(np.mean(decrements) / (math.pi * eta) - 1) < 1e-3
    period = np.mean(np.diff(tp[tp > 0.3]))
    assert math.isclose(period, 1 / model.natural_frequencies(1)[0], rel_tol=1e-4)


def energy_and_damping_power(reading):
    """Release from 1.6 N, parabolic law, 0.2 s at 0.1 ms: (converged, time, mechanical energy, damping power)."""
    model = CantileverModel(CantileverParameters(damping_model=1, damping_reading=reading))
    out = model.simulate(0.2, 1e-4, initial_tip_force=1.6, return_states=True)
    return (out["converged"], out["time"], np.array([model.mechanical_energy(z) for z in out["z"]]),
            np.array([model.damping_power(z) for z in out["z"]]))


@pytest.mark.parametrize("reading", [0, 1])
@pytest.mark.background.with_args(energy_and_damping_power)
def test_energy_balance_parabolic_damping(reading, background):
    """Loss of mechanical energy = work of the damping forces, int udot^T C(u, udot) udot dt (trapezoid)."""
    converged, time, energy, power = background(energy_and_damping_power)
    assert converged.all()
    assert np.all(power >= 0)
    loss = energy[0] - energy[-1]
    assert loss > 0.25 * energy[0]                                   # a real decay (measured 28 %)
    work = trapezoid(power, time)
    assert abs(work - loss) <= 0.01 * loss                           # measured ~1e-3


def radau_root_strain(reading):
    """Root strain every 0.1 ms over 0.02 s by Radau (rtol 1e-10) after the release from 1.6 N, 4 elements:
    (success, times, root strains)."""
    model = CantileverModel(CantileverParameters(damping_model=1, damping_reading=reading, elements=4))
    t = 1e-4 * np.arange(201)
    sol = solve_ivp(model.rhs, (0, t[-1]), model.static_state(1.6), method="Radau", rtol=1e-10, atol=1e-14,
                    t_eval=t, jac=model.jacobian)
    return sol.success, sol.t, np.array([model.root_strain(z) for z in sol.y.T])


@pytest.mark.parametrize("reading", [0, 1])
@pytest.mark.background.with_args(radau_root_strain)
def test_agrees_with_solve_ivp_radau(reading, background):
    """Same nonlinear equations (parabolic law) by Radau (rtol 1e-10): root strain within 0.5 % of its peak.

    Four elements keep Radau affordable: it resolves every mode the release excites (11k steps
    in 2 periods). Measured: 1.3e-3 (amplitude reading), 7.6e-6 (instantaneous) of the peak.
    """
    model = CantileverModel(CantileverParameters(damping_model=1, damping_reading=reading, elements=4))
    out = model.simulate(0.02, 1e-4, initial_tip_force=1.6)
    success, t_ivp, eps_ivp = background(radau_root_strain)
    assert success and np.array_equal(t_ivp, out["time"])
    deviation = np.max(np.abs(out["root_strain"] - eps_ivp)) / np.max(np.abs(eps_ivp))
    assert deviation <= 0.005, deviation


def test_passes_per_step_are_few():
    """Parabolic damping, amplitude reading, dt = 1e-4, tol 1e-9: typically 4 passes (measured 3-6;
    instantaneous reading: 3-4)."""
    model = CantileverModel(CantileverParameters(damping_model=1))
    out = model.simulate(0.02, 1e-4, initial_tip_force=1.6)
    passes = out["passes"][1:]
    assert out["converged"].all()
    assert np.median(passes) <= 4 and passes.max() <= 8
