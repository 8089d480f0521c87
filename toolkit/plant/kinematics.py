"""Where every link of a robot is over a joint trajectory, from Pinocchio, and what it looks like.

Pinocchio keeps every URDF link as a ``BODY`` frame, the links behind ``fixed``
joints included, so :func:`pinocchio.framesForwardKinematics` places them all.
:class:`Kinematics` lists those links parent first (:class:`LinkTree`) and gives,
for a joint trajectory, each link's placement in the robot's base frame and in
its parent link's frame. :func:`link_visuals` reads each link's ``<visual>``
elements (shape, size, mesh reference, offset in the link frame, colour) as
plain data; the replay (:mod:`toolkit.viz.replay`) only draws them.

Mesh references are returned as written in the URDF: resolving them to files is
:func:`toolkit.viz.meshes.resolve_mesh_uri`'s job, inside the allowed roots only.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio

from toolkit.errors import RobotModelError

__all__ = ["Kinematics", "LinkTree", "LinkVisual", "link_visuals"]

FIXED, REVOLUTE, PRISMATIC = "fixed", "revolute", "prismatic"
_PRISMATIC_JOINTS = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")


@dataclass(frozen=True)
class LinkTree:
    """The links of a robot (Pinocchio's ``BODY`` frames), parents before children.

    Attributes:
        names: Link names. Length L.
        frames: Pinocchio frame index of each link. Length L.
        parents: Index in ``names`` of each link's parent link, -1 for the root.
        motions: How each link moves in its parent's frame: ``"fixed"``,
            ``"revolute"`` or ``"prismatic"`` (the root: ``"fixed"``).
        columns: Column in q of the joint that moves the link in its parent's
            frame, ``None`` for a fixed one.
    """

    names: tuple[str, ...]
    frames: tuple[int, ...]
    parents: tuple[int, ...]
    motions: tuple[str, ...]
    columns: tuple[int | None, ...]

    @property
    def root(self) -> str:
        """Name of the root link."""
        return self.names[0]


class Kinematics:
    """Forward kinematics of one fixed-base robot over joint trajectories.

    Args:
        robot: A :class:`toolkit.plant.robot.Robot`, or a Pinocchio model whose
            joints each have one degree of freedom (revolute, prismatic, or
            continuous with nq = 2, nv = 1).

    Raises:
        RobotModelError: A joint has more than one degree of freedom.
    """

    def __init__(self, robot: Any) -> None:
        model = robot if isinstance(robot, pinocchio.Model) else _model_of(robot)
        bad = [str(model.names[j]) for j in range(1, model.njoints) if model.nvs[j] != 1]
        if bad:
            raise RobotModelError(
                str(model.name),
                f"joints {bad} have more than one degree of freedom; only revolute, "
                "continuous, prismatic and fixed joints can be placed",
            )
        self.model = model
        self.nv = int(model.nv)
        self.tree = _link_tree(model)
        self._data = model.createData()

    @classmethod
    def from_urdf(cls, text: str, source: str = "<text>") -> Kinematics:
        """Kinematics of a URDF given as text (Pinocchio's joint order is q's column order).

        Raises:
            RobotModelError: Pinocchio cannot build a model from the text.
        """
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                model = pinocchio.buildModelFromXML(text)
        except Exception as exc:  # Pinocchio reports URDF failures as ValueError/RuntimeError
            raise RobotModelError(source, f"Pinocchio cannot build a model ({exc})") from exc
        return cls(model)

    def _configuration(self, q: np.ndarray) -> np.ndarray:
        """Pinocchio configurations (continuous joints as cos, sin). (F, nv) -> (F, nq)."""
        model = self.model
        if model.nq == model.nv:
            return q
        out = np.empty((q.shape[0], model.nq))
        for j in range(1, model.njoints):
            iq, iv = model.idx_qs[j], model.idx_vs[j]
            if model.nqs[j] == 2:
                out[:, iq], out[:, iq + 1] = np.cos(q[:, iv]), np.sin(q[:, iv])
            else:
                out[:, iq] = q[:, iv]
        return out

    def _frames(self, q: Any):
        """Yield Pinocchio's frame placements (``data.oMf``) for each row of q. q (F, nv)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if q.shape[1] != self.nv:
            raise ValueError(f"q has {q.shape[1]} columns, the robot has nv = {self.nv}")
        for row in self._configuration(q):
            pinocchio.framesForwardKinematics(self.model, self._data, row)
            yield self._data.oMf

    def placements(self, q: Any) -> np.ndarray:
        """Every link's placement in the base frame.

        Args:
            q: Joint positions [rad] or [m], Pinocchio's velocity order. Shape (F, nv) or (nv,).

        Returns:
            Homogeneous transforms, shape (F, L, 4, 4), links in :attr:`tree` order.
        """
        ids = self.tree.frames
        return np.array([[oMf[f].homogeneous for f in ids] for oMf in self._frames(q)])

    def relative(self, q: Any) -> np.ndarray:
        """Every link's placement in its parent link's frame (the root: in the base frame).

        Args:
            q: Joint positions [rad] or [m]. Shape (F, nv) or (nv,).

        Returns:
            Homogeneous transforms, shape (F, L, 4, 4).
        """
        return np.array([[m.homogeneous for m in self._relative(oMf)] for oMf in self._frames(q)])

    def relative_xyzquat(self, q: Any) -> np.ndarray:
        """As :meth:`relative`, as position [m] and unit quaternion (x, y, z, w).

        The quaternion's sign is chosen so that it changes continuously over the
        rows of q (the dot product of consecutive ones is ≥ 0).

        Returns:
            Shape (F, L, 7): x, y, z, qx, qy, qz, qw.
        """
        out = np.array(
            [[pinocchio.SE3ToXYZQUAT(m) for m in self._relative(oMf)] for oMf in self._frames(q)]
        )
        for k in range(1, out.shape[0]):
            flip = np.einsum("lk,lk->l", out[k, :, 3:], out[k - 1, :, 3:]) < 0
            out[k, flip, 3:] *= -1.0
        return out

    def _relative(self, oMf: Any) -> list[Any]:
        tree = self.tree
        return [
            oMf[f] if p < 0 else oMf[tree.frames[p]].actInv(oMf[f])
            for f, p in zip(tree.frames, tree.parents, strict=True)
        ]

    def link_poses(self, q: Any) -> dict[str, np.ndarray]:
        """Every link's placement in the base frame by name. q (F, nv) -> {link: (F, 4, 4)}."""
        poses = self.placements(q)
        return {name: poses[:, k] for k, name in enumerate(self.tree.names)}


def _model_of(robot: Any) -> pinocchio.Model:
    """A robot's model rebuilt from its URDF text, whose frame tree is whole.

    ``pinocchio.buildReducedModel`` (locked joints) can leave a frame that names
    itself as its parent; :attr:`~toolkit.plant.robot.Robot.urdf_text` writes
    locked joints as ``fixed`` ones, so the model built from it has the same
    joints, in the same order, and a sound frame tree.
    """
    text = getattr(robot, "urdf_text", None)
    if text is None:
        return robot.model
    with contextlib.redirect_stdout(io.StringIO()):
        model = pinocchio.buildModelFromXML(text)
    if tuple(model.names[1:]) != tuple(robot.model.names[1:]):  # pragma: no cover - defensive
        return robot.model
    return model


def _link_tree(model: pinocchio.Model) -> LinkTree:
    """The model's BODY frames, each with its parent BODY frame and the joint between them."""
    frames = model.frames
    bodies = [i for i, f in enumerate(frames) if f.type == pinocchio.FrameType.BODY]
    index = {f: k for k, f in enumerate(bodies)}
    parents, motions, columns = [], [], []
    for f in bodies:
        joint, up, seen = None, frames[f].parentFrame, {f}
        while up != 0 and frames[up].type != pinocchio.FrameType.BODY:
            if up in seen:
                raise RobotModelError(
                    str(model.name),
                    f"frame {frames[up].name!r} is its own ancestor; build "
                    "the model from its URDF (pinocchio.buildModelFromXML)",
                )
            seen.add(up)
            if frames[up].type == pinocchio.FrameType.JOINT:
                joint = frames[up].parentJoint
            up = frames[up].parentFrame
        parents.append(index.get(up, -1))
        if joint is None:
            motions.append(FIXED)
            columns.append(None)
        else:
            kind = model.joints[joint].shortname()
            motions.append(PRISMATIC if kind in _PRISMATIC_JOINTS else REVOLUTE)
            columns.append(int(model.idx_vs[joint]))
    roots = [k for k, p in enumerate(parents) if p < 0]
    if roots != [0]:
        raise RobotModelError(str(model.name), f"expected one root link, found {len(roots)}")
    return LinkTree(
        names=tuple(str(frames[f].name) for f in bodies),
        frames=tuple(bodies),
        parents=tuple(parents),
        motions=tuple(motions),
        columns=tuple(columns),
    )


@dataclass(frozen=True)
class LinkVisual:
    """One ``<visual>`` of a link, as data.

    Attributes:
        kind: ``"box"``, ``"sphere"``, ``"cylinder"`` or ``"mesh"``.
        size: Box edge lengths (x, y, z); sphere (radius,); cylinder (length,
            radius) [m]; empty for a mesh.
        filename: The mesh reference as written in the URDF (``package://``, a
            relative or absolute path), ``None`` for a primitive.
        scale: Mesh scale per axis. Shape (3,).
        origin: The visual's placement in the link frame (URDF convention: a
            cylinder lies along z). Shape (4, 4).
        rgba: Colour in [0, 1] from the visual's material or the named material
            it refers to, ``None`` when the URDF gives none.
    """

    kind: str
    size: tuple[float, ...]
    filename: str | None
    scale: np.ndarray
    origin: np.ndarray
    rgba: tuple[float, float, float, float] | None


def link_visuals(text: str) -> dict[str, list[LinkVisual]]:
    """Every link's visuals, in the URDF's link order (links without visuals included).

    Args:
        text: URDF XML text, already checked by the caller for DOCTYPE and
            entities (it is parsed without loading any mesh).

    Returns:
        Link name -> its visuals, in document order; geometry-less or unknown
        shapes are left out.

    Raises:
        RobotModelError: The URDF cannot be read.
    """
    import yourdfpy

    try:
        urdf = yourdfpy.URDF.load(
            io.BytesIO(text.encode("utf-8")),
            load_meshes=False,
            build_scene_graph=False,
            build_collision_scene_graph=False,
            load_collision_meshes=False,
        )
    except Exception as exc:  # yourdfpy raises assorted errors on bad XML
        raise RobotModelError("<text>", f"cannot read the URDF's visuals ({exc})") from exc
    robot = urdf.robot
    materials = {m.name: m for m in robot.materials or [] if m.name}
    out: dict[str, list[LinkVisual]] = {}
    for link in robot.links:
        made = (_visual(v, materials) for v in link.visuals or [])
        out[link.name] = [v for v in made if v is not None]
    return out


def _rgba(vis: Any, materials: dict[str, Any]) -> tuple[float, float, float, float] | None:
    mat = vis.material
    if mat is None:
        return None
    color = mat.color
    if color is None and mat.name in materials:
        color = materials[mat.name].color
    if color is None or color.rgba is None:
        return None
    return tuple(float(c) for c in np.asarray(color.rgba, dtype=float)[:4])


def _visual(vis: Any, materials: dict[str, Any]) -> LinkVisual | None:
    geo = vis.geometry
    if geo is None:
        return None
    origin = np.asarray(vis.origin if vis.origin is not None else np.eye(4), dtype=float)
    rgba, one = _rgba(vis, materials), np.ones(3)
    if geo.box is not None:
        return LinkVisual("box", tuple(float(s) for s in geo.box.size), None, one, origin, rgba)
    if geo.sphere is not None:
        return LinkVisual("sphere", (float(geo.sphere.radius),), None, one, origin, rgba)
    if geo.cylinder is not None:
        size = (float(geo.cylinder.length), float(geo.cylinder.radius))
        return LinkVisual("cylinder", size, None, one, origin, rgba)
    if geo.mesh is not None:
        scale = one
        if geo.mesh.scale is not None:
            scale = np.broadcast_to(np.asarray(geo.mesh.scale, dtype=float), (3,)).copy()
        return LinkVisual("mesh", (), str(geo.mesh.filename), scale, origin, rgba)
    return None
