"""How the system is written down: mechanics of seed Parts I-III, with no control and no integration.

- :mod:`formulations.arms`: the seed's planar two-link, a spatial 6/7-DoF arm, URDF loading.
- :mod:`formulations.assembly`: several arms and an object as one Pinocchio model with grasps and contacts.
- :mod:`formulations.surfaces`: constraint surfaces (planes, spheres, CasADi-defined), rigid or elastic.
- :mod:`formulations.dynamics`: M, C, G, frame Jacobians, the stacked constraint Jacobian and drift.
- :mod:`formulations.constraint_space`: seed Part II eqs 22-28 (one arm on a surface).
- :mod:`formulations.cooperative`: seed Part III eqs 24-40 (several arms, one object, a surface).
- :mod:`formulations.grasp`: grasp matrix, null space, load distribution, internal forces.
- :mod:`formulations.regressor`: the Slotine-Li regressor and nominal models.
- :mod:`formulations.limits`: joint position, velocity and effort limits by name.
- :mod:`formulations.closure`: the closed-chain inverse kinematics, within the joint limits.
- :mod:`formulations.scenes`: scenes from any arms (models or URDF paths), bases, grasps, object, surfaces.
- :mod:`formulations.robots`: real robot arms from the optional ``qphybrid[robots]`` extra, by name.
"""

from formulations.arms import from_urdf, neutral_configuration, panda7, planar_two_link, spatial_arm
from formulations.assembly import Arm, Assembly, Contact, Grasp, RigidObject
from formulations.closure import closed_configuration
from formulations.constraint_space import SingleArmConstraintSpace
from formulations.cooperative import CooperativeConstraintSpace
from formulations.errors import (
    ClosureError,
    ConstraintViolationError,
    JointLimitError,
    ModelLoadError,
    NonFiniteError,
    NotSPDError,
    ParameterError,
    QPHybridError,
    ShapeError,
    SingularGraspError,
    SingularJacobianError,
    SurfaceNormalError,
    UnknownNameError,
)
from formulations.grasp import distribute, grasp_matrix, internal_force, null_space, object_wrench
from formulations.limits import JointLimits, LimitViolation
from formulations.regressor import SlotineLiRegressor, nominal_model
from formulations.robots import load_robot
from formulations.scenes import Mount, build_assembly, two_arm_box
from formulations.surfaces import Plane, Sphere, Surface, wall_x

__all__ = [
    "Arm",
    "Assembly",
    "ClosureError",
    "ConstraintViolationError",
    "Contact",
    "CooperativeConstraintSpace",
    "Grasp",
    "JointLimitError",
    "JointLimits",
    "LimitViolation",
    "ModelLoadError",
    "Mount",
    "NonFiniteError",
    "NotSPDError",
    "ParameterError",
    "Plane",
    "QPHybridError",
    "RigidObject",
    "ShapeError",
    "SingleArmConstraintSpace",
    "SingularGraspError",
    "SingularJacobianError",
    "SlotineLiRegressor",
    "Sphere",
    "Surface",
    "SurfaceNormalError",
    "UnknownNameError",
    "build_assembly",
    "closed_configuration",
    "distribute",
    "from_urdf",
    "grasp_matrix",
    "internal_force",
    "load_robot",
    "neutral_configuration",
    "nominal_model",
    "null_space",
    "object_wrench",
    "panda7",
    "planar_two_link",
    "spatial_arm",
    "two_arm_box",
    "wall_x",
]
