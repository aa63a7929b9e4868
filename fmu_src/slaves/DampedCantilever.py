"""FMU slave DampedCantilever: linkdamp.cantilever behind the table linkdamp_fmi.tables.DAMPED_CANTILEVER."""
import numpy as np

from linkdamp.cantilever import CantileverModel, CantileverParameters, ReducedCantilever, ReducedStepper
from linkdamp.integrator import ExponentialIntegrator
from linkdamp_fmi.base import TableSlave, _check_run_state
from linkdamp_fmi.tables import DAMPED_CANTILEVER, ITERATION_SCHEMES

_PHYSICS = ("length", "width", "height", "youngs_modulus", "density", "elements", "damping_model",
            "damping_reading", "linear_loss_factor")


class _Snapshot(dict):
    """The physics' state {"z", "t"}. A step replaces run.z by a new array and never changes one in
    place, so the deep copy the base class takes before each step (its rollback) is a shallow one."""

    def __deepcopy__(self, memo):
        return _Snapshot(self)


class _Run:
    """The physics and its state: model, integrator, z = [u; u'] at time t [s]."""

    def __init__(self, model, integrator, t, z):
        self.model, self.integrator, self.t, self.z = model, integrator, t, z


class DampedCantilever(TableSlave):
    table = DAMPED_CANTILEVER

    def create_model(self, p):
        model = CantileverModel(CantileverParameters(**{name: p[name] for name in _PHYSICS}))
        iteration = ITERATION_SCHEMES[p["iteration_scheme"]]
        r = p["ritz_vectors"]
        if r > 2 * model.n_el:
            raise ValueError(f"parameter ritz_vectors must be 0 (the full model) or an integer in "
                             f"[1, {2 * model.n_el}] (2 x elements, elements = {model.n_el}), got {r!r}")
        if r:
            model = ReducedCantilever(model, r)
        if r and iteration == "forcing":
            integrator = ReducedStepper(model, tol=p["iteration_tolerance"], pade_delta=p["pade_tolerance"])
        else:
            integrator = ExponentialIntegrator(model, tol=p["iteration_tolerance"],
                                               pade_delta=p["pade_tolerance"], iteration=iteration)
        return _Run(model, integrator, self._start_time, model.static_state(p["initial_tip_force"]))

    def advance(self, t, h):
        run = self.model
        z = self.integrate(run.integrator, run.z, t, h, float(self.tip_force))
        run.z, run.t = z, t + h

    def update_outputs(self):
        run = self.model
        self.root_strain = run.model.root_strain(run.z)
        self.tip_displacement = run.model.tip_displacement(run.z)

    def model_state(self):
        # the integrator holds no state that changes results (a reused exponential equals a
        # recomputed one); the tip force is an input, set before each step
        run = self.model
        return _Snapshot(z=run.z, t=run.t)

    def check_model_state(self, run, state, time):
        z, t = _check_run_state(state, {"z", "t"}, run.integrator.n_dof, "displacements and velocities", time)
        return {"z": z, "t": t}

    def set_model_state(self, state):
        run = self.model
        run.z = np.array(state["z"], dtype=float)
        run.t = float(state["t"])
