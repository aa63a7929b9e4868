"""Parameters of the elastic crank-rocker (Sec. 6.2, Table 4) and their validation."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..damping import DAMPING_MODELS, DAMPING_READINGS, DEFAULT_LINEAR_LOSS
from ..kinematics import FourBarGeometry

__all__ = ["FourBarParameters", "DEFAULT_COUPLER_LOSS", "DEFAULT_CRANK_SPEED", "MAX_ELEMENTS_PER_LINK"]

#: Constant loss factor of the steel coupler [1]. The paper gives none; this is
#: the order of the structural (material + joint) loss factor of a bolted steel strip.
DEFAULT_COUPLER_LOSS = 0.001

#: 200 rpm [rad/s] (Fig. 5).
DEFAULT_CRANK_SPEED = 200.0 * 2.0 * math.pi / 60.0

MAX_ELEMENTS_PER_LINK = 50

def _is_number(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))


@dataclass
class FourBarParameters:
    """Elastic crank-rocker of Sec. 6.2 (Table 4) and its model options; SI units.

    Lengths [m]: crank_length, frame_length, coupler_length, rocker_length,
    link_width (both strips), coupler_height, rocker_height (thickness in the
    plane of motion). lumped_mass at the coupler-rocker joint [kg].
    coupler_youngs_modulus [Pa], coupler_density [kg/m^3] (steel; the paper
    gives none: typical steel values), rocker_youngs_modulus [Pa],
    rocker_density [kg/m^3] (Al-33Zn-6Si, Sec. 6.1).
    elements_per_link: frame elements per elastic link, 1..50 (even: exact
    strain recovery at mid-length).
    damping_model: rocker law, 0 linear (constant linear_loss_factor),
    1 parabolic Eq. (2), 2 exponential Eq. (3), 3 identified local law.
    damping_reading: 0 amplitude, 1 instantaneous (fmu_src/README.md).
    linear_loss_factor: rocker's constant loss factor for model 0, in (0, 1) [1].
    coupler_loss_factor: constant loss factor of the steel coupler, in [0, 1) [1]
    (DEFAULT_COUPLER_LOSS = 0.001, see there).
    axial_force_stiffening: geometric stiffness from the element axial forces
    (False: the paper's classic KED).
    omega: circular frequency of Eq. (9) [rad/s]; None: the first natural
    circular frequency of the mechanism in its current configuration.
    """

    crank_length: float = 0.065
    frame_length: float = 0.360
    coupler_length: float = 0.336
    rocker_length: float = 0.270
    link_width: float = 0.025
    coupler_height: float = 0.0015
    rocker_height: float = 0.002
    lumped_mass: float = 1.05
    coupler_youngs_modulus: float = 2.06e11
    coupler_density: float = 7850.0
    rocker_youngs_modulus: float = 0.69e11
    rocker_density: float = 2700.0
    elements_per_link: int = 4
    damping_model: int = 1
    damping_reading: int = 0
    linear_loss_factor: float = DEFAULT_LINEAR_LOSS
    coupler_loss_factor: float = DEFAULT_COUPLER_LOSS
    axial_force_stiffening: bool = True
    omega: float | None = None

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first bad parameter, its range and the value received."""
        for name, unit in (("crank_length", "m"), ("frame_length", "m"), ("coupler_length", "m"),
                           ("rocker_length", "m"), ("link_width", "m"), ("coupler_height", "m"),
                           ("rocker_height", "m"), ("coupler_youngs_modulus", "Pa"),
                           ("coupler_density", "kg/m^3"), ("rocker_youngs_modulus", "Pa"),
                           ("rocker_density", "kg/m^3")):
            v = getattr(self, name)
            if not _is_number(v) or not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be > 0 [{unit}], got {v!r}")
        v = self.lumped_mass
        if not _is_number(v) or not (math.isfinite(v) and v >= 0.0):
            raise ValueError(f"lumped_mass must be >= 0 [kg], got {v!r}")
        v = self.elements_per_link
        if (isinstance(v, bool) or not isinstance(v, (int, np.integer))
                or not 1 <= v <= MAX_ELEMENTS_PER_LINK):
            raise ValueError(f"elements_per_link must be an integer in 1..{MAX_ELEMENTS_PER_LINK}, "
                             f"got {v!r}")
        for name, allowed in (("damping_model", DAMPING_MODELS), ("damping_reading", DAMPING_READINGS)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v not in allowed:
                raise ValueError(f"{name} must be an integer in {sorted(allowed)}, got {v!r}")
        v = self.linear_loss_factor
        if not _is_number(v) or not 0.0 < v < 1.0:
            raise ValueError(f"linear_loss_factor must be in (0, 1) [1], got {v!r}")
        v = self.coupler_loss_factor
        if not _is_number(v) or not 0.0 <= v < 1.0:
            raise ValueError(f"coupler_loss_factor must be in [0, 1) [1], got {v!r}")
        if not isinstance(self.axial_force_stiffening, (bool, np.bool_)):
            raise ValueError(f"axial_force_stiffening must be True or False, got "
                             f"{self.axial_force_stiffening!r}")
        v = self.omega
        if v is not None and (not _is_number(v) or not (math.isfinite(v) and v > 0.0)):
            raise ValueError(f"omega must be None or > 0 [rad/s], got {v!r}")
        self.geometry()

    def geometry(self) -> FourBarGeometry:
        """The rigid four-bar; ValueError (naming the *_length parameters) unless a Grashof crank-rocker."""
        try:
            return FourBarGeometry(self.crank_length, self.frame_length,
                                   self.coupler_length, self.rocker_length)
        except ValueError as exc:
            raise ValueError(f"crank_length, frame_length, coupler_length, rocker_length: {exc}") from None

