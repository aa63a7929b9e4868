"""KED model of the elastic crank-rocker (linkdamp.fourbar): assembly, analytic checks, convergence."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import eigh

from linkdamp.element import GAUSS_XI, fiber_strain_magnitude, frame_damping, frame_geometric_stiffness
from linkdamp.fourbar import OUTPUT_NAMES, Divergence, ElasticLink, FourBarModel, FourBarParameters
from linkdamp.fourbar.loads import OMEGA_GRID
from linkdamp.kinematics import CrankMotion

W200 = 200.0 * 2.0 * math.pi / 60.0   # 200 rpm [rad/s]
REV = 2.0 * math.pi / W200            # one revolution, 0.3 s
DT = 5e-4


def steady(run, key, t_from=REV):
    """Samples of run[key] from t_from on (the second revolution)."""
    return run[key][run["time"] >= t_from - 1e-12]


@pytest.fixture(scope="module")
def model():
    return FourBarModel()


@pytest.fixture(scope="module")
def base_run():
    """Default model (N = 4, parabolic rocker damping), 200 rpm, two revolutions."""
    return FourBarModel().simulate(2 * REV, DT)


# ------------------------------------------------------------------ interface

def test_outputs_have_exactly_the_contract_keys(model):
    motion = CrankMotion(0.0, 0.3, W200, 0.0)
    out = model.outputs(0.0, model.quasi_static_state(0.0, motion), motion)
    assert tuple(out) == OUTPUT_NAMES
    assert set(out) == {
        "coupler_mid_strain", "rocker_mid_strain", "coupler_mid_strain_axial",
        "coupler_mid_strain_bending", "rocker_mid_strain_axial", "rocker_mid_strain_bending",
        "coupler_mid_deflection", "rocker_mid_deflection", "crank_angle", "rocker_angle",
        "crank_torque"}
    assert out["crank_angle"] == 0.3
    assert out["rocker_angle"] == pytest.approx(float(model.geometry.angles(0.3)[1]), abs=1e-15)
    assert out["coupler_mid_strain"] == pytest.approx(
        out["coupler_mid_strain_axial"] + out["coupler_mid_strain_bending"], rel=1e-14)


def test_crank_motion_polynomial():
    th, w, al = CrankMotion(1.0, 0.5, 20.0, 4.0).state(1.25)
    assert th == pytest.approx(0.5 + 20.0 * 0.25 + 0.5 * 4.0 * 0.0625, rel=1e-15)
    assert w == pytest.approx(21.0, rel=1e-15) and al == 4.0
    with pytest.raises(ValueError, match="crank motion omega0 must be a finite number, got nan"):
        CrankMotion(0.0, 0.0, math.nan, 0.0)
    with pytest.raises(ValueError, match="must be a linkdamp.kinematics.CrankMotion"):
        FourBarModel().matrices(0.0, np.zeros(24), np.zeros(24), None)


@pytest.mark.parametrize("values", [(math.nan, 0.0, 0.0, 0.0), (0.0, math.inf, 0.0, 0.0), (0.0, 0.0, 0.0, -math.inf),
                                    (0.0, 0.0, True, 0.0), (0.0, "1", 0.0, 0.0)])
def test_crank_motion_refuses_whatever_is_not_a_finite_number(values):
    name = ("t0", "theta0", "omega0", "alpha")[next(i for i, v in enumerate(values) if v != 0.0)]
    with pytest.raises(ValueError, match=f"crank motion {name} must be a finite number"):
        CrankMotion(*values)


def test_crank_motion_holds_floats_whatever_numbers_it_gets():
    # large finite values whose sum overflows, integers, numpy scalars: all kept, as floats
    for values in [(1e308, 1e308, 0.0, 0.0), (1, 2, 3, 4), (np.float64(0.5), np.int64(2), 3.0, np.float32(0.25)),
                   (0.0, 1.5, 20.0, -3.0), (1e-3, -0.0, 0.0, 1e6), (-2.0, 1e300, -1e300, 5e-324)]:
        m = CrankMotion(*values)
        assert [type(x) for x in (m.t0, m.theta0, m.omega0, m.alpha)] == [float] * 4
        assert (m.t0, m.theta0, m.omega0, m.alpha) == tuple(float(v) for v in values)
        assert [math.copysign(1.0, x) for x in (m.t0, m.theta0, m.omega0, m.alpha)] == \
            [math.copysign(1.0, float(v)) for v in values]   # -0.0 kept


@pytest.mark.parametrize("field, value, message", [
    ("rocker_height", -0.002, r"rocker_height must be > 0 \[m\], got -0.002"),
    ("coupler_length", 0.0, r"coupler_length must be > 0 \[m\], got 0.0"),
    ("link_width", math.nan, r"link_width must be > 0 \[m\], got nan"),
    ("coupler_youngs_modulus", -1.0, r"coupler_youngs_modulus must be > 0 \[Pa\]"),
    ("rocker_density", 0, r"rocker_density must be > 0 \[kg/m\^3\]"),
    ("lumped_mass", -1.05, r"lumped_mass must be >= 0 \[kg\], got -1.05"),
    ("elements_per_link", 0, r"elements_per_link must be an integer in 1..50, got 0"),
    ("elements_per_link", 51, r"elements_per_link must be an integer in 1..50, got 51"),
    ("elements_per_link", 4.0, r"elements_per_link must be an integer"),
    ("damping_model", 4, r"damping_model must be an integer in \[0, 1, 2, 3\], got 4"),
    ("damping_reading", 2, r"damping_reading must be an integer in \[0, 1\], got 2"),
    ("linear_loss_factor", 1.5, r"linear_loss_factor must be in \(0, 1\)"),
    ("coupler_loss_factor", -0.001, r"coupler_loss_factor must be in \[0, 1\)"),
    ("omega", -5.0, r"omega must be None or > 0 \[rad/s\], got -5.0"),
    ("axial_force_stiffening", "yes", r"axial_force_stiffening must be True or False"),
    ("crank_length", 0.4, r"crank_length, frame_length, coupler_length, rocker_length: "
                          r"crank must be the shortest link.*crank = 0.4 m"),
    ("frame_length", 0.7, r"Grashof condition s \+ l <= p \+ q violated"),
])
def test_bad_parameters_raise_naming_them(field, value, message):
    with pytest.raises(ValueError, match=message):
        FourBarParameters(**{field: value})
    p = FourBarParameters()
    setattr(p, field, value)            # mutated later: validate() and the model catch it
    with pytest.raises(ValueError, match=message):
        p.validate()
    with pytest.raises(ValueError, match=message):
        FourBarModel(p)


def test_linear_damping_kinetostatic_model_is_ltv_and_omega_parameter():
    """Model 0 with kinetostatic axial forces: M, C, K, p depend on t only (one pass); C scales as 1/omega."""
    m = FourBarModel(FourBarParameters(damping_model=0))
    assert not m.state_dependent
    run = m.simulate(10 * DT, DT)
    assert run["passes"][1:].tolist() == [1] * 10
    motion = CrankMotion(0.0, 1.0, W200, 0.0)
    n = m.n_dof
    omega0 = m._omega(m._config(1.0))
    assert omega0 / (2 * math.pi) == pytest.approx(30.87, abs=0.01)
    c0 = m.matrices(0.0, np.zeros(n), np.zeros(n), motion)[1]
    fixed = FourBarModel(FourBarParameters(damping_model=0, omega=2 * omega0))
    assert np.allclose(fixed.matrices(0.0, np.zeros(n), np.zeros(n), motion)[1], 0.5 * c0, rtol=1e-12, atol=0)


def test_omega_is_the_first_natural_frequency_interpolated_over_the_crank_angle():
    """omega of Eq. (9): the eigenvalue at the grid angles, linear interpolation between them."""
    m = FourBarModel()
    for theta in 2 * math.pi * np.array([0, 7, 50]) / OMEGA_GRID:
        exact = 2 * math.pi * m.natural_frequencies(theta, 1)[0]
        assert m._omega(m._config(theta)) == pytest.approx(exact, rel=1e-12)
    for theta in (1.0, 2.345, 6.0, 7.5):
        exact = 2 * math.pi * m.natural_frequencies(theta, 1)[0]
        assert m._omega(m._config(theta)) == pytest.approx(exact, rel=1e-6)


# ------------------------------------------------------------------- assembly

@pytest.mark.parametrize("theta", [0.0, 1.3, 4.0])
def test_matrices_symmetric_positive_definite(model, theta):
    motion = CrankMotion(0.0, theta, W200, 0.0)
    z = model.quasi_static_state(0.0, motion)
    n = model.n_dof
    M, C, K, p = model.matrices(0.0, z[:n], z[n:], motion)
    assert M.shape == C.shape == K.shape == (24, 24) and p.shape == (24,)
    for X in (M, C, K):
        assert np.allclose(X, X.T, rtol=0, atol=1e-12 * np.abs(X).max())
    assert np.all(np.linalg.eigvalsh(M) > 0) and np.all(np.linalg.eigvalsh(C) > 0)
    assert np.all(eigh(K, M, eigvals_only=True) > 0)


def test_precomputed_damping_equals_element_assembly():
    """C of the rocker from the per-Gauss-point tensors == frame_damping of each element, assembled."""
    m = FourBarModel(FourBarParameters(coupler_loss_factor=0.0))
    motion = CrankMotion(0.0, 2.0, W200, 0.0)
    rng = np.random.default_rng(1)
    n = m.n_dof
    u, ud = 1e-4 * rng.standard_normal(n), 1e-2 * rng.standard_normal(n)
    _, C, _, _ = m.matrices(0.0, u, ud, motion)
    cfg = m._config(2.0)
    lk = m.rocker
    ul, vl = (cfg.Br @ u)[lk.elem_dofs], (cfg.Br @ ud)[lk.elem_dofs]
    omega = m._omega(cfg)
    g = m.law(fiber_strain_magnitude(ul, vl, lk.le, lk.height, omega, GAUSS_XI, "amplitude"))
    ce = frame_damping(lk.E, lk.area, lk.inertia, lk.le, omega, g)         # (N, 6, 6)
    c_link = np.zeros((lk.n, lk.n))
    for e in range(lk.n_el):
        c_link[np.ix_(lk.elem_dofs[e], lk.elem_dofs[e])] += ce[e]
    assert np.allclose(C, cfg.Br.T @ c_link @ cfg.Br, rtol=1e-12, atol=0)
    assert np.allclose(frame_geometric_stiffness(37.0, 0.1), 37.0 * frame_geometric_stiffness(1.0, 0.1))


@pytest.mark.parametrize("ratio", [-0.5, 0.0, 0.5])
def test_pinned_link_bending_frequency_under_axial_force(ratio):
    """f^2 = f0^2 (1 + N / N_cr), f0 = pi / (2 L^2) sqrt(E I / (rho A)), N_cr = pi^2 E I / L^2."""
    L, E, rho, b, h, n_el = 0.336, 2.06e11, 7850.0, 0.025, 0.0015, 4
    n = 3 * (n_el + 1)
    gmap = -np.ones(n, dtype=int)
    free = [i for i in range(n) if i not in (0, 1, n - 2)]   # pin at node 0, roller at node N
    gmap[free] = np.arange(len(free))
    link = ElasticLink(L, n_el, E, rho, b, h, gmap, len(free), global_node=None)
    S = link.transform(0.0)
    I, A = b * h**3 / 12.0, b * h
    n_cr = math.pi**2 * E * I / L**2
    axial = ratio * n_cr
    K = S.T @ (link.k + axial * link.g_unit.sum(axis=0)) @ S
    M = S.T @ link.m @ S
    f = math.sqrt(eigh(K, M, eigvals_only=True, subset_by_index=[0, 0])[0]) / (2 * math.pi)
    f0 = math.pi / (2 * L**2) * math.sqrt(E * I / (rho * A))
    assert f0 == pytest.approx(30.87, abs=0.01)   # docs/physics.md: the coupler rings at ~31 Hz
    assert f == pytest.approx(f0 * math.sqrt(1.0 + ratio), rel=5e-3)


@pytest.mark.parametrize("n_el, rel", [(4, 1e-12), (8, 1e-12), (5, 0.02)])
def test_mid_strain_recovery_uniform_load(n_el, rel):
    """Pinned-pinned link under its own uniform transverse inertia: M_mid = q L^2 / 8 exactly (even N)."""
    L, E, rho, b, h = 0.27, 0.69e11, 2700.0, 0.025, 0.002
    n = 3 * (n_el + 1)
    gmap = -np.ones(n, dtype=int)
    free = [i for i in range(n) if i not in (0, 1, n - 2)]
    gmap[free] = np.arange(len(free))
    link = ElasticLink(L, n_el, E, rho, b, h, gmap, len(free), global_node=None)
    S = link.transform(0.0)
    a = np.zeros(n)
    a[1::3] = 10.0                                  # rigid transverse acceleration [m/s^2]
    u = np.linalg.solve(S.T @ link.k @ S, -(S.T @ (link.m @ a)))
    axial, bending, defl = link.mid_values(S @ u, a)
    q = -rho * b * h * 10.0                         # inertia load [N/m]
    kappa = -q * L**2 / 8.0 / (E * b * h**3 / 12.0)  # E I v = q: v(L/2) = -q L^2 / (8 E I)
    assert axial == pytest.approx(0.0, abs=1e-15)
    assert bending == pytest.approx(-0.5 * h * kappa, rel=rel)
    assert defl == pytest.approx(5 * q * L**4 / (384 * E * b * h**3 / 12.0), rel=1e-12 if n_el % 2 == 0 else 1e-3)


# ------------------------------------------------------------- rigid reference

def test_rigid_torque_satisfies_power_balance(model):
    """T omega = dE_kin/dt for the rigid coupler, rocker and lumped mass (finite difference in time)."""
    g, p = model.geometry, model.params
    m_c = p.coupler_density * p.link_width * p.coupler_height * p.coupler_length
    m_r = p.rocker_density * p.link_width * p.rocker_height * p.rocker_length
    th0, w0, al = 0.7, W200, 35.0

    def kinetic(t):
        st = g.state(th0 + w0 * t + 0.5 * al * t * t, w0 + al * t, al)
        vg = 0.5 * (st["vA"] + st["vB"])
        return 0.5 * (m_c * vg @ vg + m_c * p.coupler_length**2 / 12 * st["w3"]**2
                      + m_r * p.rocker_length**2 / 3 * st["w4"]**2 + p.lumped_mass * st["vB"] @ st["vB"])

    h = 1e-6
    de = (kinetic(h) - kinetic(-h)) / (2 * h)
    assert model.rigid_inverse_dynamics_torque(th0, w0, al) * w0 == pytest.approx(de, rel=1e-7)


def test_quasi_static_start(model):
    """K u = P at the quasi-static state; its crank torque is the rigid one to the elastic correction."""
    motion = CrankMotion(0.0, 0.0, W200, 0.0)
    n = model.n_dof
    z = model.quasi_static_state(0.0, motion, corrections=0)
    M, C, K, p = model.matrices(0.0, z[:n], z[n:], motion)
    assert np.abs(K @ z[:n] - p).max() < 1e-9 * np.abs(p).max()
    th = np.linspace(0, 2 * np.pi, 7)
    for t in th / W200:
        torque = model.outputs(t, model.quasi_static_state(t, motion), motion)["crank_torque"]
        assert torque == pytest.approx(model.rigid_inverse_dynamics_torque(W200 * t, W200, 0.0), abs=0.02)


def test_stiff_links_approach_quasi_static_and_rigid_torque():
    """E x 1e4: mid strains -> quasi-static solution, crank torque -> rigid inverse dynamics.

    Tolerances: 1 % of the peak strain and 1.5 % of the torque range. The
    residual is the zero-order hold of P in Eq. (14): its jumps P' dt between
    steps excite the (now very stiff, omega dt >> 1) modes by ~P' dt / P; it
    shrinks with dt. The flexible links deviate from quasi-static by ~2 %.
    """
    p = FourBarParameters(coupler_youngs_modulus=2.06e15, rocker_youngs_modulus=0.69e15)
    m = FourBarModel(p)
    run = m.simulate(0.1, DT)
    idx = np.arange(0, run["time"].size, 10)
    rigid = m.rigid_inverse_dynamics_torque(run["crank_angle"], W200, 0.0)
    assert np.abs(run["crank_torque"] - rigid).max() < 0.015 * np.ptp(rigid)
    for key in ("coupler_mid_strain", "rocker_mid_strain"):
        motion = CrankMotion(0.0, 0.0, W200, 0.0)
        qs = np.array([m.outputs(t, m.quasi_static_state(t, motion, corrections=0), motion)[key]
                       for t in run["time"][idx]])
        assert np.abs(run[key][idx] - qs).max() < 0.01 * np.abs(qs).max()
        assert np.abs(qs).max() > 1e-9           # E x 1e4: strains ~ 1e4 x smaller, not zero


# ---------------------------------------------------------------- dynamics

def test_periodic_after_one_revolution(base_run):
    """From the quasi-static start the constant-speed run repeats: last revolution vs the one before."""
    n = int(round(REV / DT))
    assert base_run["converged"].all()
    for key in ("coupler_mid_strain", "rocker_mid_strain", "crank_torque"):
        x = base_run[key]
        last, before = x[n:2 * n + 1], x[:n + 1]
        assert np.abs(last - before).max() < 0.02 * np.ptp(last), key


def twice_the_elements():
    return FourBarModel(FourBarParameters(elements_per_link=8)).simulate(2 * REV, DT)


def half_the_step():
    return FourBarModel().simulate(2 * REV, DT / 2)


@pytest.mark.background.with_args(twice_the_elements, half_the_step)
def test_refinement_elements_and_step(base_run, background):
    """Peak |mid strain| in steady state changes < 1 % when doubling N (4 -> 8) and halving dt."""
    fine_n, fine_dt = background(twice_the_elements), background(half_the_step)
    for key in ("coupler_mid_strain", "rocker_mid_strain"):
        ref = np.abs(steady(base_run, key)).max()
        assert np.abs(steady(fine_n, key)).max() == pytest.approx(ref, rel=0.01), key
        assert np.abs(steady(fine_dt, key)).max() == pytest.approx(ref, rel=0.01), key


def test_fast_path_agrees_with_the_papers_algorithm(base_run):
    """The fast path (iteration="forcing", dt 1 ms) against the paper's algorithm at dt 0.5 ms:
    mid strains within 0.5 % of their peak over the first revolution."""
    fast = FourBarModel().simulate(REV, 2 * DT, iteration="forcing")
    assert fast["converged"].all()
    for key in ("coupler_mid_strain", "rocker_mid_strain"):
        ref = base_run[key][:2 * fast["time"].size - 1:2]
        assert np.abs(fast[key] - ref).max() < 0.005 * np.abs(ref).max(), key


def test_fmu_defaults_within_one_percent_of_the_refined_papers_solution(base_run):
    """ElasticLinkage's defaults (its table: elements_per_link, internal_step, iteration_tolerance, and
    the fast iteration) against the same model at a quarter of that step with the paper's iteration:
    peak |mid strain| of the second revolution at 200 rpm within 1 %."""
    from linkdamp_fmi.tables import ELASTIC_LINKAGE, ITERATION_SCHEMES

    d = ELASTIC_LINKAGE.defaults()
    dt = d["internal_step"]
    assert d["elements_per_link"] == FourBarParameters().elements_per_link   # base_run's model
    assert dt == pytest.approx(4 * DT)                                       # base_run: dt / 4
    assert ITERATION_SCHEMES[d["iteration_scheme"]] == "forcing"
    run = FourBarModel(FourBarParameters(elements_per_link=d["elements_per_link"])).simulate(
        2 * REV, dt, tol=d["iteration_tolerance"], iteration=ITERATION_SCHEMES[d["iteration_scheme"]])
    assert run["converged"].all()
    for key in ("coupler_mid_strain", "rocker_mid_strain"):
        ref = np.abs(steady(base_run, key)).max()
        assert np.abs(steady(run, key)).max() == pytest.approx(ref, rel=0.01), key


def radau_outputs(axial_force, reading):
    """Outputs every DT over 0.1 s at 200 rpm by scipy Radau (rtol 1e-10) from the quasi-static start:
    (success, times, list of output dicts)."""
    m = FourBarModel(FourBarParameters(damping_reading=reading), axial_force=axial_force)
    motion = CrankMotion(0.0, 0.0, W200, 0.0)
    t = DT * np.arange(round(0.1 / DT) + 1)
    sol = solve_ivp(m.rhs, (0.0, t[-1]), m.quasi_static_state(0.0, motion), method="Radau", rtol=1e-10,
                    atol=1e-11, t_eval=t, jac=m.jacobian, args=(motion,))
    return sol.success, sol.t, [m.outputs(t, z, motion) for t, z in zip(sol.t, sol.y.T)]


@pytest.mark.parametrize("axial_force, reading", [("kinetostatic", 0), ("elastic", 1)])
@pytest.mark.background.with_args(radau_outputs)
def test_agrees_with_radau(axial_force, reading, background):
    """The exponential integrator vs scipy Radau (rtol 1e-10) on the same ODE, within 0.5 % of peak."""
    m = FourBarModel(FourBarParameters(damping_reading=reading), axial_force=axial_force)
    assert m.state_dependent
    run = m.simulate(0.1, DT, return_states=True)
    success, t_ivp, ref = background(radau_outputs)
    assert success and np.array_equal(t_ivp, run["time"])
    assert np.array_equal(run["z"][0], m.quasi_static_state(0.0, CrankMotion(0.0, 0.0, W200, 0.0)))
    for key in ("coupler_mid_strain", "rocker_mid_strain", "crank_torque"):
        r = np.array([o[key] for o in ref])
        assert np.abs(run[key] - r).max() < 0.005 * np.abs(r).max(), key


def test_divergence_raises_and_names_the_buckling_coupler():
    """450 rpm: the coupler's compressive inertia force exceeds pi^2 E I / L^2 (about 127 N), the
    strains grow without bound: simulate raises, naming that force against the Euler load."""
    m = FourBarModel(FourBarParameters(damping_model=0))
    euler = m.euler_loads()[0]
    assert euler == pytest.approx(math.pi**2 * 2.06e11 * (0.025 * 0.0015**3 / 12) / 0.336**2, rel=1e-12)
    w = 450.0 * math.pi / 30.0
    force = m.compressive_axial_forces(w)[0]
    assert force > euler > m.compressive_axial_forces(W200)[0]
    # the kinetostatic force scales with the square of the speed
    assert force == pytest.approx(m.compressive_axial_forces(W200)[0] * (450 / 200) ** 2, rel=1e-9)
    with pytest.raises(Divergence, match=r"coupler's largest compressive axial force 1\d\d.\d N against its "
                                         r"Euler load pi\^2 E I / L\^2 = 126.6 N \(above it: the link buckles\)"):
        m.simulate(0.5, 1e-3, w)
