"""Readers of plain scenario values: numbers (with ``pi`` arithmetic), vectors,
matrices, strings, whole numbers, and the unknown-key check of a table.

Each raises a one-line :class:`~toolkit.errors.ScenarioError` naming the field.
Numbers may be written as TOML numbers or as short arithmetic strings over
``pi`` (``"pi/5"``, ``"-2*pi/3"``), which are evaluated safely (no ``eval``).
"""

from __future__ import annotations

import ast
import dataclasses
import math
import operator
from collections.abc import Mapping
from typing import Any

from toolkit.errors import ScenarioError
from toolkit.scenario.caps import MAX_FOLLOWERS, MAX_LIST


def known_keys(table: Mapping[str, Any], prefix: str, keys: set[str]) -> None:
    """Refuse a key of ``table`` not in ``keys``.

    Args:
        table: The TOML table.
        prefix: Prefix of the field names in errors, e.g. ``"sim."``.
        keys: The keys the table may hold.

    Raises:
        ScenarioError: naming the first unknown key and listing the known ones.
    """
    for k in table:
        if k not in keys:
            where = f"{prefix}{k}"
            raise ScenarioError(where, f"unknown field; expected one of {sorted(keys)}", table[k])


def subtable(data: Mapping[str, Any], key: str, required: bool = True) -> Mapping[str, Any]:
    """The table ``data[key]``; ``{}`` when absent and not ``required``.

    Raises:
        ScenarioError: for a missing required section or a value that is not a table.
    """
    if key not in data:
        if required:
            raise ScenarioError(key, "missing section", None)
        return {}
    value = data[key]
    if not isinstance(value, Mapping):
        raise ScenarioError(key, f"must be a table, got {type(value).__name__}", value)
    return value


_BINOPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}


def _eval_expr(node: ast.AST) -> float:
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return float(node.value)
    if isinstance(node, ast.Name) and node.id == "pi":
        return math.pi
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = _eval_expr(node.operand)
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        left, right = _eval_expr(node.left), _eval_expr(node.right)
        if isinstance(node.op, ast.Pow) and abs(right) > 64:
            raise ValueError("exponent too large")
        return _BINOPS[type(node.op)](left, right)
    raise ValueError("only numbers, pi, + - * / ** are allowed")


def number(value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    """A finite number: a TOML number or a short arithmetic string over ``pi``.

    Args:
        value: As written (``0.5``, ``"pi/5"``, ``"-2*pi/3"``).
        where: Field name for errors.
        positive: Require ``> 0``.
        nonneg: Require ``>= 0``.

    Raises:
        ScenarioError: for booleans, non-numbers, unreadable expressions, nan or inf,
            and values out of the required sign.
    """
    if isinstance(value, bool):
        raise ScenarioError(where, "must be a number, got a boolean", value)
    if isinstance(value, int) and abs(value) > 2**1023:
        raise ScenarioError(
            where, f"a whole number of {value.bit_length()} bits, too large for a float"
        )
    if isinstance(value, (int, float)):
        x = float(value)
    elif isinstance(value, str) and len(value) <= 100:
        try:
            x = _eval_expr(ast.parse(value, mode="eval").body)
        except (SyntaxError, ValueError, ZeroDivisionError, OverflowError) as exc:
            raise ScenarioError(where, f"cannot read {value!r} as a number ({exc})", value) from exc
    else:
        raise ScenarioError(where, f"must be a number, got {type(value).__name__}", value)
    if not math.isfinite(x):
        raise ScenarioError(where, "must be finite (no nan or inf)", value)
    if positive and x <= 0:
        raise ScenarioError(where, "must be > 0", value)
    if nonneg and x < 0:
        raise ScenarioError(where, "must be >= 0", value)
    return x


def vector(value: Any, where: str, length: int | None = None) -> tuple[float, ...]:
    """A list of numbers (see :func:`number`), of ``length`` entries if given. Shape (length,)."""
    if not isinstance(value, list):
        raise ScenarioError(where, "must be a list of numbers", value)
    if length is not None and len(value) != length:
        raise ScenarioError(where, f"must have {length} entries, got {len(value)}", value)
    return tuple(number(v, f"{where}[{i}]") for i, v in enumerate(value))


def matrix(
    value: Any, where: str, shape: tuple[int | None, int | None]
) -> tuple[tuple[float, ...], ...]:
    """A non-empty list of rows of numbers.

    Args:
        value: As written.
        where: Field name for errors.
        shape: ``(rows, cols)``; ``None`` leaves one free (the width is then the
            first row's, and every row must have it).
    """
    if not isinstance(value, list) or not value:
        raise ScenarioError(where, "must be a non-empty list of rows", value)
    rows, cols = shape
    if rows is not None and len(value) != rows:
        raise ScenarioError(where, f"must have {rows} rows, got {len(value)}", value)
    width = cols if cols is not None else (len(value[0]) if isinstance(value[0], list) else None)
    return tuple(vector(r, f"{where}[{i}]", width) for i, r in enumerate(value))


def string(value: Any, where: str) -> str:
    """A non-empty string."""
    if not isinstance(value, str) or not value:
        raise ScenarioError(where, "must be a non-empty string", value)
    return value


INVISIBLE_CATEGORIES = ("Cc", "Cf", "Zl", "Zp")
"""Unicode categories refused in names: control and format characters (the
bidirectional overrides U+202A-U+202E and isolates U+2066-U+2069, zero-width
joiners, ...) and line or paragraph separators, which make a file name read
otherwise than it is (``report\u202eexe.md``) or break a one-line message."""


def visible_name(value: str, where: str) -> str:
    """``value`` unless it holds a character of :data:`INVISIBLE_CATEGORIES`.

    For names that become file and folder names (the scenario's, the followers').

    Raises:
        ScenarioError: naming the field, the code point and its position.
    """
    import unicodedata

    for i, c in enumerate(value):
        if unicodedata.category(c) in INVISIBLE_CATEGORIES:
            label = unicodedata.name(c, "a control character")
            raise ScenarioError(
                where,
                f"holds the invisible character U+{ord(c):04X} ({label}) at position {i}; "
                "names become file names, so they may hold only visible characters",
                value,
            )
    return value


def integer(value: Any, where: str, minimum: int = 1, maximum: int = 2**62) -> int:
    """A whole number in ``[minimum, maximum]`` (not a boolean, not a float)."""
    if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= maximum:
        raise ScenarioError(where, f"must be a whole number in [{minimum}, {maximum}]", value)
    return value


def strings(value: Any, where: str) -> tuple[str, ...]:
    """A list of non-empty strings."""
    if not isinstance(value, list):
        raise ScenarioError(where, "must be a list of strings", value)
    return tuple(string(v, f"{where}[{i}]") for i, v in enumerate(value))


def plain(x: Any) -> Any:
    """``x`` with every tuple, at any depth of lists and tuples, as a list (for ``to_dict``)."""
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    return x


def flat(value: Any) -> list[Any]:
    """The scalars of a nested list (or tuple) in order; a scalar gives ``[value]``."""
    if isinstance(value, (list, tuple)):
        return [x for v in value for x in flat(v)]
    return [value]


def nested(value: Any, where: str, nonneg: bool = False, depth: int = 0) -> Any:
    """A per-follower number: a scalar, one per follower, or one list per follower.

    Args:
        value: As written.
        where: Field name for errors.
        nonneg: Require every number ``>= 0``.
        depth: Nesting level of ``value`` (0 for the field itself).

    Returns:
        A float, or lists of floats of the same nesting.

    Raises:
        ScenarioError: for deeper nesting, more than :data:`MAX_FOLLOWERS` entries
            (:data:`MAX_LIST` per follower), or a bad number.
    """
    if isinstance(value, list):
        if depth >= 2:
            raise ScenarioError(
                where, "give a number: a scalar, one per follower, or one list per follower", value
            )
        most = MAX_FOLLOWERS if depth == 0 else MAX_LIST
        if len(value) > most:
            raise ScenarioError(where, f"at most {most} entries", len(value))
        return [nested(v, f"{where}[{i}]", nonneg, depth + 1) for i, v in enumerate(value)]
    return number(value, where, nonneg=nonneg)


def field_names(spec: type) -> set[str]:
    """The field names of a spec dataclass: the keys its TOML table may hold."""
    return {f.name for f in dataclasses.fields(spec)}
