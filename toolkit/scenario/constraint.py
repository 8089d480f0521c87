"""The ``[constraint]`` section: the output constraints and their exponential curves."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from toolkit.errors import ScenarioError
from toolkit.scenario.values import field_names, known_keys, nested

CONSTRAINT_KEYS = {"envelope": ("ka", "kb"), "bounds": ("lower", "upper")}
"""TOML keys of the two curves of each constraint kind."""


@dataclass(frozen=True)
class CurveSpec:
    """``offset + amplitude exp(-rate t)``; each entry is per follower (or scalar).

    Values may be scalars, one per follower, or one list per follower (per joint).
    """

    offset: Any
    amplitude: Any
    rate: Any


@dataclass(frozen=True)
class ConstraintSpec:
    """Output constraints.

    Attributes:
        kind: ``"envelope"`` (curves bound ``Z1``: ``-ka < Z1 < kb``) or ``"bounds"``
            (curves bound ``q``: ``lower < q < upper``, eq. 3).
        low: ``ka`` curve for an envelope, ``lower`` curve for bounds [rad].
        high: ``kb`` curve for an envelope, ``upper`` curve for bounds [rad].
    """

    kind: str
    low: CurveSpec
    high: CurveSpec


def _parse_curve(t: Any, where: str) -> CurveSpec:
    if not isinstance(t, Mapping):
        raise ScenarioError(where, "must be a table with offset, amplitude, rate", t)
    known_keys(t, where + ".", field_names(CurveSpec))
    vals = []
    for key in (f.name for f in dataclasses.fields(CurveSpec)):
        vals.append(nested(t.get(key, 0.0), f"{where}.{key}", nonneg=key == "rate"))
    return CurveSpec(*vals)


def parse_constraint(t: Mapping[str, Any]) -> ConstraintSpec:
    """``[constraint]`` -> :class:`ConstraintSpec`, its curves checked.

    Raises:
        ScenarioError: naming the offending field.
    """
    kind = t.get("kind", "envelope")
    if isinstance(kind, str) and kind in CONSTRAINT_KEYS:
        keys = CONSTRAINT_KEYS[kind]
        known_keys(t, "constraint.", {"kind", *keys})
    else:
        raise ScenarioError(
            "constraint.kind", "must be 'envelope' (on Z1) or 'bounds' (on q)", kind
        )
    for k in keys:
        if k not in t:
            raise ScenarioError(f"constraint.{k}", "missing curve table", None)
    return ConstraintSpec(
        kind,
        _parse_curve(t[keys[0]], f"constraint.{keys[0]}"),
        _parse_curve(t[keys[1]], f"constraint.{keys[1]}"),
    )


def constraint_dict(c: ConstraintSpec) -> dict[str, Any]:
    """Plain-data form of ``[constraint]``, as :func:`parse_constraint` reads it back."""
    return {
        "kind": c.kind,
        **dict(
            zip(
                CONSTRAINT_KEYS[c.kind],
                (dataclasses.asdict(c.low), dataclasses.asdict(c.high)),
                strict=True,
            )
        ),
    }
