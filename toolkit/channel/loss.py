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

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np


def chunk_sizes(count: int, chunk: int) -> Iterator[int]:
    """Sizes of the consecutive chunks of ``count`` packets, ``chunk`` at most each."""
    for start in range(0, count, chunk):
        yield min(chunk, count - start)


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

    def lost_chunks(self, count: int, rng=None, chunk: int = 4096) -> Iterator[np.ndarray]:
        """The flags of :meth:`lost`, ``chunk`` packets at a time (the same flags)."""
        for c in chunk_sizes(count, chunk):
            yield np.zeros(c, dtype=bool)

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

    def lost_chunks(
        self, count: int, rng: np.random.Generator, chunk: int = 4096
    ) -> Iterator[np.ndarray]:
        """The flags of :meth:`lost`, ``chunk`` packets at a time: the same draws, in order."""
        for c in chunk_sizes(count, chunk):
            yield rng.random(c) < self.p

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

    def lost_chunks(
        self, count: int, rng: np.random.Generator, chunk: int = 4096
    ) -> Iterator[np.ndarray]:
        """The flags of :meth:`lost`, ``chunk`` packets at a time, from the same draws.

        :meth:`lost` draws ``count`` state uniforms, then ``count`` loss uniforms: the
        loss uniforms come from a copy of the stream advanced past the state ones (one
        64-bit output per double), and the chain's state carries over between chunks.
        """
        bits = type(rng.bit_generator)()
        bits.state = rng.bit_generator.state
        loss_rng = np.random.Generator(bits.advance(count))
        p_gb, p_bg, start = self.p_gb, self.p_bg, self.bad_fraction
        state = None
        for c in chunk_sizes(count, chunk):
            u_state, u_loss = rng.random(c).tolist(), loss_rng.random(c)
            bad = []
            for u in u_state:  # Python floats: the same comparisons, faster
                state = (u < start) if state is None else (u >= p_bg if state else u < p_gb)
                bad.append(state)
            yield u_loss < np.where(np.array(bad, dtype=bool), self.loss_bad, self.loss_good)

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
