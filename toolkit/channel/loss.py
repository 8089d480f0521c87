"""Packet-loss models of one edge: which packets never arrive, drawn per packet.

* :class:`NoLoss` — every packet arrives;
* :class:`BernoulliLoss` — each packet is lost independently with probability ``p``;
* :class:`GilbertElliott` — bursts: a two-state Markov chain (good, bad) steps
  once per packet, ``good -> bad`` with probability ``p_gb`` and ``bad -> good``
  with ``p_bg``; a packet is lost with ``loss_good`` in the good state and
  ``loss_bad`` in the bad one. The chain starts in its stationary distribution.

The receiver holds the last packet it received (:mod:`toolkit.channel.store`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NoLoss:
    """Every packet arrives."""

    random = False

    @property
    def rate(self) -> float:
        """Long-run fraction of packets lost."""
        return 0.0

    def lost(self, count: int, rng: np.random.Generator | None = None) -> np.ndarray:
        """Lost flags of ``count`` consecutive packets. Shape (count,)."""
        return np.zeros(count, dtype=bool)

    def to_dict(self) -> dict:
        """Plain form, as written in a scenario."""
        return {"kind": "none"}


@dataclass(frozen=True)
class BernoulliLoss:
    """Each packet lost independently with probability ``p`` in ``[0, 1)``."""

    p: float

    random = True

    @property
    def rate(self) -> float:
        """Long-run fraction of packets lost."""
        return self.p

    def lost(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """Lost flags of ``count`` consecutive packets. Shape (count,)."""
        return rng.random(count) < self.p

    def to_dict(self) -> dict:
        """Plain form, as written in a scenario."""
        return {"kind": "bernoulli", "p": self.p}


@dataclass(frozen=True)
class GilbertElliott:
    """Bursty loss: a good/bad Markov chain stepping once per packet.

    Attributes:
        p_gb: Probability of going from good to bad at a packet, in ``[0, 1]``.
        p_bg: Probability of going from bad to good, in ``(0, 1]``.
        loss_good: Loss probability in the good state, in ``[0, 1)``.
        loss_bad: Loss probability in the bad state, in ``[0, 1]``.
    """

    p_gb: float
    p_bg: float
    loss_good: float = 0.0
    loss_bad: float = 1.0

    random = True

    @property
    def bad_fraction(self) -> float:
        """Stationary probability of the bad state."""
        return self.p_gb / (self.p_gb + self.p_bg)

    @property
    def rate(self) -> float:
        """Long-run fraction of packets lost."""
        b = self.bad_fraction
        return (1.0 - b) * self.loss_good + b * self.loss_bad

    def lost(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """Lost flags of ``count`` consecutive packets. Shape (count,)."""
        u_state = rng.random(count)
        u_loss = rng.random(count)
        bad = np.empty(count, dtype=bool)
        state = bool(count) and u_state[0] < self.bad_fraction
        for k in range(count):
            if k:
                state = u_state[k] >= self.p_bg if state else u_state[k] < self.p_gb
            bad[k] = state
        return u_loss < np.where(bad, self.loss_bad, self.loss_good)

    def to_dict(self) -> dict:
        """Plain form, as written in a scenario."""
        return {
            "kind": "gilbert",
            "p_gb": self.p_gb,
            "p_bg": self.p_bg,
            "loss_good": self.loss_good,
            "loss_bad": self.loss_bad,
        }


LossModel = NoLoss | BernoulliLoss | GilbertElliott
"""Any loss model."""
