"""Real robot arms on demand: URDFs of the optional robot-description package, by name.

``pip install 'qphybrid[robots]'`` brings ``example-robot-data`` (releases
4.1 to 6.0 ship the same files; only 4.x has a Python module, so the files
are found through the installed distribution, not an import).  Each
:class:`RobotPreset` says which URDF and SRDF to read, the tool frame, the
joints to lock (the fingers) and, for a robot whose SRDF has no posture, a
start posture.  The shipped ``"panda7"`` (``formulations/data``) needs no
package.  See ``docs/robots.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np
import pinocchio as pin

from formulations.arms import DATA_DIR, from_urdf
from formulations.errors import ModelLoadError, UnknownNameError

#: The distribution and its robots folder (cmeel layout).
PACKAGE = "example-robot-data"
_ROBOTS_DIR = "cmeel.prefix/share/example-robot-data/robots"
#: How to get it, for error messages.
INSTALL_HINT = "pip install 'qphybrid[robots]'"


class RobotPackageMissingError(ModelLoadError):
    """The robot-description package is not installed (the message says how to install it)."""


@dataclass(frozen=True)
class RobotPreset:
    """Where a robot's description lives and how to load it as an arm.

    ``urdf``/``srdf`` are relative to the package's robots folder (absolute for
    shipped files); ``posture`` is stored as the ``"neutral"`` reference
    configuration when given (a start for the closed-chain inverse kinematics).
    """

    urdf: str
    tool_frame: str
    srdf: str | None = None
    locked_joints: tuple[str, ...] = ()
    posture: tuple[float, ...] | None = None
    shipped: bool = False


#: The robots that ``load_robot`` (and ``qphybrid run cooperative --robot``) knows.
ROBOTS: dict[str, RobotPreset] = {
    "panda": RobotPreset(
        "panda_description/urdf/panda.urdf",
        "panda_hand_tcp",
        "panda_description/srdf/panda.srdf",
        ("panda_finger_joint1",),
    ),
    # the SRDF of the UR5 gives no posture: elbow up, the tool pointing forward
    "ur5": RobotPreset("ur_description/urdf/ur5_robot.urdf", "tool0", posture=(0.0, -1.0, 1.5, -0.5, 1.5708, 0.0)),
    "panda7": RobotPreset(
        str(DATA_DIR / "panda7.urdf"),
        "tcp",
        str(DATA_DIR / "panda7.srdf"),
        ("finger_joint1",),
        shipped=True,
    ),
}


def robots_dir() -> Path:
    """The installed package's robots folder, or :class:`RobotPackageMissingError` with the install command."""
    try:
        dist = metadata.distribution(PACKAGE)
    except metadata.PackageNotFoundError:
        raise RobotPackageMissingError(f"the robot descriptions are not installed: {INSTALL_HINT}") from None
    path = Path(str(dist.locate_file(_ROBOTS_DIR)))
    if not path.is_dir():
        raise RobotPackageMissingError(
            f"{PACKAGE} {dist.version} has no robots folder at {str(path)!r}; reinstall it: {INSTALL_HINT}"
        )
    return path


def robot_files(name: str) -> tuple[Path, Path | None]:
    """``(urdf, srdf or None)`` of the robot ``name`` (one of :data:`ROBOTS`)."""
    if name not in ROBOTS:
        raise UnknownNameError("robot", name, ROBOTS)
    preset = ROBOTS[name]
    root = Path("/") if preset.shipped else robots_dir()
    urdf = root / preset.urdf
    if not urdf.is_file():
        version = metadata.version(PACKAGE)
        raise ModelLoadError(f"{PACKAGE} {version} has no {name!r} robot (no file {str(urdf)!r})")
    return urdf, (root / preset.srdf if preset.srdf else None)


def load_robot(name: str, *, fingers: bool = False) -> pin.Model:
    """The arm ``name`` as a model with a ``"tool"`` frame, fingers locked unless ``fingers``, postures loaded."""
    urdf, srdf = robot_files(name)
    preset = ROBOTS[name]
    model = from_urdf(
        urdf, locked_joints=() if fingers else preset.locked_joints, tool_frame=preset.tool_frame, srdf=srdf
    )
    if preset.posture is not None:
        model.referenceConfigurations["neutral"] = np.array(preset.posture, dtype=float)
    model.name = name
    return model


__all__ = [
    "INSTALL_HINT",
    "ROBOTS",
    "RobotPackageMissingError",
    "RobotPreset",
    "load_robot",
    "robot_files",
    "robots_dir",
]
