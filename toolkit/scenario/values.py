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
from toolkit.scenario.limits import MAX_FOLLOWERS, MAX_LIST


def _known(table: Mapping[str, Any], prefix: str, keys: set[str]) -> None:
    for k in table:
        if k not in keys:
            where = f"{prefix}{k}"
            raise ScenarioError(where, f"unknown field; expected one of {sorted(keys)}", table[k])


def _table(data: Mapping[str, Any], key: str, required: bool = True) -> Mapping[str, Any]:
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


def _num(value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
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


def _vec(value: Any, where: str, length: int | None = None) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise ScenarioError(where, "must be a list of numbers", value)
    if length is not None and len(value) != length:
        raise ScenarioError(where, f"must have {length} entries, got {len(value)}", value)
    return tuple(_num(v, f"{where}[{i}]") for i, v in enumerate(value))


def _mat(
    value: Any, where: str, shape: tuple[int | None, int | None]
) -> tuple[tuple[float, ...], ...]:
    if not isinstance(value, list) or not value:
        raise ScenarioError(where, "must be a non-empty list of rows", value)
    rows, cols = shape
    if rows is not None and len(value) != rows:
        raise ScenarioError(where, f"must have {rows} rows, got {len(value)}", value)
    width = cols if cols is not None else (len(value[0]) if isinstance(value[0], list) else None)
    return tuple(_vec(r, f"{where}[{i}]", width) for i, r in enumerate(value))


def _str(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value:
        raise ScenarioError(where, "must be a non-empty string", value)
    return value


def _int(value: Any, where: str, minimum: int = 1, maximum: int = 2**62) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= maximum:
        raise ScenarioError(where, f"must be a whole number in [{minimum}, {maximum}]", value)
    return value


def _strings(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list):
        raise ScenarioError(where, "must be a list of strings", value)
    return tuple(_str(v, f"{where}[{i}]") for i, v in enumerate(value))


def _plain(x: Any) -> Any:
    if isinstance(x, tuple):
        return [_plain(v) for v in x]
    return x


def _flat(value: Any) -> list[float]:
    return [x for v in value for x in _flat(v)] if isinstance(value, list) else [value]


def _nested(value: Any, where: str, nonneg: bool = False, depth: int = 0) -> Any:
    if isinstance(value, list):
        if depth >= 2:
            raise ScenarioError(
                where, "give a number: a scalar, one per follower, or one list per follower", value
            )
        most = MAX_FOLLOWERS if depth == 0 else MAX_LIST
        if len(value) > most:
            raise ScenarioError(where, f"at most {most} entries", len(value))
        return [_nested(v, f"{where}[{i}]", nonneg, depth + 1) for i, v in enumerate(value)]
    return _num(value, where, nonneg=nonneg)


def field_names(spec: type) -> set[str]:
    """The field names of a spec dataclass: the keys its TOML table may hold."""
    return {f.name for f in dataclasses.fields(spec)}
