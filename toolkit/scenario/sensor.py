"""What a sampled-data controller measures: ``controller.rate`` and ``[controller.sensor]``.

``controller.rate`` [Hz] makes each follower sample its measurements and
compute its torque at that rate, holding the torque between samples
(zero-order hold; see :mod:`toolkit.sim.sampled`). ``[controller.sensor]``
adds measurement errors to what the law sees::

    [controller]
    rate = 200.0                 # [Hz]; a whole number of steps per sample

    [controller.sensor]
    q_std = 1e-3                 # [rad], Gaussian; a number, one per follower or per joint
    qd_std = [0.01, 0.02, 0.01, 0.01]   # [rad/s]
    q_quantum = 1e-4             # [rad], encoder resolution (0: none)
    seed = 3

This module holds the spec and its parsing; the run applies it
(:class:`toolkit.sim.sensors.Sensors`). The noise of follower ``f`` comes from its
own streams (:func:`toolkit.channel.streams.stream` with ``f``'s name and ``SENSOR``
for ``q``, ``SENSOR_RATE`` for ``q'``),
drawn a chunk of samples at a time as the run reaches them (nothing for a follower
without noise), so a record is bit-identical wherever it runs. Sensor errors without
``controller.rate`` sample at every step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.errors import ScenarioError
from toolkit.scenario.caps import MAX_STEPS
from toolkit.scenario.values import flat, integer, known_keys, nested, number, plain

MAX_Q_STD = math.pi
"""Largest accepted ``q_std`` [rad]: noise of half a turn carries no position left."""
MAX_QD_STD = 1e3
"""Largest accepted ``qd_std`` [rad/s]: two orders above any arm joint's top speed."""
MIN_Q_QUANTUM = 1e-12
"""Finest accepted non-zero ``q_quantum`` [rad]: below a 2^42-count encoder; ``q /
q_quantum`` stays far inside floating point."""
MAX_Q_QUANTUM = math.pi
"""Coarsest accepted ``q_quantum`` [rad]: half a turn."""

_RANGES = {
    "q_std": (0.0, MAX_Q_STD, "rad"),
    "qd_std": (0.0, MAX_QD_STD, "rad/s"),
    "q_quantum": (MIN_Q_QUANTUM, MAX_Q_QUANTUM, "rad"),
}
"""Accepted ``(smallest non-zero, largest, unit)`` of each sensor error (0 is always fine)."""


@dataclass(frozen=True)
class SensorSpec:
    """Measurement errors of every follower.

    Attributes:
        q_std: Standard deviation of the noise on ``q`` [rad]: a number, one per
            follower, or one list per follower (one per joint).
        qd_std: Standard deviation of the noise on ``q'`` [rad/s], the same shapes.
        q_quantum: Encoder resolution [rad]: ``q`` is rounded to a multiple of it
            (after the noise); ``0`` for none. The same shapes.
        seed: Root seed of the noise streams.
    """

    q_std: Any = 0.0
    qd_std: Any = 0.0
    q_quantum: Any = 0.0
    seed: int = 0

    @property
    def active(self) -> bool:
        """Whether any error is non-zero."""
        return any(
            np.any(np.asarray(flat(v), dtype=float) != 0)
            for v in (self.q_std, self.qd_std, self.q_quantum)
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain form, as written in a scenario."""
        return {
            "q_std": plain(self.q_std),
            "qd_std": plain(self.qd_std),
            "q_quantum": plain(self.q_quantum),
            "seed": self.seed,
        }


def parse_sensor(t: Any, where: str = "controller.sensor") -> SensorSpec:
    """``[controller.sensor]`` -> :class:`SensorSpec`: every value 0 or in its range
    (:data:`MAX_Q_STD`, :data:`MAX_QD_STD`, :data:`MIN_Q_QUANTUM` to :data:`MAX_Q_QUANTUM`).

    Raises:
        ScenarioError: naming the offending field.
    """
    if not isinstance(t, Mapping):
        raise ScenarioError(where, "must be a table", t)
    known_keys(t, where + ".", {"q_std", "qd_std", "q_quantum", "seed"})
    values = {}
    for key in ("q_std", "qd_std", "q_quantum"):
        values[key] = nested(t.get(key, 0.0), f"{where}.{key}", nonneg=True)
        check_range(values[key], f"{where}.{key}", *_RANGES[key])
    seed = integer(t.get("seed", 0), where + ".seed", 0, 2**63 - 1)
    return SensorSpec(values["q_std"], values["qd_std"], values["q_quantum"], seed)


def check_range(value: Any, where: str, low: float, high: float, unit: str) -> None:
    """Refuse a number of ``value`` (a scalar or nested lists, as :func:`nested` gives)
    that is neither 0 nor in ``[low, high]``.

    Raises:
        ScenarioError: naming the entry (``where[i][j]``) and the range.
    """
    if isinstance(value, list):
        for i, v in enumerate(value):
            check_range(v, f"{where}[{i}]", low, high, unit)
        return
    if value != 0 and not low <= value <= high:
        span = f"(0, {high:g}]" if low == 0 else f"[{low:g}, {high:g}]"
        raise ScenarioError(where, f"must be 0 or in {span} {unit}", value)


def parse_rate(
    value: Any, step: float, where: str = "controller.rate", horizon: float | None = None
) -> int:
    """``controller.rate`` [Hz] -> steps per sample (at most ``1 / step``, a whole number).

    Args:
        value: The rate [Hz] as written.
        step: Integrator step [s].
        where: Field name for errors.
        horizon: End time of the run [s]; if given, one sample period must fit in it.

    Raises:
        ScenarioError: for a rate above ``1 / step``, a period longer than the
            horizon (the law would sample once) or not a whole number of steps.
    """
    rate = number(value, where, positive=True)
    longest = horizon if horizon is not None else MAX_STEPS * step
    if not 1.0 / rate <= longest:  # 1 / rate is inf for a subnormal rate
        raise ScenarioError(
            where,
            f"a sample period of {1.0 / rate:.6g} s is longer than the "
            + ("horizon" if horizon is not None else f"longest run ({MAX_STEPS:.0e} steps)")
            + f"; give a rate in [{1.0 / longest:g}, {1.0 / step:g}] Hz",
            rate,
        )
    if rate > (1.0 / step) * (1 + 1e-9):
        raise ScenarioError(
            where, f"above 1/step = {1.0 / step:g} Hz; sample at most once per step", rate
        )
    period = 1.0 / rate
    every = round(period / step)
    if abs(every * step - period) > 1e-9 * max(period, 1.0):
        raise ScenarioError(
            where,
            f"the sample period {period:.6g} s is not a whole number of steps ({step} s)",
            rate,
        )
    return every
