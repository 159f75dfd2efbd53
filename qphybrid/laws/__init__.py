"""The seed's control laws: Part I (joint space), Part II (one arm on a surface), Part III (cooperating arms).

- :mod:`qphybrid.laws.trajectory`: desired trajectories ``(q_d, qd_d, qdd_d)``
  (Assumption 5) and the check that a law gets the derivatives it needs.
- :mod:`qphybrid.laws.joint_space`: the nominal law (eq 2), its off-line
  precomputation along the trajectory (conclusion (iii)), the signal record.
- :mod:`qphybrid.laws.robust`: laws 1-4 (eqs 5-6, 19-20, 33, 42a-43).
- :mod:`qphybrid.laws.pd`: the PD baseline of section 5.
- :mod:`qphybrid.laws.tasks`: desired tangent motion (with orientation), desired
  forces, gains and leakage shared by the constraint-space laws.
- :mod:`qphybrid.laws.constraint_space`: Part II's hybrid computed torque (eqs
  29-32), robust adaptive hybrid control (eqs 37-43) and adaptive hybrid
  impedance control (eqs 53-59), torque level, ``T = J_w^T F``.
- :mod:`qphybrid.laws.cooperative`: Part III's computed torque (eq 41) and
  robust adaptive law (eqs 45-49), torque level, ``T_s = J_c^T T_cs``.

- :mod:`qphybrid.laws.acceleration`: the acceleration-level forms of the
  computed-torque laws (Part II eqs 29-32, Part III eq 41), for redundant arms.
- :mod:`qphybrid.laws.impedance`: the acceleration-level form of the
  impedance law (Part II eqs 53-57) on an elastic surface, for redundant arms
  (its task: :mod:`qphybrid.laws.elastic_contact`).
- :mod:`qphybrid.laws.targets`: the one core of each computed-torque law (its
  motion and force targets), shared by its torque- and acceleration-level forms.
- :mod:`qphybrid.laws.base`: the one interface, ``Law.update(t, measurement,
  realization) -> Demand``, through which :class:`~qphybrid.HybridController`
  realizes every law.

Every law is built from its gains, the nominal model (``Theta_0``) and a
trajectory; besides ``update`` it offers its own ``step(...)`` (the closed form
and its signal record), ``signals()`` and ``reset()``.

:data:`SEED_PART1` holds the numbers of the seed's two-link example
(section 5, dissertation lines 759-832) with the interpretations documented
in the modules (``xi`` per figure caption, ``beta = 0``).
"""

from __future__ import annotations

from types import MappingProxyType

from qphybrid.laws.acceleration import AccelerationSignals, CooperativeAccelerationLaw, SurfaceAccelerationLaw
from qphybrid.laws.base import REALIZATIONS, Demand, Law, SoftWeights
from qphybrid.laws.constraint_space import (
    AdaptiveHybridImpedance,
    GainConditionWarning,
    HybridComputedTorque,
    HybridSignals,
    ParameterAdaptation,
    RobustAdaptiveHybrid,
    constraint_space_regressor,
)
from qphybrid.laws.cooperative import (
    CooperativeComputedTorque,
    CooperativeRegressor,
    CooperativeRobustAdaptive,
    CooperativeSignals,
    InternalForceError,
    internal_force_coordinates,
    stack_grasp_wrenches,
)
from qphybrid.laws.elastic_contact import ElasticContactTask
from qphybrid.laws.grasp_geometry import GraspGeometry, internal_force_basis, stack_wrenches
from qphybrid.laws.impedance import ImpedanceSignals, SurfaceImpedanceLaw
from qphybrid.laws.joint_space import (
    JointSpaceController,
    JointSpaceLaw,
    LawSignals,
    NominalLaw,
    NominalTerms,
    OnlineNominal,
    PrecomputedNominal,
    TimeGrid,
)
from qphybrid.laws.pd import PDLaw
from qphybrid.laws.robust import (
    AdaptiveBoundLaw,
    AdaptiveState,
    ContinuousVSLaw,
    KnownBounds,
    PolynomialLaw,
    SaturationLaw,
    required_k_u,
)
from qphybrid.laws.tangent import SURFACE_TASKS, SurfaceTangentTask, TaskLayout, desired_tangent_acceleration
from qphybrid.laws.targets import ForceMotionTargets, Targets
from qphybrid.laws.tasks import (
    AxisRotation,
    ConstantOrientation,
    OrientationPoint,
    OrientationTrajectory,
    TangentTask,
)
from qphybrid.laws.trajectory import (
    CallableTrajectory,
    Cosine,
    NotTwiceDifferentiableError,
    PolynomialTrajectory,
    Spline,
    Trajectory,
    TrajectoryPoint,
)

SEED_PART1 = MappingProxyType(
    {
        "theta": (1.0, 1.0, 1.0, 1.0),  # [l1, l2, m1, m2], the true arm (line 786)
        "theta0": (1.0, 1.0, 1.5, 1.25),  # the nominal model (line 792)
        "g": 9.8,
        "q0": (0.0, 0.0),
        "qd0": (0.0, 0.0),
        "amplitude": 0.1,  # q_d = 0.1 cos(10 t) for both joints (line 800)
        "omega": 10.0,
        "omega_f": (1.0, 100.0),  # disturbance frequencies (line 806)
        "k_u": 200.0,  # = k_d of eq 2 (line 820)
        "k_c": 150.0,
        "mu": 2.0,
        "a": (5.0, 5.0, 5.0),  # law 3 (line 808)
        "b": (5.0, 5.0, 5.0),
        "Gamma": (15.0, 5.0, 5.0),  # law 4, Gamma_r = Gamma_u (line 824)
        "omega_leak": 0.1,
        "a0": (0.0, 0.0, 0.0),  # law 4 (line 816)
        "b0": (0.0, 0.0, 0.0),
        "xi_law2": {100.0: 0.1, 1.0: 0.5},  # figure captions 11-18
        "xi_law3": {100.0: 0.7, 1.0: 0.1},  # figure captions 19-26
        "xi_law4": {100.0: 0.1, 1.0: 0.1},  # figure captions 27-36
        "k_p": 400.0,  # PD baseline (line 832)
        "k_v": 200.0,
        "rk4_step": 0.005,  # the seed's step; unstable with these gains, see tests/test_laws_part1.py
    }
)

__all__ = [
    "REALIZATIONS",
    "SEED_PART1",
    "SURFACE_TASKS",
    "AccelerationSignals",
    "AdaptiveBoundLaw",
    "AdaptiveHybridImpedance",
    "AdaptiveState",
    "AxisRotation",
    "CallableTrajectory",
    "ConstantOrientation",
    "ContinuousVSLaw",
    "CooperativeAccelerationLaw",
    "CooperativeComputedTorque",
    "CooperativeRegressor",
    "CooperativeRobustAdaptive",
    "CooperativeSignals",
    "Cosine",
    "Demand",
    "ElasticContactTask",
    "ForceMotionTargets",
    "GainConditionWarning",
    "GraspGeometry",
    "HybridComputedTorque",
    "HybridSignals",
    "ImpedanceSignals",
    "InternalForceError",
    "JointSpaceController",
    "JointSpaceLaw",
    "KnownBounds",
    "Law",
    "LawSignals",
    "NominalLaw",
    "NominalTerms",
    "NotTwiceDifferentiableError",
    "OnlineNominal",
    "OrientationPoint",
    "OrientationTrajectory",
    "PDLaw",
    "ParameterAdaptation",
    "PolynomialLaw",
    "PolynomialTrajectory",
    "PrecomputedNominal",
    "RobustAdaptiveHybrid",
    "SaturationLaw",
    "SoftWeights",
    "Spline",
    "SurfaceAccelerationLaw",
    "SurfaceImpedanceLaw",
    "SurfaceTangentTask",
    "TangentTask",
    "Targets",
    "TaskLayout",
    "TimeGrid",
    "Trajectory",
    "TrajectoryPoint",
    "constraint_space_regressor",
    "desired_tangent_acceleration",
    "internal_force_basis",
    "internal_force_coordinates",
    "required_k_u",
    "stack_grasp_wrenches",
    "stack_wrenches",
]
