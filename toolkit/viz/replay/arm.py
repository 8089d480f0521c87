"""One follower's URDF for display: its kinematic tree, its visuals and their colours."""

from __future__ import annotations

import contextlib
import io
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import ReplayError
from toolkit.sim.meta import RobotEntry
from toolkit.viz.meshes import import_meshcat, load_mesh_geometry, resolve_mesh_uri

_DOCTYPE_RE = re.compile(r"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)


def _checked_urdf(text: Any, name: str) -> str:
    """The URDF re-serialised from a hardened parse; a DOCTYPE or ENTITY is refused.

    yourdfpy and Pinocchio parse with their own settings, so they are only ever
    handed this text: parsed without entity expansion, DTD loading or network
    access, with no DOCTYPE (whatever the declared encoding hid), written back
    as plain UTF-8 without any declaration.
    """
    from toolkit import xmlsafe

    if not isinstance(text, str):
        raise ReplayError(f"{name}: the record's URDF is not text ({type(text).__name__})")
    refusal = (
        f"{name}: the URDF has a DOCTYPE or ENTITY declaration, which a replay refuses "
        "(it could pull in local files); remove it"
    )
    if _DOCTYPE_RE.search(text):
        raise ReplayError(refusal)
    try:
        root = xmlsafe.parse(text)
    except (xmlsafe.XMLSyntaxError, ValueError) as exc:
        raise ReplayError(f"{name}: cannot read the URDF for display ({exc})") from exc
    if xmlsafe.declares_dtd(root, doctype=True):
        raise ReplayError(refusal)
    return xmlsafe.to_text(root)


def _rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    T = np.eye(4)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return T


def _axis_rotations(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about a unit axis. angle shape (F,) -> (F, 3, 3)."""
    x, y, z = axis
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    R = np.empty((*angle.shape, 3, 3))
    R[..., 0, 0] = c + x * x * C
    R[..., 0, 1] = x * y * C - z * s
    R[..., 0, 2] = x * z * C + y * s
    R[..., 1, 0] = y * x * C + z * s
    R[..., 1, 1] = c + y * y * C
    R[..., 1, 2] = y * z * C - x * s
    R[..., 2, 0] = z * x * C - y * s
    R[..., 2, 1] = z * y * C + x * s
    R[..., 2, 2] = c + z * z * C
    return R


def _safe_name(name: str) -> str:
    """A meshcat path component (no '/', not empty)."""
    out = str(name).replace("/", "_").strip() or "_"
    return out


@dataclass(frozen=True)
class _Visual:
    geometry: Any  # meshcat geometry
    transform: np.ndarray  # (4, 4) in the link frame, geometry conventions included
    rgba: tuple[float, float, float, float] | None


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str  # revolute, continuous, prismatic, fixed (others treated as fixed)
    parent: str
    child: str
    origin: np.ndarray  # (4, 4) child joint frame in the parent link frame
    axis: np.ndarray  # (3,) unit
    column: int | None  # column in the follower's q, None when not actuated


class _ArmModel:
    """Kinematic tree and visuals of one URDF, for display only.

    Args:
        text: URDF XML text.
        robot: The record's robot entry (``urdf_dir``, ``package_dirs``).
        package_dirs: Further package roots named by the user.
        name: Follower name (for messages).
        trust_record_paths: Use every folder the record names. Otherwise only
            folders inside installed data packages (example-robot-data) are used,
            so that a stranger's results file cannot pull local files into a page.
    """

    def __init__(
        self,
        text: str,
        robot: RobotEntry,
        package_dirs: Sequence[str],
        name: str,
        trust_record_paths: bool = False,
    ) -> None:
        import yourdfpy

        text = _checked_urdf(text, name)
        self.name = name
        try:
            urdf = yourdfpy.URDF.load(
                io.BytesIO(text.encode("utf-8")),
                load_meshes=False,
                build_scene_graph=False,
                build_collision_scene_graph=False,
                load_collision_meshes=False,
            )
        except Exception as exc:  # yourdfpy raises assorted errors on bad XML
            raise ReplayError(f"{name}: cannot read the URDF for display ({exc})") from exc
        robot_model = urdf.robot
        named = [robot.urdf_dir, *robot.package_dirs]
        kept = [str(p) for p in named if p and (trust_record_paths or _installed_root(str(p)))]
        self.urdf_dir = robot.urdf_dir if robot.urdf_dir in kept else None
        self.package_dirs = [p for p in kept if p != self.urdf_dir] + [str(p) for p in package_dirs]
        names = self._actuated_order(text, robot_model)
        column = {n: k for k, n in enumerate(names)}
        self.nv = len(names)
        self.joints: list[_Joint] = []
        for j in robot_model.joints:
            axis = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), dtype=float)
            norm = float(np.linalg.norm(axis))
            axis = axis / norm if norm > 0 else np.array([1.0, 0.0, 0.0])
            origin = np.asarray(j.origin if j.origin is not None else np.eye(4), dtype=float)
            kind = j.type if j.type in ("revolute", "continuous", "prismatic") else "fixed"
            col = column.get(j.name) if kind != "fixed" else None
            if col is None:
                kind = "fixed"
            self.joints.append(_Joint(j.name, kind, j.parent, j.child, origin, axis, col))
        children = {j.child for j in self.joints}
        roots = [lk.name for lk in robot_model.links if lk.name not in children]
        if len(roots) != 1:
            raise ReplayError(f"{name}: the URDF must have one root link, found {roots}")
        self.root = roots[0]
        by_parent: dict[str, list[_Joint]] = {}
        for j in self.joints:
            by_parent.setdefault(j.parent, []).append(j)
        # link -> path below the follower node, parent first
        self.link_rel: dict[str, str] = {self.root: _safe_name(self.root)}
        self.order: list[_Joint] = []  # joints, parents before children
        stack = [self.root]
        while stack:
            link = stack.pop(0)
            for j in by_parent.get(link, []):
                self.link_rel[j.child] = self.link_rel[link] + "/" + _safe_name(j.child)
                self.order.append(j)
                stack.append(j.child)
        materials = {m.name: m for m in robot_model.materials or [] if m.name}
        self.visuals: dict[str, list[_Visual]] = {}
        self._mesh_cache: dict[Path, Any] = {}
        for link in robot_model.links:
            out = []
            for vis in link.visuals or []:
                made = self._visual(vis, materials)
                if made is not None:
                    out.append(made)
            self.visuals[link.name] = out

    @staticmethod
    def _actuated_order(text: str, robot_model: Any) -> list[str]:
        """Movable joints in the record's column order (Pinocchio's velocity order)."""
        try:
            import pinocchio

            with contextlib.redirect_stdout(io.StringIO()):
                model = pinocchio.buildModelFromXML(text)
            if model.nq == model.nv and all(int(n) == 1 for n in model.nvs[1:]):
                return [str(n) for n in list(model.names)[1:]]
        except Exception:  # fall back to URDF order below
            pass
        return [
            j.name for j in robot_model.joints if j.type in ("revolute", "continuous", "prismatic")
        ]

    def _visual(self, vis: Any, materials: Mapping[str, Any]) -> _Visual | None:
        mg = import_meshcat().geometry

        origin = np.asarray(vis.origin if vis.origin is not None else np.eye(4), dtype=float)
        geo = vis.geometry
        rgba = None
        mat = vis.material
        if mat is not None:
            color = mat.color
            if color is None and mat.name in materials:
                color = materials[mat.name].color
            if color is not None and color.rgba is not None:
                rgba = tuple(float(c) for c in np.asarray(color.rgba, dtype=float)[:4])
        if geo is None:
            return None
        if geo.box is not None:
            return _Visual(mg.Box([float(s) for s in geo.box.size]), origin, rgba)
        if geo.sphere is not None:
            return _Visual(mg.Sphere(float(geo.sphere.radius)), origin, rgba)
        if geo.cylinder is not None:  # URDF cylinders lie along z, three.js ones along y
            cyl = mg.Cylinder(float(geo.cylinder.length), float(geo.cylinder.radius))
            return _Visual(cyl, origin @ _rot_x(math.pi / 2), rgba)
        if geo.mesh is not None:
            path = resolve_mesh_uri(geo.mesh.filename, self.urdf_dir, self.package_dirs)
            if path not in self._mesh_cache:
                self._mesh_cache[path] = load_mesh_geometry(path)
            scale = np.ones(3)
            if geo.mesh.scale is not None:
                scale = np.broadcast_to(np.asarray(geo.mesh.scale, dtype=float), (3,))
            return _Visual(self._mesh_cache[path], origin @ np.diag([*scale, 1.0]), rgba)
        return None

    def local_transforms(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Child-in-parent transform of every joint. q shape (F, nv) -> {joint: (F, 4, 4)}."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        out = {}
        for j in self.order:
            T = np.broadcast_to(j.origin, (q.shape[0], 4, 4)).copy()
            if j.kind in ("revolute", "continuous"):
                T[:, :3, :3] = j.origin[:3, :3] @ _axis_rotations(j.axis, q[:, j.column])
            elif j.kind == "prismatic":
                T[:, :3, 3] = j.origin[:3, 3] + (j.origin[:3, :3] @ j.axis) * q[:, j.column, None]
            out[j.name] = T
        return out

    def link_poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Every link's pose in the base frame. q shape (F, nv) -> {link: (F, 4, 4)}."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        local = self.local_transforms(q)
        poses = {self.root: np.broadcast_to(np.eye(4), (q.shape[0], 4, 4))}
        for j in self.order:
            poses[j.child] = poses[j.parent] @ local[j.name]
        return poses

    def skeleton(self, q: np.ndarray, per_segment: int = 24) -> np.ndarray:
        """Points along the arm in the base frame, for framing. q (F, nv) -> (F, P, 3)."""
        poses = self.link_poses(q)
        pts = [poses[self.root][:, None, :3, 3]]
        s = np.linspace(0.0, 1.0, per_segment)[None, :, None]
        for j in self.order:
            a = poses[j.parent][:, None, :3, 3]
            b = poses[j.child][:, None, :3, 3]
            pts.append(a + (b - a) * s)
        for link, visuals in self.visuals.items():
            for v in visuals:
                pts.append((poses[link] @ v.transform)[:, None, :3, 3])
        return np.concatenate(pts, axis=1)

    def sample_configurations(self, n: int = 12) -> np.ndarray:
        """Deterministic spread of configurations within ±1 rad / ±0.1 m. Shape (n, nv)."""
        rng = np.random.default_rng(0)
        span = np.ones(self.nv)
        for j in self.joints:
            if j.column is not None and j.kind == "prismatic":
                span[j.column] = 0.1
        out = rng.uniform(-1.0, 1.0, size=(n, self.nv)) * span
        out[0] = 0.0
        return out

    def colours(self) -> list[tuple[float, float, float, float]]:
        return [v.rgba for vs in self.visuals.values() for v in vs if v.rgba is not None]


def _installed_root(path: str) -> bool:
    """True for a folder inside the installed example-robot-data share folder."""
    try:
        import example_robot_data

        robots = example_robot_data.getModelPath("ur_description/urdf/ur5_robot.urdf")
        share = Path(robots).parent  # .../share/example-robot-data
    except Exception:
        return False
    try:
        return Path(path).resolve().is_relative_to(share.resolve())
    except OSError:
        return False
