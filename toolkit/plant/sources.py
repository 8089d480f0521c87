"""Where a follower comes from: a built-in name, an example-robot-data name, a URDF file
or URDF text (:func:`resolve_robot`, what a scenario uses), checked against
Properties 1 and 2 by :mod:`toolkit.plant.validate`.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Sequence
from pathlib import Path

from toolkit.errors import RobotModelError, RobotOptionError
from toolkit.plant import validate as _validation
from toolkit.plant.adapt import Recipe, RobotOverrides
from toolkit.plant.robot import (
    BUILTIN_ROBOTS,
    KINDS,
    TEXT_SOURCE,
    Robot,
    assemble,
    builtin_urdf_text,
)
from toolkit.plant.urdf_checks import read_urdf

__all__ = [
    "VALIDATION_SAMPLES",
    "RobotOverrides",
    "installed_package_root",
    "resolve_robot",
    "robot_names",
]

#: States sampled by the Property 1 and 2 checks of :func:`resolve_robot`.
VALIDATION_SAMPLES = 20


def _validate(robot: Robot) -> None:
    """Refuse a model that fails Property 1 or 2 on a few sampled states."""
    p1 = _validation.check_property1(robot, n_samples=VALIDATION_SAMPLES)
    if not p1.passed:
        raise RobotModelError(
            robot.source,
            f"Property 1 fails (Ṁ − 2C not skew-symmetric): residuals {p1.worst_quadratic:.3g} / "
            f"{p1.worst_symmetric:.3g} above {p1.threshold:.1g}; check the inertias",
        )
    p2 = _validation.check_property2(robot, n_samples=VALIDATION_SAMPLES)
    if not p2.passed:
        raise RobotModelError(
            robot.source,
            f"Property 2 fails: the smallest eigenvalue of M(q) is {p2.b_lower:.3g} kg·m² "
            "(must be > 0); every movable joint must move some mass",
        )


def _example_robot_data_names() -> list[str]:
    try:
        from example_robot_data.robots_loader import ROBOTS
    except Exception:  # pragma: no cover - example-robot-data is a dependency
        return []
    return sorted(n for n, cls in ROBOTS.items() if getattr(cls, "urdf_filename", ""))


def robot_names() -> tuple[str, ...]:
    """Every robot name :func:`resolve_robot` offers: built-in, then example-robot-data.

    Returns:
        ``("follower_1", …, "follower_4", <example-robot-data URDF robots, sorted>)``.
    """
    return (*BUILTIN_ROBOTS, *_example_robot_data_names())


def _example_robot_data(name: str) -> tuple[Path, Path] | None:
    """``(URDF path, package root)`` of an example-robot-data robot, or ``None``."""
    if name not in _example_robot_data_names():
        return None
    from example_robot_data import robots_loader

    cls = robots_loader.ROBOTS[name]
    sub = os.path.join(cls.path, cls.urdf_subpath, cls.urdf_filename)
    try:
        model_path = cls.model_path or robots_loader.getModelPath(sub)
    except OSError as exc:
        raise RobotModelError(
            name, f"example-robot-data names it but its URDF is not installed ({exc})"
        ) from exc
    # URIs read package://example-robot-data/robots/...: the root is the folder of robots/
    return (Path(model_path) / sub).resolve(), Path(model_path).resolve().parent


def _name_notices(name: str, path: Path) -> list[str]:
    """What loading an example-robot-data name should announce: a name the upstream
    loader maps to another model's URDF (``ur3`` gives the UR5's), a floating base dropped."""
    from example_robot_data.robots_loader import ROBOTS

    out = []
    m = re.match(r"([a-z]+)(\d+)", name.lower())
    stem = path.stem.lower()
    if m and m.group(0) not in stem and re.search(rf"{m.group(1)}\d", stem):
        better = [
            p
            for p in (path.parent / f"{m.group(0)}_robot.urdf", path.parent / f"{m.group(0)}.urdf")
            if p.is_file()
        ]
        instead = f'; for the {m.group(0)} itself give urdf = "{better[0]}"' if better else ""
        out.append(
            f"robot {name!r}: example-robot-data maps this name to {path.name} (its own "
            f"loader's mapping, kept as is){instead}"
        )
    if getattr(ROBOTS[name], "free_flyer", False):
        out.append(
            f"robot {name!r}: example-robot-data gives it a floating base; followers are "
            "fixed-base, so its root link is fixed at the base placement"
        )
    return out


def installed_package_root(path: Path) -> Path | None:
    """The package root of a URDF file inside the installed example-robot-data, or ``None``.

    Its URIs read ``package://example-robot-data/robots/...``, so the root is the
    ``share`` folder's ``example-robot-data`` folder (the parent of ``robots/``).
    """
    try:
        from example_robot_data import robots_loader

        robots = Path(robots_loader.getModelPath("ur_description/urdf/ur5_robot.urdf")).resolve()
    except Exception:  # not installed: nothing to add
        return None
    try:
        inside = path.resolve().is_relative_to(robots)
    except OSError:
        return None
    return robots.parent if inside else None


def _looks_like_path(source: str) -> bool:
    return "/" in source or "\\" in source or source.lower().endswith((".urdf", ".xml"))


def _unknown_robot(source: str) -> None:
    """Raise the error for a robot name that names nothing (or a missing file)."""
    import difflib

    if _looks_like_path(source):
        raise RobotModelError(
            source,
            "URDF file not found (it is not a robot name either); check the path, which is "
            "resolved from the current folder, or from the scenario file's folder in a scenario",
        )
    offered = robot_names()
    close = difflib.get_close_matches(source, offered, n=3, cutoff=0.6)
    hint = f"did you mean {' or '.join(repr(c) for c in close)}? " if close else ""
    raise RobotOptionError(
        source,
        "robot",
        f"unknown robot name; {hint}The names offered are the built-in "
        f"{list(BUILTIN_ROBOTS)} and the example-robot-data "
        f"{list(offered[len(BUILTIN_ROBOTS) :])}",
        source,
        offered,
    )


def resolve_robot(
    source: str,
    kind: str = "robot",
    *,
    name: str | None = None,
    base_dir: str | os.PathLike[str] = ".",
    overrides: RobotOverrides | None = None,
    validate: bool = True,
) -> Robot:
    """Load a follower from a robot name, a URDF file or URDF text, and adapt it.

    See the module docstring for what is adapted and checked.

    Args:
        source: A robot name (``kind="robot"``: built-in ``follower_1`` …
            ``follower_4`` first, then example-robot-data, see
            :func:`robot_names`), a URDF path (``kind="urdf"``, relative to
            ``base_dir``) or URDF XML (``kind="urdf_text"``).
        kind: ``"robot"``, ``"urdf"`` or ``"urdf_text"``.
        name: Robot name; default the URDF's ``<robot name>``.
        base_dir: Folder relative paths (URDF, package roots) are resolved against.
        overrides: Joints kept and locked, limit and armature overrides, package
            roots (an example-robot-data robot adds its own root); ``None``: none.
        validate: Check Properties 1 and 2 on :data:`VALIDATION_SAMPLES` states.

    Returns:
        The checked robot; ``robot.joint_names`` are the kept joints.

    Raises:
        RobotOptionError: Unknown robot name (lists the names offered), a
            ``joints`` or ``lock`` entry that is not a movable joint (lists the
            model's joints), a lock value outside the limits, a bad override or
            armature, or a package root that is not a folder. ``option`` names the option.
        RobotModelError: The description is unusable, or fails Property 1 or 2.
    """
    if kind not in KINDS:
        raise RobotOptionError(str(source), "kind", f"kind must be one of {KINDS}", kind)
    overrides = RobotOverrides() if overrides is None else overrides
    base = Path(base_dir)
    pkgs = _package_roots(source, overrides.package_dirs, base)
    text, label, default_name, urdf_dir, notices = _description(source, kind, base, pkgs)
    recipe = Recipe(
        text,
        label,
        name,
        default_name,
        convert_continuous=True,
        overrides=dataclasses.replace(overrides, package_dirs=tuple(pkgs)),
        urdf_dir=urdf_dir,
        notices=tuple(notices),
    )
    robot = assemble(recipe)
    if validate:
        _validate(robot)
    return robot


def _package_roots(
    source: str, package_dirs: Sequence[str | os.PathLike[str]], base: Path
) -> list[str]:
    """The package roots, absolute, each checked to be a folder."""
    pkgs: list[str] = []
    for d in package_dirs:
        p = Path(d) if Path(d).is_absolute() else base / d
        if not p.is_dir():
            raise RobotOptionError(
                str(source),
                "package_dirs",
                f"package root {str(d)!r} is not a folder (looked at {p}); give folders "
                "relative to the scenario file",
                str(d),
            )
        pkgs.append(str(p.resolve()))
    return pkgs


def _description(
    source: str, kind: str, base: Path, pkgs: list[str]
) -> tuple[str, str, str, str | None, list[str]]:
    """The URDF text, its label, default name, folder and notices; an example-robot-data
    robot (by name or by a path inside it) adds its package root to ``pkgs``."""
    urdf_dir = None
    notices: list[str] = []
    if kind == "robot":
        if source in BUILTIN_ROBOTS:
            text, label, default_name = builtin_urdf_text(source), TEXT_SOURCE, source
        else:
            found = _example_robot_data(source)
            if found is None:
                _unknown_robot(str(source))
            path, pkg_root = found
            label, default_name = str(path), source
            text = read_urdf(path, label)
            urdf_dir = str(path.parent)
            notices = _name_notices(source, path)
            if str(pkg_root) not in pkgs:
                pkgs.append(str(pkg_root))
    elif kind == "urdf":
        path = Path(source) if Path(source).is_absolute() else base / source
        label, default_name = str(path), path.stem
        text = read_urdf(path, label)
        urdf_dir = str(path.resolve().parent)
        root = installed_package_root(path) if path.is_file() else None
        if root is not None and str(root) not in pkgs:
            pkgs.append(str(root))
    else:
        text, label, default_name = str(source).lstrip(), TEXT_SOURCE, "robot"
    return text, label, default_name, urdf_dir, notices
