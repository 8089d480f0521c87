"""One robot arm: a checked URDF turned into a fixed-base Pinocchio model.

Two entry points:

* :func:`load_robot` accepts a URDF file path or URDF XML text and checks it
  strictly (below).
* :func:`resolve_robot` is what a scenario uses. It also takes a built-in name
  (``follower_1`` … ``follower_4``, the Table-2 arms, which keep priority) or an
  `example-robot-data <https://github.com/Gepetto/example-robot-data>`_ name
  (``ur5``, ``panda``, ``so100``, ``kinova``, ``z1``, ``xarm7``,
  ``double_pendulum``, …), and it adapts the description before the checks:

  - ``joints=[...]`` keeps only these movable joints, ``lock={name: value}``
    locks joints at a value [rad] or [m]. Locked joints are removed with
    ``pinocchio.buildReducedModel`` (their bodies are welded to their parents
    at the locked value). A joint excluded by ``joints`` and not given in
    ``lock`` is locked at 0 clipped into its limits.
  - ``continuous`` joints become ``revolute`` joints (so nq = nv). Their limits
    are the URDF's ``<limit lower upper>`` when it gives a range, else ±π. The
    simulator treats the angle as a real number (no wrapping), so the limits
    only bound the leader and size the RBF network; the plant never clips q.
  - ``effort``, ``velocity``, ``lower``, ``upper`` override the URDF's
    ``<limit>`` of every kept joint (a number for all, or one per kept joint in
    velocity order), e.g. for ``double_pendulum`` whose URDF has effort 0.
  - ``armature`` adds a reflected rotor inertia [kg·m²] to each kept joint
    (``pinocchio.Model.armature``, added to the diagonal of M by ``crba`` and
    ``aba``). URDF has no field for it, so it is 0 unless given; geared arms
    have armatures of order 0.01–0.5 kg·m² that the URDF omits, and which
    matter for light distal joints (see docs/robots.md, "Gains").
  - Properties 1 and 2 of the paper are checked on 20 sampled states
    (``validate=True``); a model that fails them is refused.

:func:`load_robot` parses the text itself first with a safe XML parser (no DTD,
no entity expansion, no network) and checks what the toolkit needs from a
follower, so that a bad description fails with a
:class:`~toolkit.errors.RobotModelError` that names the file, the problem and
the fix, rather than with a silent zero mass or an opaque parser message:

* the file exists, is UTF-8 and is well-formed XML (line and column reported);
* the root element is ``<robot>`` and every joint names existing links;
* there is at least one movable joint;
* no ``floating`` joint (followers have a fixed base);
* only ``revolute``, ``prismatic`` and ``fixed`` joints, so that nq = nv
  (``continuous`` and ``planar`` joints are refused; :func:`resolve_robot`
  converts ``continuous`` ones);
* every movable joint has ``<limit>`` with positive ``effort`` and ``velocity``
  and ``lower < upper``;
* every link moved by a joint has an ``<inertial>`` with positive mass and a
  positive-definite rotational inertia that satisfies the triangle
  inequalities; every other ``<inertial>`` is at least physically consistent.

The model is then built with ``pinocchio.buildModelFromXML`` from the text, so
mesh files are never needed for dynamics (``package://`` roots are only
recorded, in :attr:`Robot.package_dirs`, for the replay). ``<mimic>`` tags are
ignored (a mimic joint is an independent joint), and so are ``<dynamics damping
friction>``.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio
from lxml import etree

from toolkit import xmlsafe
from toolkit.errors import RobotModelError
from toolkit.limits import MAX_ROBOT_JOINTS
from toolkit.urdf_gen import TABLE2, ArmParameters, arm_urdf_text

__all__ = [
    "BUILTIN_ROBOTS",
    "JointLimits",
    "Robot",
    "RobotOptionError",
    "load_robot",
    "resolve_robot",
    "robot_names",
]

TEXT_SOURCE = "<text>"
_MOVABLE = ("revolute", "prismatic")
_KNOWN_TYPES = ("revolute", "prismatic", "fixed", "continuous", "floating", "planar")
#: Relative tolerance of the triangle-inequality check (URDF values are rounded).
_TRIANGLE_RTOL = 1e-6
#: Source kinds :func:`resolve_robot` accepts.
KINDS = ("robot", "urdf", "urdf_text")
#: Limit fields :func:`resolve_robot` can override.
LIMIT_FIELDS = ("effort", "velocity", "lower", "upper")
#: States sampled by the Property 1 and 2 checks of :func:`resolve_robot`.
VALIDATION_SAMPLES = 20
#: Most ``<joint>`` plus ``<link>`` elements one URDF may have (fixed ones included).
MAX_URDF_ELEMENTS = 4096
#: Largest accepted URDF [bytes] (file or text).
MAX_URDF_BYTES = 16 * 2**20

BUILTIN_ROBOTS: dict[str, ArmParameters] = {f"follower_{k + 1}": p for k, p in enumerate(TABLE2)}
"""Built-in robot names: the four Table-2 arms, generated on demand."""


class RobotOptionError(RobotModelError):
    """A robot option (name, ``joints``, ``lock``, a limit override) is unusable.

    Attributes:
        source: The file path or robot name the model came from.
        option: The option at fault: ``"robot"``, ``"joints"``, ``"lock"``,
            ``"effort"``, ``"velocity"``, ``"lower"``, ``"upper"``, ``"armature"``
            or ``"package_dirs"``.
        value: The offending value.
        choices: What would have been accepted (robot names, joint names), if any.
    """

    def __init__(
        self,
        source: str,
        option: str,
        message: str,
        value: Any = None,
        choices: Sequence[str] = (),
    ) -> None:
        self.option = option
        self.value = value
        self.choices = tuple(choices)
        super().__init__(source, message)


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


@dataclass(frozen=True)
class _Recipe:
    """How a robot was made, so that it pickles and rebuilds exactly.

    Attributes:
        text: The URDF text as read (before any adaptation).
        source: File path or ``"<text>"``.
        name: Robot name.
        default_name: Name when neither ``name`` nor ``<robot name>`` is given.
        convert_continuous: Turn ``continuous`` joints into ``revolute`` ones.
        joints: Movable joints to keep, or ``None`` for all.
        lock: ``(joint, value)`` pairs to lock.
        overrides: ``(field, value)`` pairs of limit overrides.
        armature: Armature per kept joint (or one for all) [kg·m²], or ``None``.
        urdf_dir: Folder of the URDF file, or ``None``.
        package_dirs: Package roots for ``package://`` meshes (absolute).
    """

    text: str
    source: str
    name: str | None
    default_name: str = "robot"
    convert_continuous: bool = False
    joints: tuple[str, ...] | None = None
    lock: tuple[tuple[str, float], ...] = ()
    overrides: tuple[tuple[str, Any], ...] = ()
    armature: float | tuple[float, ...] | None = None
    urdf_dir: str | None = None
    package_dirs: tuple[str, ...] = ()


class Robot:
    """A fixed-base robot arm with nq = nv, checked and ready for dynamics.

    Build it with :func:`load_robot` or :func:`resolve_robot`. The object is
    read-only; its ``model`` is a Pinocchio model that callers must not modify.
    Its gravity is Pinocchio's default; :class:`toolkit.plant.team.TeamPlant`
    sets its own. Robots pickle by their recipe (URDF text and options).
    """

    __slots__ = (
        "_joint_names",
        "_limits",
        "_locked",
        "_model",
        "_name",
        "_package_dirs",
        "_reach",
        "_recipe",
        "_source",
        "_urdf_dir",
        "_urdf_text",
    )

    def __init__(
        self,
        name: str,
        model: pinocchio.Model,
        urdf_text: str,
        source: str,
        *,
        urdf_dir: str | None = None,
        package_dirs: Sequence[str] = (),
        locked: Mapping[str, float] | None = None,
        recipe: _Recipe | None = None,
    ) -> None:
        """Wrap an already checked model; use :func:`load_robot` or :func:`resolve_robot`.

        Args:
            name: Robot name.
            model: Fixed-base Pinocchio model with nq = nv.
            urdf_text: URDF XML whose movable joints are exactly the model's.
            source: File path or ``"<text>"``.
            urdf_dir: Folder of the URDF file (relative mesh paths), or ``None``.
            package_dirs: Package roots for ``package://`` meshes.
            locked: Joints locked out of the model, with their values.
            recipe: How to rebuild the robot (pickling); default from ``urdf_text``.
        """
        self._name = name
        self._model = model
        self._urdf_text = urdf_text
        self._source = source
        self._urdf_dir = urdf_dir
        self._package_dirs = tuple(str(p) for p in package_dirs)
        self._locked = dict(locked or {})
        self._recipe = recipe or _Recipe(urdf_text, source, name, urdf_dir=urdf_dir)
        self._joint_names = tuple(str(n) for n in model.names[1:])
        self._limits = JointLimits(
            lower=np.array(model.lowerPositionLimit),
            upper=np.array(model.upperPositionLimit),
            velocity=np.array(model.velocityLimit),
            effort=np.array(model.effortLimit),
        )
        self._reach = _reach(model)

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
        """URDF XML text of the model: its movable joints are exactly the model's.

        For :func:`load_robot`, the text as given. When :func:`resolve_robot`
        adapted the description, the adapted text: converted continuous joints,
        overridden limits, and each locked joint written as a ``fixed`` joint
        whose origin includes the locked value (``<mimic>`` tags dropped).
        """
        return self._urdf_text

    @property
    def source(self) -> str:
        """File path the URDF came from, or ``"<text>"``."""
        return self._source

    @property
    def urdf_dir(self) -> str | None:
        """Absolute folder of the URDF file (for relative mesh paths), or ``None`` for text."""
        return self._urdf_dir

    @property
    def package_dirs(self) -> tuple[str, ...]:
        """Absolute package roots for ``package://`` mesh URIs (replay only)."""
        return self._package_dirs

    @property
    def locked(self) -> dict[str, float]:
        """Joints locked out of the model and their values [rad] or [m] (a copy)."""
        return dict(self._locked)

    @property
    def reach(self) -> float:
        """Upper bound of the distance from the base origin to any joint, frame or COM [m].

        The sum of joint-placement translation norms along each kinematic chain,
        plus the farthest frame or centre of mass past the last joint; it holds
        in every configuration.
        """
        return self._reach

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
        """Pickle by recipe (Pinocchio objects are rebuilt on unpickling)."""
        return (_rebuild_from_recipe, (self._recipe,))


def _reach(model: pinocchio.Model) -> float:
    dist = np.zeros(model.njoints)
    best = 0.0
    for j in range(1, model.njoints):
        dist[j] = dist[model.parents[j]] + float(
            np.linalg.norm(model.jointPlacements[j].translation)
        )
        lever = float(np.linalg.norm(model.inertias[j].lever))
        best = max(best, dist[j] + lever)
    for frame in model.frames:
        d = dist[frame.parentJoint] + float(np.linalg.norm(frame.placement.translation))
        best = max(best, d)
    return best


def _rebuild_robot(urdf_text: str, name: str, source: str) -> Robot:
    return _build(urdf_text, source, name)


def _rebuild_from_recipe(recipe: _Recipe) -> Robot:
    return _assemble(recipe, validate=False)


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
    text = _read_urdf(path, str(source))
    return _build(
        text, str(source), name, default_name=path.stem, urdf_dir=str(path.resolve().parent)
    )


def _read_urdf(path: Path, label: str) -> str:
    if not path.exists():
        raise RobotModelError(
            label,
            "URDF file not found; check the path (a relative path is resolved from the "
            "current working directory, or from the scenario file's folder in a scenario) "
            "or pass URDF XML text",
        )
    if not path.is_file():
        raise RobotModelError(label, "is not a file; give the path of a .urdf file")
    size = path.stat().st_size
    if size > MAX_URDF_BYTES:
        raise RobotModelError(
            label, f"{size} bytes, larger than a URDF may be ({MAX_URDF_BYTES}); is it a URDF?"
        )
    try:
        raw = path.read_bytes()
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


def _parse(text: str, source: str) -> etree._Element:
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


def _check_structure(
    root: etree._Element, source: str, locked: Collection[str] = (), hint: bool = False
) -> None:
    """Check joints, limits and inertias.

    Args:
        root: The parsed ``<robot>``.
        source: Label for messages.
        locked: Names of joints locked by the caller: their type and limits are
            not checked and they do not count as movable.
        hint: Also name the scenario override fields in limit messages.
    """
    link_names = {link.get("name") for link in root.findall("link")}
    locked = frozenset(locked)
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
        if jtype == "continuous" and jname not in locked:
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
        if jtype not in _MOVABLE or jname in locked:
            continue
        n_movable += 1
        movable_children.add(joint.find("child").get("link"))
        limit = joint.find("limit")
        if limit is None:
            raise RobotModelError(
                source,
                f"{where} has no <limit>; add <limit lower=... upper=... effort=... velocity=...>"
                + _hint(hint, "lower, upper, effort, velocity"),
            )
        effort = _float_attr(limit, "effort", None, source, where)
        if effort is None or not effort > 0.0:
            raise RobotModelError(
                source,
                f"{where}: effort limit is {effort!r}; add a positive <limit "
                "effort=...> [N·m] (the saturation level of the actuator)" + _hint(hint, "effort"),
            )
        velocity = _float_attr(limit, "velocity", None, source, where)
        if velocity is None or not velocity > 0.0:
            raise RobotModelError(
                source,
                f"{where}: velocity limit is {velocity!r}; add a positive <limit velocity=...>"
                + _hint(hint, "velocity"),
            )
        lower = _float_attr(limit, "lower", 0.0, source, where)
        upper = _float_attr(limit, "upper", 0.0, source, where)
        if not lower < upper:
            raise RobotModelError(
                source,
                f"{where}: position limits lower={lower!r} upper={upper!r} leave no "
                "range; set <limit lower=... upper=...> with lower < upper"
                + _hint(hint, "lower, upper"),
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


def _hint(on: bool, fields: str) -> str:
    if not on:
        return ""
    return f", or override it in the follower's scenario table ({fields} = a number or a list)"


def _build(
    text: str,
    source: str,
    name: str | None,
    default_name: str = "robot",
    urdf_dir: str | None = None,
) -> Robot:
    recipe = _Recipe(text, source, name, default_name, urdf_dir=urdf_dir)
    return _assemble(recipe, validate=False)


def _build_model(text: str, source: str) -> pinocchio.Model:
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
    return model


def _assemble(recipe: _Recipe, validate: bool) -> Robot:
    """Parse, adapt, check and build a robot from its recipe."""
    src = recipe.source
    root = _parse(recipe.text, src)
    has_continuous = any(j.get("type") == "continuous" for j in root.findall("joint"))
    adapted = bool(
        (recipe.convert_continuous and has_continuous)
        or recipe.joints is not None
        or recipe.lock
        or recipe.overrides
    )
    values: dict[str, float] = {}
    if not adapted:  # the text as given (resolve_robot only adds hints to the messages)
        _check_structure(root, src, hint=recipe.convert_continuous)
        text = recipe.text
        model = _build_model(text, src)
    else:
        order = _movable_order(root, recipe.text)
        locked = _locked_joints(recipe, order)
        if recipe.convert_continuous:
            _convert_continuous(root)
        kept = [n for n in order if n not in locked]
        _apply_overrides(root, kept, recipe.overrides, src)
        _check_structure(root, src, locked=locked, hint=True)
        full_text = etree.tostring(root, encoding="unicode")
        full = _build_model(full_text, src)
        values = _lock_values(full, locked, src)
        if values:
            ids = [full.getJointId(n) for n in values]
            q_ref = pinocchio.neutral(full)
            for n, v in values.items():
                q_ref[full.idx_qs[full.getJointId(n)]] = v
            text = _locked_as_fixed(root, values)
            try:
                model = pinocchio.buildReducedModel(full, ids, q_ref)
            except ValueError:
                # Pinocchio refuses to reduce when a locked joint's frame shares its name
                # with another frame (SO-100: joint and link "gripper"); the URDF with the
                # locked joints written as fixed ones gives the same model.
                model = _build_model(text, src)
        else:
            model, text = full, full_text
    if recipe.armature is not None:
        model.armature = _armature(recipe.armature, model, src)
    robot_name = recipe.name or root.get("name") or recipe.default_name
    model.name = robot_name
    robot = Robot(
        robot_name,
        model,
        text,
        src,
        urdf_dir=recipe.urdf_dir,
        package_dirs=recipe.package_dirs,
        locked=values,
        recipe=recipe,
    )
    if validate:
        _validate(robot)
    return robot


def _movable_order(root: etree._Element, text: str) -> list[str]:
    """Movable joint names (revolute, prismatic, continuous) in Pinocchio's velocity order."""
    xml = [
        j.get("name")
        for j in root.findall("joint")
        if j.get("type") in ("revolute", "prismatic", "continuous")
    ]
    try:
        names = [str(n) for n in pinocchio.buildModelFromXML(text).names[1:]]
    except Exception:  # the checks after the adaptation report the problem
        return xml
    return [n for n in names if n in xml] + [n for n in xml if n not in names]


def _locked_joints(recipe: _Recipe, order: list[str]) -> dict[str, float | None]:
    """Joints to lock: ``{name: value}``; ``None`` means the default value."""
    src = recipe.source
    known = f"the model's movable joints are {order}"
    locked: dict[str, float | None] = {}
    for name, value in recipe.lock:
        if name not in order:
            raise RobotOptionError(
                src, "lock", f"cannot lock {name!r}: not a movable joint; {known}", name, order
            )
        if not math.isfinite(value):
            raise RobotOptionError(src, "lock", f"lock value of {name!r} must be finite", value)
        locked[name] = value
    if recipe.joints is not None:
        seen: set[str] = set()
        for name in recipe.joints:
            if name not in order:
                raise RobotOptionError(
                    src, "joints", f"{name!r} is not a movable joint; {known}", name, order
                )
            if name in seen:
                raise RobotOptionError(src, "joints", f"{name!r} is listed twice", name, order)
            if name in locked:
                raise RobotOptionError(
                    src, "joints", f"{name!r} is both kept (joints) and locked (lock)", name
                )
            seen.add(name)
        for name in order:
            if name not in seen:
                locked.setdefault(name, None)
    if len(locked) == len(order):
        option = "joints" if recipe.joints is not None else "lock"
        raise RobotOptionError(
            src, option, f"every movable joint would be locked; keep at least one of {order}"
        )
    return locked


def _convert_continuous(root: etree._Element) -> None:
    """Continuous joints -> revolute, limits from the URDF if it gives a range, else ±π."""
    for joint in root.findall("joint"):
        if joint.get("type") != "continuous":
            continue
        joint.set("type", "revolute")
        limit = joint.find("limit")
        if limit is None:
            limit = etree.SubElement(joint, "limit")
        try:
            lo, hi = float(limit.get("lower", "nan")), float(limit.get("upper", "nan"))
        except ValueError:
            lo = hi = math.nan
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            limit.set("lower", repr(-math.pi))
            limit.set("upper", repr(math.pi))


def _apply_overrides(
    root: etree._Element, kept: list[str], overrides: tuple[tuple[str, Any], ...], src: str
) -> None:
    joints = {j.get("name"): j for j in root.findall("joint")}
    for field, value in overrides:
        if field not in LIMIT_FIELDS:
            raise RobotOptionError(src, field, f"unknown limit field; use one of {LIMIT_FIELDS}")
        vals = [value] * len(kept) if np.isscalar(value) else list(value)
        if len(vals) != len(kept):
            raise RobotOptionError(
                src,
                field,
                f"give one number for every joint or one per kept joint ({len(kept)}: "
                f"{kept}), got {len(vals)}",
                value,
                kept,
            )
        for name, v in zip(kept, vals, strict=True):
            v = float(v)
            positive = field in ("effort", "velocity")
            if not math.isfinite(v) or (positive and v <= 0.0):
                need = "finite and > 0" if positive else "finite"
                raise RobotOptionError(
                    src, field, f"{field} of joint {name!r} must be {need}, got {v!r}", value
                )
            limit = joints[name].find("limit")
            if limit is None:
                limit = etree.SubElement(joints[name], "limit")
            limit.set(field, repr(v))


def _armature(value: float | tuple[float, ...], model: pinocchio.Model, src: str) -> np.ndarray:
    names = [str(n) for n in model.names[1:]]
    arr = np.full(model.nv, float(value)) if np.isscalar(value) else np.asarray(value, float)
    if arr.shape != (model.nv,):
        raise RobotOptionError(
            src,
            "armature",
            f"give one number for every joint or one per kept joint ({model.nv}: {names}), "
            f"got {arr.size}",
            value,
            names,
        )
    if not (np.all(np.isfinite(arr)) and np.all(arr >= 0.0)):
        raise RobotOptionError(
            src, "armature", f"armature must be finite and >= 0 [kg·m²], got {arr.tolist()}", value
        )
    return np.asarray(model.armature, dtype=float) + arr


def _lock_values(
    model: pinocchio.Model, locked: dict[str, float | None], src: str
) -> dict[str, float]:
    """Resolve default lock values (0 clipped into the limits) and check given ones."""
    out = {}
    for name, value in locked.items():
        iq = model.idx_qs[model.getJointId(name)]
        lo, hi = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
        has_range = math.isfinite(lo) and math.isfinite(hi) and lo < hi
        if value is None:
            value = min(max(0.0, lo), hi) if has_range else 0.0
        elif has_range and not lo <= value <= hi:
            raise RobotOptionError(
                src,
                "lock",
                f"joint {name!r} locked at {value!r}, outside its limits [{lo!r}, {hi!r}]",
                value,
            )
        out[name] = float(value)
    return out


def _floats(text: str | None, default: tuple[float, ...]) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    return np.array([float(v) for v in text.split()], dtype=float)


def _locked_as_fixed(root: etree._Element, values: dict[str, float]) -> str:
    """URDF text with each locked joint written as a fixed joint at its value."""
    root = xmlsafe.parse(etree.tostring(root))
    for joint in root.findall("joint"):
        for mimic in joint.findall("mimic"):
            joint.remove(mimic)
        name = joint.get("name")
        if name not in values:
            continue
        origin = joint.find("origin")
        xyz = _floats(None if origin is None else origin.get("xyz"), (0.0, 0.0, 0.0))
        rpy = _floats(None if origin is None else origin.get("rpy"), (0.0, 0.0, 0.0))
        axis_el = joint.find("axis")
        axis = _floats(None if axis_el is None else axis_el.get("xyz"), (1.0, 0.0, 0.0))
        axis = axis / np.linalg.norm(axis)
        R = pinocchio.rpy.rpyToMatrix(*rpy)
        v = values[name]
        if joint.get("type") == "prismatic":
            xyz = xyz + R @ (axis * v)
        else:
            R = R @ pinocchio.exp3(axis * v)
        if origin is None:
            origin = etree.SubElement(joint, "origin")
        origin.set("xyz", " ".join(repr(float(x)) for x in xyz))
        origin.set("rpy", " ".join(repr(float(x)) for x in pinocchio.rpy.matrixToRpy(R)))
        joint.set("type", "fixed")
        for tag in ("limit", "axis", "dynamics", "safety_controller", "calibration"):
            for el in joint.findall(tag):
                joint.remove(el)
    return etree.tostring(root, encoding="unicode")


def _validate(robot: Robot) -> None:
    """Refuse a model that fails Property 1 or 2 on a few sampled states."""
    from toolkit.plant.validate import check_property1, check_property2

    p1 = check_property1(robot, n_samples=VALIDATION_SAMPLES)
    if not p1.passed:
        raise RobotModelError(
            robot.source,
            f"Property 1 fails (Ṁ − 2C not skew-symmetric): residuals {p1.worst_quadratic:.3g} / "
            f"{p1.worst_symmetric:.3g} above {p1.threshold:.1g}; check the inertias",
        )
    p2 = check_property2(robot, n_samples=VALIDATION_SAMPLES)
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
    joints: Sequence[str] | None = None,
    lock: Mapping[str, float] | None = None,
    package_dirs: Sequence[str | os.PathLike[str]] = (),
    effort: float | Sequence[float] | None = None,
    velocity: float | Sequence[float] | None = None,
    lower: float | Sequence[float] | None = None,
    upper: float | Sequence[float] | None = None,
    armature: float | Sequence[float] | None = None,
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
        joints: Movable joints to keep, or ``None`` for all. The others are
            locked (at their ``lock`` value, else 0 clipped into their limits).
        lock: Joints to lock, with their values [rad] or [m].
        package_dirs: Package roots for ``package://`` meshes (recorded for the
            replay; an example-robot-data robot adds its own root).
        effort: Effort limit override [N·m], one number or one per kept joint.
        velocity: Velocity limit override [rad/s], idem.
        lower: Lower position limit override [rad], idem.
        upper: Upper position limit override [rad], idem.
        armature: Reflected rotor inertia added to each kept joint [kg·m²], idem.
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
    base = Path(base_dir)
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
    urdf_dir = None
    if kind == "robot":
        if source in BUILTIN_ROBOTS:
            text, label, default_name = arm_urdf_text(BUILTIN_ROBOTS[source]), TEXT_SOURCE, source
        else:
            found = _example_robot_data(source)
            if found is None:
                _unknown_robot(str(source))
            path, pkg_root = found
            label, default_name = str(path), source
            text = _read_urdf(path, label)
            urdf_dir = str(path.parent)
            if str(pkg_root) not in pkgs:
                pkgs.append(str(pkg_root))
    elif kind == "urdf":
        path = Path(source) if Path(source).is_absolute() else base / source
        label, default_name = str(path), path.stem
        text = _read_urdf(path, label)
        urdf_dir = str(path.resolve().parent)
    else:
        text, label, default_name = str(source).lstrip(), TEXT_SOURCE, "robot"
    overrides = tuple(
        (f, v if np.isscalar(v) else tuple(v))
        for f, v in zip(LIMIT_FIELDS, (effort, velocity, lower, upper), strict=True)
        if v is not None
    )
    recipe = _Recipe(
        text,
        label,
        name,
        default_name,
        convert_continuous=True,
        joints=None if joints is None else tuple(str(j) for j in joints),
        lock=tuple((str(k), float(v)) for k, v in (lock or {}).items()),
        overrides=overrides,
        armature=None
        if armature is None
        else (float(armature) if np.isscalar(armature) else tuple(float(a) for a in armature)),
        urdf_dir=urdf_dir,
        package_dirs=tuple(pkgs),
    )
    return _assemble(recipe, validate=validate)
