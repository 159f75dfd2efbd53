"""The terms of the per-step QP: objectives, equalities and limits over ``x = [qdd, tau, lam]`` (``docs/qp.md``)."""

from qphybrid.terms.base import Shape, Term
from qphybrid.terms.forces import InternalForce, SurfaceForce, WrenchMetric
from qphybrid.terms.joint_limits import JointLimitBounds
from qphybrid.terms.limits import FrictionPyramid, InternalForceLimit, TorqueBox, Unilateral
from qphybrid.terms.motion import ConstraintConsistency, MotionTask
from qphybrid.terms.regularization import Regularization
from qphybrid.terms.torques import TorqueCost

__all__ = [
    "ConstraintConsistency",
    "FrictionPyramid",
    "InternalForce",
    "InternalForceLimit",
    "JointLimitBounds",
    "MotionTask",
    "Regularization",
    "Shape",
    "SurfaceForce",
    "Term",
    "TorqueBox",
    "TorqueCost",
    "Unilateral",
    "WrenchMetric",
]
