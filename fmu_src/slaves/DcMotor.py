"""FMU slave DcMotor: linkdamp.motor behind the interface table linkdamp_fmi.tables.DC_MOTOR."""
from dataclasses import fields

import numpy as np

from linkdamp.motor import DcMotorModel, DcMotorParameters
from linkdamp_fmi.base import TableSlave, _finite_array
from linkdamp_fmi.tables import DC_MOTOR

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

    def advance(self, t, h):
        dv, dT = self.input_derivative("voltage"), self.input_derivative("load_torque")
        slopes = None if dv is None and dT is None else (dv or 0.0, dT or 0.0)
        self.model.advance(self.voltage, self.load_torque, h, self.internal_step, slopes)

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
