"""The ``[[followers]]`` tables: one :class:`FollowerSpec` per robot of the team.

The follower schema is one table, :data:`FOLLOWER_FIELDS`: one :class:`Field` per
:class:`FollowerSpec` attribute, in the dataclass's own order, saying which TOML
keys it reads, how it is parsed, how :meth:`~toolkit.scenario.model.Scenario.to_dict`
writes it back, and whether it is a field of
:class:`toolkit.plant.adapt.RobotOverrides`. Parsing, the unknown-key check,
``to_dict`` and :meth:`FollowerSpec.robot_options` are all driven by it.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from toolkit.control.graph import LEADER
from toolkit.control.laws.base import fits_joints
from toolkit.errors import ScenarioError
from toolkit.scenario.caps import MAX_FOLLOWERS
from toolkit.scenario.controller import gain_overrides, law_named, parse_nominal_fields
from toolkit.scenario.values import (
    known_keys,
    matrix,
    number,
    plain,
    string,
    strings,
    vector,
    visible_name,
)

FOLLOWER_KINDS = ("urdf", "robot", "urdf_text")
"""TOML keys that give a follower's model: a file, a name, or URDF text."""
LIMIT_OVERRIDES = ("effort", "velocity", "lower", "upper", "armature")
"""Per-follower limit (and armature) override fields."""


@dataclass(frozen=True)
class FollowerSpec:
    """One follower.

    Attributes:
        name: Unique name, used in the graph.
        source: Where the model comes from: a URDF path (absolute, or relative to
            the scenario file), a robot name (built-in ``"follower_1"`` ..
            ``"follower_4"``, the Table-2 arms, then example-robot-data names such
            as ``"ur5"``, ``"panda"``), or URDF XML text.
        q0: Initial joint positions [rad]. Shape (p,).
        qd0: Initial joint velocities [rad/s]. Shape (p,).
        F: Output map ``q_leader,i = F_i v`` for this follower, or ``None`` for the
            leader's default ``F``. Shape (p, m).
        base: Base placement in the world, 4×4 homogeneous transform, or ``None``
            for the default grid.
        kind: ``"urdf"`` when ``source`` is a file path, ``"robot"`` for a name,
            ``"urdf_text"`` for URDF XML.
        joints: Movable joints to keep (the others are locked), or ``None`` for all.
        lock: ``(joint, value)`` pairs: joints locked at a value [rad] or [m].
        package_dirs: Package roots for ``package://`` meshes (relative to the
            scenario file; recorded for the replay).
        effort: Effort limit override [N·m]: one number, or one per kept joint.
        velocity: Velocity limit override [rad/s], idem.
        lower: Lower position limit override [rad], idem.
        upper: Upper position limit override [rad], idem.
        armature: Reflected rotor inertia added to each kept joint [kg·m²], idem.
        gains: Per law, this follower's own gain fields, e.g. a ``K2`` list of its
            own length: ``((law, ((field, value), ...)), ...)``.
        nominal: This follower's own ``[controller.nominal]`` fields:
            ``((field, value), ...)``.
    """

    name: str
    source: str
    q0: tuple[float, ...]
    qd0: tuple[float, ...]
    F: tuple[tuple[float, ...], ...] | None = None
    base: tuple[tuple[float, ...], ...] | None = None
    kind: str = "robot"
    joints: tuple[str, ...] | None = None
    lock: tuple[tuple[str, float], ...] = ()
    package_dirs: tuple[str, ...] = ()
    effort: float | tuple[float, ...] | None = None
    velocity: float | tuple[float, ...] | None = None
    lower: float | tuple[float, ...] | None = None
    upper: float | tuple[float, ...] | None = None
    armature: float | tuple[float, ...] | None = None
    gains: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()
    nominal: tuple[tuple[str, Any], ...] = ()

    def gain_overrides(self, law: str) -> dict[str, Any]:
        """This follower's own gains for ``law`` (on top of ``controller.gains``)."""
        return dict(dict(self.gains).get(law, ()))

    def robot_options(self) -> dict[str, Any]:
        """This follower's :class:`toolkit.plant.adapt.RobotOverrides` fields, as keywords."""
        return {
            f.name: f.option(getattr(self, f.name)) for f in FOLLOWER_FIELDS if f.option is not None
        }


class _Reading:
    """One ``[[followers]]`` table being parsed: each field read once, on first use,
    so a field may ask for another (``q0`` needs ``joints``)."""

    def __init__(self, table: Mapping[str, Any], i: int, common: tuple[str, ...]) -> None:
        self.table, self.i, self.common = table, i, common
        self.where = f"followers[{i}]"
        self._done: dict[str, Any] = {}

    def __getitem__(self, name: str) -> Any:
        if name not in self._done:
            self._done[name] = _FIELD[name].read(self)
        return self._done[name]


@dataclass(frozen=True)
class Field:
    """One follower field of the schema.

    Attributes:
        name: The :class:`FollowerSpec` attribute.
        read: Parses it from the table being read (the table, its place, the fields
            read so far, each read once: ``reading[name]``).
        keys: The TOML keys it reads (default: ``(name,)``).
        write: Its plain-data form in ``to_dict`` (``None``: written as the key ``name``
            of ``values.plain``), a ``{key: value}`` mapping;
            unset values (``None``, empty) are left out.
        option: Its conversion into a ``RobotOverrides`` field, or ``None`` if it is none.
    """

    name: str
    read: Callable[[_Reading], Any]
    keys: tuple[str, ...] | None = None
    write: Callable[[FollowerSpec], Mapping[str, Any]] | None = None
    option: Callable[[Any], Any] | None = None

    @property
    def toml_keys(self) -> tuple[str, ...]:
        """The TOML keys of this field."""
        return (self.name,) if self.keys is None else self.keys

    def plain(self, spec: FollowerSpec) -> Mapping[str, Any]:
        """The entries ``to_dict`` writes for this field of ``spec``."""
        if self.write is not None:
            return self.write(spec)
        value = getattr(spec, self.name)
        return {} if value is None or value == () else {self.name: plain(value)}


def _read_name(r: _Reading) -> str:
    name = visible_name(
        string(r.table.get("name", f"f{r.i + 1}"), r.where + ".name"), r.where + ".name"
    )
    if name == LEADER:
        raise ScenarioError(
            r.where + ".name", f"{LEADER!r} is reserved for the virtual leader", name
        )
    return name


def _read_source(r: _Reading) -> str:
    kind = r["kind"]
    source = string(r.table[kind], f"{r.where}.{kind}")
    if kind == "urdf_text" and not source.lstrip().startswith("<"):
        raise ScenarioError(f"{r.where}.urdf_text", "must be URDF XML (<robot ...>)", source)
    return source


def _read_kind(r: _Reading) -> str:
    kinds = [k for k in FOLLOWER_KINDS if k in r.table]
    if len(kinds) != 1:
        raise ScenarioError(
            r.where,
            "give exactly one of 'urdf' (a file), 'robot' (a name) or 'urdf_text' (URDF XML)",
            r.table,
        )
    return kinds[0]


def _read_q0(r: _Reading) -> tuple[float, ...]:
    joints = r["joints"]
    if "q0" not in r.table:
        raise ScenarioError(r.where + ".q0", "missing initial joint positions", None)
    q0 = vector(r.table["q0"], r.where + ".q0", None if joints is None else len(joints))
    if not q0:
        raise ScenarioError(r.where + ".q0", "give one initial position per joint", [])
    return q0


def _read_qd0(r: _Reading) -> tuple[float, ...]:
    n = len(r["q0"])
    return vector(r.table.get("qd0", [0.0] * n), r.where + ".qd0", n)


def _read_F(r: _Reading) -> tuple[tuple[float, ...], ...] | None:
    f = r.table
    return matrix(f["F"], r.where + ".F", (len(r["q0"]), None)) if "F" in f else None


def _read_base(r: _Reading) -> tuple[tuple[float, ...], ...] | None:
    return matrix(r.table["base"], r.where + ".base", (4, 4)) if "base" in r.table else None


def _read_joints(r: _Reading) -> tuple[str, ...] | None:
    where = r.where + ".joints"
    joints = strings(r.table["joints"], where) if "joints" in r.table else None
    if joints is not None and not joints:
        raise ScenarioError(where, "keep at least one joint", [])
    if joints is not None and len(set(joints)) != len(joints):
        raise ScenarioError(where, "joint names must be unique", list(joints))
    return joints


def _read_lock(r: _Reading) -> tuple[tuple[str, float], ...]:
    where = r.where
    raw_lock = r.table.get("lock", {})
    if not isinstance(raw_lock, Mapping):
        raise ScenarioError(where + ".lock", "must be a table {joint = value}", raw_lock)
    lock = tuple((str(k), number(v, f"{where}.lock.{k}")) for k, v in raw_lock.items())
    joints = r["joints"]
    if joints is not None:
        for k, _ in lock:
            if k in joints:
                raise ScenarioError(
                    f"{where}.lock.{k}", "a joint cannot be both kept (joints) and locked", k
                )
    return lock


def _read_package_dirs(r: _Reading) -> tuple[str, ...]:
    f = r.table
    own = strings(f["package_dirs"], r.where + ".package_dirs") if "package_dirs" in f else ()
    return own + tuple(d for d in r.common if d not in own)


def _limit_override(value: Any, where: str, key: str) -> float | tuple[float, ...]:
    kw = {"positive": key in ("effort", "velocity"), "nonneg": key == "armature"}
    if isinstance(value, list):
        if not value:
            raise ScenarioError(where, "give a number or a non-empty list of numbers", value)
        return tuple(number(v, f"{where}[{i}]", **kw) for i, v in enumerate(value))
    return number(value, where, **kw)


def _read_limit(key: str) -> Callable[[_Reading], float | tuple[float, ...] | None]:
    def read(r: _Reading) -> float | tuple[float, ...] | None:
        if key not in r.table:
            return None
        return _limit_override(r.table[key], f"{r.where}.{key}", key)

    return read


def _read_gains(r: _Reading) -> tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]:
    where = r.where
    raw_gains = r.table.get("gains", {})
    if not isinstance(raw_gains, Mapping):
        raise ScenarioError(where + ".gains", "must be a table of tables, one per law", raw_gains)
    q0, name = r["q0"], r["name"]
    own_gains = []
    for law_name, table in raw_gains.items():
        law = law_named(law_name, f"{where}.gains.{law_name}")
        kw = gain_overrides(table, f"{where}.gains.{law_name}", law)
        for key, value in kw.items():
            if not fits_joints(value, len(q0)):
                raise ScenarioError(
                    f"{where}.gains.{law_name}.{key}",
                    f"give one {key} per joint of {name!r} ({len(q0)}), or one number",
                    list(value),
                )
        own_gains.append((law_name, tuple(kw.items())))
    return tuple(own_gains)


def _read_nominal(r: _Reading) -> tuple[tuple[str, Any], ...]:
    return tuple(parse_nominal_fields(r.table.get("nominal", {}), f"{r.where}.nominal").items())


def _same(value: Any) -> Any:
    return value


FOLLOWER_FIELDS: tuple[Field, ...] = (
    Field("name", _read_name, write=lambda f: {"name": f.name}),
    Field("source", _read_source, keys=FOLLOWER_KINDS, write=lambda f: {f.kind: f.source}),
    Field("q0", _read_q0, write=lambda f: {"q0": list(f.q0)}),
    Field("qd0", _read_qd0, write=lambda f: {"qd0": list(f.qd0)}),
    Field("F", _read_F),
    Field("base", _read_base),
    Field("kind", _read_kind, keys=(), write=lambda f: {}),
    Field("joints", _read_joints, option=_same),
    Field(
        "lock", _read_lock, write=lambda f: {"lock": dict(f.lock)} if f.lock else {}, option=dict
    ),
    Field("package_dirs", _read_package_dirs, option=_same),
    *(Field(key, _read_limit(key), option=_same) for key in LIMIT_OVERRIDES),
    Field(
        "gains",
        _read_gains,
        write=lambda f: (
            {"gains": {law: {k: plain(v) for k, v in kv} for law, kv in f.gains}} if f.gains else {}
        ),
    ),
    Field(
        "nominal", _read_nominal, write=lambda f: {"nominal": dict(f.nominal)} if f.nominal else {}
    ),
)
"""The follower schema, one field per :class:`FollowerSpec` attribute in its order."""

_FIELD = {f.name: f for f in FOLLOWER_FIELDS}
FOLLOWER_KEYS = frozenset(k for f in FOLLOWER_FIELDS for k in f.toml_keys)
"""The keys a ``[[followers]]`` table may hold."""

if tuple(_FIELD) != tuple(f.name for f in dataclasses.fields(FollowerSpec)):  # pragma: no cover
    raise AssertionError("FOLLOWER_FIELDS must list the FollowerSpec fields, in their order")


def parse_followers(value: Any, package_dirs: Any = ()) -> tuple[FollowerSpec, ...]:
    """``[[followers]]`` -> one :class:`FollowerSpec` per table, names unique.

    Args:
        value: The list of follower tables.
        package_dirs: The scenario's top-level ``package_dirs``, added to each follower's.

    Raises:
        ScenarioError: naming the offending field.
    """
    common = strings(list(package_dirs), "package_dirs") if package_dirs else ()
    if not isinstance(value, list) or not value:
        raise ScenarioError("followers", "give at least one [[followers]] table", value)
    if len(value) > MAX_FOLLOWERS:
        raise ScenarioError(
            "followers", f"at most {MAX_FOLLOWERS} followers are supported", len(value)
        )
    out, seen = [], set()
    for i, f in enumerate(value):
        where = f"followers[{i}]"
        if not isinstance(f, Mapping):
            raise ScenarioError(where, "must be a table", f)
        known_keys(f, where + ".", set(FOLLOWER_KEYS))
        r = _Reading(f, i, common)
        if r["name"] in seen:
            raise ScenarioError(where + ".name", "follower names must be unique", r["name"])
        seen.add(r["name"])
        out.append(FollowerSpec(**{field.name: r[field.name] for field in FOLLOWER_FIELDS}))
    return tuple(out)


def follower_dict(f: FollowerSpec, with_F: bool) -> dict[str, Any]:
    """Plain-data form of one follower, as :func:`parse_followers` reads it back.

    Args:
        f: The follower.
        with_F: Write its output map ``F`` (not under a posture leader, which makes it).
    """
    out: dict[str, Any] = {}
    for field in FOLLOWER_FIELDS:
        if field.name != "F" or with_F:
            out.update(field.plain(f))
    return out


def check_package_dirs(
    data: Mapping[str, Any],
    followers: tuple[FollowerSpec, ...],
    base_dir: str,
    trusted_dirs: Sequence[str | os.PathLike[str]],
) -> None:
    """Refuse a package root outside the scenario's folder and the trusted folders.

    Args:
        data: The scenario's plain data (its top-level ``package_dirs``).
        followers: The team.
        base_dir: The scenario's folder.
        trusted_dirs: Further folders a package root may lie in.

    Raises:
        ScenarioError: at ``package_dirs`` or ``followers[i].package_dirs``.
    """
    base = Path(base_dir).resolve()
    trusted = [base, *(Path(d).expanduser().resolve() for d in trusted_dirs)]
    common = set(data.get("package_dirs") or ())
    for i, f in enumerate(followers):
        for d in f.package_dirs:
            p = Path(d).expanduser()
            root = (p if p.is_absolute() else base / p).resolve()  # symlinks followed
            if any(root == t or root.is_relative_to(t) for t in trusted):
                continue
            where = "package_dirs" if d in common else f"followers[{i}].package_dirs"
            raise ScenarioError(
                where,
                f"{d!r} resolves to {root}, outside the scenario's folder {base}; a scenario "
                "may name only folders inside its own (a replay embeds their mesh files in a "
                "page you may share); if you trust it, name it on the command line "
                "(elteam run --package-dir ...)",
                d,
            )
