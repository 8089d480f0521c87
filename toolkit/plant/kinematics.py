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

__all__ = ["Kinematics", "LinkMotion", "LinkTree", "LinkVisual", "link_motions", "link_visuals"]

FIXED, REVOLUTE, PRISMATIC = "fixed", "revolute", "prismatic"
_SHAPES = ("box", "sphere", "cylinder", "mesh")  # the URDF <geometry> shapes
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
        self._motions: list[LinkMotion] | None = None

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

        Each link moves in its parent's frame by one joint between two constant
        placements, ``A · J(q) · B`` (:class:`LinkMotion`), so every row is
        computed at once from the joint's column of q; :meth:`relative` walks
        Pinocchio's forward kinematics row by row and is the reference.

        The quaternion's sign is chosen so that it changes continuously over the
        rows of q (the dot product of consecutive ones is ≥ 0).

        Returns:
            Shape (F, L, 7): x, y, z, qx, qy, qz, qw.
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if q.shape[1] != self.nv:
            raise ValueError(f"q has {q.shape[1]} columns, the robot has nv = {self.nv}")
        if self._motions is None:
            self._motions = link_motions(self.model, self.tree)
        out = np.empty((q.shape[0], len(self.tree.names), 7))
        for k, motion in enumerate(self._motions):
            out[:, k] = motion.xyzquat(q)
        quat = out[:, :, 3:]
        same = np.einsum("flk,flk->fl", quat[1:], quat[:-1]) >= 0.0
        sign = np.cumprod(np.where(same, 1.0, -1.0), axis=0)
        quat[1:] *= sign[:, :, None]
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


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of (x, y, z, w) quaternions, broadcast over leading axes."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def _rotate(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors v rotated by unit (x, y, z, w) quaternions, broadcast over leading axes."""
    u, w = quat[..., :3], quat[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


@dataclass(frozen=True)
class LinkMotion:
    """How one link sits in its parent link's frame: ``A · J(q[column]) · B``.

    ``A`` and ``B`` are constant placements, each as position [m] and unit
    quaternion (x, y, z, w); ``J`` turns by q [rad] about ``axis`` (revolute),
    moves by q [m] along it (prismatic), or is the identity (fixed).
    """

    motion: str
    column: int | None
    a_xyz: np.ndarray
    a_quat: np.ndarray
    b_xyz: np.ndarray
    b_quat: np.ndarray
    axis: np.ndarray

    def xyzquat(self, q: np.ndarray) -> np.ndarray:
        """The link's placement in its parent's frame over the rows of q. (F, nv) -> (F, 7)."""
        n = q.shape[0]
        if self.motion == FIXED:
            one = np.concatenate([self.a_xyz + _rotate(self.a_quat, self.b_xyz), self.a_quat])
            one[3:] = _quat_mul(self.a_quat, self.b_quat)
            return np.broadcast_to(one, (n, 7))
        theta = q[:, self.column][:, None]
        if self.motion == PRISMATIC:
            inner = self.b_xyz + self.axis * theta
            quat = np.broadcast_to(_quat_mul(self.a_quat, self.b_quat), (n, 4))
        else:
            turn = np.concatenate([self.axis * np.sin(theta / 2), np.cos(theta / 2)], axis=1)
            inner = _rotate(turn, self.b_xyz)
            quat = _quat_mul(_quat_mul(self.a_quat, turn), self.b_quat)
        return np.concatenate([self.a_xyz + _rotate(self.a_quat, inner), quat], axis=1)


def _xyzquat(m: Any) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(pinocchio.SE3ToXYZQUAT(m), dtype=float)
    return v[:3].copy(), v[3:].copy()


def link_motions(model: pinocchio.Model, tree: LinkTree) -> list[LinkMotion]:
    """Every link's :class:`LinkMotion`, from the model's frame and joint placements.

    Args:
        model: A model whose joints each have one degree of freedom.
        tree: Its links (:func:`Kinematics.tree`).

    Raises:
        RobotModelError: A link is not carried by the joint just below its
            parent link (the model was not built from a URDF).
    """
    frames, out = model.frames, []
    q0 = pinocchio.neutral(model)
    links = zip(tree.frames, tree.parents, tree.motions, tree.columns, strict=True)
    for f, p, motion, column in links:
        frame = frames[f]
        parent = pinocchio.SE3.Identity() if p < 0 else frames[tree.frames[p]].placement
        below = 0 if p < 0 else frames[tree.frames[p]].parentJoint
        joint, axis = frame.parentJoint, np.zeros(3)
        carried = joint == below if motion == FIXED else model.parents[joint] == below
        if motion != FIXED and column != int(model.idx_vs[joint]):
            carried = False
        if not carried:
            raise RobotModelError(
                str(model.name),
                f"link {str(frame.name)!r} is not carried by the joint just below its "
                "parent link; build the model from its URDF (pinocchio.buildModelFromXML)",
            )
        if motion == FIXED:
            a = parent.inverse()
        else:
            a = parent.actInv(model.jointPlacements[joint])
            data = model.joints[joint].createData()
            model.joints[joint].calc(data, q0)
            s = np.asarray(data.S, dtype=float).ravel()
            axis = s[:3] if motion == PRISMATIC else s[3:]
        a_xyz, a_quat = _xyzquat(a)
        b_xyz, b_quat = _xyzquat(frame.placement)
        out.append(LinkMotion(motion, column, a_xyz, a_quat, b_xyz, b_quat, axis))
    return out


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

    The ``<visual>`` elements are read from the hardened parse of
    :func:`toolkit.xmlsafe.parse`, as the URDF specification defines them: an
    optional ``<origin xyz rpy>`` (fixed-axis roll, pitch, yaw), one shape of
    ``<geometry>`` and an optional ``<material>`` whose colour is given inline or
    by a top-level material of the same name. Reading them directly costs a few
    milliseconds; a general URDF library would pull in a mesh library on every
    replay (about 0.9 s).

    Args:
        text: URDF XML text, already checked by the caller for DOCTYPE and
            entities (it is parsed without loading any mesh).

    Returns:
        Link name -> its visuals, in document order; geometry-less or unknown
        shapes are left out.

    Raises:
        RobotModelError: The URDF cannot be read, or a visual has a missing or
            malformed number (the message names the link and the attribute).
    """
    from toolkit import xmlsafe

    try:
        root = xmlsafe.parse(text)
    except (xmlsafe.XMLSyntaxError, ValueError) as exc:
        raise RobotModelError("<text>", f"cannot read the URDF's visuals ({exc})") from exc
    if root.tag != "robot":
        raise RobotModelError("<text>", f"the URDF's root element is <{root.tag}>, not <robot>")
    materials = {m.get("name"): m for m in root.findall("material") if m.get("name")}
    out: dict[str, list[LinkVisual]] = {}
    for link in root.findall("link"):
        name = str(link.get("name"))
        made = (_visual(v, materials, name) for v in link.findall("visual"))
        out[name] = [v for v in made if v is not None]
    return out


def _numbers(element: Any, attr: str, link: str, count: int | None, default: str | None):
    """An attribute's numbers; ``count`` None accepts 1 or 3 of them (a mesh scale)."""
    raw = element.get(attr, default)
    where = f"link {link!r}: <{element.tag} {attr}=...>"
    if raw is None:
        raise RobotModelError("<text>", f"{where} is missing; the URDF must give it")
    try:
        values = tuple(float(v) for v in raw.split())
    except ValueError:
        raise RobotModelError("<text>", f"{where} is {raw!r}, not numbers") from None
    wanted = (1, 3) if count is None else (count,)
    if len(values) not in wanted or not all(np.isfinite(values)):
        need = " or ".join(str(n) for n in wanted)
        raise RobotModelError("<text>", f"{where} is {raw!r}; it needs {need} finite numbers")
    return values


def _origin(element: Any, link: str) -> np.ndarray:
    """A URDF ``<origin>`` as a (4, 4) transform: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    out = np.eye(4)
    if element is None:
        return out
    out[:3, 3] = _numbers(element, "xyz", link, 3, "0 0 0")
    roll, pitch, yaw = _numbers(element, "rpy", link, 3, "0 0 0")
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    out[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    return out


def _rgba(vis: Any, materials: dict[str, Any], link: str):
    mat = vis.find("material")
    if mat is None:
        return None
    color = mat.find("color")
    if color is None and mat.get("name") in materials:
        color = materials[mat.get("name")].find("color")
    if color is None:
        return None
    return _numbers(color, "rgba", link, 4, "1 1 1 1")


def _visual(vis: Any, materials: dict[str, Any], link: str) -> LinkVisual | None:
    geo = vis.find("geometry")
    shapes = [] if geo is None else [e for e in geo if e.tag in _SHAPES]
    if not shapes:
        return None
    shape, one = shapes[0], np.ones(3)
    origin, rgba = _origin(vis.find("origin"), link), _rgba(vis, materials, link)
    if shape.tag == "box":
        return LinkVisual("box", _numbers(shape, "size", link, 3, None), None, one, origin, rgba)
    if shape.tag == "sphere":
        radius = _numbers(shape, "radius", link, 1, None)
        return LinkVisual("sphere", radius, None, one, origin, rgba)
    if shape.tag == "cylinder":
        size = _numbers(shape, "length", link, 1, None) + _numbers(shape, "radius", link, 1, None)
        return LinkVisual("cylinder", size, None, one, origin, rgba)
    filename = shape.get("filename")
    if not filename:
        raise RobotModelError("<text>", f"link {link!r}: a <mesh> has no filename; give one")
    scale = np.broadcast_to(np.asarray(_numbers(shape, "scale", link, None, "1 1 1")), (3,))
    return LinkVisual("mesh", (), str(filename), scale.copy(), origin, rgba)
