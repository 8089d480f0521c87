"""Delay models of one edge: the delay each packet sees, drawn per packet.

A packet sent at ``t_s`` arrives at ``t_s + T(t_s)``. The models:

* :class:`ConstantDelay` — ``T`` fixed, as in the paper;
* :class:`SineDelay` — ``T(t) = mean + amplitude sin(2 pi t / period + phase)``;
* :class:`TableDelay` — piecewise linear through ``(times, delays)``, held
  constant outside the table;
* :class:`UniformDelay` — independent uniform jitter in ``[low, high]``;
* :class:`NormalDelay` — independent normal jitter ``N(mean, std²)`` truncated
  to ``[low, high]``.

Every model has bounds ``[lo, hi]`` and a ``nominal`` delay, the ``T`` that
``e^{S T}`` compensation assumes (the midpoint of the bounds unless given).
The deterministic models also satisfy the rate condition ``|dT/dt| < 1``:
the neutral-type observer reads ``eta_j(t - T(t))``, whose argument must move
forward in time (``1 - dT/dt > 0``) for the received signal to be a
re-parametrisation of the sent one; the scenario refuses a faster delay.
Random jitter has no derivative: packets may overtake each other, and the
receiver keeps the newest by send time (:mod:`toolkit.channel.store`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RATE_LIMIT = 1.0
"""``|dT/dt|`` must stay below this for a deterministic time-varying delay."""


@dataclass(frozen=True)
class ConstantDelay:
    """A fixed delay ``value`` [s]."""

    value: float

    random = False

    @property
    def bounds(self) -> tuple[float, float]:
        """``(lo, hi)`` [s]."""
        return (self.value, self.value)

    @property
    def nominal(self) -> float:
        """The delay ``e^{S T}`` compensation assumes [s]."""
        return self.value

    def sample(self, t_sent: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Delay of each packet [s]. ``t_sent``: send times [s], shape (N,)."""
        return np.full(np.shape(t_sent), self.value)

    def to_dict(self) -> float:
        """Plain form (a number, as ``graph.delay`` has always been)."""
        return self.value


@dataclass(frozen=True)
class SineDelay:
    """``T(t) = mean + amplitude sin(2 pi t / period + phase)`` [s]."""

    mean: float
    amplitude: float
    period: float
    phase: float = 0.0
    nominal_value: float | None = None

    random = False

    @property
    def bounds(self) -> tuple[float, float]:
        """``(lo, hi)`` [s]."""
        return (self.mean - abs(self.amplitude), self.mean + abs(self.amplitude))

    @property
    def nominal(self) -> float:
        """The delay ``e^{S T}`` compensation assumes [s] (default: ``mean``)."""
        return self.mean if self.nominal_value is None else self.nominal_value

    @property
    def max_rate(self) -> float:
        """``max |dT/dt|`` [s/s]."""
        return abs(self.amplitude) * 2.0 * math.pi / self.period

    def sample(self, t_sent: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Delay of each packet [s]. ``t_sent``: send times [s], shape (N,)."""
        t = np.asarray(t_sent, dtype=float)
        return self.mean + self.amplitude * np.sin(2.0 * math.pi * t / self.period + self.phase)

    def to_dict(self) -> dict:
        """Plain form, as written in a scenario."""
        return _plain(
            "sine",
            self.nominal_value,
            mean=self.mean,
            amplitude=self.amplitude,
            period=self.period,
            phase=self.phase,
        )


@dataclass(frozen=True)
class TableDelay:
    """Piecewise-linear ``T(t)`` through ``(times [s], delays [s])``; held outside."""

    times: tuple[float, ...]
    delays: tuple[float, ...]
    nominal_value: float | None = None

    random = False

    @property
    def bounds(self) -> tuple[float, float]:
        """``(lo, hi)`` [s]."""
        return (min(self.delays), max(self.delays))

    @property
    def nominal(self) -> float:
        """The delay ``e^{S T}`` compensation assumes [s] (default: midpoint of the bounds)."""
        lo, hi = self.bounds
        return 0.5 * (lo + hi) if self.nominal_value is None else self.nominal_value

    @property
    def max_rate(self) -> float:
        """``max |dT/dt|`` over the table's segments [s/s]."""
        if len(self.times) < 2:
            return 0.0
        return float(np.max(np.abs(np.diff(self.delays) / np.diff(self.times))))

    def sample(self, t_sent: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Delay of each packet [s]. ``t_sent``: send times [s], shape (N,)."""
        return np.interp(np.asarray(t_sent, dtype=float), self.times, self.delays)

    def to_dict(self) -> dict:
        """Plain form, as written in a scenario."""
        return _plain("table", self.nominal_value, times=list(self.times), delays=list(self.delays))


@dataclass(frozen=True)
class UniformDelay:
    """Independent uniform jitter: each packet's delay in ``[low, high]`` [s]."""

    low: float
    high: float
    nominal_value: float | None = None

    random = True

    @property
    def bounds(self) -> tuple[float, float]:
        """``(lo, hi)`` [s]."""
        return (self.low, self.high)

    @property
    def nominal(self) -> float:
        """The delay ``e^{S T}`` compensation assumes [s] (default: midpoint)."""
        return 0.5 * (self.low + self.high) if self.nominal_value is None else self.nominal_value

    def sample(self, t_sent: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Delay of each packet [s], from ``rng``. ``t_sent``: shape (N,)."""
        return rng.uniform(self.low, self.high, np.shape(t_sent))

    def to_dict(self) -> dict:
        """Plain form, as written in a scenario."""
        return _plain("uniform", self.nominal_value, low=self.low, high=self.high)


@dataclass(frozen=True)
class NormalDelay:
    """Independent jitter ``N(mean, std²)`` truncated to ``[low, high]`` [s]."""

    mean: float
    std: float
    low: float
    high: float
    nominal_value: float | None = None

    random = True

    @property
    def bounds(self) -> tuple[float, float]:
        """``(lo, hi)`` [s]."""
        return (self.low, self.high)

    @property
    def nominal(self) -> float:
        """The delay ``e^{S T}`` compensation assumes [s] (default: ``mean``)."""
        return self.mean if self.nominal_value is None else self.nominal_value

    def sample(self, t_sent: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Delay of each packet [s] by inverse-CDF sampling of the truncated normal."""
        from scipy.special import ndtr, ndtri

        a = ndtr((self.low - self.mean) / self.std)
        b = ndtr((self.high - self.mean) / self.std)
        u = rng.uniform(a, b, np.shape(t_sent))
        return np.clip(self.mean + self.std * ndtri(u), self.low, self.high)

    def to_dict(self) -> dict:
        """Plain form, as written in a scenario."""
        return _plain(
            "normal", self.nominal_value, mean=self.mean, std=self.std, low=self.low, high=self.high
        )


DelayModel = ConstantDelay | SineDelay | TableDelay | UniformDelay | NormalDelay
"""Any delay model."""


def _plain(kind: str, nominal: float | None, **fields) -> dict:
    """A delay model's plain form: ``kind``, its fields in order, and ``nominal`` if set."""
    out = {"kind": kind, **fields}
    if nominal is not None:
        out["nominal"] = nominal
    return out
