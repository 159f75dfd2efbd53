"""What the controller decides: the seed's laws, realized every step by a QP under torque limits."""

from formulations.errors import QPHybridError, UnknownNameError
from qphybrid.distribution import LoadDistribution, distribute_load
from qphybrid.errors import QPSolveError, SolverNotFound
from qphybrid.load_sharing import LoadSharing
from qphybrid.qp import (
    Command,
    FrameAccelerationTask,
    FrictionPyramid,
    HybridQP,
    InternalForceBounds,
    JointAccelerationTask,
    ObjectAccelerationTask,
    SoftConstraints,
    Solution,
    Weights,
    posture_task,
)
from qphybrid.solvers import Problem, QPResult, available_solvers, get_solver

__version__ = "0.1.0"

__all__ = [
    "Command",
    "FrameAccelerationTask",
    "FrictionPyramid",
    "HybridQP",
    "InternalForceBounds",
    "JointAccelerationTask",
    "LoadDistribution",
    "LoadSharing",
    "ObjectAccelerationTask",
    "Problem",
    "QPHybridError",
    "QPResult",
    "QPSolveError",
    "SoftConstraints",
    "Solution",
    "SolverNotFound",
    "UnknownNameError",
    "Weights",
    "__version__",
    "available_solvers",
    "distribute_load",
    "get_solver",
    "posture_task",
]

# The controller: every law realized through the per-step QP (qphybrid.controller, qphybrid.laws).
from qphybrid.context import StepContext
from qphybrid.controller import HybridController
from qphybrid.inputs import Fallback, Forces, Measurement, Posture
from qphybrid.laws import (
    AccelerationSignals,
    CooperativeAccelerationLaw,
    Demand,
    Law,
    SurfaceAccelerationLaw,
    SurfaceTangentTask,
)
from qphybrid.record import History, StepRecord

__all__ += [
    "AccelerationSignals",
    "CooperativeAccelerationLaw",
    "Demand",
    "Fallback",
    "Forces",
    "History",
    "HybridController",
    "Law",
    "Measurement",
    "Posture",
    "StepContext",
    "StepRecord",
    "SurfaceAccelerationLaw",
    "SurfaceTangentTask",
]
