"""Periodic steady state by shooting and Floquet stability (linkdamp.periodic).

References independent of the code under test: an LTP system built around a
chosen periodic solution; the Mathieu equation's first instability tongue
(perturbation expansion) and its monodromy from scipy's solve_ivp; Liouville's
formula det(Phi_T) = exp(-int tr C / M); time marching with the project's
integrator (a different code path: balancing, increment form, pass iteration);
rigid-body kinetostatics of the four-bar and the Euler load pi^2 E I / L^2.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from linkdamp.fourbar import FourBarModel, FourBarParameters
from linkdamp.integrator import ExponentialIntegrator
from linkdamp.kinematics import CrankMotion
from linkdamp.periodic import (classify_multiplier, euler_load, fourbar_steady_state,
                               periodic_orbit)


class OneDof:
    """x'' + c x' + k(t) x = p(t), period 2 pi / nu."""

    n_dof = 1
    state_dependent = False

    def __init__(self, k, c=0.0, p=lambda t: 0.0):
        self.k, self.c, self.p = k, c, p

    def matrices(self, t, u, udot):
        return np.eye(1), np.array([[self.c]]), np.array([[self.k(t)]]), np.array([self.p(t)])


def mathieu(delta, eps, c=0.0):
    return OneDof(lambda t: delta + eps * math.cos(t), c)


def test_ltp_system_with_known_periodic_solution_second_order_in_dt():
    # x* = sin 2t + 0.3 cos t solves x'' + c x' + k(t) x = p(t) with p built from it.
    k = lambda t: 3.0 * (1.0 + 0.4 * math.cos(t))
    c = 0.05
    xs = lambda t: math.sin(2 * t) + 0.3 * math.cos(t)
    vs = lambda t: 2 * math.cos(2 * t) - 0.3 * math.sin(t)
    acc = lambda t: -4 * math.sin(2 * t) - 0.3 * math.cos(t)
    sys_ = OneDof(k, c, lambda t: acc(t) + c * vs(t) + k(t) * xs(t))
    errs = []
    for n in (100, 200, 400):
        orb = periodic_orbit(sys_, 2 * math.pi, n)
        exact = np.array([[xs(t), vs(t)] for t in orb.times])
        errs.append(float(np.max(np.abs(orb.states - exact))))
        assert orb.closure < 1e-10
    assert errs[-1] < 1e-3
    # midpoint freezing is second order: halving dt quarters the error
    assert 3.5 < errs[0] / errs[1] < 4.5 and 3.5 < errs[1] / errs[2] < 4.5


def _solve_ivp_monodromy(delta, eps, c):
    def f(t, y):
        x, v = y[:2], y[2:]
        return np.concatenate((v, -c * v - (delta + eps * math.cos(t)) * x))
    sol = solve_ivp(f, (0, 2 * math.pi), [1, 0, 0, 1], rtol=1e-11, atol=1e-12, method="DOP853")
    y = sol.y[:, -1]
    return np.array([[y[0], y[1]], [y[2], y[3]]])


@pytest.mark.parametrize("delta,eps,c", [(0.25, 0.1, 0.0), (0.6, 0.3, 0.02), (1.0, 0.2, 0.01)])
def test_mathieu_monodromy_against_solve_ivp_and_liouville(delta, eps, c):
    orb = periodic_orbit(mathieu(delta, eps, c), 2 * math.pi, 400)
    ref = _solve_ivp_monodromy(delta, eps, c)
    assert np.max(np.abs(orb.monodromy - ref)) < 2e-4 * max(1.0, np.max(np.abs(ref)))
    # Liouville: det Phi_T = exp(-c T)
    assert np.linalg.det(orb.monodromy) == pytest.approx(math.exp(-c * 2 * math.pi), rel=1e-10)


def _tongue_edge(eps, lo, hi, n=200):
    """Bisect the stability boundary of the undamped Mathieu equation between delta lo (one side) and hi."""
    s_lo = periodic_orbit(mathieu(lo, eps), 2 * math.pi, n).max_multiplier > 1 + 1e-9
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if (periodic_orbit(mathieu(mid, eps), 2 * math.pi, n).max_multiplier > 1 + 1e-9) == s_lo:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def test_mathieu_first_tongue():
    eps = 0.1
    # inside the tongue: a real negative multiplier (period doubling), growth > 1
    orb = periodic_orbit(mathieu(0.25, eps), 2 * math.pi, 200)
    assert orb.max_multiplier > 1.05 and classify_multiplier(orb.multipliers[0]) == "period-doubling"
    # outside: on the unit circle (undamped, stable)
    assert periodic_orbit(mathieu(0.4, eps), 2 * math.pi, 200).max_multiplier == pytest.approx(1.0, abs=1e-9)
    # boundaries delta = 1/4 -+ eps/2 - eps^2/8 (+- eps^3/32): perturbation theory
    low = _tongue_edge(eps, 0.15, 0.25)
    high = _tongue_edge(eps, 0.25, 0.35)
    assert low == pytest.approx(0.25 - eps / 2 - eps ** 2 / 8, abs=1e-4)
    assert high == pytest.approx(0.25 + eps / 2 - eps ** 2 / 8, abs=1e-4)


# ------------------------------------------------------------------ four-bar
def _motion(rpm):
    return CrankMotion(0.0, 0.0, rpm * math.pi / 30, 0.0)


def _march(model, z0, rpm, n_rev, steps_per_rev):
    omega = rpm * math.pi / 30
    dt = 2 * math.pi / omega / steps_per_rev
    integ = ExponentialIntegrator(model, tol=1e-11, max_passes=40)
    motion = _motion(rpm)
    res = integ.march(z0, dt, n_rev * steps_per_rev, lambda t, z: model.outputs(t, z, motion),
                      return_states=True, inputs=motion)
    return res


def test_shooting_against_long_time_marching():
    # Heavier damping of both links so that marching from the quasi-static state
    # settles within 12 revolutions (|mu| ~ 0.7 per revolution).
    p = FourBarParameters(damping_model=0, linear_loss_factor=0.03, coupler_loss_factor=0.03)
    model = FourBarModel(p)
    n = 180
    ss = fourbar_steady_state(model, 400.0, n, keep_orbit=True)
    assert ss.stable and ss.max_multiplier < 0.75
    res = _march(model, model.quasi_static_state(0.0, _motion(400.0)), 400.0, 12, n)
    for key, p2p in (("coupler_mid_strain", ss.p2p_coupler), ("rocker_mid_strain", ss.p2p_rocker)):
        last = res[key][-n - 1:-1]
        assert np.max(np.abs(last - ss.outputs[key])) <= 0.005 * np.max(np.abs(ss.outputs[key]))
        assert np.ptp(last) == pytest.approx(p2p, rel=0.005)
    # the deviation decays as predicted by the monodromy: z(kT) - z* = Phi^k (z(0) - z*)
    z_star = ss.orbit.states[0]
    e0 = res["z"][0] - z_star
    pred = np.linalg.matrix_power(ss.orbit.monodromy, 3) @ e0
    assert np.max(np.abs(res["z"][3 * n] - z_star - pred)) < 1e-6 * np.max(np.abs(z_star))


def test_nonlinear_periodic_orbit_is_a_fixed_point_of_time_marching():
    # Parabolic damping, amplitude reading, 400 rpm (near resonance, rocker strains in Table 1's range):
    # the damping is frozen along the orbit and iterated; marching the real nonlinear
    # integrator from that state for 3 revolutions must stay on it.
    model = FourBarModel(FourBarParameters(damping_model=1))
    n = 180
    ss = fourbar_steady_state(model, 400.0, n, keep_orbit=True, tol=1e-10)
    assert ss.stable and ss.converged and ss.iterations >= 2
    res = _march(model, ss.orbit.states[0], 400.0, 3, n)
    for key in ("coupler_mid_strain", "rocker_mid_strain"):
        last = res[key][-n - 1:-1]
        assert np.max(np.abs(last - ss.outputs[key])) <= 1e-4 * np.max(np.abs(ss.outputs[key]))


def test_growth_rate_at_an_unstable_speed_is_ln_mu_per_revolution():
    model = FourBarModel(FourBarParameters(damping_model=0))
    n = 180
    ss = fourbar_steady_state(model, 450.0, n, keep_orbit=True)
    assert not ss.stable and math.isnan(ss.p2p_coupler)
    mu = ss.orbit.multipliers
    assert abs(mu[1]) < 0.5 * abs(mu[0])            # one dominant unstable multiplier
    z_star = ss.orbit.states[0]
    res = _march(model, model.quasi_static_state(0.0, _motion(450.0)), 450.0, 5, n)
    dev = [np.linalg.norm(res["z"][k * n] - z_star) for k in range(6)]
    rate = math.log(dev[5] / dev[3]) / 2
    assert rate == pytest.approx(math.log(abs(mu[0])), rel=0.02)


def _rigid_coupler_compression(params, rpm, n_theta=720, n_s=41):
    """Largest compressive axial force in the coupler [N] by rigid-body kinetostatics (uniform rods)."""
    g = params.geometry()
    w = rpm * math.pi / 30
    b, c = params.coupler_length, params.rocker_length
    m_c = params.coupler_density * params.link_width * params.coupler_height * b
    m_r = params.rocker_density * params.link_width * params.rocker_height * c
    m_b = params.lumped_mass
    D = np.array([params.frame_length, 0.0])
    cross = lambda r, f: r[0] * f[1] - r[1] * f[0]
    worst = 0.0
    for th in np.linspace(0, 2 * math.pi, n_theta, endpoint=False):
        k = g.state(th, w, 0.0)
        e3 = np.array([math.cos(k["phi3"]), math.sin(k["phi3"])])
        r_db, r_ab = k["B"] - D, k["B"] - k["A"]
        # F: force on the coupler at B. Rocker + mass about D, coupler about A.
        rhs1 = -(m_r * c * c / 3) * k["a4"] - m_b * cross(r_db, k["aB"])
        rhs2 = m_c * b / 2 * cross(e3, k["aA"]) + m_c * b * b / 3 * k["a3"]
        A = np.array([[-r_db[1], r_db[0]], [-r_ab[1], r_ab[0]]])
        F = np.linalg.solve(A, [rhs1, rhs2])
        s = np.linspace(0, b, n_s)
        rho = m_c / b
        N = F @ e3 - rho * ((k["aA"] @ e3) * (b - s) - k["w3"] ** 2 * (b * b - s * s) / 2)
        worst = max(worst, -float(np.min(N)))
    return worst


def test_buckling_speed_against_euler_load_of_the_coupler():
    p = FourBarParameters(damping_model=0)
    pe = euler_load(p.coupler_youngs_modulus, p.link_width, p.coupler_height, p.coupler_length)
    assert pe == pytest.approx(126.6, abs=0.5)
    n_c200 = _rigid_coupler_compression(p, 200.0)
    model = FourBarModel(p)
    n = 180
    ss = fourbar_steady_state(model, 200.0, n)
    assert ss.max_compression_coupler == pytest.approx(n_c200, rel=0.03)  # FE elastic vs rigid kinetostatics
    rpm_euler = 200.0 * math.sqrt(pe / n_c200)      # compression grows with the square of the speed
    lo, hi = 300.0, 600.0
    assert fourbar_steady_state(model, lo, n).stable and not fourbar_steady_state(model, hi, n).stable
    while hi - lo > 2.0:
        mid = 0.5 * (lo + hi)
        if fourbar_steady_state(model, mid, n).stable:
            lo = mid
        else:
            hi = mid
    onset = 0.5 * (lo + hi)
    assert onset == pytest.approx(rpm_euler, rel=0.04)
    above = fourbar_steady_state(model, 1.15 * rpm_euler, n)
    assert not above.stable and above.mode_link == "coupler"
    # the paper's classic KED (no geometric stiffness) does not see it
    ked = FourBarModel(FourBarParameters(damping_model=0, axial_force_stiffening=False))
    assert fourbar_steady_state(ked, 1.4 * rpm_euler, n).stable
