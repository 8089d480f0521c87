"""The plant: robot descriptions, the merged team model, and model validation.

This package and :mod:`toolkit.urdf_gen` are the only places that import Pinocchio.
"""

from toolkit.plant.robot import JointLimits, Robot, load_robot
from toolkit.plant.team import TeamPlant, line_placements

__all__ = ["JointLimits", "Robot", "TeamPlant", "line_placements", "load_robot"]
