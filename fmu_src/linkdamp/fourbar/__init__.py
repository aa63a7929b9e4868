"""Sec. 3 / 6.2: kineto-elasto-dynamic (KED) model of the elastic crank-rocker, Eq. (10)-(11).

Mechanism (Fig. 4, Table 4): rigid crank, elastic steel coupler and elastic
Al-33Zn-6Si rocker, each meshed with N planar frame elements
(:mod:`linkdamp.element`), and a lumped mass at the coupler-rocker joint B.
The modules follow the model's concerns: :mod:`.parameters` (parameters and
their validation), :mod:`.links` (DOF maps, the links' element matrices),
:mod:`.loads` (configuration-dependent M, K_e, inertia loads, omega),
:mod:`.forces` (damping and axial forces), :mod:`.outputs` (strains, torque)
and :mod:`.model` (FourBarModel, quasi-static start, runs).
"""
from .links import ElasticLink
from .model import STRAIN_LIMIT, Divergence, FourBarModel
from .outputs import OUTPUT_NAMES
from .parameters import DEFAULT_COUPLER_LOSS, DEFAULT_CRANK_SPEED, MAX_ELEMENTS_PER_LINK, FourBarParameters

__all__ = ["FourBarParameters", "FourBarModel", "ElasticLink", "OUTPUT_NAMES", "DEFAULT_COUPLER_LOSS",
           "DEFAULT_CRANK_SPEED", "MAX_ELEMENTS_PER_LINK", "Divergence", "STRAIN_LIMIT"]
