"""What a follower's URDF must satisfy before Pinocchio sees it: read, parse, count, check.

Each check raises a :class:`~toolkit.errors.RobotModelError` that names the file,
the problem and the fix (the list is in :mod:`toolkit.plant.robot`).
"""

from __future__ import annotations

import re
from collections.abc import Collection
from pathlib import Path

import numpy as np
from lxml import etree

from toolkit import xmlsafe
from toolkit.errors import RobotModelError
from toolkit.files import InputFileError, check_regular_file, read_regular_file
from toolkit.limits import MAX_ROBOT_JOINTS

__all__ = [
    "MAX_URDF_BYTES",
    "MAX_URDF_ELEMENTS",
    "check_structure",
    "parse_urdf",
    "read_urdf",
]

_MOVABLE = ("revolute", "prismatic")
_KNOWN_TYPES = ("revolute", "prismatic", "fixed", "continuous", "floating", "planar")
#: Relative tolerance of the triangle-inequality check (URDF values are rounded).
_TRIANGLE_RTOL = 1e-6
#: Most ``<joint>`` plus ``<link>`` elements one URDF may have (fixed ones included).
MAX_URDF_ELEMENTS = 4096
#: Largest accepted URDF [bytes] (file or text).
MAX_URDF_BYTES = 16 * 2**20


def read_urdf(path: Path, label: str) -> str:
    """The text of a URDF file, checked to exist, be a file, fit the size cap and be UTF-8.

    Args:
        path: The file.
        label: Its name in messages (the path as the user gave it).

    Raises:
        RobotModelError: Missing, not a file, larger than :data:`MAX_URDF_BYTES`,
            unreadable or not UTF-8.
    """
    try:
        size = check_regular_file(path).st_size
    except FileNotFoundError:
        raise RobotModelError(
            label,
            "URDF file not found; check the path (a relative path is resolved from the "
            "current working directory, or from the scenario file's folder in a scenario) "
            "or pass URDF XML text",
        ) from None
    except InputFileError as exc:
        raise RobotModelError(label, f"{exc.problem}; give the path of a .urdf file") from None
    if size > MAX_URDF_BYTES:
        raise RobotModelError(
            label, f"{size} bytes, larger than a URDF may be ({MAX_URDF_BYTES}); is it a URDF?"
        )
    try:
        raw = read_regular_file(path, MAX_URDF_BYTES)
    except InputFileError as exc:
        raise RobotModelError(label, f"{exc.problem}; give the path of a .urdf file") from None
    except OSError as exc:
        raise RobotModelError(
            label, f"cannot read the URDF file ({exc.strerror}); check its permissions"
        ) from exc
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RobotModelError(
            label, f"is not UTF-8 text (byte {exc.start}); save the URDF as UTF-8"
        ) from exc


def parse_urdf(text: str, source: str) -> etree._Element:
    """Parse URDF text safely (no DTD, no entities) into its ``<robot>`` element.

    Args:
        text: The URDF XML.
        source: Label for messages.

    Raises:
        RobotModelError: Too large, malformed XML (line and column named), a
            ``<!DOCTYPE>``, a root other than ``<robot>``, or more joints and links
            than a follower may have.
    """
    if len(text) > MAX_URDF_BYTES:
        raise RobotModelError(
            source, f"{len(text)} characters, larger than a URDF may be ({MAX_URDF_BYTES})"
        )
    try:
        root = xmlsafe.parse(text)
    except xmlsafe.XMLSyntaxError as exc:
        line, column = exc.position
        detail = re.sub(r",? ?line \d+, column \d+\s*$", "", exc.msg or "syntax error")
        raise RobotModelError(
            source,
            f"malformed XML at line {line}, column {column}: {detail}; fix the XML syntax "
            "(unclosed tag, stray character, bad attribute quoting)",
        ) from exc
    if xmlsafe.declares_dtd(root):
        raise RobotModelError(
            source, "the URDF declares a <!DOCTYPE>; remove it (URDF needs no DTD or entities)"
        )
    if root.tag != "robot":
        raise RobotModelError(
            source,
            f"root element is <{root.tag}>, expected <robot>; give a URDF (run xacro "
            "first if this is a .xacro file)",
        )
    _check_counts(root, source)
    return root


def _check_counts(root: etree._Element, source: str) -> None:
    """Refuse a description too large to model, before Pinocchio sees it."""
    joints = root.findall("joint")
    elements = len(joints) + len(root.findall("link"))
    if elements > MAX_URDF_ELEMENTS:
        raise RobotModelError(
            source,
            f"{elements} <joint> and <link> elements, more than {MAX_URDF_ELEMENTS}; a follower "
            "is one arm",
        )
    movable = sum(j.get("type") not in ("fixed", None) for j in joints)
    if movable > MAX_ROBOT_JOINTS:
        raise RobotModelError(
            source,
            f"{movable} movable joints, more than {MAX_ROBOT_JOINTS} per robot (Pinocchio's data "
            f"for {movable} joints would take {32 * movable**3 / 2**30:.3g} GiB); split the "
            "description into several followers",
        )


def _float_attr(
    element: etree._Element, attr: str, default: float | None, source: str, where: str
) -> float | None:
    value = element.get(attr)
    if value is None:
        return default
    try:
        return float(value)
    except ValueError as exc:
        raise RobotModelError(
            source,
            f"{where}: attribute {attr}={value!r} (line {element.sourceline}) is not a "
            "number; write a decimal number",
        ) from exc


def _check_inertial(link: etree._Element, source: str, moved: bool) -> str | None:
    """Check one link's <inertial>; ``moved``: the link is the child of a movable joint.

    Returns a notice for a fixed-attached link whose inertia is positive
    semi-definite but breaks the triangle inequalities: it is merged into its
    parent body, whose mass matrix Properties 1 and 2 still check."""
    lname = link.get("name")
    where = f"link {lname!r}"
    inertial = link.find("inertial")
    if inertial is None:
        if moved:
            raise RobotModelError(
                source,
                f"{where} (line {link.sourceline}) is moved by a joint but has no "
                "<inertial>, so Pinocchio would give it zero mass; add <inertial> with <mass "
                "value=...> and <inertia ixx=... iyy=... izz=... ixy=... ixz=... iyz=...>",
            )
        return None
    mass_el = inertial.find("mass")
    mass = 0.0 if mass_el is None else _float_attr(mass_el, "value", 0.0, source, where)
    inertia_el = inertial.find("inertia")
    names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    if inertia_el is None:
        vals = dict.fromkeys(names, 0.0)
    else:
        vals = {k: _float_attr(inertia_el, k, 0.0, source, where) for k in names}
    inertia = np.array(
        [
            [vals["ixx"], vals["ixy"], vals["ixz"]],
            [vals["ixy"], vals["iyy"], vals["iyz"]],
            [vals["ixz"], vals["iyz"], vals["izz"]],
        ]
    )
    if not (np.isfinite(mass) and np.all(np.isfinite(inertia))):
        raise RobotModelError(source, f"{where}: non-finite mass or inertia; write finite numbers")
    if mass < 0.0 or (moved and mass <= 0.0):
        raise RobotModelError(
            source,
            f"{where} (line {inertial.sourceline}) has mass {mass!r} kg; a link moved "
            "by a joint needs a positive <mass value=...>",
        )
    eig = np.linalg.eigvalsh(inertia)
    scale = max(float(np.max(np.abs(eig))), np.finfo(float).tiny)
    triangle_ok = all(
        eig[i] + eig[j] >= eig[k] - _TRIANGLE_RTOL * scale
        for i, j, k in ((0, 1, 2), (0, 2, 1), (1, 2, 0))
    )
    pd_ok = bool(eig[0] > 0.0) if moved else bool(eig[0] >= -_TRIANGLE_RTOL * scale)
    if pd_ok and not triangle_ok and not moved:
        return (
            f"{source}: {where} (line {inertial.sourceline}) is fixed to its parent and its "
            f"principal moments {', '.join(f'{e:.6g}' for e in eig)} break the triangle "
            "inequality; accepted, as it is merged into its parent body"
        )
    if not (pd_ok and triangle_ok):
        need = "positive definite" if moved else "positive semi-definite"
        raise RobotModelError(
            source,
            f"{where} (line {inertial.sourceline}) has a non-physical inertia "
            f"ixx={vals['ixx']!r} iyy={vals['iyy']!r} izz={vals['izz']!r} ixy={vals['ixy']!r} "
            f"ixz={vals['ixz']!r} iyz={vals['iyz']!r} kg·m² (principal moments "
            f"{', '.join(f'{e:.6g}' for e in eig)}); the rotational inertia must be {need} "
            "and each principal moment at most the sum of the other two; correct the "
            "<inertia> values",
        )
    return None


def check_structure(
    root: etree._Element, source: str, locked: Collection[str] = (), hint: bool = False
) -> list[str]:
    """Check joints, limits and inertias of a parsed URDF.

    Args:
        root: The parsed ``<robot>``.
        source: Label for messages.
        locked: Names of joints locked by the caller: their type and limits are
            not checked and they do not count as movable.
        hint: Also name the scenario override fields in limit messages.

    Returns:
        Notices: one per link that no kept joint moves (a fixed root, a sensor
        mount on it) whose ``<inertial>`` is not physical. Such a link cannot
        change the dynamics of the kept joints, so it is reported, not refused.

    Raises:
        RobotModelError: The first problem found, named with its line and fix;
            every limit problem of the URDF at once, in one message.
    """
    link_names = {link.get("name") for link in root.findall("link")}
    locked = frozenset(locked)
    movable_children: set[str] = set()
    limit_problems: list[str] = []
    n_movable = 0
    for joint in root.findall("joint"):
        jname = joint.get("name")
        jtype = joint.get("type")
        where = f"joint {jname!r} (line {joint.sourceline})"
        _check_joint_type(jtype, jname in locked, source, where)
        _check_joint_links(joint, link_names, source, where)
        if jtype not in _MOVABLE or jname in locked:
            continue
        n_movable += 1
        movable_children.add(joint.find("child").get("link"))
        limit_problems += _limit_problems(joint, source, where)
        _check_axis(joint, source, where)
    if n_movable == 0:
        if source.lower().endswith(".xacro") or _has_xacro_elements(root):
            raise _xacro_error(source)
        raise RobotModelError(
            source,
            "the URDF has no movable joint; a follower needs at least one 'revolute' "
            "or 'prismatic' joint",
        )
    if limit_problems:
        raise _limit_error(source, limit_problems, hint)
    moving = _moving_links(root, movable_children)
    notices: list[str] = []
    for link in root.findall("link"):
        lname = link.get("name")
        try:
            notice = _check_inertial(link, source, moved=lname in movable_children)
            if notice:
                notices.append(notice)
        except RobotModelError as exc:
            if lname in moving:
                raise
            notices.append(
                f"{source}: link {lname!r} moves with no kept joint, so its inertia cannot "
                "change the dynamics; accepted although "
                + str(exc)[len(source) + 2 :].split(";")[0]
            )
    return notices


def _moving_links(root: etree._Element, movable_children: set[str]) -> set[str]:
    """The links below some kept movable joint (their inertia enters M(q))."""
    children: dict[str, list[str]] = {}
    for joint in root.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        children.setdefault(parent.get("link"), []).append(child.get("link"))
    out: set[str] = set()
    stack = list(movable_children)
    while stack:
        link = stack.pop()
        if link not in out:
            out.add(link)
            stack += children.get(link, [])
    return out


def _has_xacro_elements(root: etree._Element) -> bool:
    """Whether the description uses xacro macros (elements in a xacro namespace)."""
    return any(
        isinstance(el.tag, str) and el.tag.startswith("{") and "xacro" in el.tag
        for el in root.iter()
    )


def _xacro_error(source: str) -> RobotModelError:
    return RobotModelError(
        source,
        "this is a xacro file (a URDF macro), not a URDF; run xacro first: "
        "`xacro FILE > out.urdf`, then give out.urdf",
    )


def _check_joint_type(jtype: str | None, locked: bool, source: str, where: str) -> None:
    """Refuse unknown, floating, planar and (unless locked) continuous joints."""
    if jtype not in _KNOWN_TYPES:
        raise RobotModelError(
            source,
            f"{where} has unknown type {jtype!r}; use one of 'revolute', 'prismatic' or 'fixed'",
        )
    if jtype == "floating":
        raise RobotModelError(
            source,
            f"{where} is a 'floating' joint: followers must have a fixed base; "
            "remove the floating joint (or make it 'fixed') and place the base with "
            "the team's base placement",
        )
    if jtype == "continuous" and not locked:
        raise RobotModelError(
            source,
            f"{where} is 'continuous' (nq != nv is not supported); change it to "
            'type="revolute" with <limit lower=... upper=... effort=... velocity=...>',
        )
    if jtype == "planar":
        raise RobotModelError(
            source,
            f"{where} is 'planar' (nq != nv is not supported); replace it by two "
            "'prismatic' joints and one 'revolute' joint, each with <limit>",
        )


def _check_joint_links(
    joint: etree._Element, link_names: Collection[str | None], source: str, where: str
) -> None:
    """Refuse a joint whose ``<parent>`` or ``<child>`` names no ``<link>``."""
    for tag in ("parent", "child"):
        el = joint.find(tag)
        if el is None or el.get("link") not in link_names:
            got = None if el is None else el.get("link")
            raise RobotModelError(
                source,
                f"{where}: <{tag} link=...> is missing or names no <link> (got "
                f"{got!r}); name an existing link",
            )


def _limit_problems(
    joint: etree._Element, source: str, where: str
) -> list[tuple[str, tuple[str, ...]]]:
    """Every limit problem of a movable joint, each ``(message with its fix, fields)``:
    no <limit>, effort or velocity not positive, no position range."""
    limit = joint.find("limit")
    if limit is None:
        return [
            (
                f"{where} has no <limit>; add <limit lower=... upper=... effort=... velocity=...>",
                ("lower", "upper", "effort", "velocity"),
            )
        ]
    out = []
    effort = _float_attr(limit, "effort", None, source, where)
    if effort is None or not effort > 0.0:
        out.append(
            (
                f"{where}: effort limit is {effort!r}; add a positive <limit effort=...> [N·m] "
                "(the saturation level of the actuator)",
                ("effort",),
            )
        )
    velocity = _float_attr(limit, "velocity", None, source, where)
    if velocity is None or not velocity > 0.0:
        out.append(
            (
                f"{where}: velocity limit is {velocity!r}; add a positive <limit velocity=...>",
                ("velocity",),
            )
        )
    lower = _float_attr(limit, "lower", 0.0, source, where)
    upper = _float_attr(limit, "upper", 0.0, source, where)
    if not lower < upper:
        out.append(
            (
                f"{where}: position limits lower={lower!r} upper={upper!r} leave no "
                "range; set <limit lower=... upper=...> with lower < upper",
                ("lower", "upper"),
            )
        )
    return out


def _limit_error(
    source: str, problems: list[tuple[str, tuple[str, ...]]], hint: bool
) -> RobotModelError:
    """One error for every limit problem of a URDF, each joint and field named."""
    if len(problems) == 1:
        text, fields = problems[0]
        return RobotModelError(source, text + _hint(hint, ", ".join(fields)))
    named = [
        f for f in ("lower", "upper", "effort", "velocity") if any(f in p[1] for p in problems)
    ]
    tail = ""
    if hint:
        tail = (
            ", or override them in the follower's scenario table ("
            + "; ".join(f"{f} = a number or a list" for f in named)
            + ")"
        )
    listed = "; ".join(f"({k + 1}) {text}" for k, (text, _) in enumerate(problems))
    return RobotModelError(source, f"{len(problems)} joint limit problems: {listed}{tail}")


def _check_axis(joint: etree._Element, source: str, where: str) -> None:
    """Refuse an ``<axis>`` that is not a non-zero 3-vector (a missing one is allowed)."""
    axis = joint.find("axis")
    if axis is not None:
        try:
            xyz = [float(v) for v in axis.get("xyz", "1 0 0").split()]
        except ValueError:
            xyz = []
        if len(xyz) != 3 or not np.linalg.norm(xyz) > 0.0:
            raise RobotModelError(
                source,
                f"{where}: <axis xyz={axis.get('xyz')!r}> is not a non-zero "
                '3-vector; write e.g. xyz="0 0 1"',
            )


def _hint(on: bool, fields: str) -> str:
    if not on:
        return ""
    return f", or override it in the follower's scenario table ({fields} = a number or a list)"
