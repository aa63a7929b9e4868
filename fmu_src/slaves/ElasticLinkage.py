"""FMU slave ElasticLinkage: linkdamp.fourbar behind the interface table linkdamp_fmi.tables.ELASTIC_LINKAGE.

The crank motion over a communication step [t_k, t_k + h_k] is extrapolated
linearly from the input history (crank_speed ω_k at t_k and ω_(k−1) at
t_(k−1) = t_k − h_(k−1)):

    α_k = (ω_k − ω_(k−1)) / h_(k−1)       (0 on the first step after initialization)
    ω(t) = ω_k + α_k (t − t_k),   θ(t) = θ_k + ω_k (t − t_k) + α_k (t − t_k)² / 2,

so the inertia loads of the crank's acceleration enter the step
(a linkdamp.kinematics.CrankMotion, the model's input) and θ_(k+1) = θ_k + ω_k h_k + α_k h_k² / 2.
A constant crank speed gives α_k = 0 exactly (the constant-speed results are
those of a held speed, bit for bit). ω_(k−1) and h_(k−1) are part of the FMU
state.
"""
from dataclasses import fields

import numpy as np

from linkdamp.fourbar import FourBarModel, FourBarParameters
from linkdamp.integrator import ExponentialIntegrator
from linkdamp.kinematics import CrankMotion
from linkdamp_fmi.base import TableSlave
from linkdamp_fmi.tables import ELASTIC_LINKAGE

_PHYSICS = tuple(f.name for f in fields(FourBarParameters) if f.name != "omega")


class _Run:
    """The physics and its state: model, integrator, z = [u; u'] at time t [s], crank angle theta [rad],
    the crank motion of the last step (CrankMotion), and the input history of the extrapolation: previous_speed ω_(k−1) [rad/s] and previous_step
    h_(k−1) [s] of the last step taken (None before the first step)."""

    def __init__(self, model, integrator, t, theta, z):
        self.model, self.integrator, self.t, self.theta, self.z = model, integrator, t, theta, z
        self.motion = CrankMotion(t, theta, 0.0, 0.0)
        self.previous_speed: float | None = None
        self.previous_step: float | None = None

    def crank_acceleration(self, speed: float) -> float:
        """α_k = (ω_k − ω_(k−1)) / h_(k−1) [rad/s²] for the input ω_k = speed [rad/s]; 0 without history."""
        if self.previous_speed is None:
            return 0.0
        return (speed - self.previous_speed) / self.previous_step


class ElasticLinkage(TableSlave):
    table = ELASTIC_LINKAGE

    def create_model(self, p):
        model = FourBarModel(FourBarParameters(**{name: p[name] for name in _PHYSICS}))
        integrator = ExponentialIntegrator(model, tol=p["iteration_tolerance"], pade_delta=p["pade_tolerance"])
        t0, theta0 = self._start_time, p["initial_crank_angle"]
        motion = CrankMotion(t0, theta0, self.crank_speed, 0.0)
        run = _Run(model, integrator, t0, theta0, model.quasi_static_state(t0, motion))
        run.motion = motion
        return run

    def advance(self, t, h):
        run, speed = self.model, self.crank_speed
        alpha = run.crank_acceleration(speed)
        run.motion = CrankMotion(t, run.theta, speed, alpha)
        z = self.integrate(run.integrator, run.z, t, h, run.motion)
        run.z, run.t, run.theta = z, t + h, run.theta + speed * h + 0.5 * alpha * h * h
        run.previous_speed, run.previous_step = speed, h

    def update_outputs(self):
        run = self.model
        for name, value in run.model.outputs(run.t, run.z, run.motion).items():
            setattr(self, name, value)

    def model_state(self):
        # the integrator holds no state that changes results (a reused exponential equals a recomputed one)
        run = self.model
        m = run.motion
        return {"z": run.z, "t": run.t, "theta": run.theta, "motion": [m.t0, m.theta0, m.omega0, m.alpha],
                "previous_speed": run.previous_speed, "previous_step": run.previous_step}

    def set_model_state(self, state):
        run = self.model
        run.z = np.array(state["z"], dtype=float)
        run.t, run.theta = float(state["t"]), float(state["theta"])
        run.motion = CrankMotion(*state["motion"])
        previous = state.get("previous_speed"), state.get("previous_step")  # None: no input history
        run.previous_speed, run.previous_step = (None, None) if None in previous else map(float, previous)
