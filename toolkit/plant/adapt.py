"""How :func:`~toolkit.plant.sources.resolve_robot` adapts a description: joints kept or
locked, continuous joints made revolute, limits overridden, armature added.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio
from lxml import etree

from toolkit import xmlsafe
from toolkit.errors import RobotOptionError

#: Limit fields :func:`~toolkit.plant.sources.resolve_robot` can override.
LIMIT_FIELDS = ("effort", "velocity", "lower", "upper")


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
