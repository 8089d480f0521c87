"""Merge fixed-base robots into one Pinocchio model, and check the team's arguments.

Used by :class:`~toolkit.plant.team.TeamPlant`: :func:`merge_models` copies every
robot's joints, bodies and frames into a single model, each robot's root joints placed
at its base placement and its names prefixed ``"<robot>/"``; :func:`group_robots`
cuts a team into consecutive groups of at most a given joint count (the chunks the
forward dynamics runs on). The ``check_*`` functions validate the constructor's
arguments, raising :class:`~toolkit.errors.ScenarioError` with the offending value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio

from toolkit.errors import ScenarioError
from toolkit.plant.robot import Robot

__all__ = [
    "NAME_SEPARATOR",
    "check_gravity",
    "check_placement",
    "check_placements",
    "check_robots",
    "group_robots",
    "line_placements",
    "merge_models",
    "readonly",
]

#: Separator between robot name and joint/frame name in the merged model.
NAME_SEPARATOR = "/"


def line_placements(n: int, spacing: float = 0.5) -> list[np.ndarray]:
    """Base placements of n robots on a line along +y.

    Args:
        n: Number of robots.
        spacing: Distance between neighbouring bases [m].

    Returns:
        n homogeneous transforms, each shape (4, 4); robot k at y = k·spacing.
    """
    out = []
    for k in range(n):
        T = np.eye(4)
        T[1, 3] = k * spacing
        out.append(T)
    return out


def readonly(a: np.ndarray) -> np.ndarray:
    """A read-only float copy of ``a``."""
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def check_placement(k: int, T: np.ndarray) -> pinocchio.SE3:
    """Robot k's base placement as an SE3, refused unless a proper rigid transform."""
    field = f"TeamPlant.base_placements[{k}]"
    try:
        T = np.asarray(T, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(field, "must be a 4x4 homogeneous transform", T) from exc
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ScenarioError(
            field, f"must be a finite 4x4 homogeneous transform, got shape {T.shape}", T
        )
    R = T[:3, :3]
    if (
        not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0), atol=1e-12)
        or not np.allclose(R.T @ R, np.eye(3), atol=1e-9)
        or np.linalg.det(R) <= 0.0
    ):
        raise ScenarioError(
            field,
            "the rotation block must be a proper rotation (R^T R = I, "
            "det R = 1) and the last row [0, 0, 0, 1]",
            T,
        )
    return pinocchio.SE3(R.copy(), T[:3, 3].copy())


def check_robots(robots: Sequence[Robot]) -> tuple[Robot, ...]:
    """The robots as a tuple, refused if empty, not Robots, or with repeated names."""
    robots = tuple(robots)
    if not robots:
        raise ScenarioError("TeamPlant.robots", "give at least one robot", robots)
    names: set[str] = set()
    for k, r in enumerate(robots):
        if not isinstance(r, Robot):
            raise ScenarioError(
                f"TeamPlant.robots[{k}]",
                f"must be a Robot (use toolkit.plant.load_robot), got {type(r).__name__}",
                r,
            )
        if r.name in names:
            raise ScenarioError(
                f"TeamPlant.robots[{k}]",
                f"duplicate robot name {r.name!r};"
                " give each robot its own name (load_robot(..., name=...))",
                r.name,
            )
        names.add(r.name)
    return robots


def check_placements(base_placements: Sequence[np.ndarray] | None, n: int) -> list[pinocchio.SE3]:
    """One checked SE3 per robot; ``None`` gives :func:`line_placements`."""
    if base_placements is None:
        base_placements = line_placements(n)
    base_placements = list(base_placements)
    if len(base_placements) != n:
        raise ScenarioError(
            "TeamPlant.base_placements",
            f"has {len(base_placements)} entries for {n} robots; give one per robot",
            base_placements,
        )
    return [check_placement(k, T) for k, T in enumerate(base_placements)]


def check_gravity(gravity: float, disturbance: float) -> tuple[float, float]:
    """Gravity [m/s²] ≥ 0 and disturbance f ∈ [0, 1), as floats."""
    try:
        gravity = float(gravity)
        disturbance = float(disturbance)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(
            "TeamPlant.gravity",
            "gravity and disturbance must be numbers",
            (gravity, disturbance),
        ) from exc
    if not (math.isfinite(gravity) and gravity >= 0.0):
        raise ScenarioError(
            "TeamPlant.gravity", f"must be finite and ≥ 0 [m/s²], got {gravity!r}", gravity
        )
    if not (math.isfinite(disturbance) and 0.0 <= disturbance < 1.0):
        raise ScenarioError(
            "TeamPlant.disturbance", f"must be in [0, 1), got {disturbance!r}", disturbance
        )
    return gravity, disturbance


def group_robots(robots: Sequence[Robot], limit: int) -> list[tuple[int, int]]:
    """Consecutive robots ``[start, stop)`` of at most ``limit`` joints (at least one robot)."""
    out, start = [], 0
    while start < len(robots):
        stop, nv = start, 0
        while stop < len(robots) and (stop == start or nv + robots[stop].nv <= limit):
            nv += robots[stop].nv
            stop += 1
        out.append((start, stop))
        start = stop
    return out


def merge_models(
    robots: Sequence[Robot], placements: Sequence[pinocchio.SE3], gravity: float
) -> tuple[pinocchio.Model, tuple[slice, ...]]:
    """Copy each robot's joints, bodies and frames into one model."""
    team = pinocchio.Model()
    team.name = "team"
    slices = []
    armature = []
    for robot, base in zip(robots, placements, strict=True):
        src = robot.model
        prefix = robot.name + NAME_SEPARATOR
        joint_map = {0: 0}
        v_start = team.nv
        for j in range(1, src.njoints):
            parent = src.parents[j]
            placement = src.jointPlacements[j]
            if parent == 0:
                placement = base * placement
            iq, nq_j = src.idx_qs[j], src.nqs[j]
            iv, nv_j = src.idx_vs[j], src.nvs[j]
            jid = team.addJoint(
                joint_map[parent],
                src.joints[j],
                placement,
                prefix + src.names[j],
                src.effortLimit[iv : iv + nv_j],
                src.velocityLimit[iv : iv + nv_j],
                src.lowerPositionLimit[iq : iq + nq_j],
                src.upperPositionLimit[iq : iq + nq_j],
            )
            team.appendBodyToJoint(jid, src.inertias[j], pinocchio.SE3.Identity())
            joint_map[j] = jid
        frame_map = {0: 0}
        for f in range(1, src.nframes):
            frame = src.frames[f]
            placement = frame.placement
            if frame.parentJoint == 0:
                placement = base * placement
            new = pinocchio.Frame(
                prefix + frame.name,
                joint_map[frame.parentJoint],
                frame_map.get(frame.parentFrame, 0),
                placement,
                frame.type,
                frame.inertia,
            )
            frame_map[f] = team.addFrame(new, False)
        armature.append(np.asarray(src.armature, dtype=float))
        slices.append(slice(v_start, team.nv))
    team.armature = np.concatenate(armature)
    team.gravity = pinocchio.Motion(np.array([0.0, 0.0, -gravity]), np.zeros(3))
    return team, tuple(slices)
