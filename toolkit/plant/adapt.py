"""How :func:`~toolkit.plant.sources.resolve_robot` adapts a description: joints kept or
locked, continuous joints made revolute, limits overridden, armature added.

:class:`RobotOverrides` says what to adapt (a follower's scenario options, checked for
their types once); :class:`Recipe` is a description with its overrides, from which
:func:`toolkit.plant.robot.assemble` builds (and rebuilds, on unpickling) a robot. The
functions below are its steps, in the order ``assemble`` runs them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import sys
import tempfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio
from lxml import etree

from toolkit import xmlsafe
from toolkit.errors import RobotOptionError

__all__ = [
    "LIMIT_FIELDS",
    "OVERRIDES_SOURCE",
    "ParserOutput",
    "Recipe",
    "RobotOverrides",
    "apply_limit_overrides",
    "convert_continuous",
    "lock_values",
    "locked_as_fixed",
    "locked_joints",
    "movable_order",
    "quiet_parser",
    "total_armature",
]

#: Limit fields :func:`~toolkit.plant.sources.resolve_robot` can override.
LIMIT_FIELDS = ("effort", "velocity", "lower", "upper")
#: Source label of the errors :class:`RobotOverrides` raises itself (no model is known yet).
OVERRIDES_SOURCE = "RobotOverrides"

Numbers = float | tuple[float, ...]


class ParserOutput:
    """What a C++ parser wrote to stderr inside :func:`quiet_parser` (``text``, after it)."""

    def __init__(self) -> None:
        self.text = ""

    def first_line(self) -> str:
        """The first non-empty line written, or ``""``."""
        return next((ln.strip() for ln in self.text.splitlines() if ln.strip()), "")


@contextlib.contextmanager
def quiet_parser() -> Iterator[ParserOutput]:
    """Hold what Pinocchio's URDF parser (urdfdom) prints on file descriptor 2.

    urdfdom reports every odd ``<limit>`` or ``<inertial>`` of the original text
    on stderr, even when the toolkit overrides or accepts it; the caller decides
    what matters and says it in one line (``out.first_line()`` on a failure).
    The descriptor is restored on exit, whatever happens.
    """
    out = ParserOutput()
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable fd 2: nothing to silence
        yield out
        return
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            held.seek(0)
            out.text = held.read(1 << 16).decode("utf-8", "replace")


def _numbers(option: str, value: Any) -> Numbers | None:
    """``value`` as a float or a tuple of floats (``None`` stays ``None``)."""
    if value is None:
        return None
    try:
        if np.isscalar(value):
            return float(value)
        return tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise RobotOptionError(
            OVERRIDES_SOURCE,
            option,
            f"{option} must be a number or a sequence of numbers, got {value!r}",
            value,
        ) from exc


@dataclass(frozen=True)
class RobotOverrides:
    """How to adapt a robot description: a follower's scenario options.

    Built from plain values (lists, a ``{joint: value}`` mapping, path-likes) and
    stored normalised (tuples of str and float), so it is hashable and pickles.
    The types are checked here, once; what needs the model (joint names, counts,
    ranges) is checked when the robot is assembled, with the model's name in the
    message.

    Attributes:
        joints: Movable joints to keep, or ``None`` for all. The others are
            locked (at their ``lock`` value, else 0 clipped into their limits).
        lock: ``(joint, value)`` pairs: joints locked at a value [rad] or [m]
            (a mapping is accepted).
        package_dirs: Package roots for ``package://`` meshes, relative to the
            ``base_dir`` of :func:`~toolkit.plant.sources.resolve_robot` or absolute
            (recorded for the replay).
        effort: Effort limit override [N·m]: one number, or one per kept joint.
        velocity: Velocity limit override [rad/s], idem.
        lower: Lower position limit override [rad], idem.
        upper: Upper position limit override [rad], idem.
        armature: Reflected rotor inertia added to each kept joint [kg·m²], idem.

    Raises:
        RobotOptionError: A value of the wrong type (``option`` names the field).
    """

    joints: tuple[str, ...] | None = None
    lock: tuple[tuple[str, float], ...] = ()
    package_dirs: tuple[str, ...] = ()
    effort: Numbers | None = None
    velocity: Numbers | None = None
    lower: Numbers | None = None
    upper: Numbers | None = None
    armature: Numbers | None = None

    def __post_init__(self) -> None:
        norm = object.__setattr__
        if self.joints is not None:
            if isinstance(self.joints, str):
                raise RobotOptionError(
                    OVERRIDES_SOURCE, "joints", "joints must be a list of joint names", self.joints
                )
            norm(self, "joints", tuple(str(j) for j in self.joints))
        lock = self.lock.items() if isinstance(self.lock, Mapping) else self.lock
        try:
            norm(self, "lock", tuple((str(k), float(v)) for k, v in lock))
        except (TypeError, ValueError) as exc:
            raise RobotOptionError(
                OVERRIDES_SOURCE,
                "lock",
                f"lock must map joint names to numbers, got {self.lock!r}",
                self.lock,
            ) from exc
        if isinstance(self.package_dirs, (str, os.PathLike)):
            raise RobotOptionError(
                OVERRIDES_SOURCE,
                "package_dirs",
                "package_dirs must be a list of folders",
                self.package_dirs,
            )
        norm(self, "package_dirs", tuple(str(d) for d in self.package_dirs))
        for option in (*LIMIT_FIELDS, "armature"):
            norm(self, option, _numbers(option, getattr(self, option)))

    @property
    def limits(self) -> tuple[tuple[str, Numbers], ...]:
        """The given limit overrides, ``(field, value)`` pairs in :data:`LIMIT_FIELDS` order."""
        pairs = ((f, getattr(self, f)) for f in LIMIT_FIELDS)
        return tuple((f, v) for f, v in pairs if v is not None)

    @property
    def adapts(self) -> bool:
        """Whether joints are kept, locked or their limits overridden (armature aside)."""
        return self.joints is not None or bool(self.lock) or bool(self.limits)


@dataclass(frozen=True)
class Recipe:
    """How a robot was made, so that it pickles and rebuilds exactly.

    Attributes:
        text: The URDF text as read (before any adaptation).
        source: File path or ``"<text>"``.
        name: Robot name.
        default_name: Name when neither ``name`` nor ``<robot name>`` is given.
        convert_continuous: Turn ``continuous`` joints into ``revolute`` ones.
        overrides: Joints kept and locked, limit overrides and armature; its
            ``package_dirs`` are absolute.
        urdf_dir: Folder of the URDF file, or ``None``.
        notices: What loading it announced before the URDF was read (a name the
            upstream loader maps to another robot, a floating base dropped).
    """

    text: str
    source: str
    name: str | None
    default_name: str = "robot"
    convert_continuous: bool = False
    overrides: RobotOverrides = dataclasses.field(default_factory=RobotOverrides)
    urdf_dir: str | None = None
    notices: tuple[str, ...] = ()


def movable_order(root: etree._Element, text: str) -> list[str]:
    """Movable joint names (revolute, prismatic, continuous) in Pinocchio's velocity order.

    Args:
        root: The parsed ``<robot>``.
        text: Its URDF text (for Pinocchio; if Pinocchio cannot build it, the XML order).
    """
    xml = [
        j.get("name")
        for j in root.findall("joint")
        if j.get("type") in ("revolute", "prismatic", "continuous")
    ]
    try:
        with quiet_parser():
            names = [str(n) for n in pinocchio.buildModelFromXML(text).names[1:]]
    except Exception:  # the checks after the adaptation report the problem
        return xml
    return [n for n in names if n in xml] + [n for n in xml if n not in names]


def locked_joints(recipe: Recipe, order: list[str]) -> dict[str, float | None]:
    """Joints to lock, from the recipe's ``joints`` and ``lock``, checked against ``order``.

    Args:
        recipe: The description and its overrides (``source`` names it in errors).
        order: The movable joints (:func:`movable_order`).

    Returns:
        ``{name: value}`` [rad] or [m]; ``None`` means the default value
        (:func:`lock_values`).

    Raises:
        RobotOptionError: A joint that is not movable, listed twice, both kept and
            locked, a non-finite lock value, or every joint locked.
    """
    src = recipe.source
    joints, lock = recipe.overrides.joints, recipe.overrides.lock
    known = f"the model's movable joints are {order}"
    locked: dict[str, float | None] = {}
    for name, value in lock:
        if name not in order:
            raise RobotOptionError(
                src, "lock", f"cannot lock {name!r}: not a movable joint; {known}", name, order
            )
        if not math.isfinite(value):
            raise RobotOptionError(src, "lock", f"lock value of {name!r} must be finite", value)
        locked[name] = value
    if joints is not None:
        seen: set[str] = set()
        for name in joints:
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
        option = "joints" if joints is not None else "lock"
        raise RobotOptionError(
            src, option, f"every movable joint would be locked; keep at least one of {order}"
        )
    return locked


def convert_continuous(root: etree._Element) -> None:
    """Make continuous joints revolute, in place: limits from the URDF if it gives a range,
    else ±π [rad]."""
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


def apply_limit_overrides(
    root: etree._Element, kept: list[str], overrides: tuple[tuple[str, Any], ...], src: str
) -> None:
    """Write limit overrides into the kept joints' ``<limit>``, in place.

    Args:
        root: The parsed ``<robot>``.
        kept: The kept movable joints, in velocity order.
        overrides: ``(field, value)`` pairs (:attr:`RobotOverrides.limits`): a field of
            :data:`LIMIT_FIELDS` and one number for all, or one per kept joint
            ([N·m], [rad/s], [rad]).
        src: Source label for messages.

    Raises:
        RobotOptionError: An unknown field, a wrong count, or a value that is not
            finite (or, for effort and velocity, not positive).
    """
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


def total_armature(
    value: float | tuple[float, ...], model: pinocchio.Model, src: str
) -> np.ndarray:
    """The model's armature plus ``value`` [kg·m²], shape (nv,).

    Args:
        value: One number for every joint, or one per joint (velocity order).
        model: The built model.
        src: Source label for messages.

    Raises:
        RobotOptionError: A wrong count, or a negative or non-finite value.
    """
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


def lock_values(
    model: pinocchio.Model, locked: dict[str, float | None], src: str
) -> dict[str, float]:
    """Resolve default lock values (0 clipped into the limits) and check given ones.

    Args:
        model: The full (unreduced) model.
        locked: ``{name: value or None}`` (:func:`locked_joints`).
        src: Source label for messages.

    Returns:
        ``{name: value}`` [rad] or [m].

    Raises:
        RobotOptionError: A given value outside the joint's limits.
    """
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


def locked_as_fixed(root: etree._Element, values: dict[str, float]) -> str:
    """URDF text with each locked joint written as a fixed joint at its value.

    Args:
        root: The parsed ``<robot>`` (not modified).
        values: ``{name: value}`` [rad] or [m] (:func:`lock_values`).

    Returns:
        The text; ``<mimic>`` tags are dropped.
    """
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
