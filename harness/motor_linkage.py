"""The motor–linkage system as FMUs: DcMotor.fmu drives ElasticLinkage.fmu through a master.

    motor.speed               → linkage.crank_speed   [rad/s]
    linkage.crank_torque_mean → motor.load_torque     [N.m]

The motor is loaded with the linkage's torque averaged over the step it took (the work over the
step per crank angle), not the instantaneous crank_torque at its end: a sample's mean over many
steps aliases where the step frequency meets a natural frequency of the linkage. The motor's
parameters are read from the DcMotor FMU, so that the references integrate the motor it simulates.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .fmi import Archive, fmu_path
from .master import CosimMaster, run

__all__ = ["CONNECTIONS", "CRANK_MOTIONS", "crank_motion_coupling", "RECORD", "LINKAGE_OUTPUTS", "RPM", "fmu_paths", "motor_parameters", "motor_physics",
           "expected_mean_speed", "inertia_margin", "cosimulate", "constant_speed_run"]

RPM = 30.0 / math.pi  # rpm per rad/s
CRANK_MOTIONS = ("linear", "hermite", "quintic")
CONNECTIONS = ("motor.speed -> linkage.crank_speed", "linkage.crank_torque_mean -> motor.load_torque")
LINKAGE_OUTPUTS = ("coupler_mid_strain", "rocker_mid_strain", "coupler_mid_strain_axial",
                   "coupler_mid_strain_bending", "rocker_mid_strain_axial", "rocker_mid_strain_bending",
                   "coupler_mid_deflection", "rocker_mid_deflection", "crank_angle", "rocker_angle",
                   "crank_torque", "crank_torque_mean")
RECORD = (("motor.speed", "motor.angle", "motor.current", "motor.motor_torque", "motor.load_torque")
          + tuple(f"linkage.{n}" for n in LINKAGE_OUTPUTS))


def fmu_paths(fmu_dir=None) -> dict[str, Path]:
    """{"motor": DcMotor.fmu, "linkage": ElasticLinkage.fmu} in fmu_dir (default build/fmus)."""
    return {"motor": fmu_path("DcMotor", fmu_dir), "linkage": fmu_path("ElasticLinkage", fmu_dir)}


def motor_parameters(fmu_dir=None) -> dict:
    """The DcMotor FMU's parameter and input start values (its modelDescription) by name."""
    return Archive.load(fmu_paths(fmu_dir)["motor"]).start_values()


def motor_physics(fmu_dir=None):
    """linkdamp.motor.DcMotorParameters from the DcMotor FMU's parameter start values."""
    from dataclasses import fields

    from linkdamp.motor import DcMotorParameters

    values = motor_parameters(fmu_dir)
    return DcMotorParameters(**{f.name: float(values[f.name]) for f in fields(DcMotorParameters)})


def expected_mean_speed(motor: dict, voltage: float, mean_load_torque: float) -> float:
    """Mean crank speed [rad/s] of the periodic steady state, the motor equations averaged over a
    period (exact, the motor is linear): ω̄ = (V k − R T̄ / n) / ((k² + R b) n)."""
    R, k, b, n = (motor["resistance"], motor["torque_constant"], motor["viscous_friction"],
                  motor["gear_ratio"])
    return (voltage * k - R * mean_load_torque / n) / ((k * k + R * b) * n)


def inertia_margin(motor: dict) -> dict:
    """The rigid linkage's inertia at the crank I(θ) = ∂T/∂α (0.1° grid) against the drive's J n² + J_f
    (motor: the FMU's start values): the explicit coupling needs the drive well above I(θ)."""
    from linkdamp.fourbar import FourBarModel

    th = np.radians(np.arange(0.0, 360.0, 0.1))
    inertia = FourBarModel().rigid_inverse_dynamics_torque(th, np.zeros_like(th), np.ones_like(th))
    n = motor["gear_ratio"]
    drive = motor["rotor_inertia"] * n * n + motor["flywheel_inertia"]
    return {"rigid_inertia_min_kgm2": float(inertia.min()), "rigid_inertia_max_kgm2": float(inertia.max()),
            "drive_inertia_at_crank_kgm2": float(drive),
            "drive_over_max_rigid_inertia": float(drive / inertia.max())}


def crank_motion_coupling(crank_motion: str = "linear", **options):
    """harness.coupling.CouplingOptions for the crank speed handed to the linkage over each macro step:
    "linear" (the first-order hold: ω_k and the iterate's ω_(k+1)) or "hermite" (the cubic Hermite
    through ω and α at both points, α_(k+1) the motor's crank acceleration at t_(k+1) under the linkage's
    instantaneous crank_torque there, fmi2GetRealOutputDerivatives; handed as the speed's derivatives of
    orders 1 to 3) or "quintic" (the quintic Hermite through ω, α and dα/dt at both points, dα/dt_(k+1)
    the motor's under the instantaneous crank_torque and its rate there, the linkage's
    fmi2GetRealOutputDerivatives; orders 1 to 5); further CouplingOptions fields as keywords."""
    from .coupling import CouplingOptions

    if crank_motion not in CRANK_MOTIONS:
        raise ValueError(f"crank_motion must be one of {CRANK_MOTIONS}, got {crank_motion!r}")
    if crank_motion != "linear":
        options = {"interpolation": crank_motion,
                   "point_values": {"linkage.crank_torque_mean": "linkage.crank_torque"}, **options}
    return CouplingOptions(**options)


def cosimulate(fmu_dir=None, step: float = 5e-4, stop_time: float = 2.0, algorithm: str = "gauss-seidel",
               voltage: float | None = None, parameters: dict | None = None, record=RECORD,
               progress=None, master=CosimMaster, summary: bool = False, coupling=None):
    """The motor–linkage co-simulation from rest at `voltage` [V] (default the FMU's) on `master` (a
    CosimMaster class), with further "component.variable" parameters: the record, and with summary
    the master's coupling_summary() ({} for an explicit master). coupling: the CouplingOptions of an
    iterative algorithm (crank_motion_coupling; None: the master's defaults)."""
    paths = fmu_paths(fmu_dir)
    values = dict(parameters or {})
    if voltage is not None:
        values["motor.voltage"] = float(voltage)
    extra = {"coupling": coupling} if coupling is not None else {}
    with master(paths, CONNECTIONS, step, algorithm=algorithm, order=("motor", "linkage"),
                parameters=values, stop_time=stop_time, **extra) as m:
        m.initialize()
        result = m.run(stop_time, record=record, progress=progress)
        if summary:
            return result, (m.coupling_summary() if hasattr(m, "coupling_summary") else {})
        return result


def constant_speed_run(fmu_dir=None, speed: float = 200.0 / RPM, stop_time: float = 0.9,
                       step: float = 5e-4, parameters: dict | None = None, progress=None) -> np.ndarray:
    """ElasticLinkage alone at a constant crank speed [rad/s] (its input held), from its quasi-static start."""
    return run({"linkage": fmu_paths(fmu_dir)["linkage"]}, (), step, stop_time, progress=progress,
               parameters={"linkage.crank_speed": float(speed), **(parameters or {})},
               record=tuple(f"linkage.{n}" for n in LINKAGE_OUTPUTS))
