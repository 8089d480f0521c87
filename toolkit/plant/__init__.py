"""The plant: robot descriptions, the merged team model, and model validation.

This package and :mod:`toolkit.urdf_gen` are the only places that import Pinocchio.
"""

from toolkit.plant.adapt import RobotOverrides
from toolkit.plant.hold import rk4_hold_step
from toolkit.plant.robot import (
    BUILTIN_ROBOTS,
    JointLimits,
    Robot,
    RobotOptionError,
    load_robot,
)
from toolkit.plant.sources import resolve_robot, robot_names
from toolkit.plant.team import TeamPlant, line_placements

__all__ = [
    "BUILTIN_ROBOTS",
    "JointLimits",
    "Robot",
    "RobotOptionError",
    "RobotOverrides",
    "TeamPlant",
    "line_placements",
    "load_robot",
    "resolve_robot",
    "rk4_hold_step",
    "robot_names",
]
