"""The benchmark's linkage scenario in Exudyn (optional dependency, extra ``[bench]``): a peer solver.

The same crank-rocker (Table 4, rocker 2.0 mm, 1.05 kg lumped mass, no gravity) of Exudyn's own
elements: each link a chain of ``ANCFCable2D`` (large rotations, nonlinear beam), the crank a
``RigidBody2D`` whose rotation is prescribed (the benchmark's ramp), pins ``JointRevolute2D``,
solved by its implicit generalized-alpha integrator. Exudyn has no strain-dependent damping: each
link gets viscous bending and axial damping equivalent to a constant loss factor at the first
natural frequency (coupler 0.001, rocker DEFAULT_LINEAR_LOSS), so each solver is compared only
with its own refined solution.
"""
from __future__ import annotations

import importlib.util
import math

import numpy as np

from linkdamp.damping import DEFAULT_LINEAR_LOSS
from linkdamp.fourbar import FourBarModel, FourBarParameters

__all__ = ["available", "version", "linkage_exudyn"]

VERBOSE = 0
MODIFIED_NEWTON = False


def available() -> bool:
    """True if exudyn is installed (found without importing it)."""
    return importlib.util.find_spec("exudyn") is not None


def version() -> str:
    import exudyn

    return exudyn.__version__


def linkage_exudyn(scenario_state, end_time: float, dt: float, elements: int = 10,
                   after: float = 0.0) -> np.ndarray:
    """Peak |mid-length surface strain| (coupler, rocker; axial strain − (h/2) curvature) after
    ``after`` [s] of an Exudyn run: scenario_state(t) -> (theta [rad], omega, alpha) of the crank,
    constant step dt [s], an even number of elements per link (a node at mid-length)."""
    import exudyn as exu
    from exudyn.itemInterface import (Cable2D, MarkerBodyPosition, MarkerNodeCoordinate, MarkerNodePosition,
                                      NodePoint2D, NodePoint2DSlope1, NodePointGround, NodeRigidBody2D,
                                      ObjectConnectorCoordinate, ObjectGround, ObjectJointRevolute2D,
                                      ObjectMassPoint2D, ObjectRigidBody2D, SensorBody)

    if elements % 2:
        raise ValueError(f"elements must be even (a node at mid-length), got {elements!r}")
    p = FourBarParameters(elements_per_link=4)
    model = FourBarModel(p)
    kin = model.geometry.state(0.0, 0.0, 0.0)
    A0, B0, D0 = np.array(kin["A"], float), np.array(kin["B"], float), np.array([p.frame_length, 0.0])
    w1 = 2.0 * math.pi * float(model.natural_frequencies(0.0, 1)[0])

    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    ground = mbs.AddObject(ObjectGround(referencePosition=[0, 0, 0]))
    gnode = mbs.AddNode(NodePointGround(referenceCoordinates=[0, 0, 0]))
    mg_coord = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=gnode, coordinate=0))

    # rigid crank: rotation prescribed, pivot fixed
    crank_node = mbs.AddNode(NodeRigidBody2D(referenceCoordinates=[0, 0, 0]))
    crank = mbs.AddObject(ObjectRigidBody2D(nodeNumber=crank_node, mass=1e-3, inertia=1e-6))
    theta = lambda mbs_, t, item, offset: float(scenario_state(t)[0])  # noqa: E731
    for c in range(3):
        mc = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=crank_node, coordinate=c))
        mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[mg_coord, mc],
                                                **({"offsetUserFunction": theta} if c == 2 else {})))
    m_pin = mbs.AddMarker(MarkerBodyPosition(bodyNumber=crank, localPosition=[p.crank_length, 0, 0]))

    def link(start, end, E, rho, h, g):
        """Cable elements from start to end: (first node, last node, mid element, its length)."""
        L = float(np.linalg.norm(end - start))
        e = (end - start) / L
        area, inertia = p.link_width * h, p.link_width * h**3 / 12.0
        le = L / elements
        nodes = [mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[*(start + e * le * i), *e]))
                 for i in range(elements + 1)]
        objs = [mbs.AddObject(Cable2D(physicsLength=le, physicsMassPerLength=rho * area,
                                      physicsBendingStiffness=E * inertia, physicsAxialStiffness=E * area,
                                      physicsBendingDamping=g * E * inertia / w1,
                                      physicsAxialDamping=g * E * area / w1,
                                      nodeNumbers=[nodes[i], nodes[i + 1]]))
                for i in range(elements)]
        return nodes[0], nodes[-1], objs[elements // 2], h

    c0, c1, c_mid, hc = link(A0, B0, p.coupler_youngs_modulus, p.coupler_density, p.coupler_height,
                             p.coupler_loss_factor)
    r0, r1, r_mid, hr = link(D0, B0, p.rocker_youngs_modulus, p.rocker_density, p.rocker_height,
                             DEFAULT_LINEAR_LOSS)
    mass_node = mbs.AddNode(NodePoint2D(referenceCoordinates=list(B0)))
    mbs.AddObject(ObjectMassPoint2D(nodeNumber=mass_node, physicsMass=p.lumped_mass))
    m_b = mbs.AddMarker(MarkerNodePosition(nodeNumber=mass_node))
    m_d = mbs.AddMarker(MarkerBodyPosition(bodyNumber=ground, localPosition=[*D0, 0]))
    for m0, node in ((m_pin, c0), (m_b, c1), (m_b, r1), (m_d, r0)):
        mbs.AddObject(ObjectJointRevolute2D(markerNumbers=[m0, mbs.AddMarker(MarkerNodePosition(nodeNumber=node))]))

    sensors = {}
    for name, obj in (("coupler", c_mid), ("rocker", r_mid)):
        sensors[name] = [mbs.AddSensor(SensorBody(bodyNumber=obj, localPosition=[0, 0, 0], storeInternal=True,
                                                  writeToFile=False, outputVariableType=ovt))
                         for ovt in (exu.OutputVariableType.StrainLocal, exu.OutputVariableType.CurvatureLocal)]
    mbs.Assemble()

    s = exu.SimulationSettings()
    s.timeIntegration.endTime = end_time
    s.timeIntegration.numberOfSteps = int(round(end_time / dt))
    s.timeIntegration.verboseMode = VERBOSE
    s.timeIntegration.newton.useModifiedNewton = MODIFIED_NEWTON
    # the default goals (1e-8, 1e-10 N) are below what Newton reaches here in double precision
    s.timeIntegration.newton.relativeTolerance = 1e-6
    s.timeIntegration.newton.absoluteTolerance = 1e-6
    s.timeIntegration.adaptiveStep = False
    s.timeIntegration.generalizedAlpha.spectralRadius = 0.8
    s.solutionSettings.writeSolutionToFile = False
    s.solutionSettings.sensorsWritePeriod = dt
    s.displayStatistics = False
    s.displayComputationTime = False
    s.linearSolverType = exu.LinearSolverType.EigenSparse
    if not mbs.SolveDynamic(s, solverType=exu.DynamicSolverType.GeneralizedAlpha):
        raise RuntimeError("Exudyn's solver did not converge")

    peaks = []
    for name, h in (("coupler", hc), ("rocker", hr)):
        ax = np.asarray(mbs.GetSensorStoredData(sensors[name][0]))
        ku = np.asarray(mbs.GetSensorStoredData(sensors[name][1]))
        t = ax[:, 0]
        eps = ax[:, 1] - 0.5 * h * ku[:, 1]
        peaks.append(np.abs(eps[t >= after]).max())
    return np.array(peaks)
