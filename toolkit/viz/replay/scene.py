"""The replay scene: the team, the leader ghosts and the communication graph in meshcat nodes."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolkit.errors import RecordError, ReplayError
from toolkit.records.meta import RobotEntry, RunMeta
from toolkit.viz.meshes import MeshBudget, import_meshcat
from toolkit.viz.replay.arm import ArmModel, Visual, node_name
from toolkit.viz.replay.camera import fit_camera, view_direction

PALETTE: tuple[tuple[float, float, float, float], ...] = (
    (0.12, 0.47, 0.71, 1.0),  # blue
    (1.00, 0.50, 0.05, 1.0),  # orange
    (0.17, 0.63, 0.17, 1.0),  # green
    (0.84, 0.15, 0.16, 1.0),  # red
    (0.09, 0.75, 0.81, 1.0),  # cyan
    (0.74, 0.74, 0.13, 1.0),  # olive
    (0.55, 0.34, 0.29, 1.0),  # brown
    (0.00, 0.30, 0.55, 1.0),  # dark blue
    (0.60, 0.30, 0.00, 1.0),  # dark orange
    (0.05, 0.40, 0.15, 1.0),  # dark green
)
"""Colours (RGBA in [0, 1]) given to followers whose URDF does not set their own.
No purple: purple is the graph's colour."""

GHOST_RGBA = (0.15, 0.15, 0.18, 0.3)
"""Colour and opacity of the leader ghosts."""

GRAPH_RGBA = (0.55, 0.15, 0.75, 1.0)
"""Colour of the communication graph and the leader marker."""

FLOOR_RGBA = (0.62, 0.64, 0.67, 1.0)
"""Colour of the floor grid under the team."""

BACKGROUND_TOP = (0.97, 0.97, 0.97)
BACKGROUND_BOTTOM = (0.80, 0.82, 0.85)


def _hex(rgba: Sequence[float]) -> int:
    r, g, b = (round(255 * min(max(float(c), 0.0), 1.0)) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


def _saturation(rgba: Sequence[float]) -> float:
    hi, lo = max(rgba[:3]), min(rgba[:3])
    return 0.0 if hi <= 0 else (hi - lo) / hi


@dataclass
class Scene:
    """What :func:`build_scene` put into a visualizer.

    Attributes:
        followers: Follower names, team order.
        link_paths: Follower -> link name -> meshcat path of the link node.
        ghost_paths: Follower -> link name -> meshcat path of the ghost's link
            node (empty dicts when the scene has no ghosts).
        colors: Follower -> its identifying RGBA colour in [0, 1].
        base_placements: World pose of each follower's base. Each shape (4, 4).
        leader_position: World position of the leader marker [m]. Shape (3,).
        graph_path: Meshcat path of the graph subtree.
        camera_target: World point the camera orbits [m]. Shape (3,).
        camera_position: Camera position in the world [m]. Shape (3,).
        joint_offsets: Start column of each follower in the flat q (length n + 1).
    """

    followers: list[str]
    link_paths: dict[str, dict[str, str]]
    ghost_paths: dict[str, dict[str, str]]
    colors: dict[str, tuple[float, float, float, float]]
    base_placements: list[np.ndarray]
    leader_position: np.ndarray
    graph_path: str
    camera_target: np.ndarray
    camera_position: np.ndarray
    joint_offsets: list[int]
    models: list[ArmModel] = field(default_factory=list, repr=False)


def meta_of(record: Any) -> RunMeta:
    """The record's checked metadata (a meta dict, e.g. a live view's, is checked here)."""
    meta = record.meta if hasattr(record, "meta") else record
    if not isinstance(meta, RunMeta | Mapping):
        raise ReplayError("expected a Record or its meta dict")
    try:
        meta = RunMeta.from_dict(meta)
    except RecordError as exc:
        raise ReplayError(f"the record cannot be replayed: {exc}") from exc
    if meta.urdf is None:
        raise ReplayError("the record's metadata has no 'urdf'; it cannot be replayed")
    return meta


def _identity_colours(models: Sequence[ArmModel]) -> list[tuple[tuple, dict]]:
    """Per follower: its identifying colour and a map old rgba -> new rgba for recolouring."""
    used: list[tuple] = []
    palette = [p for p in PALETTE]
    out = []
    for model in models:
        coloured = [c for c in model.colours() if _saturation(c) > 0.15]
        own = None
        if coloured:
            counts: dict[tuple, int] = {}
            for c in coloured:
                key = tuple(round(x, 3) for x in c)
                counts[key] = counts.get(key, 0) + 1
            own = max(counts, key=counts.get)
        if own is not None and all(
            max(abs(a - b) for a, b in zip(own[:3], u[:3], strict=True)) > 0.05 for u in used
        ):
            used.append(own)
            out.append((own, {}))
            continue
        pick = next(
            (
                p
                for p in palette
                if all(
                    max(abs(a - b) for a, b in zip(p[:3], u[:3], strict=True)) > 0.05 for u in used
                )
            ),
            palette[len(used) % len(palette)],
        )
        used.append(pick)
        # no colour of its own: every visual; duplicate: the visuals of that colour
        out.append((pick, {"*": pick} if own is None else {own: pick}))
    return out


def _visual_rgba(v: Visual, identity: tuple, recolour: dict) -> tuple:
    if "*" in recolour:
        return recolour["*"]
    if v.rgba is None:
        return identity
    key = tuple(round(x, 3) for x in v.rgba)
    return recolour.get(key, v.rgba)


def build_scene(
    vis: Any,
    record: Any,
    package_dirs: Sequence[str] = (),
    ghosts: bool | None = None,
    trust_record_paths: bool = False,
) -> Scene:
    """Put the team, the leader ghosts and the communication graph into ``vis``.

    Every follower is posed at the first sample of ``record["q"]`` (a meta dict
    gives the zero configuration); the ghosts, at ``record["q_leader"]``.

    Args:
        vis: A ``meshcat.Visualizer`` (any window: live server or static page).
        record: A :class:`toolkit.records.record.Record`, or a meta dict of the same
            form (``followers``, ``urdf``, ``robots``, ``base_placements``,
            ``edges``, optionally ``joint_offsets``) for a live view.
        package_dirs: Package roots for ``package://`` meshes, besides the roots
            each robot entry of the record names.
        ghosts: Draw the leader ghosts; default, when the record has ``q_leader``
            (a meta dict: no ghosts unless asked, then posed at zero).
        trust_record_paths: Also look for meshes in the folders the record names
            (its URDF folders and package roots). Leave it off for a record from
            someone else: only installed data packages and ``package_dirs`` are used.

    Returns:
        The scene's node paths, colours and camera.

    Raises:
        ReplayError: The metadata is incomplete or a URDF cannot be displayed.
        MeshPathError: A mesh reference is refused (outside the allowed roots).
    """
    meta = meta_of(record)
    names = list(meta.followers)
    models, offsets, bases = _load_arms(meta, names, package_dirs, trust_record_paths)
    q, q_leader = _pose_signals(record, offsets)
    q0 = _first_finite(q) if q is not None else np.zeros(offsets[-1])
    if ghosts is None:
        ghosts = q_leader is not None
    ql0 = None
    if ghosts:
        ql0 = _first_finite(q_leader) if q_leader is not None else np.zeros(offsets[-1])
    clouds, ghost_points = _framing_points(q, q_leader if ghosts else None, models, bases, offsets)
    frame = _frame(clouds, ghost_points, bases)
    vis["floor"].delete()
    vis["team"].delete()
    vis["ghosts"].delete()
    vis["graph"].delete()
    link_paths, ghost_paths, colors = _draw_arms(vis, names, models, bases, offsets, q0, ql0)
    graph = _draw_graph(vis, meta.edges, names, bases, frame.leader, frame.extent)
    _set_look(vis, frame)
    return Scene(
        followers=names,
        link_paths=link_paths,
        ghost_paths=ghost_paths,
        colors=colors,
        base_placements=bases,
        leader_position=frame.leader,
        graph_path=graph.path.lower(),
        camera_target=frame.target,
        camera_position=frame.camera,
        joint_offsets=[int(x) for x in offsets],
        models=models,
    )


def _load_arms(
    meta: RunMeta, names: list[str], package_dirs: Sequence[str], trust_record_paths: bool
) -> tuple[list[ArmModel], list[int], list[np.ndarray]]:
    """Each follower's display model, the joint offsets and the base placements, checked."""
    n = len(names)
    robots = list(meta.robots or [RobotEntry() for _ in names])
    meshes = MeshBudget()  # what the replay's meshes may take, all arms together
    models = [
        ArmModel(text, robot, package_dirs, name, trust_record_paths, meshes)
        for text, robot, name in zip(meta.urdf, robots, names, strict=True)
    ]
    offsets = list(meta.joint_offsets)
    for i, model in enumerate(models):
        width = offsets[i + 1] - offsets[i]
        if width != model.nv:
            raise ReplayError(
                f"{names[i]}: the record has {width} joint columns but its URDF has {model.nv} "
                "movable joints"
            )
    bases = [np.asarray(b, dtype=float) for b in meta.base_placements or [np.eye(4)] * n]
    if len(bases) != n or any(b.shape != (4, 4) for b in bases):
        raise ReplayError("base_placements must hold one 4x4 transform per follower")
    return models, offsets, bases


def _pose_signals(record: Any, offsets: Sequence[int]) -> tuple[Any, Any]:
    """The record's ``q`` and ``q_leader`` (``None`` when absent), their widths checked."""
    signals = getattr(record, "signals", None)
    q = signals.get("q") if signals else None
    q_leader = signals.get("q_leader") if signals else None

    for label, sig in (("q", q), ("q_leader", q_leader)):
        if sig is not None and (np.ndim(sig) != 2 or np.shape(sig)[1] != offsets[-1]):
            raise ReplayError(
                f"signal {label!r} has shape {np.shape(sig)}, expected (T, {offsets[-1]})"
            )
    return q, q_leader


def _first_finite(a: np.ndarray) -> np.ndarray:
    ok = np.flatnonzero(np.isfinite(a).all(axis=1))
    return a[ok[0]] if ok.size else np.zeros(a.shape[1])


def _framing_points(
    q: Any,
    q_leader: Any,
    models: Sequence[ArmModel],
    bases: Sequence[np.ndarray],
    offsets: Sequence[int],
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """World skeleton points over sampled frames of the run (or a spread of poses).

    Returns:
        Per follower, points of shape (F, P, 3) (scored by the view), and the
        ghosts' points, each (K, 3) (kept in view, not scored; empty without
        ``q_leader``).
    """
    n = len(models)
    if q is not None:
        rows = np.flatnonzero(np.isfinite(q).all(axis=1))
        if rows.size:
            rows = rows[np.linspace(0, rows.size - 1, min(12, rows.size)).astype(int)]
            samples = [q[rows, offsets[i] : offsets[i + 1]] for i in range(n)]
        else:
            samples = [np.zeros((1, m.nv)) for m in models]
    else:
        samples = [m.sample_configurations() for m in models]
    clouds = []
    for base, model, qs in zip(bases, models, samples, strict=True):
        pts = model.skeleton(qs)
        clouds.append(pts @ base[:3, :3].T + base[:3, 3])
    ghost_points = []  # kept in view, not scored
    if q_leader is not None:
        rows = np.flatnonzero(np.isfinite(q_leader).all(axis=1))
        rows = rows[np.linspace(0, rows.size - 1, min(12, rows.size)).astype(int)]
        for i, (base, model) in enumerate(zip(bases, models, strict=True)):
            if rows.size:
                pts = model.skeleton(q_leader[rows, offsets[i] : offsets[i + 1]]).reshape(-1, 3)
                ghost_points.append(pts @ base[:3, :3].T + base[:3, 3])
    return clouds, ghost_points


@dataclass(frozen=True)
class _Frame:
    """Where things go: the leader marker, the camera, and the points to keep in view."""

    origins: np.ndarray  # (n, 3) base positions [m]
    extent: float  # size of the team's motion [m]
    leader: np.ndarray  # (3,) leader marker [m]
    every: np.ndarray  # (K, 3) every point kept in view [m]
    target: np.ndarray  # (3,) camera target [m]
    camera: np.ndarray  # (3,) camera position [m]


def _frame(
    clouds: Sequence[np.ndarray], ghost_points: Sequence[np.ndarray], bases: Sequence[np.ndarray]
) -> _Frame:
    origins = np.array([b[:3, 3] for b in bases])
    top = max(float(c[..., 2].max()) for c in clouds)
    extent = float(np.ptp(np.concatenate([c.reshape(-1, 3) for c in clouds]), axis=0).max())
    extent = max(extent, 0.5)
    fwd = view_direction(clouds)
    # leader marker: above the team, a little behind it as seen from the camera
    back = np.array([fwd[0], fwd[1], 0.0])
    back = back / np.linalg.norm(back) if np.linalg.norm(back) > 1e-9 else back
    leader = np.array([*origins[:, :2].mean(axis=0), top + 0.1 * extent]) + 0.25 * extent * back
    every = np.concatenate(
        [c.reshape(-1, 3) for c in clouds] + list(ghost_points) + [origins, leader[None]]
    )
    target, cam = fit_camera(every, fwd)
    return _Frame(origins, extent, leader, every, target, cam)


def _draw_arms(
    vis: Any,
    names: Sequence[str],
    models: Sequence[ArmModel],
    bases: Sequence[np.ndarray],
    offsets: Sequence[int],
    q0: np.ndarray,
    ql0: np.ndarray | None,
) -> tuple[dict[str, dict[str, str]], dict[str, dict[str, str]], dict[str, tuple]]:
    """Every follower under ``/team`` at ``q0`` and its ghost under ``/ghosts`` at ``ql0``.

    Returns:
        The link paths, the ghost link paths and the identifying colours.
    """
    identities = _identity_colours(models)
    link_paths: dict[str, dict[str, str]] = {}
    ghost_paths: dict[str, dict[str, str]] = {}
    colors: dict[str, tuple] = {}
    for i, (name, model, base) in enumerate(zip(names, models, bases, strict=True)):
        identity, recolour = identities[i]
        colors[name] = tuple(float(c) for c in identity)
        node = node_name(name)
        cols = slice(offsets[i], offsets[i + 1])
        for group, qq, paths in (
            ("team", q0, link_paths),
            ("ghosts", ql0, ghost_paths),
        ):
            paths[name] = {}
            if qq is None:
                continue
            root = vis[group][node]
            root.set_transform(base)
            relative = model.kinematics.relative(qq[None, cols])[0]
            for link, rel in model.link_rel.items():
                paths[name][link] = root[rel].path.lower()
            for k, link in enumerate(model.tree.names):
                if model.tree.parents[k] >= 0:  # the root link sits at the follower's base
                    root[model.link_rel[link]].set_transform(relative[k])
            _draw_visuals(root, model, group == "team", identity, recolour)
    return link_paths, ghost_paths, colors


def _draw_visuals(root: Any, model: ArmModel, own: bool, identity: tuple, recolour: dict) -> None:
    """The visuals of every link below ``root``: in their colours, or as a translucent ghost."""
    mg = import_meshcat().geometry

    for link, visuals in model.visuals.items():
        for k, v in enumerate(visuals):
            if own:
                rgba = _visual_rgba(v, identity, recolour)
                material = mg.MeshPhongMaterial(
                    color=_hex(rgba), opacity=float(rgba[3]) if len(rgba) > 3 else 1.0
                )
            else:
                material = mg.MeshPhongMaterial(
                    color=_hex(GHOST_RGBA), opacity=GHOST_RGBA[3], transparent=True
                )
                material.properties["depthWrite"] = False
            leaf = root[model.link_rel[link]][f"visual:{k}"]
            leaf.set_object(v.geometry, material)
            leaf.set_transform(v.transform)


def _draw_graph(
    vis: Any,
    edges: Any,
    names: Sequence[str],
    bases: Sequence[np.ndarray],
    leader: np.ndarray,
    extent: float,
) -> Any:
    """The communication graph under ``/graph``: the leader marker, segments and cones."""
    mg = import_meshcat().geometry

    graph = vis["graph"]
    where = {name: bases[i][:3, 3] for i, name in enumerate(names)}
    where["leader"] = leader
    graph["leader"].set_object(
        mg.Sphere(0.012 * extent), mg.MeshPhongMaterial(color=_hex(GRAPH_RGBA))
    )
    graph["leader"].set_transform(_translation(leader))
    segments = []
    for k, edge in enumerate(edges or ()):
        src, dst = str(edge[0]), str(edge[1])
        if src not in where or dst not in where or src == dst:
            continue
        a, b = where[src], where[dst]
        segments.append((a, b))
        cone_len = 0.06 * extent
        d = b - a
        length = float(np.linalg.norm(d))
        if length < 2 * cone_len:
            continue
        u = d / length
        # three.js cones point along +y; rotate +y onto u
        T = _translation(b - u * (0.6 * cone_len + 0.03 * extent))
        T[:3, :3] = _rotation_y_to(u)
        cone = mg.Cylinder(cone_len, radiusTop=0.0, radiusBottom=0.018 * extent)
        graph["arrows"][f"edge:{k}"].set_object(cone, mg.MeshPhongMaterial(color=_hex(GRAPH_RGBA)))
        graph["arrows"][f"edge:{k}"].set_transform(T)
    if segments:
        pts = np.array([p for s in segments for p in s], dtype=np.float32).T
        graph["edges"].set_object(
            mg.LineSegments(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=_hex(GRAPH_RGBA)))
        )
    return graph


def _set_look(vis: Any, frame: _Frame) -> None:
    """Background, floor grid and camera."""
    mg = import_meshcat().geometry

    target, cam = frame.target, frame.camera
    vis["/Axes"].set_property("visible", False)
    vis["/Background"].set_property("top_color", list(BACKGROUND_TOP))
    vis["/Background"].set_property("bottom_color", list(BACKGROUND_BOTTOM))
    # meshcat's orbit controls always aim at the world origin, so the scene (with its
    # own floor grid; meshcat's grid is hidden) is shifted to put the target there
    vis.set_transform(_translation(-target))
    vis["/Grid"].set_property("visible", False)
    floor = _floor_grid(frame.every, float(frame.origins[:, 2].min()), frame.extent)
    vis["floor"].set_object(
        mg.LineSegments(mg.PointsGeometry(floor), mg.LineBasicMaterial(color=_hex(FLOOR_RGBA)))
    )
    off = cam - target  # the camera node is rotated by +90° about x: world (x, y, z) = (a, -c, b)
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [float(off[0]), float(off[2]), float(-off[1])]
    )


def _floor_grid(points: np.ndarray, z: float, extent: float) -> np.ndarray:
    """Segments of a square grid under ``points`` at height ``z`` [m]. Shape (3, 2·L), float32."""
    step = 10.0 ** math.floor(math.log10(max(extent, 1e-3) / 4.0))
    step *= 5.0 if extent / step > 40 else (2.0 if extent / step > 20 else 1.0)
    lo = np.floor((points[:, :2].min(axis=0) - 0.3 * extent) / step) * step
    hi = np.ceil((points[:, :2].max(axis=0) + 0.3 * extent) / step) * step
    segs = []
    for x in np.arange(lo[0], hi[0] + step / 2, step):
        segs += [(x, lo[1], z), (x, hi[1], z)]
    for y in np.arange(lo[1], hi[1] + step / 2, step):
        segs += [(lo[0], y, z), (hi[0], y, z)]
    return np.asarray(segs, dtype=np.float32).T


def _translation(p: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _rotation_y_to(u: np.ndarray) -> np.ndarray:
    """A rotation taking +y onto the unit vector u. Shape (3, 3)."""
    y = np.array([0.0, 1.0, 0.0])
    v = np.cross(y, u)
    c = float(np.dot(y, u))
    if np.linalg.norm(v) < 1e-9:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K * (1.0 / (1.0 + c))
