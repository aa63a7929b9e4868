"""FMU slave ElasticLinkage: linkdamp.fourbar behind the interface table linkdamp_fmi.tables.ELASTIC_LINKAGE.

Crank motion over a communication step [t_k, t_k + h_k]: constant crank
acceleration α_k,

    ω(t) = ω_k + α_k (t − t_k),   θ(t) = θ_k + ω_k (t − t_k) + α_k (t − t_k)² / 2,

so the inertia loads of the crank's acceleration enter the step
(a linkdamp.kinematics.CrankMotion, the model's input) and θ_(k+1) = θ_k + ω_k h_k + α_k h_k² / 2.
When the master also set derivatives of crank_speed of orders 2 to 5 for the step
(fmi2SetRealInputDerivatives: ω_k^(n) = dⁿω/dtⁿ at t_k), the speed over the step is their Taylor
polynomial

    ω(t) = ω_k + α_k s + Σ_(n=2..5) ω_k^(n) sⁿ / n!,   s = t − t_k,

(a linkdamp.kinematics.PolynomialCrankMotion, a missing order taken as 0; a master's cubic Hermite
through ω and α at both points is orders 1 to 3, its quintic through dα/dt too orders 1 to 5), θ its
exact integral, and
every internal step (internal_step below the communication step: substeps) evaluates the crank state
(θ, ω, α) of that polynomial at its own points, in the compiled step too. Like the first derivative they
apply to the next doStep only; a refused or discarded doStep leaves them set. ω_k is the crank_speed
input at t_k. α_k is, in this order:

1. the first derivative of crank_speed the master set for this step with
   fmi2SetRealInputDerivatives (order 1; it applies to the next doStep only);
2. otherwise the slope of the input's own history over the step's length,
   α_k = (ω_k − ω̂(t_k − h_k)) / h_k, where ω̂ is the piecewise-linear
   interpolation of the inputs (t_j, ω_j) of the steps taken. A step longer
   than the whole history takes the secant over the history when that is at
   least h_k / 2 long, else ω̂ = the input at initialization before the start
   time (the linkage starts in the quasi-static state of a constant speed),
   so the first step after initialization has α = 0 for an unchanged input.
   When t_k − h_k falls on a
   communication point t_j (to 1e-9 h_k, as on any regular grid) the slope is
   (ω_k − ω_j) / (t_k − t_j): on a regular grid the backward difference
   (ω_k − ω_(k−1)) / h_(k−1).

Why the step's own length: the extrapolated speed change over the step,
α_k h_k = ω_k − ω̂(t_k − h_k), is never larger than the change of the input
over the same length of its history (twice that for a step longer than the
history since the start). A slope taken over a shorter base (the
previous step, which can be a 1e-6 s step to an event) would amplify a small
input change by h_k / h_(k−1) — 0.1 rad/s after a 1 µs step became an
acceleration of 1e5 rad/s² over the next 1 ms step, with fmi2OK. For a
smooth input the slope is first-order accurate in h_k whatever the grid; a
jump of the input is spread over the step that follows it (on a finer grid,
over a finer step: the results converge as the grid is refined). A constant
input gives α = 0 exactly.

Model (parameter reduced_basis_size): 0 the full finite-element model
(linkdamp.fourbar.FourBarModel, stepped by linkdamp.integrator.ExponentialIntegrator), r >= 1
its projection on a constant Ritz basis of r vectors (linkdamp.fourbar.reduced:
ReducedFourBarModel, stepped by ReducedIntegrator, the same step specialised); the state is then
[q; q'] of the reduced coordinates. exponential_reuse_tolerance > 0 (the reduced model with
iteration_scheme 1) is ReducedIntegrator's exponential_reuse: an internal step may take the matrix
exponential of an earlier one; the key it is kept by (dt and that step's state matrix) is part of the FMU
state ("exponential"), so that a restored state and a rolled-back step continue bit for bit.

Warnings (fmi2Warning, once per instance and cause): the rocker's strain
amplitude (its largest extreme-fibre strain at a Gauss point, reached at a
communication point) above the range of Table 1, over which its loss-factor laws were
fitted (below it every law is close to the small-strain loss factor), and a
link's mid-length strain beyond the elastic limit assumed for its material
(linkdamp.periodic.ELASTIC_LIMIT_STRESS). A diverging state is refused with
the links' compressive forces against their Euler loads, the usual cause.

Output crank_torque_mean: the crank torque averaged over the communication step just taken, the
h-weighted mean of linkdamp.fourbar.outputs.step_mean_crank_torque over its internal steps (each from
the step's own end states and frozen matrices); the work the crank did over the step is
crank_torque_mean × its angle increment at constant speed. It is part of the FMU state. After a lean step
(ElasticLinkage.do_step) that followed one whose crank_torque_mean no one read, it is computed when it is
read (or the FMU state taken): the same number (_pending_mean).

The history is part of the FMU state. It keeps the initialization sample, the
last 8 samples, and at most 64 in all (older samples are thinned where they
are densest), so a step longer than any before still finds its base.

Output derivatives (fmi2GetRealOutputDerivatives, order 1, maxOutputDerivativeOrder 1): the time
derivative at the current time t of each instantaneous output y(t) = Y(t, z, crank state), along the
state's own motion and the crank motion of the step just taken (continued past its end; at
initialization the constant input speed): the central difference (Y(t + ε, z₊) − Y(t − ε, z₋)) / (2 ε),
ε = RATE_OFFSET, of the outputs at z₊, z₋ = z ± ε z', z' from the model's state equation at t (with
static condensation: the slow coordinates s ± ε s', s' ± ε s'' by the condensed equation, the condensed
ones G s + h, G s' of the crank state at t ± ε, as each step sets them). It differs from the derivative
by ε² y'''/6 and rounding (ε = 1e-7 s: (2π f ε)²/6, below 1e-6 of it for content up to 4 kHz, 7e-6 at
10 kHz). crank_angle's is
the crank speed of the motion, exactly. crank_torque's is the rate of the instantaneous crank torque a
master needs for the crank's dα/dt at the point (docs/fmi.md, The crank motion within a step);
crank_torque_mean, a mean over the step just taken, has none.
"""
import math
import operator
import sys
from dataclasses import fields

import numpy as np

from linkdamp.fourbar import FourBarModel, FourBarParameters
from linkdamp.fourbar.kernel import OUTPUT_KEYS, STATUS_OK
from linkdamp.fourbar.outputs import step_mean_crank_torque
from linkdamp.fourbar.reduced import ReducedFourBarModel, ReducedIntegrator
from linkdamp.integrator import ExponentialIntegrator
from linkdamp.kinematics import CrankMotion, PolynomialCrankMotion
from linkdamp.periodic import ELASTIC_LIMIT_STRESS, TABLE1_STRAIN_RANGE, link_limits, rocker_strain_amplitude
from linkdamp_fmi.base import SlaveError, TableSlave, _check_run_state, _finite_array, _finite_number
from linkdamp_fmi.derivatives import requested_output_derivatives
from linkdamp_fmi.tables import (CRANK_SPEED_DERIVATIVE_LIMITS, ELASTIC_LINKAGE, EXPONENTIAL_REUSE_DEFAULT,
                                 ITERATION_SCHEMES, OUTPUT_DERIVATIVE_ORDERS)

_PHYSICS = tuple(f.name for f in fields(FourBarParameters) if f.name != "omega")

HISTORY_MAX = 64      # samples kept in all
HISTORY_RECENT = 8    # newest samples never thinned
SNAP = 1e-9           # t_k - h_k within SNAP h_k of a sample t_j: that sample is the base
_NEWEST = HISTORY_MAX - HISTORY_RECENT   # a full history's newest sample that record may drop
RATE_OFFSET = 1e-7    # ε [s] of the outputs' time derivatives (module docstring, Output derivatives)
_RATE_ORDERS = OUTPUT_DERIVATIVE_ORDERS[ELASTIC_LINKAGE.model_name]
_NO_RATE = {"crank_torque_mean": "a mean over the communication step just taken (crank_torque's derivative is "
                                 "the instantaneous torque's rate)"}
_TIME = operator.itemgetter(0)   # t_j of a sample [t_j, ω_j]
_isclose, _isfinite, _NAN = math.isclose, math.isfinite, math.nan
#: the methods whose work the lean path of ElasticLinkage.do_step does itself (it applies only with these
#: as this module defines them, _LEAN_OWN: on the class, not replaced on it or set on the instance, when
#: its _Lean is made)
_LEAN_STANDS_IN = ("advance", "crank_acceleration", "fused_step", "internal_steps", "update_outputs", "step_warnings",
                   "substep_count", "rollback_state", "set_model_state", "log_step_warnings", "_check_outputs",
                   "do_step")   # the last: the bridge's C lean step stands in for it too
#: the outputs the lean path of ElasticLinkage.do_step writes, in its order (that of the compiled step)
_LEAN_OUTPUTS = ("coupler_mid_strain", "rocker_mid_strain", "coupler_mid_strain_axial", "coupler_mid_strain_bending",
                 "rocker_mid_strain_axial", "rocker_mid_strain_bending", "coupler_mid_deflection",
                 "rocker_mid_deflection", "crank_angle", "rocker_angle", "crank_torque")


def history_slope(history: list[list[float]], t: float, speed: float, h: float) -> float:
    """α = (speed − ω̂(t − h)) / h [rad/s²] for the input speed [rad/s] at t [s] and a step h [s].

    history : [[t_j, ω_j], ...] chronological, t_j <= t (the inputs of the steps taken, the first
        one the input at initialization). ω̂: piecewise-linear interpolation of history and (t,
        speed). A base sample within SNAP h of t − h is used as it is: (speed − ω_j) / (t − t_j).
        If t − h is before the first sample (t_0, ω_0): the secant (speed − ω_0) / (t − t_0) when
        the history is at least h / 2 long, else (speed − ω_0) / h (ω_0 before the start).
    """
    tau = t - h
    for j in range(len(history) - 1, -1, -1):
        tj, wj = history[j]
        if tj <= tau + SNAP * h:
            if abs(tj - tau) <= SNAP * h or j == len(history) - 1:
                # on a sample, or tau between the newest sample and t: the secant to (t, speed)
                return (speed - wj) / (t - tj)
            t1, w1 = history[j + 1]
            w = min(1.0, max(0.0, (tau - tj) / (t1 - tj)))
            return (speed - (wj + w * (w1 - wj))) / h
    t0, w0 = history[0]  # t - h is before the first sample (the input at initialization)
    if t - t0 >= 0.5 * h:
        return (speed - w0) / (t - t0)  # the secant over the whole history (at least h / 2 long)
    return (speed - w0) / h  # a history too short for a slope: the speed was w0 before the start


def record(history: list[list[float]], t: float, speed: float) -> None:
    """Append the input (t, speed) of a step taken (replacing a sample at the same t), then thin."""
    if history and history[-1][0] == t:
        history[-1] = [t, speed]
    else:
        history.append([t, speed])
    while len(history) > HISTORY_MAX:
        # drop the interior, not recent, sample whose neighbours are closest (the oldest of equals)
        # gaps[i - 1] = t_(i+1) - t_(i-1) for i = 1 .. len - HISTORY_RECENT - 1
        times = list(map(_TIME, history[:len(history) - HISTORY_RECENT + 1]))
        gaps = list(map(operator.sub, times[2:], times[:-2]))
        del history[1 + gaps.index(min(gaps))]   # index: the first (oldest) of equal gaps


def interior_gaps(history: list[list[float]]) -> list[float]:
    """[t_(i+1) − t_(i−1) for each interior sample i = 1 .. len − 2] [s]: what record's thinning compares."""
    times = list(map(_TIME, history))
    return list(map(operator.sub, times[2:], times[:-2]))


class KeptHistory:
    """record for the slave's history without its search of every gap: the same samples as record.

    Made from a history, then record(history, t, speed) at every step taken, with nothing else changing the
    history in between (a restored state makes a new one). Once the history is full (HISTORY_MAX samples),
    each record appends a sample and drops one: the candidate (an interior sample outside the newest
    HISTORY_RECENT) with the smallest gap t_(i+1) − t_(i−1), the oldest of equals. The newest candidate,
    sample _NEWEST, has just left the newest HISTORY_RECENT; kept between records (None: the history is
    not full): ``low``, the smallest gap of the candidates older than the two newest, and its first place
    ``low_at``, and ``last``, the gap of the second newest (sample _NEWEST - 1). The sample dropped is then
    _NEWEST when its gap is below both (on a regular grid nearly always), else the older of the two places.
    A drop at _NEWEST changes no older candidate but the second newest, whose gap (``last``) grows; any
    other drop means finding them again. A sample replaced (the same t) changes no time."""

    __slots__ = ("low", "low_at", "last")

    def __init__(self, history: list[list[float]]):
        self._find(history)

    def _find(self, history: list[list[float]]) -> None:
        """low, low_at and last of a full history, else low None."""
        if len(history) != HISTORY_MAX:
            self.low = None
            return
        gaps = interior_gaps(history[:_NEWEST + 1])   # those of samples 1 .. _NEWEST - 1
        self.last = gaps.pop()
        self.low = min(gaps)
        self.low_at = 1 + gaps.index(self.low)   # index: the first (oldest) of equal gaps, as record

    def record(self, history: list[list[float]], t: float, speed: float) -> None:
        """record(history, t, speed)."""
        if history[-1][0] == t:
            history[-1] = [t, speed]   # the times are unchanged
            return
        history.append([t, speed])
        low = self.low
        if low is None:   # not full before: nothing dropped
            if len(history) == HISTORY_MAX:
                self._find(history)
            return
        gap, last = history[_NEWEST + 1][0] - history[_NEWEST - 1][0], self.last
        if gap < low and gap < last:   # record's choice: the newest candidate
            del history[_NEWEST]
            self.last = history[_NEWEST][0] - history[_NEWEST - 2][0]
        else:   # the oldest of the smallest: at low_at, or the second newest
            del history[self.low_at if low <= last else _NEWEST - 1]
            self._find(history)


class _Run:
    """The physics and its state: model, integrator, z = [u; u'] at time t [s], crank angle theta [rad],
    and the input history [[t_j, ω_j], ...] of the crank-acceleration estimate (module docstring).

    Derived from the model (not state): ``limits`` (link_limits), ``bound`` (_AmplitudeBound of a reduced
    model, else None), ``step_with_torque`` (ReducedIntegrator.step_with_torque, else None: the step, its
    step-mean torque and at the last internal step the outputs in one compiled call) and ``extra``, the
    outputs and rocker strain amplitude it computed for the current state (None: none; not state, a
    restored state computes them), ``kept`` (the KeptHistory that records into the history; None: to be made) and ``elastic`` ((link, its mid-strain output, elastic limit [1]) of each link).

    z is never changed in place (each step and each restored state assign a new array): the rollback
    snapshot holds it by reference, and a lean step's pending mean torque (``torque_mean``: computed when first
    read, _pending_mean) its start and end states. ``motion`` (the CrankMotion of the last step) is made when it is first
    read after a lean step of ElasticLinkage.do_step, which keeps only its four fields (``_motion_args``)."""

    @property
    def motion(self):
        motion = self._motion
        if motion is None:   # after a lean step: its fields, finite floats
            motion = self._motion = CrankMotion.of_floats(*self._motion_args)
        return motion

    @motion.setter
    def motion(self, motion):
        self._motion = motion

    @property
    def torque_mean(self):
        """crank_torque_mean of the last step [N m] (None: none taken, crank_torque); after a lean step of
        ElasticLinkage.do_step computed when first read (_pending_mean)."""
        mean = self._torque_mean
        if type(mean) is tuple:   # a lean step's pending mean
            value = _pending_mean(self.model, mean)
            self.resolved = (mean, value)   # for ElasticLinkage.crank_torque_mean of the same step
            mean = self._torque_mean = value
        return mean

    @torque_mean.setter
    def torque_mean(self, mean):
        self._torque_mean = mean

    def __init__(self, model, integrator, t, theta, z, speed):
        self.model, self.integrator, self.t, self.theta, self.z = model, integrator, t, theta, z
        self.motion = CrankMotion(t, theta, speed, 0.0)   # the crank motion of the last step
        self.history: list[list[float]] = [[float(t), float(speed)]]
        self.kept = None
        self.torque_mean = None   # crank_torque_mean of the last step (None: none taken, crank_torque)
        self.resolved = (None, None)   # (the pending mean last computed by torque_mean, its value)
        self.limits = link_limits(model.params)   # fixed parameters: once per model, not per step
        self.elastic = tuple((link, f"{link}_mid_strain", self.limits[f"elastic_limit_{link}"])
                             for link in ("coupler", "rocker"))
        reduced = isinstance(model, ReducedFourBarModel)
        self.bound = _AmplitudeBound(model) if reduced else None
        self.step_with_torque = integrator.step_with_torque if isinstance(integrator, ReducedIntegrator) else None
        self.extra = None
        #: (d²ω/dt² [rad/s³], ..., d⁵ω/dt⁵ [rad/s⁶], each or None) set for the next doStep, or None (none
        #: set): part of the physics' state while set, so that a refused step restores them with it
        self.speed_derivatives = None


_ORDER_NAMES = {1: "first", 2: "second", 3: "third", 4: "fourth", 5: "fifth"}
_SPEED_ORDERS = tuple(range(1, len(CRANK_SPEED_DERIVATIVE_LIMITS) + 1))   # 1 to 5
_SPEED_VR = next(i for i, v in enumerate(ELASTIC_LINKAGE.variables) if v.name == "crank_speed")   # its valueReference


def _speed_derivative_refusal(order: int, value) -> str | None:
    """Why `value` is no derivative of crank_speed of order 2 to 5 (a finite number within
    CRANK_SPEED_DERIVATIVE_LIMITS), or None: it is one."""
    bound = CRANK_SPEED_DERIVATIVE_LIMITS[order - 1]
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
            or abs(value) > bound):
        return (f"{_ORDER_NAMES[order]} derivative of input crank_speed must be in [{-bound!r}, {bound!r}] "
                f"[rad/s{order + 1}], got {value!r}")
    return None


def _motion_of(fields: list[float]):
    """The crank motion of a state's "motion" entry: 4 fields a CrankMotion, 6 or 8 a PolynomialCrankMotion."""
    return CrankMotion(*fields) if len(fields) == 4 else PolynomialCrankMotion(*fields)


def _motion_fields(m) -> list[float]:
    """A state's "motion" entry of the crank motion m (the inverse of _motion_of): 8 fields only with a
    derivative of order 4 or 5 (a state of a motion without them is as before they existed)."""
    if type(m) is CrankMotion:
        return [m.t0, m.theta0, m.omega0, m.alpha]
    if m.crackle == 0.0 and m.pop == 0.0:
        return [m.t0, m.theta0, m.omega0, m.alpha, m.jerk, m.jerk_rate]
    return [m.t0, m.theta0, m.omega0, m.alpha, m.jerk, m.jerk_rate, m.crackle, m.pop]


def _pending_mean(model, pending: tuple) -> float:
    """crank_torque_mean [N m] of a lean step of ElasticLinkage.do_step, which leaves it to be computed when it is
    read: pending = (mean_torque, z0, z1, t, h, theta, speed, alpha), the compiled step's advance.mean_torque
    (ReducedKernel.advancer), the step's start and end states (arrays never changed in place), its communication
    point and size [s] and its CrankMotion's other fields (t0 = t). The number the step would have given
    computing it at once: ldk_advance's step-mean torque is mean_torque of the same states and motion, which
    ldk_step_mean_torque computes alone (the crank states' geometries through the angle cache: the same bits);
    where that fails, step_mean_crank_torque (the compiled one again, then the Python one), as the general
    path's ReducedIntegrator.step_with_torque does; then fused_step's work / h.

    SlaveError naming crank_torque_mean where the mean is not finite or cannot be computed. That is not excluded
    for a committed step with finite strains, so it is refused loudly rather than read as NaN: the mean is
    linear in (z0, z1) with coefficients of the model's matrices at the step's start, midpoint and end, finite
    for the step's finite states, but it solves with the midpoint's stiffness K (the step's own exponential
    does not), which is singular or indefinite where a link's compressive force reaches its Euler load (the
    compiled Cholesky then fails, the Python solve may overflow or raise), and its sums may overflow where the
    strains do not. Taken at once, such a step was refused (an output not finite, or the step's exception)."""
    mean_torque, z0, z1, t, h, theta, speed, alpha = pending
    motion = CrankMotion.of_floats(t, theta, speed, alpha)
    torque = mean_torque(z0, z1, t + 0.0, h, motion)
    if torque is None:   # the compiled one failed
        try:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
                torque = step_mean_crank_torque(model, t + 0.0, h, z0, z1, motion)
        except Exception as e:
            raise SlaveError(f"output crank_torque_mean, the mean crank torque over the step from t = {t!r} s by "
                             f"{h!r} s, could not be computed: {type(e).__name__}: {e}") from e
    mean = (0.0 + h * torque) / h   # fused_step's work / h
    if not _isfinite(mean):
        raise SlaveError(f"output crank_torque_mean, the mean crank torque over the step from t = {t!r} s by {h!r} "
                         f"s, is not finite ({mean!r} [N.m]): the state diverged or left the range where the model "
                         f"holds")
    return mean


def _states_along(model, t: float, z: np.ndarray, motion, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """(z₊, z₋) = z ± ε z' of the state z (2 n_dof,) at t [s] under the crank motion, z' from the model's
    state equation; with static condensation the slow coordinates so and the condensed ones set from them
    with (G, h) of the crank state at t ± ε (ElasticLinkage's module docstring, Output derivatives)."""
    n = model.n_dof
    nc = getattr(model, "condensed", 0)
    if not nc:
        zd = model.rhs(t, z, motion)
        return z + eps * zd, z - eps * zd
    ns = n - nc
    q, qd = z[:n], z[n:]
    Mc, Cc, Kc, pc = model.condensed_matrices(t, q, qd, motion)
    s, sd = q[:ns], qd[:ns]
    sdd = np.linalg.solve(Mc, pc - Cc @ sd - Kc @ s)
    out = []
    for e in (eps, -eps):
        G, h = model.static_part(t + e, motion)
        s1, sd1 = s + e * sd, sd + e * sdd
        out.append(np.concatenate((s1, G @ s1 + h, sd1, G @ sd1)))
    return out[0], out[1]


class _AmplitudeBound:
    """Whether the reduced model's rocker strain amplitude (rocker_strain_amplitude_at) is certainly within a
    limit, without its crank kinematics again (in Python): step_warnings computes the exact amplitude only
    when this cannot tell.

    The rocker's Gauss-point strains are x = S(φ4) q, S(φ4) = S0 + cos φ4 S1 + sin φ4 S2 (the model's
    _SP; the first n_el rows the axial strains ε, the others the curvatures κ); here they are evaluated
    as [1, cos φ4, sin φ4] @ (S' q), S' the same with the curvature rows times h/2, φ4 the rocker_angle
    output of the same state. That differs from the exact evaluation only by rounding and by the last
    bits of φ4 (computed in C or in Python): below 1e-14 max|S'_i| √r |q| in each of |ε| and h/2 |κ|;
    the margin taken in the amplitude max(|ε| + h/2 |κ|) is 1e5 times twice that."""

    def __init__(self, model):
        r, ns, n = model.n_dof, model._n_strain, model.n_el
        half_h = 0.5 * model.rocker.height
        sp = np.array(model._SP, dtype=float).reshape(3, ns, r)
        sp[:, n:, :] *= half_h
        self.parts = np.ascontiguousarray(sp.reshape(3 * ns, r))
        self.r, self.ns, self.n_el = r, ns, n
        self.margin = 2e-9 * float(np.max(np.abs(sp))) * math.sqrt(r)

    def estimate_at_most(self, amplitude: float, q_norm: float, limit: float) -> bool:
        """True if the exact amplitude is certainly <= limit, from an evaluation `amplitude` of it by the
        compiled kernel (its S(φ4) q at the same state, |q| = q_norm): it differs from the exact one by
        rounding and the last bits of φ4 as this class's own evaluation does, within the same margin."""
        return amplitude + self.margin * q_norm <= limit

    def at_most(self, z: np.ndarray, phi4: float, limit: float) -> bool:
        """True if the exact amplitude at the state z (rocker angle phi4 [rad]) is certainly <= limit."""
        q = z[:self.r]
        n = self.n_el
        x = np.array((1.0, math.cos(phi4), math.sin(phi4))) @ (self.parts @ q).reshape(3, self.ns)
        np.abs(x, out=x)
        amp = (x[:n, None] + x[n:].reshape(n, -1)).max()
        return self.estimate_at_most(float(amp), math.sqrt(float(q @ q)), limit)


def _one_step_max(internal_step: float) -> float:
    """The largest h [s] with substep_count(h, internal_step) == 1, i.e. h / internal_step * (1 − 1e-12) <= 1:
    for 0 < h, that test is h <= this (it is monotone in h, each operation rounding monotonically)."""
    def one(h):
        return h / internal_step * (1.0 - 1e-12) <= 1.0

    h = internal_step / (1.0 - 1e-12)
    while not one(h):
        h = math.nextafter(h, 0.0)
    while one(math.nextafter(h, math.inf)):
        h = math.nextafter(h, math.inf)
    return h


class _Lean:
    """What ElasticLinkage.do_step's lean path needs of a _Run, gathered once (not state; remade for another
    _Run): the run, its integrator, the compiled step's advance (ReducedKernel.advancer), its mean_torque, its
    lean_step (``step``) and lean_step's parts for the FMU's binary (``c_step``: the binary takes the lean step
    itself, the same as do_step's, build/export/pyfmi2_bridge.c's linkage_lean_step), the strains' range ±strain_limit [1], the input's range (lo, hi as _bounds gives them),
    the longest step of one internal step (one_step [s], _one_step_max), the amplitude bound's margin and the top
    of Table 1's range, and each link's elastic limit [1] (coupler, rocker)."""

    __slots__ = ("run", "integrator", "advance", "mean_torque", "step", "c_step", "strain_limit", "speed_lo", "speed_hi",
                 "one_step", "margin", "table1_hi", "elastic_c", "elastic_r")


class ElasticLinkage(TableSlave):
    table = ELASTIC_LINKAGE
    input_derivatives_taken = "the derivatives of orders 1 to 5"
    #: advance takes a communication step of one internal step with the compiled model in fused_step (False:
    #: always internal_steps, the general loop, which gives the same numbers; the tests compare them)
    fast_path = True
    #: do_step takes the common step (step mode, one internal step of the compiled model, no input derivative,
    #: the history's newest sample at or before t - h) by its lean path, the same numbers as the general
    #: one (TableSlave.do_step and advance; False: always the general path; the tests compare them)
    lean_step = True
    _lean = None   # the _Lean of the current _Run (None: not made yet)
    #: crank_torque_mean is computed when read after a lean step (_pending_mean); held in _crank_torque_mean
    computed_outputs = ("crank_torque_mean",)
    #: crank_torque_mean was read since the last lean step: the next one computes its mean torque with the step
    #: (a master that reads it at every step pays no separate call), else leaves it to the read
    _mean_read = False

    @property
    def crank_torque_mean(self):
        """Output crank_torque_mean [N m]; after a lean step computed here when first read (SlaveError naming it
        where it is not finite, _pending_mean), once for this attribute and the run's torque_mean."""
        self._mean_read = True
        mean = self._crank_torque_mean
        if type(mean) is tuple:   # a lean step's pending mean
            run = self._model
            if run._torque_mean is mean:
                mean = run.torque_mean
            else:
                pending, value = run.resolved
                mean = value if pending is mean else _pending_mean(run.model, mean)
            self._crank_torque_mean = mean
        return mean

    @crank_torque_mean.setter
    def crank_torque_mean(self, mean):
        self._crank_torque_mean = mean

    def create_model(self, p):
        params = FourBarParameters(**{name: p[name] for name in _PHYSICS})
        condense = p["condensation_frequency"] or None   # 0: no static condensation
        if p["reduced_basis_size"]:   # the reduced model (its own lean integrator), else the full one
            model = ReducedFourBarModel(params, p["reduced_basis_size"], condense_above=condense)
            integrate = ReducedIntegrator
        else:   # the full model is never condensed (the parameter's description)
            if condense is not None:
                self.log(f"condensation_frequency = {condense!r} Hz has no effect: reduced_basis_size = 0 "
                         f"selects the full model, which is never condensed")
            model, integrate = FourBarModel(params), ExponentialIntegrator
        options = {}
        reuse = p["exponential_reuse_tolerance"]
        if reuse and (integrate is not ReducedIntegrator or ITERATION_SCHEMES[p["iteration_scheme"]] != "forcing"):
            if reuse != EXPONENTIAL_REUSE_DEFAULT:   # a value set for a model it does not apply to (the default: silent)
                self.log(f"exponential_reuse_tolerance = {reuse!r} has no effect: it applies to the reduced model "
                         f"(reduced_basis_size >= 1) with iteration_scheme 1")
        elif reuse:
            options["exponential_reuse"] = reuse
        integrator = integrate(model, tol=p["iteration_tolerance"], pade_delta=p["pade_tolerance"],
                               iteration=ITERATION_SCHEMES[p["iteration_scheme"]], **options)
        # the input at initialization (checked by then); a state being restored replaces it all
        speed = float(self.crank_speed) if math.isfinite(self.crank_speed) else 0.0
        t0, theta0 = self._start_time, p["initial_crank_angle"]
        return _Run(model, integrator, t0, theta0, model.quasi_static_state(t0, CrankMotion(t0, theta0, speed, 0.0)),
                    speed)

    def set_real_input_derivatives(self, vrs, orders, values):
        """fmi2SetRealInputDerivatives: the derivatives of crank_speed of orders 1 to 5 for the next doStep
        (module docstring), each within CRANK_SPEED_DERIVATIVE_LIMITS; all or nothing. Orders 2 to 5 need
        the initialized instance (after fmi2ExitInitializationMode), order 1 is taken in initialization mode
        too."""
        if not (len(vrs) == len(orders) == len(values)):
            raise SlaveError(f"{len(vrs)} valueReferences, {len(orders)} orders, {len(values)} values")
        first, higher = [], {}
        for vr, order, value in zip(vrs, orders, values):
            if vr == _SPEED_VR and (isinstance(order, bool) or order not in _SPEED_ORDERS):
                raise SlaveError(f"input crank_speed: derivative order must be 1 to {_SPEED_ORDERS[-1]} (the speed "
                                 f"polynomial of the step), got {order!r}")
            if order == 1 or vr != _SPEED_VR:
                first.append((vr, order, value))   # the base's checks and messages (the input, its range)
                continue
            refusal = _speed_derivative_refusal(order, value)
            if refusal is not None:
                raise SlaveError(refusal)
            higher[order] = float(value)
        if higher and self._model is None:
            raise SlaveError(f"fmi2SetRealInputDerivatives of order {min(higher)} of crank_speed before "
                             f"fmi2ExitInitializationMode: orders 2 to {_SPEED_ORDERS[-1]} are taken by the "
                             f"initialized instance")
        if first:
            self.accept_input_derivatives(*(list(x) for x in zip(*first)))
        if higher:
            run = self._model
            pending = list(run.speed_derivatives or (None,) * (len(_SPEED_ORDERS) - 1))
            for order, value in higher.items():
                pending[order - 2] = value
            run.speed_derivatives = tuple(pending)

    def crank_acceleration(self, t: float, h: float) -> float:
        """α_k [rad/s²] of the step from t [s] by h [s] (module docstring)."""
        given = self.input_derivative("crank_speed")
        if given is not None:
            return given
        return history_slope(self.model.history, t, float(self.crank_speed), h)

    def get_real_output_derivatives(self, vrs, orders):
        """fmi2GetRealOutputDerivatives: [dy/dt at the current time for each output y of vrs] (module docstring,
        Output derivatives); SlaveError naming a variable that is no output, crank_torque_mean, an order other
        than 1, or a call before fmi2ExitInitializationMode."""
        request = requested_output_derivatives(self, vrs, orders, _RATE_ORDERS, _NO_RATE)
        rates = self.output_rates()
        out = []
        for name, _ in request:
            value = rates[name]
            if not math.isfinite(value):
                raise SlaveError(f"output {name}: its derivative of order 1 is not finite ({value!r})")
            out.append(float(value))
        return out

    def output_rates(self) -> dict:
        """{output: its time derivative at the current time} of the 11 instantaneous outputs [unit/s] (module
        docstring, Output derivatives)."""
        run = self._model
        t, z, motion, model = run.t, run.z, run.motion, run.model
        ahead, behind = _states_along(model, t, z, motion, RATE_OFFSET)
        hi, lo = model.outputs(t + RATE_OFFSET, ahead, motion), model.outputs(t - RATE_OFFSET, behind, motion)
        rates = {k: (hi[k] - lo[k]) / (2.0 * RATE_OFFSET) for k in hi}
        rates["crank_angle"] = motion.state(t)[1]
        return rates

    def advance(self, t, h):
        run, speed = self._model, float(self.crank_speed)
        alpha = self.crank_acceleration(t, h)
        higher = run.speed_derivatives
        if higher is None:
            motion = run.motion = CrankMotion(t, run.theta, speed, alpha)
            theta1 = run.theta + speed * h + 0.5 * alpha * h * h
        else:   # the Taylor polynomial of the derivatives set for this step (they apply to it only)
            run.speed_derivatives = None
            motion = run.motion = PolynomialCrankMotion.from_speed_derivatives(t, run.theta, speed, (alpha,) + higher)
            theta1 = motion.angle_after(h)
        run.extra = None
        if run.step_with_torque is not None and self.substep_count(h, self.internal_step) == 1 and self.fast_path:
            z, work, extra = self.fused_step(run, t, h, motion)
        else:
            z, work, extra = self.internal_steps(run, t, h, motion)
        run.z, run.t, run.theta = z, t + h, theta1
        run.torque_mean = work / h
        run.extra = extra
        if run.kept is None:
            run.kept = KeptHistory(run.history)
        run.kept.record(run.history, t, speed)

    def do_step(self, current_time, step_size):
        """TableSlave.do_step; the common step by a lean path with the same result (lean_step).

        The lean path computes the step from the state as advance and fused_step do, checks its outputs and
        only then commits it: no rollback snapshot, as nothing is changed before the checks pass. Anything
        else goes to the general path, which takes the step from the same, unchanged state: a mode other
        than step, a communication point the general path would refuse, an input derivative of any order set
        (crank_acceleration, speed_derivatives), a step of more than one internal step, an input or step that
        is not a float in range, no compiled
        step yet (the first step makes it), a step the compiled kernel did not complete (not converged, or
        to be re-taken in Python), an output out of its range or not finite, and any exception. Where a
        warning may be due, step_warnings decides as after the general path (once committed). The step's
        crank_torque_mean is computed with it only if it was read since the last lean step, else when it is
        read (_pending_mean; the same number: a master that never reads it never pays for it)."""
        lean, run = self._lean, self._model
        if (lean is None or lean.run is not run or self._input_derivatives or run.speed_derivatives is not None
                or self._mode != "step" or type(step_size) is not float or not (self.lean_step and self.fast_path)):
            return self._general_step(current_time, step_size)
        speed, history, ok, end = self.crank_speed, run.history, False, self._time
        try:
            # a float input in range; one internal step (substep_count(h, internal_step) == 1), finite, > 0;
            # current_time the end of the last step as TableSlave.do_step accepts it
            # (isclose's abs_tol alone accepts at once)
            if (type(speed) is float and lean.speed_lo <= speed <= lean.speed_hi and 0.0 < step_size <= lean.one_step
                    and (current_time == end or abs(current_time - end) <= 1e-9 * step_size
                         or _isclose(current_time, end, rel_tol=1e-9, abs_tol=1e-9 * step_size))):
                tj, wj = history[-1]
                theta = run.theta
                # history_slope when the newest sample is the base; CrankMotion's fields finite
                alpha = (speed - wj) / (current_time - tj) if tj <= (current_time - step_size) + SNAP * step_size else _NAN
                if _isfinite(alpha + theta):
                    # the step, its outputs and their check in one compiled call (ReducedKernel.advancer's
                    # lean_step: advance's with CrankMotion(current_time, theta, speed, alpha), the six strains
                    # within ±strain_limit, NaN not, and every output finite: a sum that overflows sends a finite
                    # step to the general path); its mean torque with them only if crank_torque_mean was read
                    # since the last lean step (_mean_read), else computed when read (_pending_mean): the same
                    t_end, z0 = current_time + step_size, run.z
                    z, v = lean.step(z0, current_time + 0.0, step_size, current_time, theta, speed, alpha, t_end,
                                     self._mean_read, lean.strain_limit)
                    ok = z is not None
        except Exception:   # the general path takes the step again, and refuses it with its message
            ok = False
        if not ok:
            return self._general_step(current_time, step_size)
        # commit (nothing below can fail); v: info (5), the mean torque, the 11 outputs, amplitude, |q|, check
        extra = v[6:19]
        cs, rs, csa, csb, rsa, rsb, cd, rd, ca, ra, ct, amp, q_norm = extra
        torque_mean = ((0.0 + step_size * v[5]) / step_size if v[3]    # fused_step's work / h
                       else (lean.mean_torque, z0, z, current_time, step_size, theta, speed, alpha))   # pending
        run._motion, run._motion_args, run.z, run.t = None, (current_time, theta, speed, alpha), z, t_end
        run.theta = theta + speed * step_size + 0.5 * alpha * step_size * step_size
        self._mean_read = False
        run._torque_mean, run.extra = torque_mean, extra
        if v[2]:
            integrator = lean.integrator
            integrator.exponentials += int(v[2])
            if integrator.exponential_reuse:   # its new exponential is the kept one now
                integrator.keep_exponential()
        if run.kept is None:
            run.kept = KeptHistory(history)
        run.kept.record(history, current_time, speed)
        # update_outputs
        self.coupler_mid_strain, self.rocker_mid_strain, self.coupler_mid_strain_axial = cs, rs, csa
        self.coupler_mid_strain_bending, self.rocker_mid_strain_axial, self.rocker_mid_strain_bending = csb, rsa, rsb
        self.coupler_mid_deflection, self.rocker_mid_deflection, self.crank_angle = cd, rd, ca
        self.rocker_angle, self.crank_torque, self._crank_torque_mean = ra, ct, torque_mean
        self._time = t_end
        self._steps += 1
        if (("table1" not in self._warned and not amp + lean.margin * q_norm <= lean.table1_hi)
                or abs(cs) > lean.elastic_c or abs(rs) > lean.elastic_r):
            self.log_step_warnings()   # step_warnings decides (the bound cannot tell, or a strain is beyond)
        return True

    def _prepare(self):
        TableSlave._prepare(self)
        self._mean_read = False   # the initial outputs' check read crank_torque_mean, not the master

    def _general_step(self, current_time, step_size):
        """TableSlave.do_step; then the _Lean of the run once its compiled step exists."""
        read = self._mean_read   # as the master left it (the step's own checks read crank_torque_mean)
        try:
            ok = TableSlave.do_step(self, current_time, step_size)
        finally:
            self._mean_read = read
        run = self._model
        if (self._lean is None or self._lean.run is not run) and run is not None:
            self._lean = self._make_lean(run)
        return ok

    def _make_lean(self, run):
        """The _Lean of run, or None where the lean path never applies (the full model, the general loop
        only, no compiled step yet, another table than one Real input, outputs other than those it writes
        or with other ranges, one of the methods it stands in for replaced, _LEAN_STANDS_IN)."""
        integrator = run.integrator
        advance = getattr(integrator, "_advance", None)   # ReducedIntegrator's compiled step, after its first
        inputs = self._input_bounds
        if run.step_with_torque is None or not self.fast_path or advance is None or len(inputs) != 1:
            return None
        own = vars(self)
        if any(name in own or getattr(type(self), name) is not f for name, f in zip(_LEAN_STANDS_IN, _LEAN_OWN)):
            return None   # a method the lean path stands in for is another (a subclass's, a patched one)
        # the outputs' ranges as the lean path checks them: the six strains within one symmetric range, the
        # others without min/max (finite); and the compiled step's outputs those it writes
        bounds = {v.name: (lo, hi) for v, lo, hi in self._real_outputs}
        big = sys.float_info.max
        lim = bounds[_LEAN_OUTPUTS[0]][1]
        if (OUTPUT_KEYS != _LEAN_OUTPUTS or set(bounds) != set(_LEAN_OUTPUTS) | {"crank_torque_mean"}
                or any(bounds[name] != (-lim, lim) for name in _LEAN_OUTPUTS[:6])
                or any(bounds[name] != (-big, big) for name in _LEAN_OUTPUTS[6:] + ("crank_torque_mean",))):
            return None
        lean = _Lean()
        lean.run, lean.integrator, lean.advance, lean.strain_limit = run, integrator, advance, lim
        lean.mean_torque, lean.step = advance.mean_torque, advance.lean_step
        (_, lean.speed_lo, lean.speed_hi), = inputs
        lean.one_step = _one_step_max(float(self.internal_step))
        lean.margin, lean.table1_hi = run.bound.margin, TABLE1_STRAIN_RANGE[1]
        limits = {output: limit for _, output, limit in run.elastic}
        lean.elastic_c, lean.elastic_r = limits[OUTPUT_KEYS[0]], limits[OUTPUT_KEYS[1]]
        # for the FMU's binary: the advancer's parts, then these values (as made here) and the history's sizes
        lean.c_step = advance.c_step + (lean.speed_lo, lean.speed_hi, lean.one_step, lean.strain_limit, lean.margin,
                                        lean.table1_hi, lean.elastic_c, lean.elastic_r, lean.mean_torque, integrator,
                                        HISTORY_MAX, _NEWEST)
        return lean

    def fused_step(self, run, t: float, h: float, motion):
        """internal_steps for one internal step with the compiled fused step (run.step_with_torque):
        substeps gives [(t + 0 · h, h)], and the same arithmetic without the loop."""
        t0 = t + 0.0
        step, torque, extra = run.step_with_torque(run.z, t0, h, motion, t + h)
        if not step.converged:
            raise self.step_failed(t0, step)
        return step.z, 0.0 + h * torque, extra

    def internal_steps(self, run, t: float, h: float, motion):
        """(z at t + h, the work h · crank_torque_mean [J], extra of the last internal step or None) of the
        internal steps of substeps(t, h, internal_step) from run.z, crank motion `motion`."""
        z, work, extra = run.z, 0.0, None
        fused = run.step_with_torque
        steps = self.substeps(t, h, self.internal_step)
        last = len(steps) - 1
        for j, (tj, dt) in enumerate(steps):   # one internal step each
            if fused is not None:   # the step, its mean torque and (last) the outputs at t + h in one call
                step, torque, extra = fused(z, tj, dt, motion, t + h if j == last else None)
                if not step.converged:
                    raise self.step_failed(tj, step)
                z1 = step.z
            else:
                z1 = self.integrate(run.integrator, z, tj, dt, motion)
                torque = step_mean_crank_torque(run.model, tj, dt, z, z1, motion)
            work += dt * torque
            z = z1
        return z, work, extra

    def update_outputs(self):
        run = self._model
        if run.extra is not None:   # computed with the step (the same numbers as run.model.outputs)
            # plain instance attributes (TableSlave): one dict update instead of a setattr each
            vars(self).update(zip(OUTPUT_KEYS, run.extra))   # zip stops at the 11 outputs
        else:
            for name, value in run.model.outputs(run.t, run.z, run.motion).items():
                setattr(self, name, value)
        self.crank_torque_mean = self.crank_torque if run.torque_mean is None else run.torque_mean

    def divergence_cause(self):
        return self.model.model.divergence_cause(float(self.crank_speed))

    def step_warnings(self):
        run = self._model
        lo, hi = TABLE1_STRAIN_RANGE
        out = []
        if "table1" in self._warned:  # once warned, not again
            amp = 0.0
        elif run.extra is not None and run.bound.estimate_at_most(run.extra[11], run.extra[12], hi):
            amp = 0.0  # provably not above the range (compiled estimate): the exact amplitude would not warn either
        elif run.bound is not None and run.extra is None and run.bound.at_most(run.z, self.rocker_angle, hi):
            amp = 0.0  # likewise, evaluated here
        elif isinstance(run.model, ReducedFourBarModel):
            amp = run.model.rocker_strain_amplitude_at(run.t, run.z, run.motion)  # geometry of the outputs
        else:
            amp = rocker_strain_amplitude(run.model, run.motion.state(run.t)[0], run.z, "instantaneous")
        if amp > hi:
            out.append(("table1", f"the rocker's strain amplitude {amp:.4g} [1] is above the range of Table 1, "
                                  f"[{lo:.4g}, {hi:.4g}] [1], over which its loss-factor laws were fitted: "
                                  f"the damping (damping_model = {run.model.params.damping_model}) is extrapolated"))
        for link, output, limit in run.elastic:
            strain = getattr(self, output)
            if abs(strain) > limit:
                out.append((f"elastic_{link}", f"{link}_mid_strain = {strain:.4g} [1] is beyond the {link}'s "
                            f"elastic limit {limit:.4g} [1] (assumed {ELASTIC_LIMIT_STRESS[link] / 1e6:g} MPa "
                            f"/ E): the linear-elastic model no longer holds"))
        return out

    def model_state(self):
        # of the integrator, only the kept exponential's key changes results (exponential_reuse_tolerance > 0;
        # a reused exponential of the same arrays equals a recomputed one)
        run = self._model
        return self._run_state([list(s) for s in run.history], run.torque_mean)

    def rollback_state(self):
        # complete without a deep copy: the history's samples are replaced or deleted, never changed in
        # place (KeptHistory.record, set_model_state), so a copy of its list keeps them; z by reference (_Run);
        # a pending mean torque as it is (its arrays by reference too), not computed
        run = self._model
        return self._run_state(list(run.history), run._torque_mean)

    def _run_state(self, history, torque_mean):
        """The physics' state with `history` as its input history and torque_mean; "speed_derivatives" only
        while orders 2 to 5 are set for the next doStep."""
        run = self._model
        state = {"z": run.z, "t": run.t, "theta": run.theta, "motion": _motion_fields(run.motion),
                 "history": history, "torque_mean": torque_mean}
        if run.speed_derivatives is not None:
            state["speed_derivatives"] = list(run.speed_derivatives)
        key = run.integrator.kept_exponential() if isinstance(run.integrator, ReducedIntegrator) else None
        if key is not None:   # [dt, F_kept, s_kept] of the exponential kept (exponential_reuse_tolerance > 0)
            state["exponential"] = key
        return state

    def check_model_state(self, run, state, time):
        z, t = _check_run_state(state, {"z", "t", "theta", "motion", "history", "torque_mean"}, run.model.n_dof,
                                "elastic displacements and velocities", time)
        theta = _finite_number(state["theta"], "theta")
        motion = state["motion"]
        if not (isinstance(motion, list) and len(motion) in (4, 6, 8)):
            raise ValueError(f"motion must be [t0, theta0, omega0, alpha], [t0, theta0, omega0, alpha, jerk, "
                             f"jerk_rate] or [t0, theta0, omega0, alpha, jerk, jerk_rate, crackle, pop], "
                             f"got {motion!r}")
        motion = [_finite_number(m, "motion") for m in motion]
        pending = state.get("speed_derivatives")
        if pending is not None:
            if not (isinstance(pending, list) and len(pending) in (2, 4)):
                raise ValueError(f"speed_derivatives must be [d2 crank_speed, ..., d5 crank_speed] (each a number or "
                                 f"None; a state of orders 2 and 3 only: two), got {pending!r}")
            for order, value in zip(_SPEED_ORDERS[1:], pending):
                refusal = None if value is None else _speed_derivative_refusal(order, value)
                if refusal is not None:
                    raise ValueError(f"speed_derivatives: {refusal}")
            pending = tuple(None if v is None else float(v) for v in pending)
            pending += (None,) * (len(_SPEED_ORDERS) - 1 - len(pending))
        history = state["history"]
        if not (isinstance(history, list) and 1 <= len(history) <= HISTORY_MAX
                and all(isinstance(s, list) and len(s) == 2 for s in history)):
            raise ValueError(f"history must be 1 to {HISTORY_MAX} samples [t, crank_speed]")
        history = [[_finite_number(a, "history time"), _finite_number(w, "history crank_speed")]
                   for a, w in history]
        times = [s[0] for s in history]
        if any(b <= a for a, b in zip(times, times[1:])) or times[-1] > t:
            raise ValueError(f"history times must increase and not pass t = {t!r} s")
        mean = state["torque_mean"]
        mean = None if mean is None else _finite_number(mean, "torque_mean")
        key = state.get("exponential")
        if key is not None:   # [dt, F, s] of the kept exponential: dt > 0, F finite, s > 0, of the step's size
            n2 = 2 * (run.model.n_dof - getattr(run.model, "condensed", 0))
            if not (isinstance(key, list) and len(key) == 3):
                raise ValueError(f"exponential must be [dt, F, s] (the kept exponential's step [s], state matrix "
                                 f"and balancing), got {type(key).__name__}")
            dt = _finite_number(key[0], "exponential's dt")
            if not dt > 0.0:
                raise ValueError(f"exponential's dt must be > 0 [s], got {dt!r}")
            s = _finite_array(key[2], (n2,), "exponential's balancing s")
            if not np.all(s > 0.0):
                raise ValueError("exponential's balancing s must be > 0")
            key = [dt, _finite_array(key[1], (n2, n2), "exponential's state matrix F"), s]
        return {"z": z, "t": t, "theta": theta, "motion": motion, "history": history, "torque_mean": mean,
                "speed_derivatives": pending, "exponential": key}

    def set_model_state(self, state):
        run = self.model
        run.z = np.array(state["z"], dtype=float)
        run.t, run.theta = float(state["t"]), float(state["theta"])
        run.motion = _motion_of(state["motion"])
        run.history = [[float(a), float(w)] for a, w in state["history"]]
        run.kept = None
        mean = state["torque_mean"]   # None, a number or (rollback_state's) a pending mean
        run.torque_mean = mean if mean is None or type(mean) is tuple else float(mean)
        run.extra = None
        pending = state.get("speed_derivatives")
        run.speed_derivatives = None if pending is None else tuple(pending)
        if isinstance(run.integrator, ReducedIntegrator):
            run.integrator.set_kept_exponential(state.get("exponential"))


#: ElasticLinkage's own methods of _LEAN_STANDS_IN (as defined here, before anything may replace them)
_LEAN_OWN = tuple(getattr(ElasticLinkage, name) for name in _LEAN_STANDS_IN)
