"""FMU slave DcMotor: linkdamp.motor behind the interface table linkdamp_fmi.tables.DC_MOTOR.

fmi2GetRealOutputDerivatives: the time derivatives of orders 1 and 2 (tables.OUTPUT_DERIVATIVE_ORDERS)
of every output at the current time, from the state and the inputs as they are set now with their
derivatives set for the next step (linkdamp.motor.DcMotorModel.state_derivatives): a master that sets
load_torque to the linkage's instantaneous crank torque at the communication point reads the crank's
acceleration there as the first derivative of speed.
"""
import math
from dataclasses import fields

import numpy as np

from linkdamp.motor import DcMotorModel, DcMotorParameters
from linkdamp_fmi.base import SlaveError, TableSlave, _finite_array
from linkdamp_fmi.derivatives import requested_output_derivatives
from linkdamp_fmi.tables import DC_MOTOR, OUTPUT_DERIVATIVE_ORDERS

_ORDERS = OUTPUT_DERIVATIVE_ORDERS[DC_MOTOR.model_name]

_PHYSICS = tuple(f.name for f in fields(DcMotorParameters))  # every one is a parameter of the table


class DcMotor(TableSlave):
    table = DC_MOTOR

    def create_model(self, p):
        params = DcMotorParameters(**{name: p[name] for name in _PHYSICS})
        return DcMotorModel(params, current=p["initial_current"], speed=p["initial_speed"],
                            angle=p["initial_angle"])

    def set_real_input_derivatives(self, vrs, orders, values):
        """fmi2SetRealInputDerivatives: der(voltage), der(load_torque), order 1, for the next doStep."""
        self.accept_input_derivatives(vrs, orders, values)

    def get_real_output_derivatives(self, vrs, orders):
        """fmi2GetRealOutputDerivatives: [d^order y / dt^order at the current time for each output y of vrs]
        (module docstring); SlaveError naming a variable that is no output, an order outside 1 .. 2, an input
        outside its range, or a call before fmi2ExitInitializationMode."""
        request = requested_output_derivatives(self, vrs, orders, _ORDERS)
        for v in self.table.inputs:   # the inputs as set now (a doStep checks them; so is this)
            value = getattr(self, v.name)
            if not v.in_range(value):
                raise SlaveError(f"{v.refusal(value)} (fmi2GetRealOutputDerivatives)")
        derivs = self.model.state_derivatives(self.voltage, self.load_torque, self._input_slopes())
        m = self.model.params
        out = []
        for name, order in request:
            d = derivs[order - 1]
            value = {"current": d[0], "speed": d[1] / m.gear_ratio, "angle": d[2],
                     "motor_torque": m.torque_constant * d[0]}[name]
            if not math.isfinite(value):
                raise SlaveError(f"output {name}: its derivative of order {order} is not finite ({value!r})")
            out.append(float(value))
        return out

    def _input_slopes(self):
        """(dV/dt [V/s], dT_load/dt [N.m/s]) set for the next step, a missing one 0; None: neither set."""
        dv, dT = self.input_derivative("voltage"), self.input_derivative("load_torque")
        return None if dv is None and dT is None else (dv or 0.0, dT or 0.0)

    def advance(self, t, h):
        self.model.advance(self.voltage, self.load_torque, h, self.internal_step, self._input_slopes())

    def update_outputs(self):
        m = self.model
        self.speed, self.angle, self.current, self.motor_torque = m.speed, m.angle, m.current, m.motor_torque

    def model_state(self):
        return {"z": self.model.state}

    def rollback_state(self):
        # by reference: DcMotorModel.step assigns a new state array, never changes one in place, and
        # set_model_state copies
        return {"z": self.model.state}

    def check_model_state(self, model, state, time):
        if not (isinstance(state, dict) and set(state) == {"z"}):
            raise ValueError("the physics' state must be {'z': [current, motor speed, angle]}")
        return {"z": _finite_array(state["z"], np.shape(model.state), "z [current, motor speed, angle]")}

    def set_model_state(self, state):
        self.model.state = np.array(state["z"], dtype=float)
