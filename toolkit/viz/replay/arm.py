"""One follower's URDF for display: its visuals as meshcat geometry, and its link paths.

Where the links are comes from :class:`toolkit.plant.kinematics.Kinematics`
(Pinocchio); this module only turns the URDF's visuals into meshcat geometry
(meshes read through :func:`toolkit.viz.meshes.resolve_mesh_uri`) and keeps the
meshcat path of every link.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import ReplayError, RobotModelError
from toolkit.plant.kinematics import PRISMATIC, Kinematics, LinkVisual, link_visuals
from toolkit.records.meta import RobotEntry
from toolkit.viz.meshes import (
    MeshBudget,
    MeshPathError,
    import_meshcat,
    load_mesh_geometry,
    replay_roots,
    resolve_mesh_uri,
)

_DOCTYPE_RE = re.compile(r"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)


def _checked_urdf(text: Any, name: str) -> str:
    """The URDF re-serialised from a hardened parse; a DOCTYPE or ENTITY is refused.

    Pinocchio parses with its own settings, so it (and the visual reader) is only ever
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


def node_name(name: str) -> str:
    """``name`` as one meshcat path component: ``'/'`` becomes ``'_'``, never empty."""
    out = str(name).replace("/", "_").strip() or "_"
    return out


@dataclass(frozen=True)
class Visual:
    """One visual of a link, ready for meshcat.

    Attributes:
        geometry: The meshcat geometry (box, sphere, cylinder or mesh).
        transform: Its placement in the link frame, three.js conventions (cylinder
            axis, mesh scale) folded in. Shape (4, 4).
        rgba: The URDF's colour, or ``None`` when it names none.
    """

    geometry: Any
    transform: np.ndarray
    rgba: tuple[float, float, float, float] | None


class ArmModel:
    """One URDF for display: its links' kinematics (Pinocchio), visuals and meshcat paths.

    Args:
        text: URDF XML text.
        robot: The record's robot entry (``urdf_dir``, ``package_dirs``).
        package_dirs: Further package roots named by the user.
        name: Follower name (for messages).
        trust_record_paths: Use every folder the record names. Otherwise only
            folders inside installed data packages (example-robot-data) are used,
            so that a stranger's results file cannot pull local files into a page.
        meshes: The replay's mesh budget, shared by its arms (default: one of its
            own); a mesh over it is left out, with one warning.

    Attributes:
        kinematics: The links' placements over q (:class:`~toolkit.plant.kinematics.Kinematics`).
        link_rel: Link -> its meshcat path below the follower node, parent first.
        visuals: Link -> its visuals, in the URDF's link order.
    """

    def __init__(
        self,
        text: str,
        robot: RobotEntry,
        package_dirs: Sequence[str],
        name: str,
        trust_record_paths: bool = False,
        meshes: MeshBudget | None = None,
    ) -> None:
        recorded, text = text, _checked_urdf(text, name)
        self.meshes = meshes or MeshBudget()
        self.name = name
        try:
            self.kinematics = Kinematics.from_urdf(text, name)
            described = link_visuals(text)
        except RobotModelError as exc:
            raise ReplayError(f"{name}: cannot read the URDF for display ({exc})") from exc
        own = _own_file(robot, recorded)  # the record's URDF file is there, unchanged

        def trusted(p: str) -> bool:
            return trust_record_paths or _installed_root(p) or (own and p == robot.urdf_dir)

        self.urdf_dir, self.package_dirs = replay_roots(
            robot.urdf_dir, robot.package_dirs, package_dirs, trusted
        )
        self.untrusted_dir = robot.urdf_dir if robot.urdf_dir and not self.urdf_dir else None
        self.tree = self.kinematics.tree
        self.nv = self.kinematics.nv
        self.link_rel: dict[str, str] = {}
        for link, parent in zip(self.tree.names, self.tree.parents, strict=True):
            above = self.link_rel[self.tree.names[parent]] + "/" if parent >= 0 else ""
            self.link_rel[link] = above + node_name(link)
        self._mesh_cache: dict[Path, Any] = {}
        self.visuals: dict[str, list[Visual]] = {
            link: [vis for v in vs if (vis := self._visual(v)) is not None]
            for link, vs in described.items()
        }

    def _visual(self, v: LinkVisual) -> Visual | None:
        """Meshcat geometry of one visual, with three.js conventions folded into its transform."""
        mg = import_meshcat().geometry

        if v.kind == "box":
            return Visual(mg.Box(list(v.size)), v.origin, v.rgba)
        if v.kind == "sphere":
            return Visual(mg.Sphere(v.size[0]), v.origin, v.rgba)
        if v.kind == "cylinder":  # URDF cylinders lie along z, three.js ones along y
            return Visual(mg.Cylinder(*v.size), v.origin @ _rot_x(math.pi / 2), v.rgba)
        try:
            path = resolve_mesh_uri(v.filename, self.urdf_dir, self.package_dirs)
        except MeshPathError as exc:
            if self.untrusted_dir is None or v.filename.startswith("package://"):
                raise
            raise MeshPathError(
                v.filename,
                exc.roots,
                f"the record names the URDF folder {self.untrusted_dir}, which a replay "
                "does not read unless the record is yours: give --trust-record-paths (or "
                "--package-dir for package:// meshes)",
            ) from None
        if path not in self._mesh_cache:
            if not self.meshes.admit(path):  # over a cap: this visual is left out
                return None
            self._mesh_cache[path] = load_mesh_geometry(path, self.meshes.per_file)
        return Visual(self._mesh_cache[path], v.origin @ np.diag([*v.scale, 1.0]), v.rgba)

    def link_poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Every link's pose in the base frame. q shape (F, nv) -> {link: (F, 4, 4)}."""
        return self.kinematics.link_poses(q)

    def skeleton(self, q: np.ndarray, per_segment: int = 24) -> np.ndarray:
        """Points along the arm in the base frame, for framing. q (F, nv) -> (F, P, 3)."""
        poses = self.kinematics.placements(q)  # (F, L, 4, 4)
        pts = [poses[:, 0, None, :3, 3]]
        s = np.linspace(0.0, 1.0, per_segment)[None, :, None]
        for k, parent in enumerate(self.tree.parents):
            if parent >= 0:
                a, b = poses[:, parent, None, :3, 3], poses[:, k, None, :3, 3]
                pts.append(a + (b - a) * s)
        index = {link: k for k, link in enumerate(self.tree.names)}
        for link, visuals in self.visuals.items():
            for v in visuals:
                pts.append((poses[:, index[link]] @ v.transform)[:, None, :3, 3])
        return np.concatenate(pts, axis=1)

    def sample_configurations(self, n: int = 12) -> np.ndarray:
        """Deterministic spread of configurations within ±1 rad / ±0.1 m. Shape (n, nv)."""
        rng = np.random.default_rng(0)
        span = np.ones(self.nv)
        for motion, col in zip(self.tree.motions, self.tree.columns, strict=True):
            if motion == PRISMATIC:
                span[col] = 0.1
        out = rng.uniform(-1.0, 1.0, size=(n, self.nv)) * span
        out[0] = 0.0
        return out

    def colours(self) -> list[tuple[float, float, float, float]]:
        """The URDF's own colours (RGBA in 0-1), one per visual that names one."""
        return [v.rgba for vs in self.visuals.values() for v in vs if v.rgba is not None]


def _own_file(robot: RobotEntry, text: str) -> bool:
    """Whether the record's URDF file exists in its recorded folder with the recorded text
    (a record the user made: its folder may be read without ``--trust-record-paths``)."""
    from toolkit.files import InputFileError, read_regular_file

    if not robot.source or not robot.urdf_dir:
        return False
    path = Path(robot.source)
    try:
        if path.resolve().parent != Path(robot.urdf_dir).resolve():
            return False
        return read_regular_file(path, len(text.encode("utf-8")) + 1).decode("utf-8") == text
    except (OSError, InputFileError, UnicodeDecodeError):
        return False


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
