"""The energy of the crank torque: what the linkage takes from the crank over its steps.

The ElasticLinkage FMU's crank_torque is the instantaneous torque at the end of each step: a sample.
Where the step frequency 1/h meets a natural frequency, the frozen step leaves a small vibration
near a multiple of 1/h that the samples alias to a mean (at 200 rpm and the default 2 ms step the
samples' mean is 15.9 mN.m, 0.33 W, against 0.035 mN.m converged). crank_torque_mean is the mean over
the step (linkdamp.fourbar.outputs.step_mean_crank_torque): these tests hold it to the work of the
same equations solved independently, and to the step's own solution.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from harness.motor_linkage import constant_speed_run
from linkdamp.fourbar import FourBarParameters
from linkdamp.fourbar.outputs import _step_mean_crank_torque, step_mean_crank_torque
from linkdamp.fourbar.reduced import ReducedFourBarModel, ReducedIntegrator
from linkdamp.kinematics import CrankMotion

W200 = 200.0 * math.pi / 30.0
PERIOD = 2.0 * math.pi / W200          # 0.3 s


@pytest.fixture(scope="module")
def radau_torque():
    """(mean, RMS) [N.m] of the crank torque of the FMU's reduced model (r = 16, not condensed) at a constant
    200 rpm over the second revolution from the quasi-static start, by scipy's Radau (rtol 1e-8; 1e-7
    and 1e-9 give the same mean to 4 digits, 3.539e-5 N.m) and 3000 midpoint samples of its dense
    output: the mean power the equations take from the crank in their periodic state, over the speed."""
    model = ReducedFourBarModel()
    motion = CrankMotion(0.0, 0.0, W200, 0.0)
    sol = solve_ivp(model.rhs, (0.0, 2.0 * PERIOD), model.quasi_static_state(0.0, motion), method="Radau",
                    rtol=1e-8, atol=1e-12, jac=model.jacobian, args=(motion,), dense_output=True)
    assert sol.success
    t = PERIOD + (np.arange(3000) + 0.5) * (PERIOD / 3000)
    T = np.array([model.outputs(float(tt), sol.sol(tt), motion)["crank_torque"] for tt in t])
    return float(T.mean()), float(np.sqrt(np.mean(T ** 2)))


def test_the_linkage_at_its_defaults_takes_the_power_its_equations_take(fmu_dir, radau_torque):
    """The FMU alone at a constant 200 rpm, default settings (internal step 2 ms), communication steps
    2 ms and 1 ms: the mean of crank_torque_mean over the second revolution (the work done on the crank
    over it, divided by 2 pi) against the Radau mean of the same equations.

    The default condenses the directions above 1 kHz, which the Radau reference keeps; the 415-540 Hz
    mode is dynamic in both. 1 ms: within 5 % of it (measured 2.1 %). 2 ms (the default step, where
    1/h = 500 Hz meets the 415-540 Hz mode): within 1e-4 of the torque's RMS (0.9 N.m; measured
    3.6e-5, 0.8 mW of spurious power at 200 rpm, the step's own integration error; not condensed
    the same to 1e-9 N.m). The samples' mean (crank_torque) is 7.1e-4 N.m at 1 ms and 1.6e-2 N.m at
    2 ms: about 400x and 180x these bounds."""
    mean_ref, rms = radau_torque
    for h, bound in ((1e-3, 0.05 * abs(mean_ref)), (2e-3, 1e-4 * rms)):
        n = round(PERIOD / h)
        run = constant_speed_run(fmu_dir, W200, 2.0 * PERIOD, h)
        assert len(run) == 2 * n + 1
        # row k holds the mean over the step that ends at t_k: rows n+1 .. 2n cover the second revolution
        mean = float(np.mean(run["linkage.crank_torque_mean"][n + 1:2 * n + 1]))
        assert abs(mean - mean_ref) <= bound, (h, mean, mean_ref)


def _frozen_step_mean(model, t0, h, z0, z1, motion, points=200):
    """(1/h) ∫ T dt along the exact solution of the step's frozen equations (the midpoint matrices at
    the mean end state, eigendecomposition), by Gauss-Legendre quadrature of `points` points."""
    r = model.n_dof
    zm = 0.5 * (z0 + z1)
    M, C, K, p = model.matrices(t0 + 0.5 * h, zm[:r], zm[r:], motion)
    m_inv = np.linalg.inv(M)
    F = np.block([[np.zeros((r, r)), np.eye(r)], [-m_inv @ K, -m_inv @ C]])
    z_static = np.concatenate((np.linalg.solve(K, p), np.zeros(r)))
    lam, V = np.linalg.eig(F)
    c = np.linalg.solve(V, z0 - z_static)
    assert np.abs(z_static + (V @ (np.exp(lam * h) * c)).real - z1).max() <= 1e-6 * np.abs(z1).max()
    x, w = np.polynomial.legendre.leggauss(points)
    return sum(0.5 * wk * model.outputs(t0 + tau, z_static + (V @ (np.exp(lam * tau) * c)).real, motion)["crank_torque"]
               for tau, wk in zip(0.5 * h * (x + 1.0), w))


def test_the_step_mean_is_the_mean_of_the_steps_own_solution():
    """Steps of 2 ms of the default reduced model with the paper's iteration (so that the frozen
    equations of the last pass are those at the mean end state) at a constant speed and on a speed
    ramp: step_mean_crank_torque against the quadrature of the step's exact frozen solution. Summed
    over the steps, its error is below 1 % of the end-of-step samples' (measured 0.05 %); compiled and
    Python agree to rounding."""
    model = ReducedFourBarModel()
    integrator = ReducedIntegrator(model, iteration="exponential")
    h = 2e-3
    for motion in (CrankMotion(0.0, 0.0, W200, 0.0), CrankMotion(0.0, 0.0, 0.5 * W200, 200.0)):
        z = model.quasi_static_state(0.0, motion)
        err = sampled = 0.0
        for k in range(60):
            t0 = k * h
            z1 = integrator.step(z, t0, h, motion).z
            if k >= 20:
                exact = _frozen_step_mean(model, t0, h, z, z1, motion)
                compiled = step_mean_crank_torque(model, t0, h, z, z1, motion)
                assert compiled == pytest.approx(_step_mean_crank_torque(model, t0, h, z, z1, motion), abs=1e-12)
                err += abs(compiled - exact)
                sampled += abs(model.outputs(t0 + h, z1, motion)["crank_torque"] - exact)
            z = z1
        assert err <= 0.01 * sampled, (motion, err, sampled)


def test_the_step_mean_of_the_full_model_is_that_of_its_reduction_with_the_whole_basis():
    """The Python formula on the full FourBarModel and on its reduction with the complete basis (the
    same equations in other coordinates; without the axial forces, which the reduction interpolates)
    gives the same step mean over 20 steps, to 1e-7 of the torque (measured 2e-8: rounding of the mean
    displacement K^-1 (p h - M dv - C dq), cond(K) = 1.5e7 with the stiff axial directions; the
    end-of-step outputs agree to 2e-15)."""
    params = FourBarParameters(elements_per_link=2, axial_force_stiffening=False)   # no interpolated axial force
    reduced = ReducedFourBarModel(params, r=None)
    full = reduced.full
    assert reduced.n_dof == full.n_dof
    motion = CrankMotion(0.0, 0.0, W200, 50.0)
    integrator = ReducedIntegrator(reduced, iteration="exponential")
    z = reduced.quasi_static_state(0.0, motion)
    for k in range(20):
        z1 = integrator.step(z, k * 1e-3, 1e-3, motion).z
        a = step_mean_crank_torque(reduced, k * 1e-3, 1e-3, z, z1, motion)
        b = step_mean_crank_torque(full, k * 1e-3, 1e-3, reduced.full_state(z), reduced.full_state(z1), motion)
        assert b == pytest.approx(a, abs=1e-7 * max(1.0, abs(a))), k
        z = z1


def test_the_condensed_linkage_takes_that_power_at_every_step_and_its_samples_do_not_alias(fmu_dir,
                                                                                          radau_torque):
    """condensation_frequency 400 Hz (the 415-540 Hz mode is among the quasi-static directions): at
    2 ms and 1 ms the mean of crank_torque_mean and that of the crank_torque samples over the second
    revolution within 1e-4 of the torque's RMS of the Radau mean of the uncondensed equations (the
    default's bound at 2 ms): no aliased power in either output, at either step."""
    mean_ref, rms = radau_torque
    for h in (2e-3, 1e-3):
        n = round(PERIOD / h)
        run = constant_speed_run(fmu_dir, W200, 2.0 * PERIOD, h,
                                 parameters={"linkage.condensation_frequency": 400.0})
        for name in ("linkage.crank_torque_mean", "linkage.crank_torque"):
            mean = float(np.mean(run[name][n + 1:2 * n + 1]))
            assert abs(mean - mean_ref) <= 1e-4 * rms, (h, name, mean, mean_ref)
