"""Reduced (Ritz) four-bar model (linkdamp.fourbar.reduced) against the full KED model it projects."""
import math

import numpy as np
import pytest

from linkdamp.fourbar import Divergence, FourBarModel, FourBarParameters
from linkdamp.fourbar.reduced import DEFAULT_BASIS_SIZE, ReducedFourBarModel, ritz_basis
from linkdamp.kinematics import CrankMotion
from linkdamp.periodic import rocker_strain_amplitude

W200 = 200.0 * 2.0 * math.pi / 60.0
REV = 2.0 * math.pi / W200


def steady(run, key):
    return run[key][run["time"] >= REV - 1e-12]


@pytest.mark.parametrize("kw, axial_force", [({}, "kinetostatic"), ({"damping_reading": 1}, "elastic"),
                                             ({"damping_model": 0}, "kinetostatic"),
                                             ({"axial_force_stiffening": False, "elements_per_link": 3},
                                              "kinetostatic")])
def test_complete_basis_reproduces_the_full_models_matrices_and_outputs(kw, axial_force):
    """With Phi square (r = n_dof) the reduced matrices are Phi^T (M, C, K) Phi and Phi^T P of the full
    model, and every output of q is the full model's output of u = Phi q: the precomputed link
    tensors are exact, not an approximation."""
    p = FourBarParameters(**kw)
    n = 6 * p.elements_per_link
    red = ReducedFourBarModel(p, n, modes_per_angle=n, axial_force=axial_force)
    full, Phi = red.full, red.basis
    assert Phi.shape == (n, n)
    motion = CrankMotion(0.0, 1.1, 21.0, 35.0)
    rng = np.random.default_rng(3)
    for t in (0.0, 0.013, 0.2):
        q, qd = 1e-4 * rng.standard_normal(n), 1e-2 * rng.standard_normal(n)
        for a, b in zip(full.matrices(t, Phi @ q, Phi @ qd, motion), red.matrices(t, q, qd, motion)):
            proj = Phi.T @ a @ Phi if a.ndim == 2 else Phi.T @ a
            assert np.abs(proj - b).max() <= 1e-12 * np.abs(proj).max()
        z = np.concatenate((q, qd))
        of, orr = full.outputs(t, red.full_state(z), motion), red.outputs(t, z, motion)
        assert list(orr) == list(of)
        for key in of:
            assert orr[key] == pytest.approx(of[key], rel=1e-11, abs=1e-13 * abs(of["crank_torque"])), key
        theta = motion.state(t)[0]
        assert red.rocker_strain_amplitude(theta, z) == pytest.approx(
            rocker_strain_amplitude(full, theta, red.full_state(z), "instantaneous"), rel=1e-12)


def test_kinetostatic_axial_forces_interpolant_matches_the_full_solution():
    """N(theta, omega, alpha) from the trigonometric interpolant vs K_e U = P of the full model, off the
    sampling grid."""
    red = ReducedFourBarModel()
    full = red.full
    for theta, w, al in ((0.31, 21.0, 35.0), (2.9, 45.0, -800.0), (5.77, 10.0, 0.0)):
        exact = np.concatenate(full._kinetostatic_axial(full._build_load((theta, w, al))))
        assert np.abs(red._kinetostatic_axial(theta, w, al) - exact).max() < 1e-9 * np.abs(exact).max()


def test_basis_is_mass_orthonormal_and_spans_the_quasi_static_deflections():
    """Phi^T M_mean Phi = I; the quasi-static deflection K_e^-1 P at an angle between the sampled ones
    lies in the span (its reduced solution equals the full one), with the statics first in the basis."""
    p = FourBarParameters(axial_force_stiffening=False)          # K = K_e: the statics' own stiffness
    m = FourBarModel(p)
    Phi = ritz_basis(m, DEFAULT_BASIS_SIZE)
    m_mean = sum(m._build_config(t).M for t in 2 * np.pi * np.arange(8) / 8) / 8
    assert np.abs(Phi.T @ m_mean @ Phi - np.eye(Phi.shape[1])).max() < 1e-10
    red = ReducedFourBarModel(p, r=12)     # the static deflections alone (12 of them independent)
    motion = CrankMotion(0.0, 0.123, W200, 57.0)
    u_full = m.quasi_static_state(0.0, motion, corrections=0)[:m.n_dof]
    u_red = red.full_state(red.quasi_static_state(0.0, motion, corrections=0))[:m.n_dof]
    assert np.abs(u_red - u_full).max() < 1e-6 * np.abs(u_full).max()


@pytest.fixture(scope="module")
def refined():
    """The paper's algorithm, full model, dt 0.5 ms: two revolutions at 200 rpm from the quasi-static start."""
    return FourBarModel().simulate(2 * REV, 5e-4)


def test_default_basis_within_one_percent_of_the_refined_papers_solution(refined):
    """DEFAULT_BASIS_SIZE at the FMU's default step and iteration (2 ms, fast): peak |mid strain| and
    crank torque of the second revolution within 1 % of the refined full solution (the paper's
    iteration at 0.5 ms), rocker 2.0 mm. (The choice of 16 itself: test_error_falls_as_the_basis_grows.)"""
    from linkdamp_fmi.tables import ELASTIC_LINKAGE, ITERATION_SCHEMES

    d = ELASTIC_LINKAGE.defaults()          # the FMU's defaults: this basis, its step and iteration
    assert d["reduced_basis_size"] == DEFAULT_BASIS_SIZE and d["internal_step"] == 2e-3
    assert ITERATION_SCHEMES[d["iteration_scheme"]] == "forcing" and d["iteration_tolerance"] == 1e-8
    run = ReducedFourBarModel().simulate(2 * REV, 2e-3, tol=1e-8, iteration="forcing")
    assert run["converged"].all()
    for key in ("coupler_mid_strain", "rocker_mid_strain", "crank_torque"):
        ref = np.abs(steady(refined, key)).max()
        assert np.abs(steady(run, key)).max() == pytest.approx(ref, rel=0.01), key


def test_error_falls_as_the_basis_grows():
    """Peak-to-peak of the second revolution, rocker 1.5 mm (the hardest case), against the full
    model at the same step: the error falls with r, the complete basis reproduces the full model;
    the default 16 is the first size within 0.1 % (14 is not)."""
    p = FourBarParameters(rocker_height=0.0015)
    full = FourBarModel(p).simulate(2 * REV, 1e-3, iteration="forcing")
    ref = {k: np.ptp(steady(full, k)) for k in ("coupler_mid_strain", "rocker_mid_strain")}
    errors = []
    for r in (12, 14, 16, 24):
        run = ReducedFourBarModel(p, r, modes_per_angle=24 if r == 24 else 4, condense_above=None).simulate(
            2 * REV, 1e-3, iteration="forcing")
        errors.append(max(abs(np.ptp(steady(run, k)) / ref[k] - 1.0) for k in ref))
    assert errors[0] > errors[1] > errors[2] > errors[3]
    assert errors[0] > 0.01 and errors[1] > 0.001 > errors[2]   # r = 12 misses 1 %, 14 misses 0.1 %
    assert DEFAULT_BASIS_SIZE == 16
    assert errors[3] < 1e-7


@pytest.mark.parametrize("height", [0.0015, 0.002, 0.0025])
def test_steady_peak_to_peak_of_the_readme_table(height):
    """The README's "Four-bar at 200 rpm" quantities (peak-to-peak mid strains, linear and parabolic
    damping) of the default reduced model within 1 % of the full model's at the same step."""
    for model in (0, 1):
        p = FourBarParameters(rocker_height=height, damping_model=model)
        full = FourBarModel(p).simulate(2 * REV, 1e-3, iteration="forcing")
        red = ReducedFourBarModel(p).simulate(2 * REV, 1e-3, iteration="forcing")
        for key in ("coupler_mid_strain", "rocker_mid_strain"):
            assert np.ptp(steady(red, key)) == pytest.approx(np.ptp(steady(full, key)), rel=0.01), (model, key)


def test_divergence_above_the_stability_boundary_as_the_full_model():
    """450 rpm, linear damping: the reduced model diverges like the full one and names the coupler's
    compressive force against its Euler load."""
    m = ReducedFourBarModel(FourBarParameters(damping_model=0))
    with pytest.raises(Divergence, match=r"coupler's largest compressive axial force 1\d\d.\d N against its "
                                         r"Euler load pi\^2 E I / L\^2 = 126.6 N \(above it: the link buckles\)"):
        m.simulate(0.5, 1e-3, 450.0 * math.pi / 30.0)


@pytest.mark.parametrize("kw, message", [({"r": 0}, r"the basis size r must be an integer >= 1 \(capped at the "
                                                    r"basis rank\), got 0"),
                                         ({"r": 4.0}, r"the basis size r must be an integer >= 1.*got 4.0"),
                                         ({"angles": 0}, r"angles must be an integer >= 1, got 0"),
                                         ({"modes_per_angle": -1}, r"modes_per_angle must be an integer in 0..24")])
def test_bad_basis_arguments_raise_naming_them(kw, message):
    with pytest.raises(ValueError, match=message):
        ReducedFourBarModel(**kw)


@pytest.mark.parametrize("iteration", ["exponential", "forcing"])
def test_reduced_integrator_takes_the_steps_of_the_exponential_integrator(iteration):
    """ReducedIntegrator (the specialised step) against ExponentialIntegrator on the reduced model: the
    same passes, states within rounding (1e-12 of their size), over 50 steps of a crank-speed ramp."""
    from linkdamp.fourbar.reduced import ReducedIntegrator
    from linkdamp.integrator import ExponentialIntegrator

    m = ReducedFourBarModel(FourBarParameters(damping_reading=1), condense_above=None)   # the step of all r
    lean, ref = ReducedIntegrator(m, iteration=iteration), ExponentialIntegrator(m, iteration=iteration)
    motion = CrankMotion(0.0, 0.4, 10.0, 300.0)
    z = m.quasi_static_state(0.0, motion)
    for k in range(50):
        a, b = lean.step(z, k * 2e-3, 2e-3, motion), ref.step(z, k * 2e-3, 2e-3, motion)
        assert a.converged and b.converged and a.passes == b.passes
        assert np.abs(a.z - b.z).max() <= 1e-12 * np.abs(b.z).max()
        z = b.z


def test_stability_boundary_the_floquet_multipliers_of_the_full_model():
    """The sweep's boundary (2.0 mm, parabolic law: coupler period doubling between 430 and 440 rpm)
    from the default reduced model: its largest |Floquet multiplier| of the 200 rpm orbit and
    of 440 rpm equal the full model's (shooting over one revolution, 180 steps)."""
    from linkdamp.periodic import _Driven, periodic_orbit

    for rpm, stable in ((200.0, True), (440.0, False)):
        w = rpm * math.pi / 30.0
        mu = []
        for m in (FourBarModel(), ReducedFourBarModel()):
            m.cache_size = 400
            orb = periodic_orbit(_Driven(m, CrankMotion(0.0, 0.0, w, 0.0)), 2 * math.pi / w, 180)
            mu.append(abs(complex(orb.multipliers[0])))
        assert (mu[0] < 1.0) is stable and (mu[1] < 1.0) is stable
        assert mu[1] == pytest.approx(mu[0], rel=1e-5), (rpm, mu)


@pytest.mark.parametrize("damping_model, bound", [(0, 1e-13), (1, 1e-9)], ids=["constant-loss", "parabolic"])
def test_the_step_mean_torque_takes_the_steps_mean_acceleration(damping_model, bound):
    """step_mean_crank_torque's mean term evaluates the torque at the mean state with q'' = Δq'/h, the mean
    acceleration (∫ q'' = Δq'), not with q'' solved from the equation of motion at that state: the two
    differ only where the damping depends on the state (C of the mean end state in the moments against C
    of the mean state (∫q/h, Δq/h) in the solve). Along the ramp at 1 ms (the FMU's default model, r = 16
    condensed above 1 kHz, compiled step): with a constant loss factor the same to rounding (within 1e-13
    of the torque's largest magnitude; measured 2e-16), with the parabolic law within 1e-9 of it (measured
    2.3e-11: the damping's state dependence times the step's velocity); the compiled step mean equals the
    Python one."""
    from linkdamp.fourbar.outputs import _step_mean_crank_torque, step_mean_crank_torque
    from linkdamp.fourbar.reduced import DEFAULT_CONDENSATION, ReducedIntegrator

    params = FourBarParameters(damping_model=damping_model)
    model = ReducedFourBarModel(params, condense_above=DEFAULT_CONDENSATION)
    python = ReducedFourBarModel(params, condense_above=DEFAULT_CONDENSATION, kernel=False)
    integrator = ReducedIntegrator(model, iteration="forcing")
    r, h = model.n_dof, 1e-3
    z = model.quasi_static_state(0.0, CrankMotion(0.0, 0.0, 0.0, 0.0))
    theta, prev, diffs, torques = 0.0, None, [], []
    for k in range(300):
        t = k * h
        s = min(t / 0.3, 1.0)
        w = W200 * s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)
        motion = CrankMotion(t, theta, w, 0.0 if prev is None else (w - prev) / h)
        z1 = integrator.step(z, t, h, motion).z
        mean = step_mean_crank_torque(model, t, h, z, z1, motion)
        assert mean == pytest.approx(_step_mean_crank_torque(python, t, h, z, z1, motion), rel=1e-11, abs=1e-12)
        # the mean state and its term both ways
        zm = 0.5 * (z + z1)
        M, C, K, p = python.matrices(t + 0.5 * h, zm[:r], zm[r:], motion)
        dq, dv = z1[:r] - z[:r], z1[r:] - z[r:]
        state = np.concatenate((np.linalg.solve(K, p * h - M @ dv - C @ dq) / h, dq / h))
        solved = python.outputs(t + 0.5 * h, state, motion)["crank_torque"]
        diffs.append(solved - python.crank_torque_at(t + 0.5 * h, state, dv / h, motion))
        torques.append(mean)
        z, theta, prev = z1, theta + w * h + 0.5 * motion.alpha * h * h, w
    assert np.max(np.abs(diffs)) <= bound * np.max(np.abs(torques)), (np.max(np.abs(diffs)), np.max(np.abs(torques)))
