"""FMU slave DampedCantilever: linkdamp.cantilever behind the table linkdamp_fmi.tables.DAMPED_CANTILEVER."""
import numpy as np

from linkdamp.cantilever import CantileverModel, CantileverParameters
from linkdamp.integrator import ExponentialIntegrator
from linkdamp_fmi.base import (TableSlave, _finite_array, _finite_number, check_integrator_state,
                               integrator_state, set_integrator_state)
from linkdamp_fmi.tables import DAMPED_CANTILEVER

_PHYSICS = ("length", "width", "height", "youngs_modulus", "density", "elements", "damping_model",
            "damping_reading", "linear_loss_factor")


class _Run:
    """The physics and its state: model, integrator, z = [u; u'] at time t [s]."""

    def __init__(self, model, integrator, t, z):
        self.model, self.integrator, self.t, self.z = model, integrator, t, z


class DampedCantilever(TableSlave):
    table = DAMPED_CANTILEVER

    def create_model(self, p):
        model = CantileverModel(CantileverParameters(**{name: p[name] for name in _PHYSICS}))
        integrator = ExponentialIntegrator(model, tol=p["iteration_tolerance"], pade_delta=p["pade_tolerance"])
        return _Run(model, integrator, self._start_time, model.static_state(p["initial_tip_force"]))

    def advance(self, t, h):
        run = self.model
        run.model.tip_force = float(self.tip_force)
        z = self.integrate(run.integrator, run.z, t, h)
        run.z, run.t = z, t + h

    def update_outputs(self):
        run = self.model
        self.root_strain = run.model.root_strain(run.z)
        self.tip_displacement = run.model.tip_displacement(run.z)

    def model_state(self):
        # the integrator's reuse cache too: with damping_model 0 and a constant tip force every
        # step reuses the last exponential, and a state restored without it would continue
        # differently in the last bits (linkdamp_fmi.base.integrator_state)
        run = self.model
        return {"z": run.z, "t": run.t, "tip_force": float(run.model.tip_force),
                "integrator": integrator_state(run.integrator)}

    def check_model_state(self, run, state, time):
        if not isinstance(state, dict):
            raise ValueError("the physics' state must be a mapping")
        missing = sorted({"z", "t", "tip_force", "integrator"} - set(state))
        if missing:
            raise ValueError(f"the physics' state lacks {missing}")
        n = run.integrator.n_dof
        z = _finite_array(state["z"], (2 * n,), f"z (the {2 * n} displacements and velocities)")
        t = _finite_number(state["t"], "t")
        if time is not None and t != time:
            raise ValueError(f"the physics' time t = {t!r} s is not the FMU's time {time!r} s")
        return {"z": z, "t": t, "tip_force": _finite_number(state["tip_force"], "tip_force"),
                "integrator": check_integrator_state(run.integrator, state["integrator"])}

    def set_model_state(self, state):
        run = self.model
        run.z = np.array(state["z"], dtype=float)
        run.t = float(state["t"])
        run.model.tip_force = float(state["tip_force"])
        set_integrator_state(run.integrator, state["integrator"])
