"""Delay models of one edge: the delay each packet sees, drawn per packet.

A packet sent at ``t_s`` arrives at ``t_s + T(t_s)``. The models:

* :class:`ConstantDelay` — ``T`` fixed, as in the paper;
* :class:`SineDelay` — ``T(t) = mean + amplitude sin(2 pi t / period + phase)``;
* :class:`TableDelay` — piecewise linear through ``(times, delays)``, held
  constant outside the table;
* :class:`UniformDelay` — independent uniform jitter in ``[low, high]``;
* :class:`NormalDelay` — independent normal jitter ``N(mean, std²)`` truncated
  to ``[low, high]``;
* :class:`~toolkit.channel.trace.TraceDelay` — measured send and delivery times
  replayed packet by packet (it fixes the send times and losses too).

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

import functools
import math
from dataclasses import dataclass

import numpy as np

from toolkit.channel.trace import TraceDelay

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

    @functools.cached_property
    def _lists(self) -> tuple[list[float], list[float]]:
        return list(self.times), list(self.delays)

    def to_dict(self) -> dict:
        """Plain form, as written in a scenario.

        Its ``times`` and ``delays`` are the same two lists at every call: a record's
        metadata, which holds this table once per edge and again in the scenario,
        shares them (and writes them once) instead of copying a long table each time.
        Treat them as read-only.
        """
        times, delays = self._lists
        return _plain("table", self.nominal_value, times=times, delays=delays)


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
        """Delay of each packet [s] by inverse-CDF sampling of the truncated normal.

        One uniform draw per packet. When ``[low, high]`` holds the mean, the CDF
        is inverted directly; when the interval lies wholly on one side of the
        mean, in log space on the tail side (:func:`left_tail_quantile`), which
        stays exact however many standard deviations away the interval is (the
        plain CDF rounds to 0 or 1 beyond about 8 σ).
        """
        from scipy.special import ndtr, ndtri

        alpha = (self.low - self.mean) / self.std
        beta = (self.high - self.mean) / self.std
        if alpha <= 0.0 <= beta:
            u = rng.uniform(ndtr(alpha), ndtr(beta), np.shape(t_sent))
            return np.clip(self.mean + self.std * ndtri(u), self.low, self.high)
        v = rng.random(np.shape(t_sent))  # the same stream use as rng.uniform
        if beta < 0.0:
            z = left_tail_quantile(alpha, beta, v)
        else:  # the right tail, mirrored onto the left one
            z = -left_tail_quantile(-beta, -alpha, 1.0 - v)
        return np.clip(self.mean + self.std * z, self.low, self.high)

    def to_dict(self) -> dict:
        """Plain form, as written in a scenario."""
        return _plain(
            "normal", self.nominal_value, mean=self.mean, std=self.std, low=self.low, high=self.high
        )


def left_tail_quantile(alpha: float, beta: float, v: np.ndarray) -> np.ndarray:
    """Quantile ``v`` of the standard normal truncated to ``[alpha, beta]``, ``beta <= 0``.

    Computed from the log-CDF (``log_ndtr``, ``ndtri_exp``), anchored at ``beta``:
    ``u = Φ(β) (1 - (1 - Φ(α)/Φ(β)) (1 - v))``, exact in relative terms even where
    ``Φ`` underflows (``beta`` 40 σ below the mean).

    Args:
        alpha, beta: The standardized bounds, ``alpha <= beta <= 0``.
        v: Uniform draws in ``[0, 1]``, any shape; ``v = 0`` gives ``alpha``.

    Returns:
        The truncated standard normal quantiles, shape of ``v``.
    """
    from scipy.special import log_ndtr, ndtri_exp

    la, lb = log_ndtr(alpha), log_ndtr(beta)
    return ndtri_exp(lb + np.log1p(np.expm1(la - lb) * (1.0 - v)))


DelayModel = ConstantDelay | SineDelay | TableDelay | UniformDelay | NormalDelay | TraceDelay
"""Any delay model."""


def _plain(kind: str, nominal: float | None, **fields) -> dict:
    """A delay model's plain form: ``kind``, its fields in order, and ``nominal`` if set."""
    out = {"kind": kind, **fields}
    if nominal is not None:
        out["nominal"] = nominal
    return out
