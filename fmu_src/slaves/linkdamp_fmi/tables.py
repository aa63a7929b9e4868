"""The declarative interface table of each FMU (names exact, as specified).

Parameter defaults are read from the physics parameter dataclasses, so that
the FMU, the physics and the docs cannot disagree.
"""
from __future__ import annotations

from linkdamp.cantilever import DEFAULT_RITZ_VECTORS, MAX_ELEMENTS, CantileverParameters
from linkdamp.damping import VALIDATED_MAX_AMPLITUDE
from linkdamp.fourbar import DEFAULT_CRANK_SPEED, MAX_ELEMENTS_PER_LINK, FourBarParameters
from linkdamp.fourbar.reduced import DEFAULT_BASIS_SIZE, DEFAULT_CONDENSATION, EXPONENTIAL_REUSE_MAX
from linkdamp.motor import DcMotorParameters
from linkdamp.pade import DEFAULT_PADE_DELTA

from .variables import ModelTable, boolean, integer, real

__all__ = ["ELASTIC_LINKAGE", "DAMPED_CANTILEVER", "DC_MOTOR", "TABLES", "STRAIN_LIMIT",
           "CRANK_ACCELERATION_LIMIT", "CRANK_SPEED_DERIVATIVE_LIMITS", "ITERATION_SCHEMES",
           "OUTPUT_DERIVATIVE_ORDERS", "EXPONENTIAL_REUSE_DEFAULT"]

#: The orders of fmi2GetRealOutputDerivatives each FMU gives, by model name (maxOutputDerivativeOrder is
#: the largest; none: 0). DcMotor: every output's first and second time derivative (DcMotor.py);
#: ElasticLinkage: the first time derivative of its instantaneous outputs (ElasticLinkage.py).
OUTPUT_DERIVATIVE_ORDERS = {"DcMotor": (1, 2), "ElasticLinkage": (1,)}

#: Values of the parameter iteration_scheme of ElasticLinkage and DampedCantilever: the
#: ``iteration`` of linkdamp.integrator.ExponentialIntegrator. 0 "exponential", the paper's: an
#: exponential per pass (the accuracy reference); 1 "forcing" (the default): one exponential per
#: step, the change of C and K in later passes moved into the load (tested against the paper's in
#: tests/test_fourbar.py, tests/test_cantilever.py, tests/test_integrator.py).
ITERATION_SCHEMES = ("exponential", "forcing")
ITERATION_SCHEME_DEFAULT = 1
#: Default of ElasticLinkage's exponential_reuse_tolerance (0: a new exponential every internal step): on the
#: benchmark's scenario at 1 ms its change of the peak and RMS mid strains, the crank torque, the revolution's
#: mean torque and a 10 ms run-up is at most a tenth of the default model's own error against the converged
#: full model, and 60 % of the scenario's internal steps reuse an exponential (docs/performance.md)
EXPONENTIAL_REUSE_DEFAULT = 7e-3

_M = DcMotorParameters()
#: Plausible ranges of the DC motor's inputs and outputs: a DC drive of at most 1 kV, 10 kN.m
#: at the crank, 100 kA and 1e5 rad/s (about 1e6 rpm). Every parameter set in range with an
#: input in range either stays within the output ranges or the step is refused; 1e9 V in, or
#: 1e9 A out, is no motor.
MOTOR_VOLTAGE_LIMIT, MOTOR_TORQUE_LIMIT = 1e3, 1e4
MOTOR_CURRENT_LIMIT, MOTOR_SPEED_LIMIT = 1e5, 1e5
#: Largest first derivatives of the motor's inputs a master may pass (fmi2SetRealInputDerivatives)
#: [V/s, N.m/s]: each input's whole range in 1 µs.
MOTOR_VOLTAGE_RATE_LIMIT, MOTOR_TORQUE_RATE_LIMIT = 1e9, 1e10

DC_MOTOR = ModelTable(
    model_name="DcMotor",
    description=("Permanent-magnet DC motor with an ideal gear to the crank and an optional flywheel on the "
                 "crank shaft: armature R-L circuit, torque constant, rotor and flywheel inertia, viscous "
                 "friction; exact exponential step for inputs held, or linear (input derivatives), over "
                 "each communication step."),
    variables=(
        real("voltage", "input", 24.0, "V", "Armature terminal voltage (24 V nominal; a DC drive of "
             "at most 1 kV); held over a step, or linear if the master sets its first derivative "
             "(fmi2SetRealInputDerivatives) for the step", min=-MOTOR_VOLTAGE_LIMIT, max=MOTOR_VOLTAGE_LIMIT,
             derivative_max=MOTOR_VOLTAGE_RATE_LIMIT),
        real("load_torque", "input", 0.0, "N.m",
             "Load torque at the crank shaft (what the driven linkage demands); held over a step, or "
             "linear if the master sets its first derivative (fmi2SetRealInputDerivatives) for the step",
             min=-MOTOR_TORQUE_LIMIT, max=MOTOR_TORQUE_LIMIT, derivative_max=MOTOR_TORQUE_RATE_LIMIT),
        real("speed", "output", None, "rad/s", "Crank speed (motor speed / gear_ratio); a step that "
             "leaves the range is refused", initial_depends=("initial_speed",),
             min=-MOTOR_SPEED_LIMIT, max=MOTOR_SPEED_LIMIT),
        real("angle", "output", None, "rad", "Crank angle, integrated, not wrapped",
             initial_depends=("initial_angle",)),
        real("current", "output", None, "A", "Armature current; a step that leaves the range is refused",
             initial_depends=("initial_current",), min=-MOTOR_CURRENT_LIMIT, max=MOTOR_CURRENT_LIMIT),
        real("motor_torque", "output", None, "N.m",
             "Electromagnetic torque torque_constant*current on the rotor (motor side of the gear)",
             initial_depends=("torque_constant", "initial_current")),
        real("resistance", "parameter", _M.resistance, "Ohm", "Armature resistance R",
             min=1e-6, max=1e3),
        real("inductance", "parameter", _M.inductance, "H", "Armature inductance L",
             min=1e-9, max=10.0),
        real("torque_constant", "parameter", _M.torque_constant, "N.m/A",
             "Torque constant k_t = back-EMF constant k_e [V.s/rad]", min=1e-6, max=100.0),
        real("rotor_inertia", "parameter", _M.rotor_inertia, "kg.m2",
             "Rotor inertia J, motor side, including the gear input stage", min=1e-12, max=100.0),
        real("viscous_friction", "parameter", _M.viscous_friction, "N.m.s/rad",
             "Viscous friction coefficient b, motor side", min=0.0, max=100.0),
        real("gear_ratio", "parameter", _M.gear_ratio, "1",
             "Gear ratio n = motor speed / crank speed (ideal gear)", min=1e-3, max=1e4),
        real("flywheel_inertia", "parameter", _M.flywheel_inertia, "kg.m2",
             "Flywheel inertia J_f on the crank (output) shaft (adds J_f/n^2 on the motor side; "
             "default 0: no flywheel, the motor as specified). Explicit co-simulation with "
             "ElasticLinkage needs one (the harness's explicit schemes use 0.15 kg.m2; the measured "
             "bound: the project's docs/physics.md); iterative coupling needs none",
             min=0.0, max=100.0),
        real("initial_speed", "parameter", 0.0, "rad/s", "Crank speed at the start time",
             min=-1e4, max=1e4),
        real("initial_angle", "parameter", 0.0, "rad", "Crank angle at the start time",
             min=-1e6, max=1e6),
        real("initial_current", "parameter", 0.0, "A", "Armature current at the start time",
             min=-1e4, max=1e4),
        real("internal_step", "parameter", 1e-3, "s",
             "Largest internal step inside a communication step (the step is exact for held "
             "inputs; this only bounds the argument of expm)", min=1e-9, max=10.0),
    ),
    default_experiment=(0.0, 0.5, 1e-3),
    equations=(
        "L di/dt = V - R i - k omega_m",
        "(J + J_f / n^2) d(omega_m)/dt = k i - b omega_m - T_load / n    (J_f: flywheel_inertia)",
        "d(theta)/dt = omega_m / n,   speed = omega_m / n,   motor_torque = k i",
        "z(t+h) = Phi(h) z(t) + Gamma0(h) u + Gamma1(h) du/dt,   "
        "[[Phi, Gamma0, Gamma1], [0, I, hI], [0, 0, I]] = expm([[A, B, 0], [0, 0, I], [0, 0, 0]] h)  (du/dt = 0: held)",
        "fmi2GetRealOutputDerivatives at the current time: z' = A z + B u, z'' = A z' + B du/dt, u the inputs as "
        "set now, du/dt their derivatives set for the next step (else 0); the outputs' derivatives from them",
    ),
    assumptions=(
        "Linear permanent-magnet DC motor: constant R, L, k; no saturation, brush drop or cogging.",
        "Ideal, rigid, lossless gear of ratio n; backlash and gear friction are neglected "
        "(viscous friction b lumps the bearing and gear losses on the motor side). The flywheel "
        "is rigidly fixed to the crank shaft.",
        "Inputs are held constant over a communication step (zero-order hold), or linear over it "
        "when the master sets their first derivatives for the step (canInterpolateInputs; they apply "
        "to the next doStep only): the step is exact in both cases, for any step length, so results "
        "do not depend on the communication grid beyond rounding.",
        "The load torque acts at the crank; the linkage's inertia reaches the motor only through "
        "it (no direct feedthrough: every output is a function of the state).",
    ),
    notes=(
        "Defaults: a small 24 V permanent-magnet DC gearmotor of the 100 W class "
        "(order-of-magnitude catalogue values, not a specific product), designed so that 24 V "
        "gives a no-load crank speed of V k / ((k^2 + R b) n) = 20.947 rad/s = 200.0 rpm: "
        "no-load motor speed about 3000 rpm (k = 0.0761 V.s/rad), gear ratio 15, R = 0.6 Ohm "
        "(speed drop 0.46 rad/s per N.m at the crank), L = 0.6 mH (L/R = 1 ms), "
        "J = 2e-5 kg.m2 (J n^2 = 4.5e-3 kg.m2 at the crank), b = 3.6e-5 N.m.s/rad (no-load "
        "current 0.15 A).",
        "Flywheel: none by default (flywheel_inertia = 0, the motor as specified). The linkage's "
        "rigid-body inertia reduced to the crank varies over a revolution and exceeds the reflected "
        "rotor inertia J n^2 over part of it. ElasticLinkage estimates the crank acceleration from "
        "its input history, so in an explicit co-simulation the linkage's inertia torque reaches the "
        "motor one communication step late, and the lightly damped modes of the lumped mass on the "
        "links amplify it: explicit schemes need a flywheel (the harness uses 0.15 kg.m2, a steel "
        "disc of 290 mm diameter and 28 mm thickness). An iterative master (each step retaken from "
        "the saved FMU state until speed and torque agree, canGetAndSetFMUstate) couples the motor "
        "without one. The measured stability bound and how to regenerate it: the project's "
        "docs/physics.md (The DC motor and explicit coupling).",
    ),
)

# ------------------------------------------------------------------ shared rows
#: Validity range of every strain output [1]: |strain| <= 0.01, the amplitude range on which
#: the damping laws are checked (linkdamp.damping.VALIDATED_MAX_AMPLITUDE) and several times
#: the elastic limit of steel and Al-33Zn-6Si (~0.2-0.5 %). Outside it the small-strain model
#: does not hold; the slave refuses such a step (a buckling linkage, a state that diverges)
#: instead of returning numbers that mean nothing (linkdamp_fmi.base, _check_outputs).
STRAIN_LIMIT = VALIDATED_MAX_AMPLITUDE

#: Largest first derivative of crank_speed a master may pass [rad/s2]: 100 times the run-up
#: acceleration of the default motor without flywheel (about 1e4 rad/s2).
CRANK_ACCELERATION_LIMIT = 1e6

#: Largest derivatives of crank_speed of orders 1 to 5 a master may pass [rad/s2 ... rad/s6]: the
#: first CRANK_ACCELERATION_LIMIT; the second that acceleration changing over 0.1 ms (1e10 rad/s3), and
#: each further one the one before changing over 10 us (1e15, 1e20, 1e25): a cubic Hermite speed through
#: accelerations of up to 1e4 rad/s2 differing by their own size over a step of 10 us stays within them,
#: and so does a quintic one through those accelerations and their rates (up to 1e8 rad/s3) over a step
#: of 0.1 ms or more.
CRANK_SPEED_DERIVATIVE_LIMITS = (CRANK_ACCELERATION_LIMIT, 1e10, 1e15, 1e20, 1e25)


def _strain(name, description):
    return real(name, "output", None, "1", description, quantity="Strain",
                min=-STRAIN_LIMIT, max=STRAIN_LIMIT)


def _damping_rows(defaults):
    return (
        integer("damping_model", "parameter", defaults.damping_model,
                "Loss-factor law: 0 linear (constant linear_loss_factor), 1 parabolic Eq. (2), "
                "2 exponential Eq. (3), 3 identified local law", min=0, max=3),
        integer("damping_reading", "parameter", defaults.damping_reading,
                "Strain fed to the law: 0 local strain amplitude, 1 instantaneous strain", min=0, max=1),
        real("linear_loss_factor", "parameter", defaults.linear_loss_factor, "1",
             "Constant loss factor of damping_model 0", min=1e-9, max=0.999, quantity="LossFactor"),
    )


#: The nonlinear iteration of Sec. 4 stops when ||z_k - z_(k-1)||inf <= tol max(||z_k||, ||z0||);
#: rounding keeps that relative change from falling below a stall level, below which no step
#: converges. The declared minimum is above the stall level of every law and reading, and the
#: default keeps a margin for hard steps (a jump of the crank speed, where the iteration
#: contracts slowly): tests/test_fmu_contract.py (8.6) checks both on the default experiments.
ITERATION_TOLERANCE_MIN, ITERATION_TOLERANCE_DEFAULT = 1e-9, 1e-8


def _integrator_rows(internal_step):
    return (
        real("internal_step", "parameter", internal_step, "s",
             "Largest integrator step inside a communication step (a longer doStep takes several "
             "equal internal steps)", min=1e-7, max=0.1),
        real("iteration_tolerance", "parameter", ITERATION_TOLERANCE_DEFAULT, "1",
             "Relative precision of the nonlinear iteration per step (Sec. 4, eps1). The iteration "
             "stalls at a rounding level below the minimum 1e-9; the default 1e-8 leaves a margin "
             "for hard steps such as a jump of the crank speed",
             min=ITERATION_TOLERANCE_MIN, max=0.1, quantity="RelativeTolerance"),
        integer("iteration_scheme", "parameter", ITERATION_SCHEME_DEFAULT,
                "Iteration of Sec. 4 per step: 0 the paper's (a new matrix exponential in each pass, the "
                "accuracy reference), 1 one exponential per step, the change of C and K in later passes "
                "moved into the load (the same fixed point to O(dt^2 dC))", min=0, max=1),
        real("pade_tolerance", "parameter", DEFAULT_PADE_DELTA, "1",
             "Precision delta of the Pade approximation of the matrix exponential (Sec. 5)",
             min=1e-30, max=0.1, quantity="RelativeTolerance"),
    )


_INTEGRATOR_EQUATIONS = (
    "M(t) u'' + C(u, u') u' + K(t) u = p(t)                       (Eq. (10)/(11))",
    "z = [u; u'],  z' = F z + G p,  F = [[0, I], [-M^-1 K, -M^-1 C]]  (Eq. (12))",
    "z(t+dt) = e^(F dt) z(t) + int_0^dt e^(F s) ds G p,  F, G, p frozen at the step midpoint (Eq. (14))",
    "passes k >= 2 re-freeze C, K, p at (t + dt/2, (z0 + z_(k-1))/2) until ||z_k - z_(k-1)||inf <= "
    "iteration_tolerance * max(||z_k||inf, ||z0||inf)  (Eq. (15)/(16)); iteration_scheme 0: a new "
    "exponential in each pass; 1: the exponential of pass 1 is kept and the change of C and K since "
    "pass 1 enters the load, p - dC u' - dK u at the pass's estimate",
    "g(eps) of damping_model at each Gauss point; C from Eq. (9)/(10) with omega the first natural "
    "circular frequency",
)

# ------------------------------------------------------------------ ElasticLinkage
_F = FourBarParameters()


def _length(name, value, description):
    return real(name, "parameter", value, "m", description, min=1e-6, max=10.0)


ELASTIC_LINKAGE = ModelTable(
    model_name="ElasticLinkage",
    description=("Elastic crank-rocker of Table 4 (rigid crank, elastic steel coupler and Al-33Zn-6Si "
                 "rocker, lumped mass at the coupler-rocker joint) with strain-dependent material "
                 "damping: kineto-elasto-dynamic finite-element model driven at the crank speed, "
                 "exponential integrator with the nonlinear iteration of Sec. 4."),
    variables=(
        real("crank_speed", "input", DEFAULT_CRANK_SPEED, "rad/s",
             "Crank speed (counterclockwise positive) at the start t_k of each communication step, "
             "linear over the step: omega(t) = omega_k + alpha_k (t - t_k), alpha_k the first "
             "derivative set by fmi2SetRealInputDerivatives for the step, else the slope of the "
             "input's history over the step's own length, (omega_k - omega(t_k - h_k)) / h_k "
             "(0 at constant speed); with its second and third derivatives set too (orders 2, 3) the "
             "speed is their Taylor polynomial at t_k, cubic in time; the crank angle is its exact "
             "integral and the acceleration enters the inertia loads", derivative_max=CRANK_ACCELERATION_LIMIT),
        _strain("coupler_mid_strain", "Surface strain (local +y) of the coupler at mid-length: axial + bending"),
        _strain("rocker_mid_strain", "Surface strain (local +y) of the rocker at mid-length: axial + bending"),
        _strain("coupler_mid_strain_axial", "Axial part u' of coupler_mid_strain"),
        _strain("coupler_mid_strain_bending", "Bending part -(h/2) v'' of coupler_mid_strain"),
        _strain("rocker_mid_strain_axial", "Axial part u' of rocker_mid_strain"),
        _strain("rocker_mid_strain_bending", "Bending part -(h/2) v'' of rocker_mid_strain"),
        real("coupler_mid_deflection", "output", None, "m",
             "Elastic deflection (local y) of the coupler at mid-length"),
        real("rocker_mid_deflection", "output", None, "m",
             "Elastic deflection (local y) of the rocker at mid-length"),
        real("crank_angle", "output", None, "rad", "Crank angle from the frame line, integrated, not wrapped"),
        real("rocker_angle", "output", None, "rad", "Rocker angle from the frame line (rigid kinematics)"),
        real("crank_torque", "output", None, "N.m",
             "Torque the crank shaft must deliver to the linkage (counterclockwise positive)"),
        real("crank_torque_mean", "output", None, "N.m",
             "crank_torque averaged over the last communication step, (1/h) int T dt from the "
             "integrator's own step solution: the work the crank did over the step per crank angle "
             "at constant speed. The torque to load a motor with over that step: the instantaneous "
             "crank_torque at the step's end is a sample, in which a vibration near a multiple of "
             "the step frequency aliases to a mean that the work does not have. At initialization: "
             "crank_torque"),
        *_damping_rows(_F),
        real("coupler_loss_factor", "parameter", _F.coupler_loss_factor, "1",
             "Constant loss factor of the steel coupler", min=0.0, max=0.999, quantity="LossFactor"),
        _length("crank_length", _F.crank_length, "Crank length (Table 4)"),
        _length("frame_length", _F.frame_length, "Frame length, crank pivot to rocker pivot (Table 4)"),
        _length("coupler_length", _F.coupler_length, "Coupler length (Table 4)"),
        _length("rocker_length", _F.rocker_length, "Rocker length (Table 4)"),
        real("link_width", "parameter", _F.link_width, "m", "Width of the coupler and rocker strips",
             min=1e-6, max=1.0),
        real("coupler_height", "parameter", _F.coupler_height, "m",
             "Coupler thickness in the plane of motion", min=1e-6, max=1.0),
        real("rocker_height", "parameter", _F.rocker_height, "m",
             "Rocker thickness in the plane of motion", min=1e-6, max=1.0),
        real("lumped_mass", "parameter", _F.lumped_mass, "kg", "Lumped mass at the coupler-rocker joint",
             min=0.0, max=1e3),
        real("coupler_youngs_modulus", "parameter", _F.coupler_youngs_modulus, "Pa",
             "Young's modulus of the coupler (steel)", min=1e3, max=1e13, quantity="YoungsModulus"),
        real("coupler_density", "parameter", _F.coupler_density, "kg/m3", "Density of the coupler",
             min=1.0, max=1e5),
        real("rocker_youngs_modulus", "parameter", _F.rocker_youngs_modulus, "Pa",
             "Young's modulus of the rocker (Al-33Zn-6Si)", min=1e3, max=1e13, quantity="YoungsModulus"),
        real("rocker_density", "parameter", _F.rocker_density, "kg/m3", "Density of the rocker",
             min=1.0, max=1e5),
        integer("elements_per_link", "parameter", _F.elements_per_link,
                "Frame elements per elastic link (even: exact strain recovery at mid-length)",
                min=1, max=MAX_ELEMENTS_PER_LINK),
        *_integrator_rows(2e-3),
        real("initial_crank_angle", "parameter", 0.0, "rad", "Crank angle at the start time",
             min=-1e3, max=1e3),
        boolean("axial_force_stiffening", "parameter", _F.axial_force_stiffening,
                "Geometric stiffness of the axial forces (false: the paper's classic KED)"),
        integer("reduced_basis_size", "parameter", DEFAULT_BASIS_SIZE,
                "Model: 0 the full finite-element model (6 elements_per_link DOFs, the accuracy "
                "reference); r >= 1 its projection on a constant Ritz basis of r vectors (the "
                "quasi-static deflections under the inertia loads, then the lowest modes, at 8 crank "
                "angles; r is capped at the basis rank). The default is the smallest r whose "
                "peak-to-peak mid-length strains are within 0.1 % of the full model's at 200 rpm",
                min=0, max=6 * MAX_ELEMENTS_PER_LINK),
        real("condensation_frequency", "parameter", DEFAULT_CONDENSATION, "Hz",
             "Static condensation of the reduced model: the basis directions whose frequency (modes of "
             "the mean mass and stiffness over the crank angles) is above this value follow the others "
             "quasi-statically (Guyan; their inertia and damping neglected) and the step advances the "
             "rest (the slowest direction always stays dynamic). 0: none. The default lies in the gap of "
             "the default basis' spectrum (dynamic up to 0.9 kHz, condensed from 1.7 kHz: the stiff axial "
             "directions): within 0.1 % of the converged full model on peak-to-peak strains and torque at "
             "1 ms, and faster per step than none (docs/performance.md); studied for the paper's links "
             "(rocker 1.5 to 2.5 mm): for other links compare with 0. No effect on the full model "
             "(reduced_basis_size 0), which is never condensed",
             min=0.0, max=1e7),
        real("exponential_reuse_tolerance", "parameter", EXPONENTIAL_REUSE_DEFAULT, "1",
             "Reuse of the matrix exponential across internal steps (reduced model, iteration_scheme 1): "
             "an internal step whose state matrix F differs from that of the exponential kept by at most "
             "this relative change (balanced infinity norm, ||D^-1 (F - F_kept) D|| <= tol ||D^-1 F_kept D||), "
             "with the same step length, takes the kept exponential and moves (F - F_kept) z into its load, "
             "iterated in the passes; else it computes a new one, which is then kept. 0: a new exponential "
             "every internal step. The error falls with the tolerance; the default changes the benchmark's "
             "results by at most a tenth of the model's own error at 1 ms (docs/performance.md). No effect on "
             "the full model (reduced_basis_size 0) or with iteration_scheme 0",
             min=0.0, max=EXPONENTIAL_REUSE_MAX, quantity="RelativeTolerance"),
    ),
    default_experiment=(0.0, 1.5, 1e-3),
    equations=_INTEGRATOR_EQUATIONS + (
        "crank over each communication step [t_k, t_k + h_k], omega_k = crank_speed at t_k:",
        "  alpha_k = der(crank_speed) if the master set it for this step (fmi2SetRealInputDerivatives),",
        "  else alpha_k = (omega_k - w(t_k - h_k)) / h_k,   w: the inputs (t_j, omega_j) of the steps taken, "
        "interpolated linearly; a step longer than the history: its secant if the history is at least "
        "h_k / 2 long, else w = the input at initialization before the start time",
        "  omega(s) = omega_k + alpha_k (s - t_k),   theta(s) = theta_k + omega_k (s - t_k) + alpha_k (s - t_k)^2 / 2",
        "  with der(crank_speed, 2) = j_k and der(crank_speed, 3) = sigma_k set for the step: "
        "omega(s) = omega_k + alpha_k (s - t_k) + j_k (s - t_k)^2 / 2 + sigma_k (s - t_k)^3 / 6, theta its integral",
        "  P(s) = inertia loads of the rigid-body motion (theta, omega, alpha_k)(s)",
        "K includes K_G(N) of the kinetostatic axial forces N(t) when axial_force_stiffening",
    ),
    assumptions=(
        "Kineto-elasto-dynamics: small elastic displacements superposed on the rigid-body motion; "
        "the coupling terms of elastic and rigid motion are dropped (classic KED).",
        "Rigid, massless crank; pins without clearance or friction; horizontal platform (no gravity).",
        "The crank speed is linear over a communication step (constant crank acceleration alpha_k): "
        "the first derivative the master passes for the step (canInterpolateInputs; it applies to the "
        "next doStep only, |alpha| <= 1e6 rad/s2; with derivatives of orders 2 to 5 too, at most 1e10 "
        "rad/s3, 1e15 rad/s4, 1e20 rad/s5, 1e25 rad/s6, the speed is their Taylor polynomial, evaluated "
        "at each internal step's points), else the slope of the input's own history over "
        "the step's length, so that the speed change extrapolated over a step never exceeds the "
        "input's change over the same length of its history (a short step before an input change "
        "does not amplify it). On a regular grid this is the backward difference (omega_k - "
        "omega_(k-1)) / h. A jump of the input is spread over the step after it. A constant input "
        "gives alpha = 0 exactly. The crank angle is the exact integral. The input history is part "
        "of the FMU state.",
        "Start: the quasi-static deflection under the inertia loads of the initial crank speed, "
        "with the first dynamic correction.",
        "Outputs are computed at the end of each step from the state: no direct feedthrough.",
    ),
    notes=("Model details: linkdamp/fourbar/ (bundled in resources/linkdamp); the readings of the paper "
           "and the measured effects: the linkdamp repository's docs/physics.md and README.",),
)

# ------------------------------------------------------------------ DampedCantilever
_C = CantileverParameters()
#: Default internal step of DampedCantilever [s], also the step of its default experiment.
CANTILEVER_INTERNAL_STEP = 2e-3

DAMPED_CANTILEVER = ModelTable(
    model_name="DampedCantilever",
    description=("Al-33Zn-6Si cantilever specimen of Table 1 / Fig. 2: clamped-free frame-element beam "
                 "with strain-dependent material damping under a tip force, exponential integrator "
                 "with the nonlinear iteration of Sec. 4; by default reduced to a Ritz basis of the static "
                 "deflection and the lowest bending modes (ritz_vectors; 0: the full model)."),
    variables=(
        real("tip_force", "input", 0.0, "N", "Transverse (+y) force at the free end"),
        real("root_strain", "output", None, "1",
             "Surface strain (local +y) at the clamped end: axial + bending", quantity="Strain",
             min=-STRAIN_LIMIT, max=STRAIN_LIMIT,
             initial_depends=("length", "width", "height", "youngs_modulus", "elements",
                              "initial_tip_force")),
        real("tip_displacement", "output", None, "m", "Transverse (+y) displacement of the free end",
             initial_depends=("length", "width", "height", "youngs_modulus", "elements",
                              "initial_tip_force")),
        *_damping_rows(_C),
        real("length", "parameter", _C.length, "m", "Free length of the specimen", min=1e-6, max=10.0),
        real("width", "parameter", _C.width, "m", "Width of the specimen", min=1e-6, max=1.0),
        real("height", "parameter", _C.height, "m", "Thickness of the specimen in the bending plane",
             min=1e-6, max=1.0),
        real("youngs_modulus", "parameter", _C.youngs_modulus, "Pa", "Young's modulus (Al-33Zn-6Si)",
             min=1e3, max=1e13, quantity="YoungsModulus"),
        real("density", "parameter", _C.density, "kg/m3", "Density", min=1.0, max=1e5),
        integer("elements", "parameter", _C.elements, "Frame elements along the beam",
                min=1, max=MAX_ELEMENTS),
        integer("ritz_vectors", "parameter", DEFAULT_RITZ_VECTORS,
                "Reduced model: size r of the constant Ritz basis, the static deflection under a tip "
                "force and the lowest r - 1 bending modes of the frame-element beam (1 .. 2 x elements; "
                "damping at the same Gauss points through the projected strains); 0 the full "
                "frame-element model (3 x elements DOFs). With r >= 1, iteration_scheme 1 takes one "
                "exponential per step length (of the damping at zero strain, its strain-dependent part "
                "in the load), 0 the paper's iteration on the reduced equations",
                min=0, max=2 * MAX_ELEMENTS),
        *_integrator_rows(CANTILEVER_INTERNAL_STEP),
        real("initial_tip_force", "parameter", 1.6, "N",
             "Tip force of the static equilibrium the beam starts from (release test: "
             "initial_tip_force = P, tip_force = 0)", min=-1e4, max=1e4),
    ),
    default_experiment=(0.0, 0.2, CANTILEVER_INTERNAL_STEP),
    equations=_INTEGRATOR_EQUATIONS + (
        "ritz_vectors = r >= 1: u = V q, V the r Ritz vectors (M-orthonormal); M_r = V^T M V, "
        "K_r = V^T K V, C_r = V^T C(V q, V q') V, p_r = V^T p; the same equations in q",
        "p = tip_force on the transverse DOF of the free end, held over each communication step",
        "start: K u0 = p(initial_tip_force), u0' = 0",
    ),
    assumptions=(
        "Euler-Bernoulli frame elements with consistent mass; small displacements; clamped root.",
        "The tip force is held over a communication step (zero-order hold).",
        "The default experiment is the release test from 1.6 N (the largest load of Table 1).",
        "Outputs are functions of the state: no direct feedthrough.",
    ),
    notes=("Model details: linkdamp/cantilever.py (bundled in resources/linkdamp).",),
)

TABLES: dict[str, ModelTable] = {t.model_name: t for t in (ELASTIC_LINKAGE, DAMPED_CANTILEVER, DC_MOTOR)}
