"""MJCF (MuJoCo's model format) of a team, written from the plant's own description.

Two writers, both independent of MuJoCo itself (importing this module loads no
``mujoco``): :func:`mjcf_from_arm_parameters` from the physical parameters of
planar arms (:class:`~toolkit.urdf_gen.ArmParameters`, no Pinocchio involved), and
:func:`mjcf_from_pinocchio` from a fixed-base Pinocchio model (e.g. the merged team
model of :class:`~toolkit.plant.team.TeamPlant`). :func:`team_mjcf` picks one for a
team. The benchmark (:mod:`toolkit.bench.mujoco_peer`) compiles the text with MuJoCo.

Every model has no geoms (so no contacts), no damping, gravity along -z, RK4 at
the given time step, and one motor (gear 1) per joint; joint ``c`` is named
``j<c>`` in flat team (velocity) order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from toolkit.errors import RobotModelError
from toolkit.urdf_gen import ArmParameters


def _f(x: float) -> str:
    return repr(float(x))


def _vec(v: Sequence[float]) -> str:
    return " ".join(_f(x) for x in v)


def _quat_wxyz(R: np.ndarray) -> list[float]:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    t = np.trace(R)
    if t > 0.0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    return q


def _mjcf(bodies: str, actuators: str, h: float, gravity: float) -> str:
    return (
        '<mujoco model="team">\n'
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>\n'
        f'  <option timestep="{_f(h)}" integrator="RK4" gravity="0 0 {_f(-gravity)}">\n'
        '    <flag contact="disable"/>\n'
        "  </option>\n"
        f"  <worldbody>\n{bodies}  </worldbody>\n"
        f"  <actuator>\n{actuators}  </actuator>\n"
        "</mujoco>\n"
    )


def _motors(nv: int) -> str:
    return "".join(f'    <motor name="m{c}" joint="j{c}" gear="1"/>\n' for c in range(nv))


def mjcf_from_arm_parameters(
    arms: Sequence[ArmParameters],
    placements: Sequence[np.ndarray],
    h: float,
    gravity: float = 9.8,
) -> str:
    """MJCF of a team of planar arms, written from their physical parameters.

    Independent of the URDF and of Pinocchio: link ``i`` starts at the end of link
    ``i - 1`` along +x, turns about -y, has its centre of mass at
    ``com_distances[i]`` and the inertia ``diag(m w^2 / 6, J, J)`` about it (as
    :func:`toolkit.urdf_gen.arm_urdf` describes it). No geoms (so no contacts),
    no damping, no armature; one motor (gear 1) per joint, joint ``c`` named
    ``j<c>`` in flat team order.

    Args:
        arms: Parameters of each arm.
        placements: Base placement of each arm (4, 4); only the translation and a
            rotation are used.
        h: Time step [s] (RK4).
        gravity: Gravity along -z [m/s²].

    Returns:
        The MJCF text.
    """
    out = []
    c = 0
    for a, T in zip(arms, placements, strict=True):
        T = np.asarray(T, dtype=float)
        out.append(f'    <body pos="{_vec(T[:3, 3])}" quat="{_vec(_quat_wxyz(T[:3, :3]))}">\n')
        depth = 0
        for i in range(a.n_links):
            m, J, w = a.masses[i], a.inertias[i], a.link_width
            x = 0.0 if i == 0 else a.lengths[i - 1]
            pad = "  " * (depth + 3)
            out.append(
                f'{pad}<body pos="{_f(x)} 0 0">\n'
                f'{pad}  <joint name="j{c}" type="hinge" axis="0 -1 0"/>\n'
                f'{pad}  <inertial pos="{_f(a.com_distances[i])} 0 0" mass="{_f(m)}" '
                f'diaginertia="{_vec([m * w * w / 6.0, J, J])}"/>\n'
            )
            depth += 1
            c += 1
        for d in range(depth, 0, -1):
            out.append("  " * (d + 2) + "</body>\n")
        out.append("    </body>\n")
    return _mjcf("".join(out), _motors(c), h, gravity)


_AXES = {
    "JointModelRX": (1.0, 0.0, 0.0),
    "JointModelRY": (0.0, 1.0, 0.0),
    "JointModelRZ": (0.0, 0.0, 1.0),
    "JointModelPX": (1.0, 0.0, 0.0),
    "JointModelPY": (0.0, 1.0, 0.0),
    "JointModelPZ": (0.0, 0.0, 1.0),
}


def _joint_axis(model: pin.Model, j: int) -> tuple[str, tuple[float, ...]]:
    """MJCF joint type (``"hinge"`` or ``"slide"``) and axis of ``model``'s joint ``j``."""
    jm = model.joints[j]
    kind = jm.shortname()
    if kind in _AXES:
        axis = _AXES[kind]
    elif kind in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        # the generic JointModel holds no axis: the concrete joint model does
        axis = tuple(float(x) for x in jm.extract().axis)
    else:
        raise RobotModelError(
            f"joint {model.names[j]}",
            f"type {kind} has no MJCF equivalent here "
            "(only 1-dof revolute and prismatic joints are written)",
        )
    return ("slide" if "Prismatic" in kind or kind.startswith("JointModelP") else "hinge"), axis


def mjcf_from_pinocchio(model: pin.Model, h: float) -> str:
    """MJCF of a fixed-base Pinocchio model (e.g. a merged team), body by body.

    Each joint becomes a body at its joint placement, with a hinge (or slide) on
    the joint axis and the body's inertia (mass, centre of mass, rotational
    inertia about it) as Pinocchio holds it (fixed links already merged), its
    armature as the joint's armature. Gravity is the model's.

    Args:
        model: A ``pinocchio.Model`` of 1-dof revolute or prismatic joints.
        h: Time step [s] (RK4).

    Returns:
        The MJCF text, joint ``c`` named ``j<c>`` in the model's velocity order.

    Raises:
        RobotModelError: (a ``ValueError``) if ``model`` is not a
            ``pinocchio.Model``, or naming the joint, for a joint type MuJoCo has
            no 1-dof equivalent of here.
    """
    if not isinstance(model, pin.Model):
        raise RobotModelError(
            "mjcf_from_pinocchio",
            f"needs a pinocchio.Model (e.g. TeamPlant.model), got {type(model).__name__}",
        )
    children: dict[int, list[int]] = {}
    for j in range(1, model.njoints):
        children.setdefault(int(model.parents[j]), []).append(j)
    armature = np.asarray(model.armature, dtype=float)

    def body(j: int, depth: int) -> str:
        jm = model.joints[j]
        jtype, axis = _joint_axis(model, j)
        M = model.jointPlacements[j]
        Y = model.inertias[j]
        inertia = np.asarray(Y.inertia)
        c = int(jm.idx_v)
        pad = "  " * (depth + 2)
        arm = f' armature="{_f(armature[c])}"' if armature[c] else ""
        text = (
            f'{pad}<body pos="{_vec(M.translation)}" '
            f'quat="{_vec(_quat_wxyz(M.rotation))}">\n'
            f'{pad}  <joint name="j{c}" type="{jtype}" axis="{_vec(axis)}"{arm}/>\n'
            f'{pad}  <inertial pos="{_vec(Y.lever)}" mass="{_f(Y.mass)}" fullinertia="'
            f'{_vec(inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]])}"/>\n'
        )
        for k in children.get(j, []):
            text += body(k, depth + 1)
        return text + f"{pad}</body>\n"

    bodies = "".join(body(j, 0) for j in children.get(0, []))
    gravity = -float(np.asarray(model.gravity.linear)[2])
    return _mjcf(bodies, _motors(model.nv), h, gravity)


def team_mjcf(plant, h: float, arms: Sequence[ArmParameters] | None = None) -> tuple[str, str]:
    """MJCF of a team, and what it was written from.

    Args:
        plant: The team (:class:`~toolkit.plant.team.TeamPlant`).
        h: Time step [s] (RK4).
        arms: The physical parameters of every arm, in team order, when the team
            is made of such arms (e.g. the built-in Table-2 arms); ``None`` writes
            from the merged Pinocchio model's inertias.

    Returns:
        ``(xml, source)`` where source is ``"ArmParameters"`` or ``"pinocchio inertias"``.
    """
    if arms is not None:
        xml = mjcf_from_arm_parameters(arms, plant.base_placements, h, plant.gravity)
        return xml, "ArmParameters"
    return mjcf_from_pinocchio(plant.model, h), "pinocchio inertias"


__all__ = ["mjcf_from_arm_parameters", "mjcf_from_pinocchio", "team_mjcf"]
