"""The reduced cantilever (Ritz basis: static tip-load deflection + lowest bending modes) against the
full frame-element model and beam theory: modes, static strain of Table 1, convergence with the basis
size, and the exact step of its exponential for a constant loss factor."""
import math

import numpy as np
import pytest
import scipy.linalg

from linkdamp.cantilever import (DEFAULT_RITZ_VECTORS, CantileverModel, CantileverParameters,
                                 ReducedCantilever, ReducedStepper)
from linkdamp.integrator import ExponentialIntegrator
from test_cantilever import TABLE1, euler_bernoulli_frequencies, first_mode_envelope, refined_release

P = CantileverParameters()


def full_bending_frequencies(full, k):
    """Lowest k bending frequencies of the full model [Hz] (its axial modes left out)."""
    lam, vec = scipy.linalg.eigh(full.K, full.M)
    bending = np.sum(vec[0::3] ** 2, axis=0) < 0.5 * np.sum(vec ** 2, axis=0)
    return np.sqrt(lam[bending][:k]) / (2 * math.pi)


def test_the_reduced_modes_are_the_full_models_and_euler_bernoulli():
    """The r - 1 modes in the basis are eigenvectors of the full model: the reduced model has their
    frequencies exactly (Rayleigh-Ritz), within the mesh's error of Euler-Bernoulli, from above; the
    r-th Ritz value (the static shape's remainder) lies above the r-th bending frequency."""
    full = CantileverModel()
    r = 5
    red = ReducedCantilever(full, r)
    f_red, f_full = red.natural_frequencies(), full_bending_frequencies(full, r)
    assert np.allclose(f_red[:r - 1], f_full[:r - 1], rtol=1e-9, atol=0)
    assert f_red[r - 1] > f_full[r - 1]
    err = f_red[:3] / euler_bernoulli_frequencies(3) - 1
    assert np.all((err > 0) & (err < 5e-3)), err
    assert np.allclose(red.M, np.eye(r), rtol=0, atol=1e-8)    # M-orthonormal Ritz vectors
    assert np.allclose(red.K, np.diag(np.diag(red.K)), rtol=0, atol=1e-9 * red.K.max())


@pytest.mark.parametrize("r", [1, DEFAULT_RITZ_VECTORS])
@pytest.mark.parametrize("load, strain", TABLE1)
def test_reduced_static_root_strain_matches_table1(r, load, strain):
    """The static shape is in the basis: Table 1's root strain to its 4 digits and P L^3/(3 E I)."""
    red = ReducedCantilever(CantileverModel(), r)
    z = red.static_state(load)
    assert round(abs(red.root_strain(z)) * 1e3, 4) == strain and red.root_strain(z) < 0
    delta = load * P.length ** 3 / (3 * P.youngs_modulus * P.inertia)
    assert math.isclose(red.tip_displacement(z), delta, rel_tol=1e-12)
    z_full = CantileverModel().static_state(load)
    assert np.abs(red.full_state(z) - z_full).max() <= 1e-12 * np.abs(z_full).max()


@pytest.mark.background.with_args(refined_release, damping_model=P.damping_model, dt=2.5e-4)
def test_convergence_with_the_basis_size(background):
    """Release from 1.6 N, parabolic law, reduced against full with the same step and the paper's
    iteration on both: the first-mode envelope over 0.3 s and the root strain of the transient (the
    higher modes the release excites) converge as the basis grows. The full run is the first 0.3 s of
    test_cantilever's refined reference (the same model, step and iteration)."""
    from linkdamp_fmi.tables import DAMPED_CANTILEVER

    full = CantileverModel()
    assert DAMPED_CANTILEVER.defaults()["elements"] == P.elements      # refined_release's model is `full`
    dt, t_end = 2.5e-4, 0.3
    ref = background(refined_release)
    n = round(t_end / dt) + 1
    assert ref["time"][n - 1] == pytest.approx(t_end, abs=1e-12)
    ref_strain = ref["root_strain"][:n]
    env_ref, peak = first_mode_envelope(full, ref["z"][:n]), np.abs(ref_strain).max()
    env_err, strain_err = [], []
    for r in (1, 2, 3, 6, 8):
        red = ReducedCantilever(full, r)
        out = red.simulate(t_end, dt, 1.6, iteration="exponential", return_states=True)
        env = first_mode_envelope(full, np.array([red.full_state(z) for z in out["z"]]))
        env_err.append(np.abs(env / env_ref - 1).max())
        strain_err.append(np.abs(out["root_strain"] - ref_strain).max() / peak)
    # measured: envelope 1.5e-2, 3.5e-4, 1.6e-5, 1.3e-7, 1.0e-8; strain 1.26, 0.175, 0.058, 2.5e-3, 9.5e-5
    assert np.all(np.diff(env_err) < 0) and env_err[0] > 1e-2 and env_err[-1] < 1e-6, env_err
    assert np.all(np.diff(strain_err) < 0) and strain_err[0] > 0.1 and strain_err[-1] < 5e-4, strain_err


def test_constant_loss_factor_step_is_the_exact_modal_solution():
    """Linear damping is stiffness-proportional (C = eta/omega K): each Ritz coordinate is a damped
    oscillator with zeta_k = eta omega_k / (2 omega), and the stepper's exponential solves it exactly
    at any step (here 5 ms, half a period of the first mode)."""
    eta = 0.01
    full = CantileverModel(CantileverParameters(damping_model=0, linear_loss_factor=eta))
    red = ReducedCantilever(full, 4)
    stepper = ReducedStepper(red)
    z0 = red.static_state(1.6)
    w = np.sqrt(np.diag(red.K))
    zeta = eta * w / (2 * full.omega)
    wd = w * np.sqrt(1 - zeta ** 2)
    z, dt = z0, 5e-3
    for k in range(1, 41):
        z = stepper.step(z, (k - 1) * dt, dt, 0.0).z
        t = k * dt
        q = z0[:4] * np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta * w / wd * np.sin(wd * t))
        assert np.allclose(z[:4], q, rtol=0, atol=1e-10 * np.abs(z0).max()), k


def test_the_chord_stepper_reaches_the_papers_iteration_on_the_reduced_model():
    """With Sec. 4's chord midpoint, one exponential (the damping at zero strain) with the
    strain-dependent rest in the load against the paper's iteration (an exponential per pass) on the
    same reduced equations: the same fixed point to O(dt^2 (C - C0)), for the identified law (the
    steepest) over 0.1 s at 1 ms."""
    red = ReducedCantilever(CantileverModel(CantileverParameters(damping_model=3)), DEFAULT_RITZ_VECTORS)
    fast = red.simulate(0.1, 1e-3, 1.6, tol=1e-9, midpoint="chord")
    paper = red.simulate(0.1, 1e-3, 1.6, tol=1e-9, iteration="exponential")
    assert fast["converged"].all() and paper["converged"].all()
    peak = np.abs(paper["root_strain"]).max()
    assert np.abs(fast["root_strain"] - paper["root_strain"]).max() <= 1e-3 * peak


def test_the_half_step_midpoint_reads_the_amplitude_on_the_orbit():
    """A free first-mode vibration (no higher modes), identified law, amplitude reading: the
    amplitude of Eq. (9) at the half-step estimate is the orbit's (to the decay over dt/2), at the
    chord's midpoint cos(omega dt / 2) of it (0.35 at 4 ms). Over 0.2 s at 4 ms (2.6 steps per
    period) the half-step decay is within 0.15 % of the refined one (measured 0.09 %), the chord's
    error more than twice that (measured 0.23 %)."""
    full = CantileverModel(CantileverParameters(damping_model=3))
    red = ReducedCantilever(full, 3)
    lam, vec = scipy.linalg.eigh(red.K, red.M, subset_by_index=[0, 0])
    w1 = math.sqrt(lam[0])
    z0 = np.concatenate((vec[:, 0], np.zeros(3)))
    z0 *= 3e-4 / np.abs(red.gauss_strain(z0[:3], z0[3:])).max()    # root strain amplitude 3e-4

    def amplitude(z):
        return np.hypot(vec[:, 0] @ red.M @ z[:3], vec[:, 0] @ red.M @ z[3:] / w1)

    def decay(dt, midpoint, t_end=0.2):
        stepper, z = ReducedStepper(red, midpoint=midpoint), z0
        for k in range(round(t_end / dt)):
            step = stepper.step(z, k * dt, dt, 0.0)
            assert step.converged
            z = step.z
        return amplitude(z) / amplitude(z0)

    ref = decay(2.5e-4, "half-step")
    assert ref < 0.9                                             # it decays
    half, chord = abs(decay(4e-3, "half-step") / ref - 1), abs(decay(4e-3, "chord") / ref - 1)
    assert half < 1.5e-3 and chord > 2 * half, (half, chord)


def test_ritz_vectors_is_range_checked():
    full = CantileverModel(CantileverParameters(elements=4))
    for bad in (0, 9, 2.0, True):
        with pytest.raises(ValueError, match=r"ritz_vectors must be an integer in 1\.\.8 .*got"):
            ReducedCantilever(full, bad)
