"""The specimen of Sec. 6.1: Euler-Bernoulli frequencies, convergence order, Table 1 root strains."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from linkdamp.cantilever import CantileverModel, CantileverParameters

P = CantileverParameters()


def euler_bernoulli_frequencies(n=3):
    """Clamped-free beam: cos(bL) cosh(bL) = -1, f = (bL)^2 / (2 pi) sqrt(E I / (rho A L^4)) [Hz]."""
    roots = [brentq(lambda x: math.cos(x) * math.cosh(x) + 1.0, (k - 1) * math.pi, k * math.pi,
                    xtol=1e-15, rtol=1e-15) for k in range(1, n + 1)]
    scale = math.sqrt(P.youngs_modulus * P.inertia / (P.density * P.area * P.length**4)) / (2 * math.pi)
    return np.array(roots) ** 2 * scale


def test_euler_bernoulli_reference_values():
    assert np.allclose(euler_bernoulli_frequencies(), [96.64, 605.6, 1695.8], rtol=1e-4)


def test_first_three_frequencies_within_half_percent():
    f = CantileverModel().natural_frequencies(3)
    err = f / euler_bernoulli_frequencies() - 1
    assert np.all(np.abs(err) < 0.005), err            # measured 1e-6, 3e-5, 2.6e-4 (10 elements)
    assert np.all(err > 0)                             # consistent mass, conforming: upper bounds


def test_frequency_convergence_order():
    """Cubic Hermite (p = 3) on the 4th-order beam operator, consistent mass: eigenvalue error
    O(h^(2(p + 1 - 2))) = O(h^4). Fitted over 6..24 elements (asymptotic, above round-off) the
    slopes are 3.99, 3.96, 3.92 for modes 1-3; the band [3.8, 4.2] admits the pre-asymptotic
    drift of mode 3 and nothing of order 3 or 5."""
    ns = np.array([6, 8, 12, 16, 24])
    errs = np.array([CantileverModel(CantileverParameters(elements=int(n), damping_model=0))
                     .natural_frequencies(3) for n in ns]) / euler_bernoulli_frequencies() - 1
    for mode in range(3):
        slope = np.polyfit(np.log(P.length / ns), np.log(errs[:, mode]), 1)[0]
        assert 3.8 < slope < 4.2, (mode, slope)


# Table 1, strain column [1e-3] for loads 0.8 ... 1.6 N.
TABLE1 = [(0.8, 0.1809), (1.0, 0.2261), (1.2, 0.2713), (1.4, 0.3165), (1.6, 0.3617)]


@pytest.mark.parametrize("load, strain", TABLE1)
def test_static_root_strain_matches_table1(load, strain):
    model = CantileverModel()
    z = model.static_state(load)
    eps = model.root_strain(z)
    assert eps < 0                                     # +y tip force compresses the +y surface at the root
    assert round(abs(eps) * 1e3, 4) == strain
    # Hermite elements are exact for a tip load: deflection P L^3 / (3 E I), energy P delta / 2
    delta = load * P.length**3 / (3 * P.youngs_modulus * P.inertia)
    assert math.isclose(model.tip_displacement(z), delta, rel_tol=1e-12)
    assert math.isclose(model.strain_energy(z), 0.5 * load * delta, rel_tol=1e-12)
    assert np.all(z[model.n_dof:] == 0)


def test_parameter_validation_messages():
    with pytest.raises(ValueError, match=r"height must be > 0 \[m\], got -0.002"):
        CantileverParameters(height=-0.002)
    with pytest.raises(ValueError, match=r"youngs_modulus must be > 0 \[Pa\]"):
        CantileverParameters(youngs_modulus=math.nan)
    for bad in (0, 201, 2.5):
        with pytest.raises(ValueError, match="elements must be an integer"):
            CantileverParameters(elements=bad)
    with pytest.raises(ValueError, match="damping_model"):
        CantileverParameters(damping_model=4)
    with pytest.raises(ValueError, match="damping_reading"):
        CantileverParameters(damping_reading=2)
    with pytest.raises(ValueError, match=r"linear_loss_factor must be in \(0, 1\)"):
        CantileverParameters(linear_loss_factor=0.0)
    with pytest.raises(ValueError, match=r"omega must be > 0 \[rad/s\]"):
        CantileverParameters(omega=-1.0)


def test_model_flags_and_omega():
    for model_id in range(4):
        model = CantileverModel(CantileverParameters(damping_model=model_id))
        assert model.state_dependent == (model_id != 0)
        assert model.n_dof == 30
    model = CantileverModel()
    assert math.isclose(model.omega, 2 * math.pi * model.natural_frequencies(1)[0], rel_tol=1e-14)
    assert CantileverModel(CantileverParameters(omega=500.0)).omega == 500.0


def test_linear_damping_is_stiffness_proportional_and_rhs_consistent():
    eta = 0.003
    model = CantileverModel(CantileverParameters(damping_model=0, linear_loss_factor=eta))
    rng = np.random.default_rng(0)
    z = np.concatenate((model.static_state(1.0)[:model.n_dof], rng.normal(size=model.n_dof)))
    M, C, K, p = model.matrices(0.0, z[:30], z[30:])
    ref = eta / model.omega * K
    d = np.sqrt(np.diag(ref))                       # unit-consistent scale for mixed DOFs
    assert np.all(np.abs(C - ref) <= 1e-13 * (np.abs(ref) + np.outer(d, d)))
    ud = z[30:]
    assert math.isclose(model.damping_power(z), eta / model.omega * ud @ K @ ud, rel_tol=1e-12)
    force = lambda t: 2.0 * t
    g = np.concatenate((np.zeros(30), np.linalg.solve(M, model.load(0.5, force))))
    assert model.load(0.5, force)[-2] == 1.0
    assert np.allclose(model.rhs(0.5, z, force), model.jacobian(0.5, z, force) @ z + g, rtol=1e-10, atol=1e-8)


def test_simulate_times_from_counter():
    model = CantileverModel(CantileverParameters(damping_model=0))
    out = model.simulate(0.003, 1e-4, initial_tip_force=1.0)
    assert np.array_equal(out["time"], 1e-4 * np.arange(31))
    assert out["passes"][0] == 0 and np.all(out["passes"][1:] == 1)
    assert math.isclose(out["root_strain"][0], model.root_strain(model.static_state(1.0)))
    with pytest.raises(ValueError, match="multiple of dt"):
        model.simulate(0.00315, 1e-4, 1.0)


def test_damped_static_hold_stays_static():
    """Held at the same load, the static state is an equilibrium for every damping model.

    Round-off only: the residual K u - p of the static solve, ~1e-16 ||K|| ||u||, drives drifts of
    ~1e-11 (measured <= 1.2e-11); the state-dependent models converge in 2 passes (the
    increment form of Eq. (14) keeps the near-static pass-to-pass change at round-off)."""
    for model_id, reading in ((0, 0), (1, 0), (1, 1), (2, 0), (3, 0)):
        model = CantileverModel(CantileverParameters(damping_model=model_id, damping_reading=reading))
        out = model.simulate(0.002, 1e-4, initial_tip_force=1.2, tip_force=1.2)
        assert np.allclose(out["root_strain"], out["root_strain"][0], rtol=1e-10, atol=0)
        assert out["converged"].all() and out["passes"][1:].max() <= 2


def refined_release(damping_model, dt):
    """The full model with the FMU's default elements released from 1.6 N, 1 s at dt [s] with the
    paper's iteration: its run (time, root_strain, z, converged, ...)."""
    from linkdamp_fmi.tables import DAMPED_CANTILEVER

    model = CantileverModel(CantileverParameters(elements=DAMPED_CANTILEVER.defaults()["elements"],
                                                 damping_model=damping_model))
    return model.simulate(1.0, dt, initial_tip_force=1.6, iteration="exponential", return_states=True)


def first_mode_envelope(model, z):
    """Modal amplitude sqrt(q1^2 + (q1'/w1)^2), q1 = phi1^T M u, of full states z, shape (m, 2 n_dof)."""
    from scipy.linalg import eigh

    lam, vec = eigh(model.K, model.M, subset_by_index=[0, 0])
    mphi, n = model.M @ vec[:, 0], model.n_dof
    return np.hypot(z[:, :n] @ mphi, z[:, n:] @ mphi / math.sqrt(lam[0]))


def _default_step():
    from linkdamp_fmi.tables import DAMPED_CANTILEVER

    return DAMPED_CANTILEVER.defaults()["internal_step"]


@pytest.mark.parametrize("damping_model", [1, 3])
@pytest.mark.background.with_args(refined_release, dt=_default_step() / 8)
def test_fmu_defaults_within_one_percent_of_the_refined_papers_solution(damping_model, background):
    """DampedCantilever's defaults (its table: ritz_vectors, internal_step, iteration_tolerance,
    elements and the fast iteration), release from 1.6 N with the parabolic law (the default) and the
    identified law (the steepest), against the full model at an eighth of that step with the paper's
    iteration: the decay envelope of the first mode, its modal amplitude sqrt(q1^2 + (q1'/w1)^2) with
    q1 = phi1^T M u (exact at every step, no peak picking), within 1 % over 1 s; so is the full model
    (ritz_vectors 0) with the fast iteration at half the default step (its default before)."""
    from linkdamp.cantilever import ReducedCantilever
    from linkdamp_fmi.tables import DAMPED_CANTILEVER, ITERATION_SCHEMES

    d = DAMPED_CANTILEVER.defaults()
    dt = d["internal_step"]
    assert ITERATION_SCHEMES[d["iteration_scheme"]] == "forcing" and d["ritz_vectors"] >= 1
    model = CantileverModel(CantileverParameters(elements=d["elements"], damping_model=damping_model))
    reduced = ReducedCantilever(model, d["ritz_vectors"])
    fast = reduced.simulate(1.0, dt, initial_tip_force=1.6, tol=d["iteration_tolerance"], return_states=True)
    full = model.simulate(1.0, dt / 2, initial_tip_force=1.6, tol=d["iteration_tolerance"],
                          iteration=ITERATION_SCHEMES[d["iteration_scheme"]], return_states=True)
    ref = background(refined_release)
    assert fast["converged"].all() and full["converged"].all() and ref["converged"].all()
    env_ref = first_mode_envelope(model, ref["z"])
    assert env_ref[-1] < 0.5 * env_ref[0]          # the run covers the decay, not its start only
    env_fast = first_mode_envelope(model, np.array([reduced.full_state(z) for z in fast["z"]]))
    assert np.abs(env_fast / env_ref[::8] - 1.0).max() <= 0.01
    assert np.abs(first_mode_envelope(model, full["z"]) / env_ref[::4] - 1.0).max() <= 0.01
