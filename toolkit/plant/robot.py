"""One robot arm: a checked URDF turned into a fixed-base Pinocchio model.

:func:`load_robot` accepts a URDF file path or URDF XML text. It parses the text
itself first with a safe XML parser (no DTD, no entity expansion, no network)
and checks what the toolkit needs from a follower, so that a bad description
fails with a :class:`~toolkit.errors.RobotModelError` that names the file, the
problem and the fix, rather than with a silent zero mass or an opaque parser
message:

* the file exists, is UTF-8 and is well-formed XML (line and column reported);
* the root element is ``<robot>`` and every joint names existing links;
* there is at least one movable joint;
* no ``floating`` joint (followers have a fixed base);
* only ``revolute``, ``prismatic`` and ``fixed`` joints, so that nq = nv
  (``continuous`` and ``planar`` joints are refused);
* every movable joint has ``<limit>`` with positive ``effort`` and ``velocity``
  and ``lower < upper``;
* every link moved by a joint has an ``<inertial>`` with positive mass and a
  positive-definite rotational inertia that satisfies the triangle
  inequalities; every other ``<inertial>`` is at least physically consistent.

The model is then built with ``pinocchio.buildModelFromXML`` from the text, so
mesh files are never needed for dynamics. ``<mimic>`` tags are ignored (a mimic
joint is an independent joint), and so are ``<dynamics damping friction>``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio
from lxml import etree

from toolkit.errors import RobotModelError

__all__ = ["JointLimits", "Robot", "load_robot"]

TEXT_SOURCE = "<text>"
_MOVABLE = ("revolute", "prismatic")
_KNOWN_TYPES = ("revolute", "prismatic", "fixed", "continuous", "floating", "planar")
#: Relative tolerance of the triangle-inequality check (URDF values are rounded).
_TRIANGLE_RTOL = 1e-6


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Joint limits of a robot, in joint order (read-only arrays; compared by identity).

    Attributes:
        lower: Lower position limits [rad] or [m]. Shape (nv,).
        upper: Upper position limits [rad] or [m]. Shape (nv,).
        velocity: Velocity limits [rad/s] or [m/s]. Shape (nv,).
        effort: Effort limits [N·m] or [N]. Shape (nv,).
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def __post_init__(self) -> None:
        for name in ("lower", "upper", "velocity", "effort"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)


class Robot:
    """A fixed-base robot arm with nq = nv, checked and ready for dynamics.

    Build it with :func:`load_robot`. The object is read-only; its ``model``
    is a Pinocchio model that callers must not modify. Its gravity is
    Pinocchio's default; :class:`toolkit.plant.team.TeamPlant` sets its own.
    Robots pickle by their URDF text.
    """

    __slots__ = ("_joint_names", "_limits", "_model", "_name", "_source", "_urdf_text")

    def __init__(self, name: str, model: pinocchio.Model, urdf_text: str, source: str) -> None:
        """Wrap an already checked model; use :func:`load_robot` instead.

        Args:
            name: Robot name.
            model: Fixed-base Pinocchio model with nq = nv.
            urdf_text: The URDF XML the model was built from.
            source: File path or ``"<text>"``.
        """
        self._name = name
        self._model = model
        self._urdf_text = urdf_text
        self._source = source
        self._joint_names = tuple(str(n) for n in model.names[1:])
        self._limits = JointLimits(
            lower=np.array(model.lowerPositionLimit),
            upper=np.array(model.upperPositionLimit),
            velocity=np.array(model.velocityLimit),
            effort=np.array(model.effortLimit),
        )

    @property
    def name(self) -> str:
        """Robot name (``name=`` argument, else the URDF's ``<robot name>``)."""
        return self._name

    @property
    def model(self) -> pinocchio.Model:
        """Fixed-base Pinocchio model (do not modify)."""
        return self._model

    @property
    def urdf_text(self) -> str:
        """URDF XML text the model was built from."""
        return self._urdf_text

    @property
    def source(self) -> str:
        """File path the URDF came from, or ``"<text>"``."""
        return self._source

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the movable joints, in velocity order. Length nv."""
        return self._joint_names

    @property
    def limits(self) -> JointLimits:
        """Joint limits read from the model."""
        return self._limits

    @property
    def nq(self) -> int:
        """Configuration dimension (= nv)."""
        return int(self._model.nq)

    @property
    def nv(self) -> int:
        """Velocity dimension (number of movable joints)."""
        return int(self._model.nv)

    def __repr__(self) -> str:
        return f"Robot(name={self._name!r}, nv={self.nv}, source={self._source!r})"

    def __reduce__(self):
        """Pickle by URDF text (Pinocchio objects are rebuilt on unpickling)."""
        return (_rebuild_robot, (self._urdf_text, self._name, self._source))


def _rebuild_robot(urdf_text: str, name: str, source: str) -> Robot:
    return _build(urdf_text, source, name)


def load_robot(source: str | os.PathLike[str], *, name: str | None = None) -> Robot:
    """Load and check a fixed-base robot from a URDF file or URDF text.

    Args:
        source: Path of a URDF file, or URDF XML text (recognised by a leading
            ``<`` after whitespace).
        name: Robot name; default the URDF's ``<robot name>``, else the file stem.

    Returns:
        The checked robot.

    Raises:
        RobotModelError: The file is missing or unreadable, the XML is malformed,
            or the description is unusable (see the module docstring). The
            message names the file and the problem, and says how to fix it.
    """
    if isinstance(source, str) and source.lstrip().startswith("<"):
        return _build(source.lstrip(), TEXT_SOURCE, name)
    path = Path(source)
    label = str(source)
    if not path.exists():
        raise RobotModelError(
            label,
            "URDF file not found; check the path (a relative path is resolved from the "
            "current working directory) or pass URDF XML text",
        )
    if not path.is_file():
        raise RobotModelError(label, "is not a file; give the path of a .urdf file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise RobotModelError(
            label, f"cannot read the URDF file ({exc.strerror}); check its permissions"
        ) from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RobotModelError(
            label, f"is not UTF-8 text (byte {exc.start}); save the URDF as UTF-8"
        ) from exc
    return _build(text, label, name, default_name=path.stem)


def _parse(text: str, source: str) -> etree._Element:
    parser = etree.XMLParser(
        resolve_entities=False, no_network=True, load_dtd=False, huge_tree=False
    )
    try:
        root = etree.fromstring(text.encode("utf-8"), parser)
    except etree.XMLSyntaxError as exc:
        line, column = exc.position
        detail = re.sub(r",? ?line \d+, column \d+\s*$", "", exc.msg or "syntax error")
        raise RobotModelError(
            source,
            f"malformed XML at line {line}, column {column}: {detail}; fix the XML syntax "
            "(unclosed tag, stray character, bad attribute quoting)",
        ) from exc
    if root.getroottree().docinfo.internalDTD is not None:
        raise RobotModelError(
            source, "the URDF declares a <!DOCTYPE>; remove it (URDF needs no DTD or entities)"
        )
    if root.tag != "robot":
        raise RobotModelError(
            source,
            f"root element is <{root.tag}>, expected <robot>; give a URDF (run xacro "
            "first if this is a .xacro file)",
        )
    return root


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


def _check_inertial(link: etree._Element, source: str, moved: bool) -> None:
    """Check one link's <inertial>; ``moved``: the link is the child of a movable joint."""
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
        return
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


def _check_structure(root: etree._Element, source: str) -> None:
    link_names = {link.get("name") for link in root.findall("link")}
    movable_children: set[str] = set()
    n_movable = 0
    for joint in root.findall("joint"):
        jname = joint.get("name")
        jtype = joint.get("type")
        where = f"joint {jname!r} (line {joint.sourceline})"
        if jtype not in _KNOWN_TYPES:
            raise RobotModelError(
                source,
                f"{where} has unknown type {jtype!r}; use one of "
                "'revolute', 'prismatic' or 'fixed'",
            )
        if jtype == "floating":
            raise RobotModelError(
                source,
                f"{where} is a 'floating' joint: followers must have a fixed base; "
                "remove the floating joint (or make it 'fixed') and place the base with "
                "the team's base placement",
            )
        if jtype == "continuous":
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
        for tag in ("parent", "child"):
            el = joint.find(tag)
            if el is None or el.get("link") not in link_names:
                got = None if el is None else el.get("link")
                raise RobotModelError(
                    source,
                    f"{where}: <{tag} link=...> is missing or names no <link> (got "
                    f"{got!r}); name an existing link",
                )
        if jtype not in _MOVABLE:
            continue
        n_movable += 1
        movable_children.add(joint.find("child").get("link"))
        limit = joint.find("limit")
        if limit is None:
            raise RobotModelError(
                source,
                f"{where} has no <limit>; add <limit lower=... upper=... effort=... velocity=...>",
            )
        effort = _float_attr(limit, "effort", None, source, where)
        if effort is None or not effort > 0.0:
            raise RobotModelError(
                source,
                f"{where}: effort limit is {effort!r}; add a positive <limit "
                "effort=...> [N·m] (the saturation level of the actuator)",
            )
        velocity = _float_attr(limit, "velocity", None, source, where)
        if velocity is None or not velocity > 0.0:
            raise RobotModelError(
                source,
                f"{where}: velocity limit is {velocity!r}; add a positive <limit velocity=...>",
            )
        lower = _float_attr(limit, "lower", 0.0, source, where)
        upper = _float_attr(limit, "upper", 0.0, source, where)
        if not lower < upper:
            raise RobotModelError(
                source,
                f"{where}: position limits lower={lower!r} upper={upper!r} leave no "
                "range; set <limit lower=... upper=...> with lower < upper",
            )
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
    if n_movable == 0:
        raise RobotModelError(
            source,
            "the URDF has no movable joint; a follower needs at least one 'revolute' "
            "or 'prismatic' joint",
        )
    for link in root.findall("link"):
        _check_inertial(link, source, moved=link.get("name") in movable_children)


def _build(text: str, source: str, name: str | None, default_name: str = "robot") -> Robot:
    root = _parse(text, source)
    _check_structure(root, source)
    try:
        model = pinocchio.buildModelFromXML(text)
    except Exception as exc:  # Pinocchio reports all URDF failures as ValueError/RuntimeError
        raise RobotModelError(
            source,
            f"Pinocchio could not build a model from the URDF ({exc}); check the "
            "link tree (one root, no loops, every link reached) and the messages above",
        ) from exc
    if model.nq != model.nv:  # pragma: no cover - excluded by the joint-type check
        raise RobotModelError(
            source, f"nq={model.nq} != nv={model.nv}; use only revolute, prismatic and fixed joints"
        )
    robot_name = name or root.get("name") or default_name
    model.name = robot_name
    return Robot(robot_name, model, text, source)
