"""Typed metadata of a run: :class:`RunMeta`, :class:`Fault` and their enums.

A results file carries its metadata as one JSON object; :meth:`RunMeta.from_dict`
turns it into frozen dataclasses and checks every field's type and shape (and
:meth:`RunMeta.check_signals` checks it against the signals), so a record with,
say, ``base_placements`` of strings or a ``q`` narrower than its followers'
joints is refused with a :class:`~toolkit.errors.RecordError` naming the field,
instead of crashing a replay or skewing metrics.

Every field but ``followers`` and ``joint_offsets`` is optional (``None`` or
empty when a record, e.g. one built by hand, does not carry it). Keys the schema
does not know (at most :data:`MAX_EXTRA_KEYS` of them) are kept, checked to be
plain JSON of bounded size, in :attr:`RunMeta.extra`: files written by a newer
version still load.

What parsing the metadata builds is bounded before it is parsed: the JSON text
is first counted by :class:`JsonScan` (nesting depth, containers, values; linear,
in chunks, nothing large allocated), so a few kB of compressed ``[[],[],...]``
cannot make ``json.loads`` build gigabytes of lists. A long table shared by many
fields (a table delay copied into every edge's channel) is one Python list, checked
once (:meth:`RunMeta.from_dict` keeps shared lists shared), and written once in a
results file (:func:`extract_tables`, :func:`restore_tables`).

Length: one concept, the schema of a run's metadata. Its checkers, the bounded JSON
scan and the shared-table handling are what makes that schema safe to load, and
they exist only for it; split apart they would only trade one file for private
names used across modules.

Adding a field is one line in :class:`RunMeta`::

    model_based: bool | None = field(default=None, metadata=_check(_bool))

i.e. a default and a checker defined below (``_str``, ``_bool``, ``_int``,
``_float``, ``_strings``, ``_json`` ...), which receives the raw JSON value and
the field name and returns the stored value or raises ``RecordError``.

The fields are read as attributes (``meta.status``, ``meta.fault.kind``; a key
of a newer version as ``meta.extra["key"]``); :meth:`RunMeta.to_dict` gives the
plain JSON form.
"""

from __future__ import annotations

import contextvars
import dataclasses
import enum
import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolkit.errors import RecordError, short_repr

__all__ = [
    "EVENT_PREFIXES",
    "MAX_EXTRA_KEYS",
    "MAX_META_CONTAINERS",
    "MAX_META_DEPTH",
    "MAX_META_VALUES",
    "PER_JOINT",
    "TABLE_MIN_LENGTH",
    "TABLE_REF",
    "Fault",
    "FaultKind",
    "JsonScan",
    "RobotEntry",
    "RunMeta",
    "Status",
    "extract_tables",
    "restore_tables",
]

MAX_EXTRA_DEPTH = 32
"""Deepest nesting accepted in free-form metadata (``scenario``, ``extra``)."""

MAX_EXTRA_KEYS = 256
"""Most keys of the metadata the schema does not know (a record has about five)."""

MAX_META_DEPTH = MAX_EXTRA_DEPTH + 4
"""Deepest nesting of the metadata's JSON text (the document, a field, its value)."""

MAX_META_CONTAINERS = 1_000_000
"""Most lists and objects in the metadata's JSON text. An empty list costs Python
about 56 bytes, checked twice that: at most about 120 MiB. A 4096-arm team's
record holds a few tens of thousands."""

MAX_META_VALUES = 4_000_000
"""Most values (numbers, strings, lists, objects) in the metadata's JSON text; a
float in a list costs about 32 bytes: at most about 130 MiB. Long numeric tables
are stored as arrays (:func:`extract_tables`) and do not count."""

TABLE_MIN_LENGTH = 1024
"""A list of at least this many floats is written as an array member of the results
file, once however many fields hold it, and referenced as ``{TABLE_REF: k}``."""

TABLE_REF = "elteam_table"
"""The key of a reference to an array member in the written metadata."""


def _bad(where: str, problem: str, value: Any) -> RecordError:
    return RecordError(f"metadata field {where!r}: {problem} (got {short_repr(value)})")


# --------------------------------------------------------------------- checkers


def _str(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise _bad(where, "must be a string", value)
    return value


def _bool(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise _bad(where, "must be true or false", value)
    return value


def _int(value: Any, where: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise _bad(where, f"must be a whole number >= {minimum}", value)
    return value


def _float(value: Any, where: str, minimum: float = -math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _bad(where, "must be a number", value)
    x = float(value)
    if not (math.isfinite(x) and x >= minimum):
        raise _bad(where, f"must be finite and >= {minimum}", value)
    return x


def _list(value: Any, where: str) -> list:
    if not isinstance(value, list | tuple):
        raise _bad(where, "must be a list", value)
    return list(value)


def _strings(value: Any, where: str) -> tuple[str, ...]:
    return tuple(_str(v, f"{where}[{i}]") for i, v in enumerate(_list(value, where)))


def _positive_step(value: Any, where: str) -> float:
    x = _float(value, where, 0.0)
    if x <= 0:
        raise _bad(where, "must be > 0", value)
    return x


def _offsets(value: Any, where: str) -> tuple[int, ...]:
    off = tuple(_int(v, f"{where}[{i}]") for i, v in enumerate(_list(value, where)))
    if len(off) < 2 or off[0] != 0 or any(b <= a for a, b in itertools.pairwise(off)):
        raise _bad(where, "must start at 0 and increase (one entry per follower, plus one)", value)
    return off


def _floats(value: Any, where: str) -> tuple[float, ...]:
    return tuple(_float(v, f"{where}[{i}]") for i, v in enumerate(_list(value, where)))


def _placements(value: Any, where: str) -> tuple[tuple[tuple[float, ...], ...], ...]:
    out = []
    for i, T in enumerate(_list(value, where)):
        rows = _list(T, f"{where}[{i}]")
        if len(rows) != 4 or any(not isinstance(r, list | tuple) or len(r) != 4 for r in rows):
            raise _bad(f"{where}[{i}]", "must be a 4x4 matrix", T)
        out.append(tuple(_floats(r, f"{where}[{i}][{k}]") for k, r in enumerate(rows)))
    return tuple(out)


def _edges(value: Any, where: str) -> tuple[tuple[str, str, float], ...]:
    out = []
    for i, e in enumerate(_list(value, where)):
        e = _list(e, f"{where}[{i}]")
        if len(e) != 3:
            raise _bad(f"{where}[{i}]", "must be [from, to, delay]", e)
        w = f"{where}[{i}]"
        out.append((_str(e[0], w + "[0]"), _str(e[1], w + "[1]"), _float(e[2], w + "[2]", 0.0)))
    return tuple(out)


_SHARED: contextvars.ContextVar[dict[int, tuple[Any, Any]] | None] = contextvars.ContextVar(
    "elteam_meta_shared", default=None
)
"""While :meth:`RunMeta.from_dict` runs: long flat lists already checked, by ``id``."""

_SCALARS = (type(None), bool, int, str)


def _json(value: Any, where: str, depth: int = 0) -> Any:
    """Plain JSON (what ``json.loads`` gives), nested at most :data:`MAX_EXTRA_DEPTH` deep.

    A long flat list met again (the same object, e.g. a table shared by every edge)
    gives the same checked list: shared tables stay shared.
    """
    if depth > MAX_EXTRA_DEPTH:
        raise _bad(where, f"nested more than {MAX_EXTRA_DEPTH} levels", "...")
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise _bad(where, "must be finite", value)
        return value
    if isinstance(value, list | tuple):
        shared = _SHARED.get() if len(value) >= 64 else None
        if shared is not None and id(value) in shared:
            return shared[id(value)][1]
        out, flat = [], True
        for i, v in enumerate(value):
            if (type(v) is float and math.isfinite(v)) or type(v) in _SCALARS:
                out.append(v)
            else:
                flat = False
                out.append(_json(v, f"{where}[{i}]", depth + 1))
        if shared is not None and flat:
            shared[id(value)] = (value, out)  # kept alive: the id stays its own
        return out
    if isinstance(value, Mapping):
        return {_str(k, where): _json(v, f"{where}.{k}", depth + 1) for k, v in value.items()}
    raise _bad(where, "must be plain JSON (numbers, strings, lists, objects)", value)


def _signals(value: Any, where: str) -> tuple[dict, ...]:
    """A law's declared signals: ``[{"name": str, "unit": str, "doc": str}, ...]``."""
    if not isinstance(value, list | tuple) or len(value) > 256:
        raise _bad(where, "must be a list of at most 256 signals", value)
    out = []
    for i, item in enumerate(value):
        keys = {"name", "unit", "doc"}
        if not isinstance(item, Mapping) or set(item) != keys:
            raise _bad(f"{where}[{i}]", f"must be an object with keys {sorted(keys)}", item)
        out.append({k: _str(item[k], f"{where}[{i}].{k}") for k in sorted(keys)})
    return tuple(out)


def _object(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise _bad(where, "must be an object", value)
    return _json(value, where)


def _versions(value: Any, where: str) -> dict[str, str]:
    if not isinstance(value, Mapping):
        raise _bad(where, "must be an object of version strings", value)
    return {_str(k, where): _str(v, f"{where}.{k}") for k, v in value.items()}


def _optional(check: Callable[[Any, str], Any]) -> Callable[[Any, str], Any]:
    def inner(value: Any, where: str) -> Any:
        return None if value is None else check(value, where)

    return inner


def _check(check: Callable[[Any, str], Any], *, nullable: bool = True) -> dict[str, Any]:
    """Field metadata: the checker of the field's raw JSON value (``None`` passes if nullable)."""
    return {"check": _optional(check) if nullable else check}


def _nonneg_float(value: Any, where: str) -> float:
    return _float(value, where, 0.0)


def _count(value: Any, where: str) -> int:
    return _int(value, where, 1)


# --------------------------------------------------------------------- schema base


class _View:
    """Base of the schema dataclasses: the names of their fields."""

    def _names(self) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(self) if f.name != "extra")


def _from_dict(cls: type, data: Any, where: str) -> dict[str, Any]:
    """Checked keyword arguments of ``cls`` from ``data``; unknown keys under ``extra``."""
    if not isinstance(data, Mapping):
        raise _bad(where or "metadata", "must be an object", data)
    kwargs: dict[str, Any] = {}
    names = set()
    for f in dataclasses.fields(cls):
        names.add(f.name)
        if f.name == "extra" or f.name not in data:
            continue
        prefix = f"{where}." if where else ""
        kwargs[f.name] = f.metadata["check"](data[f.name], prefix + f.name)
    rest = {k: v for k, v in data.items() if k not in names}
    if len(rest) > MAX_EXTRA_KEYS:
        raise _bad(
            where or "metadata",
            f"{len(rest)} keys the schema does not know (at most {MAX_EXTRA_KEYS})",
            sorted(map(str, rest))[:8],
        )
    if "extra" in names:
        kwargs["extra"] = _object({**dict(data.get("extra") or {}), **rest}, "extra")
    elif rest:
        raise _bad(where, f"unknown keys {sorted(map(str, rest))}", rest)
    return kwargs


def _plain(value: Any, memo: dict[int, tuple[Any, Any]] | None = None) -> Any:
    """Plain JSON form of a field's value; with ``memo``, a list met again (the same
    object) gives the same plain list."""
    if isinstance(value, _View):
        return value.to_dict()
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, tuple | list):
        if memo is not None and id(value) in memo:
            return memo[id(value)][1]
        out = [_plain(v, memo) for v in value]
        if memo is not None and len(value) >= 64:
            memo[id(value)] = (value, out)
        return out
    if isinstance(value, Mapping):
        return {k: _plain(v, memo) for k, v in value.items()}
    return value


# --------------------------------------------------------------------- the schema

PER_JOINT = ("q", "qd", "q_leader", "q_r", "Z1", "Z2", "r", "tau_cmd", "tau", "tau_tv", "ka", "kb")
"""Signals with one column per flat joint: shape (T, nv)."""

EVENT_PREFIXES = ("packet_", "tick_")
"""Names of event tables (per packet, per tick; 1-D, any length), see ``record.SIGNALS``."""


class Status(enum.StrEnum):
    """How a run ended."""

    COMPLETE = "complete"
    FAULT = "fault"
    INTERRUPTED = "interrupted"


class FaultKind(enum.StrEnum):
    """What stopped (or, for saturation with ``on_fault = "continue"``, marked) a run."""

    BARRIER = "barrier"
    NON_FINITE = "non_finite"
    SATURATION = "saturation"
    PLANT = "plant"
    LOST = "lost"  # a deployment's plant or leader went silent


# --------------------------------------------------------------------- records


def _fault_kind(value: Any, where: str) -> FaultKind:
    try:
        return FaultKind(value)
    except ValueError:
        raise _bad(where, f"must be one of {[k.value for k in FaultKind]}", value) from None


def _status(value: Any, where: str) -> Status:
    try:
        return Status(value)
    except ValueError:
        raise _bad(where, f"must be one of {[s.value for s in Status]}", value) from None


@dataclass(frozen=True)
class Fault(_View):
    """A numerical fault of a run.

    Attributes:
        kind: What happened.
        time: Simulation time of the fault [s].
        message: Says who, which joint and what.
        follower: Follower name, or ``None`` (a ``plant`` fault).
        joint: Joint index within the follower (0-based), or ``None``.
    """

    kind: FaultKind = field(default=FaultKind.PLANT, metadata=_check(_fault_kind, nullable=False))
    time: float = field(default=0.0, metadata=_check(_nonneg_float, nullable=False))
    message: str = field(default="", metadata=_check(_str, nullable=False))
    follower: str | None = field(default=None, metadata=_check(_str))
    joint: int | None = field(default=None, metadata=_check(_int))

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", _fault_kind(self.kind, "fault.kind"))

    @classmethod
    def from_dict(cls, data: Any, where: str = "fault") -> Fault:
        """A checked fault from its JSON object.

        Raises:
            RecordError: naming the field.
        """
        kwargs = _from_dict(cls, data, where)
        for key in ("kind", "time", "message"):
            if key not in kwargs:
                raise _bad(f"{where}.{key}", "missing", None)
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON form."""
        return {k: _plain(getattr(self, k)) for k in self._names()}


def _fault(value: Any, where: str) -> Fault:
    return value if isinstance(value, Fault) else Fault.from_dict(value, where)


def _faults(value: Any, where: str) -> tuple[Fault, ...]:
    return tuple(_fault(v, f"{where}[{i}]") for i, v in enumerate(_list(value, where)))


@dataclass(frozen=True)
class RobotEntry(_View):
    """Where a follower's model came from (for mesh lookup in a replay).

    Attributes:
        name: Robot name.
        source: URDF file path or ``"<text>"``.
        urdf_dir: Folder of the URDF file, or ``None``.
        package_dirs: Package roots for ``package://`` meshes.
    """

    name: str | None = field(default=None, metadata=_check(_str))
    source: str | None = field(default=None, metadata=_check(_str))
    urdf_dir: str | None = field(default=None, metadata=_check(_str))
    package_dirs: tuple[str, ...] = field(default=(), metadata=_check(_strings, nullable=False))
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON form."""
        return {**self.extra, **{k: _plain(getattr(self, k)) for k in self._names()}}


def _robots(value: Any, where: str) -> tuple[RobotEntry, ...]:
    out = []
    for i, r in enumerate(_list(value, where)):
        if isinstance(r, RobotEntry):
            out.append(r)
            continue
        if not isinstance(r, Mapping):
            raise _bad(f"{where}[{i}]", "must be an object", r)
        out.append(RobotEntry(**_from_dict(RobotEntry, r, f"{where}[{i}]")))
    return tuple(out)


@dataclass(frozen=True)
class RunMeta(_View):
    """The metadata of a run, checked.

    Attributes:
        followers: Follower names, team order. Length n.
        joint_offsets: Start of each follower's columns in per-joint signals. Length n + 1.
        joint_names: Name of every flat joint. Length nv.
        effort_limit: Effort limit of every flat joint [N·m]. Length nv.
        base_placements: Each follower's base in the world, 4x4 homogeneous, finite.
        edges: Graph edges ``(from, to, delay [s])``.
        urdf: URDF text per follower.
        robots: Model origin per follower (mesh lookup).
        law: Control law name.
        law_origin: Where the law came from (built-in, a plug-in file, an entry point).
        law_signals: The law's own per-joint signals: ``{"name", "unit", "doc"}`` each.
        model_based: The law used a nominal model.
        nominal: Per follower, what its nominal model was, or ``None``.
        barrier: A barrier crossing stops the law's run.
        compensate: Observer delay compensation on.
        status: How the run ended.
        partial: The run stopped before its horizon.
        fault: The fault that stopped the run, or ``None``.
        faults: Every fault recorded (saturation faults a run went on through).
        interrupted_by: ``"SIGINT"`` or ``"SIGTERM"``, or ``None``.
        steps_done: Integrator steps completed.
        wall_time: Time of the step loop [s].
        dynamics: The forward-dynamics path that ran: ``"native"`` (the compiled block
            with Pinocchio's C++ ``aba``) or ``"python-aba"`` (the Python loop).
        dynamics_note: Why the run did not take the native block (e.g. ``"sampled-data
            control runs on the Python path"``), or ``None`` when it did (and in
            records written before the note existed).
        step: Integrator step [s].
        record_every: Steps per recorded sample.
        scenario: The scenario in ``Scenario.to_dict`` form.
        versions: Package versions.
        extra: Any other key of the file, plain JSON (for fields of newer versions).
    """

    followers: tuple[str, ...] = field(default=(), metadata=_check(_strings, nullable=False))
    joint_offsets: tuple[int, ...] = field(default=(0,), metadata=_check(_offsets, nullable=False))
    joint_names: tuple[str, ...] | None = field(default=None, metadata=_check(_strings))
    effort_limit: tuple[float, ...] | None = field(default=None, metadata=_check(_floats))
    base_placements: tuple | None = field(default=None, metadata=_check(_placements))
    edges: tuple[tuple[str, str, float], ...] | None = field(default=None, metadata=_check(_edges))
    urdf: tuple[str, ...] | None = field(default=None, metadata=_check(_strings))
    robots: tuple[RobotEntry, ...] | None = field(default=None, metadata=_check(_robots))
    law: str | None = field(default=None, metadata=_check(_str))
    law_origin: str | None = field(default=None, metadata=_check(_str))
    law_signals: tuple[dict, ...] = field(default=(), metadata=_check(_signals, nullable=False))
    model_based: bool | None = field(default=None, metadata=_check(_bool))
    nominal: list | None = field(default=None, metadata=_check(_json))
    barrier: bool | None = field(default=None, metadata=_check(_bool))
    compensate: bool | None = field(default=None, metadata=_check(_bool))
    status: Status | None = field(default=None, metadata=_check(_status))
    partial: bool | None = field(default=None, metadata=_check(_bool))
    fault: Fault | None = field(default=None, metadata=_check(_fault))
    faults: tuple[Fault, ...] = field(default=(), metadata=_check(_faults, nullable=False))
    interrupted_by: str | None = field(default=None, metadata=_check(_str))
    steps_done: int | None = field(default=None, metadata=_check(_int))
    wall_time: float | None = field(default=None, metadata=_check(_nonneg_float))
    dynamics: str | None = field(default=None, metadata=_check(_str))
    dynamics_note: str | None = field(default=None, metadata=_check(_str))
    step: float | None = field(default=None, metadata=_check(_positive_step))
    record_every: int | None = field(default=None, metadata=_check(_count))
    scenario: dict | None = field(default=None, metadata=_check(_object))
    versions: dict | None = field(default=None, metadata=_check(_versions))
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_dict(cls, data: Any) -> RunMeta:
        """Checked metadata from its JSON object (the shapes are checked against each other).

        Raises:
            RecordError: naming the offending field.
        """
        if isinstance(data, RunMeta):
            return data
        token = _SHARED.set({})
        try:
            kwargs = _from_dict(cls, data, "")
        finally:
            _SHARED.reset(token)
        for key in ("followers", "joint_offsets"):
            if key not in kwargs:
                raise _bad(key, "missing", None)
        meta = cls(**kwargs)
        meta._check_shapes()
        return meta

    def _check_shapes(self) -> None:
        n, nv = len(self.followers), self.nv
        if len(self.joint_offsets) != n + 1:
            raise _bad(
                "joint_offsets", f"needs {n + 1} entries for {n} followers", self.joint_offsets
            )
        for key, size, what in (
            ("joint_names", nv, "joint"),
            ("effort_limit", nv, "joint"),
            ("base_placements", n, "follower"),
            ("urdf", n, "follower"),
            ("robots", n, "follower"),
        ):
            value = getattr(self, key)
            if value is not None and len(value) != size:
                raise _bad(key, f"needs one entry per {what} ({size})", len(value))

    @property
    def nv(self) -> int:
        """Joints over the team."""
        return self.joint_offsets[-1]

    def check_signals(self, signals: Mapping[str, np.ndarray]) -> None:
        """Check the signals' shapes against the metadata (``T`` samples; event tables 1-D).

        Raises:
            RecordError: naming the signal.
        """
        t = signals.get("t")
        if t is not None:
            _check_time(t)
        T = None if t is None else t.shape[0]
        for name, a in signals.items():
            self._check_signal(name, a, T)
        eta, v = signals.get("eta"), signals.get("v")
        if eta is not None and v is not None and eta.shape[2] != v.shape[1]:
            raise RecordError(f"signals 'eta' {eta.shape} and 'v' {v.shape} disagree on m")

    def _check_signal(self, name: str, a: np.ndarray, T: int | None) -> None:
        """One signal's shape: ``T`` samples and its name's columns (event tables: 1-D)."""
        if name.startswith(EVENT_PREFIXES) and name not in {s["name"] for s in self.law_signals}:
            if a.ndim != 1:
                raise RecordError(f"signal {name!r} has shape {a.shape}; an event table is 1-D")
            return
        n, nv = len(self.followers), self.nv
        if a.ndim == 0 or (T is not None and a.shape[0] != T):
            raise RecordError(f"signal {name!r} has shape {a.shape}; expected {T} samples")
        want = {"W_norm": (n,), "eta": (n, None), "v": (None,)}.get(name)
        if name in PER_JOINT or name in {s["name"] for s in self.law_signals}:
            want = (nv,)
        if want is None:
            return
        rest = a.shape[1:]
        if len(rest) != len(want) or any(
            w is not None and w != r for w, r in zip(want, rest, strict=True)
        ):
            shape = ", ".join("m" if w is None else str(w) for w in want)
            raise RecordError(
                f"signal {name!r} has shape {a.shape}, expected (T, {shape}) for "
                f"{n} followers with {nv} joints (joint_offsets)"
            )

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON form (``extra`` keys at the top level), read back by :meth:`from_dict`.

        A list held by several fields (the same object) is one list here too."""
        memo: dict[int, tuple[Any, Any]] = {}
        out = {k: _plain(getattr(self, k), memo) for k in self._names()}
        return {**_plain(self.extra, memo), **out}

    def replace(self, **changes: Any) -> RunMeta:
        """A checked copy with some fields changed (raw JSON values accepted)."""
        return RunMeta.from_dict({**self.to_dict(), **{k: _plain(v) for k, v in changes.items()}})


def _check_time(t: np.ndarray) -> None:
    """The ``t`` signal: 1-D, finite and non-decreasing."""
    if t.ndim != 1:
        raise RecordError(f"signal 't' must be 1-D, has shape {t.shape}")
    if not np.isfinite(t).all() or np.any(np.diff(t) < 0):
        raise RecordError("signal 't' must be finite and non-decreasing")


# --------------------------------------------------------------------- bounds of the text


_NOT_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")
_STEP = np.zeros(256, dtype=np.int8)
_STEP[list(b"[{")], _STEP[list(b"]}")] = 1, -1


class JsonScan:
    """Counts what parsing a JSON text would build, fed in chunks, before it is parsed.

    Outside strings (escapes honoured, across chunk ends too) it counts the
    nesting depth, the containers (``[``, ``{``) and the values (containers plus
    commas, plus one). Linear in the text and done by byte-string methods: the
    escaped backslashes and quotes are dropped, the text is split at the quotes,
    and what lies outside the strings is counted; nothing larger than a few
    copies of a chunk is allocated. :meth:`feed` refuses as soon as a count passes
    its limit. (Up to the first syntax error, which stops ``json.loads``, its
    strings are the parser's strings: outside them a backslash is an error.)

    Args:
        where: What the text is, for the error (e.g. the results file).
        max_depth, max_containers, max_values: The limits.

    Example:
        >>> scan = JsonScan("doc")
        >>> scan.feed(b'{"a": [1, 2, "[,"], "b": [["x')
        >>> scan.feed(b'"]]}')
        >>> (scan.max_seen, scan.containers, scan.values)
        (3, 4, 8)
    """

    def __init__(
        self,
        where: str,
        max_depth: int = MAX_META_DEPTH,
        max_containers: int = MAX_META_CONTAINERS,
        max_values: int = MAX_META_VALUES,
    ) -> None:
        self.where = where
        self.limits = (max_depth, max_containers, max_values)
        self.max_seen = 0
        self.containers = 0
        self.commas = 0
        self.depth = 0
        self.in_string = False
        self._carry = b""  # a backslash that ended the last chunk, escaping what follows

    @property
    def values(self) -> int:
        """Values counted so far (an upper bound: containers + commas + 1)."""
        return self.containers + self.commas + 1

    def feed(self, chunk: bytes) -> None:
        """Count the next piece of the text.

        Raises:
            RecordError: naming the limit passed and the figure reached.
        """
        # backslashes pair up from the left: drop the pairs, then the escaped quotes
        text = (self._carry + chunk).replace(b"\\\\", b"")
        self._carry = b"\\" if text.endswith(b"\\") else b""
        text = text[: len(text) - len(self._carry)].replace(b'\\"', b"")
        parts = text.split(b'"')
        outside = b"".join(parts[1 if self.in_string else 0 :: 2])
        self.in_string ^= len(parts) % 2 == 0
        opens = outside.count(b"[") + outside.count(b"{")
        self.containers += opens
        self.commas += outside.count(b",")
        if opens:
            steps = _STEP[np.frombuffer(outside.translate(None, _NOT_BRACKETS), dtype=np.uint8)]
            depth = np.cumsum(steps, dtype=np.int32)
            self.max_seen = max(self.max_seen, self.depth + int(depth.max()))
            self.depth += int(depth[-1])
        else:
            self.depth -= outside.count(b"]") + outside.count(b"}")
        max_depth, max_containers, max_values = self.limits
        if (
            self.max_seen > max_depth
            or self.containers > max_containers
            or (self.values > max_values)
        ):
            self._refuse()

    def _refuse(self) -> None:
        max_depth, max_containers, max_values = self.limits
        for figure, limit, what in (
            (self.max_seen, max_depth, "levels of nesting"),
            (self.containers, max_containers, "lists and objects"),
            (self.values, max_values, "JSON values"),
        ):
            if figure > limit:
                raise RecordError(
                    f"{self.where}: refused, its metadata holds at least {figure:,} {what} "
                    f"(at most {limit:,})"
                )


# --------------------------------------------------------------------- shared tables


def _is_table(value: Any) -> bool:
    return (
        isinstance(value, list | tuple)
        and len(value) >= TABLE_MIN_LENGTH
        and all(type(v) is float for v in value)
        and all(map(math.isfinite, value))
    )


def extract_tables(data: Any) -> tuple[Any, list[np.ndarray]]:
    """The metadata with every long float list (:data:`TABLE_MIN_LENGTH`) replaced by a
    reference ``{TABLE_REF: k}``, and the tables, each once (by object, then by content).

    Args:
        data: Plain JSON (:meth:`RunMeta.to_dict`, which keeps shared lists shared).

    Returns:
        ``(data, tables)``: a copy of ``data`` with the references, and the tables as
        float64 arrays (``k`` indexes them); ``data`` itself when there is none.
    """
    tables: list[np.ndarray] = []
    by_id: dict[int, int] = {}
    by_content: dict[bytes, int] = {}

    def walk(value: Any) -> Any:
        if isinstance(value, Mapping):
            return {k: walk(v) for k, v in value.items()}
        if not isinstance(value, list | tuple):
            return value
        k = by_id.get(id(value))
        if k is None and _is_table(value):
            array = np.asarray(value, dtype=np.float64)
            k = by_content.setdefault(array.tobytes(), len(tables))
            if k == len(tables):
                tables.append(array)
            by_id[id(value)] = k
        if k is not None:
            return {TABLE_REF: k}
        return [walk(v) for v in value]

    out = walk(data)
    return (out, tables) if tables else (data, [])


def restore_tables(data: Any, table: Callable[[int], np.ndarray | None]) -> Any:
    """The metadata with each reference ``{TABLE_REF: k}`` replaced by table ``k`` as a
    list of floats, one list object however many references name it.

    Args:
        data: Metadata read from a results file.
        table: Gives table ``k`` (a 1-D float64 array), or ``None`` if there is none.

    Raises:
        RecordError: a reference to a table the file lacks, or a table that is not a
            1-D array of finite floats.
    """
    lists: dict[int, list[float]] = {}

    def resolve(k: Any) -> list[float]:
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise _bad(TABLE_REF, "must be a table number >= 0", k)
        if k not in lists:
            a = table(k)
            if a is None:
                raise _bad(TABLE_REF, "names a table the file does not hold", k)
            if a.ndim != 1 or a.dtype != np.float64 or not np.isfinite(a).all():
                raise RecordError(f"table_{k}: must be a 1-D array of finite float64 values")
            lists[k] = a.tolist()
        return lists[k]

    def walk(value: Any) -> Any:
        if isinstance(value, dict):
            if len(value) == 1 and TABLE_REF in value:
                return resolve(value[TABLE_REF])
            return {k: walk(v) for k, v in value.items()}
        if isinstance(value, list):
            return [walk(v) for v in value]
        return value

    return walk(data)
