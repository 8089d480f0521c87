"""The ``[observer]`` section: packet compensation and the initial estimates."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.errors import ScenarioError
from toolkit.scenario.values import known_keys, matrix, number, vector

COMPENSATION_CHOICES = ("scenario", "off", "on", "both")
"""What a run may ask of the observer compensation (``elteam run --compensation``): as
the scenario says, off, on (the scenario's way of advancing packets), or off and on
in turn (see :meth:`~toolkit.scenario.model.Scenario.with_run`)."""


@dataclass(frozen=True)
class ObserverSpec:
    """Observer options.

    Attributes:
        compensate: Advance each received packet before use (not in the paper).
        eta0: Initial estimates ``eta_i(0)``. Shape (n, m).
        advance: With ``compensate``, by what: ``"nominal"`` (``e^{S T}``, the
            edge's nominal delay ``T``) or ``"age"`` (``e^{S (t - t_s)}``, the
            packet's true age from its timestamp; see :mod:`toolkit.channel.packets`).
            Written ``compensate = "age"`` in a scenario.
    """

    compensate: bool = False
    eta0: tuple[tuple[float, ...], ...] = ()
    advance: str = "nominal"

    @property
    def mode(self) -> str:
        """``"none"``, ``"nominal"`` or ``"age"``: how packets are advanced."""
        return self.advance if self.compensate else "none"

    @property
    def compensate_value(self) -> bool | str:
        """``compensate`` as a scenario writes it: ``false``, ``true`` or ``"age"``."""
        return "age" if self.mode == "age" else self.compensate


def parse_observer(t: Mapping[str, Any], n: int, m: int, default: Any = 0.0) -> ObserverSpec:
    """``[observer]`` -> :class:`ObserverSpec`.

    Args:
        t: The table.
        n: Followers.
        m: Leader state size.
        default: ``eta0`` when not given (the leader's ``v0`` for a posture leader).

    Raises:
        ScenarioError: naming the offending field.
    """
    known_keys(t, "observer.", {"compensate", "eta0"})
    comp, advance = parse_compensation(t.get("compensate", False), "observer.compensate")
    raw = t.get("eta0", default if np.isscalar(default) else list(default))
    if isinstance(raw, list):
        if raw and isinstance(raw[0], list):
            eta0 = matrix(raw, "observer.eta0", (n, m))
        else:
            row = vector(raw, "observer.eta0", m)
            eta0 = (row,) * n
    else:
        eta0 = ((number(raw, "observer.eta0"),) * m,) * n
    return ObserverSpec(comp, eta0, advance)


def parse_compensation(value: Any, where: str) -> tuple[bool, str]:
    """``compensate`` -> ``(on, advance)``: ``false``, ``true`` (= ``"nominal"``) or ``"age"``
    (also ``"nominal"`` and ``"none"``).

    Raises:
        ScenarioError: at ``where`` for anything else.
    """
    if isinstance(value, bool):
        return value, "nominal"
    if value in ("nominal", "age"):
        return True, value
    if value == "none":
        return False, "nominal"
    raise ScenarioError(
        where, 'must be false, true (advance by e^{S T}) or "age" (by e^{S age})', value
    )


def observer_dict(o: ObserverSpec) -> dict[str, Any]:
    """Plain-data form of ``[observer]``, as :func:`parse_observer` reads it back."""
    return {"compensate": o.compensate_value, "eta0": [list(r) for r in o.eta0]}
