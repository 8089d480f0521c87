"""The field checkers of the typed run metadata (:mod:`toolkit.sim.meta`).

Each checker receives a field's raw JSON value and its name, and returns the value
to store or raises :class:`~toolkit.errors.RecordError` naming the field; a field
of :class:`~toolkit.sim.meta.RunMeta` declares its checker with :func:`_check`.
:class:`_View` gives the typed objects their read-only dict access,
:func:`_from_dict` checks an object's keys field by field and :func:`_plain` turns
them back into plain JSON.
"""

from __future__ import annotations

import dataclasses
import enum
import itertools
import math
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from toolkit.errors import RecordError, _short

MAX_EXTRA_DEPTH = 32
"""Deepest nesting accepted in free-form metadata (``scenario``, ``extra``)."""


def _bad(where: str, problem: str, value: Any) -> RecordError:
    return RecordError(f"metadata field {where!r}: {problem} (got {_short(value)})")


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


def _json(value: Any, where: str, depth: int = 0) -> Any:
    """Plain JSON (what ``json.loads`` gives), nested at most :data:`MAX_EXTRA_DEPTH` deep."""
    if depth > MAX_EXTRA_DEPTH:
        raise _bad(where, f"nested more than {MAX_EXTRA_DEPTH} levels", "...")
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise _bad(where, "must be finite", value)
        return value
    if isinstance(value, list | tuple):
        return [_json(v, f"{where}[{i}]", depth + 1) for i, v in enumerate(value)]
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


# --------------------------------------------------------------------- mapping view


class _View(Mapping):
    """Read-only ``obj[name]`` access to the fields (and ``extra`` keys)."""

    def _names(self) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(self) if f.name != "extra")

    def __getitem__(self, key: str) -> Any:
        if key in self._names():
            return getattr(self, key)
        extra = getattr(self, "extra", None) or {}
        if key in extra:
            return extra[key]
        raise KeyError(key)

    def __iter__(self) -> Iterator[str]:
        yield from self._names()
        yield from getattr(self, "extra", None) or {}

    def __len__(self) -> int:
        return len(self._names()) + len(getattr(self, "extra", None) or {})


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
    if "extra" in names:
        kwargs["extra"] = _object({**dict(data.get("extra") or {}), **rest}, "extra")
    elif rest:
        raise _bad(where, f"unknown keys {sorted(map(str, rest))}", rest)
    return kwargs


def _plain(value: Any) -> Any:
    if isinstance(value, _View):
        return value.to_dict()
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value
