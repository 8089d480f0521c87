"""The channel of every edge: its delay model, loss model and send schedule.

:class:`EdgeChannel` is one edge's channel, :class:`ChannelSpec` every edge's and
the seed of their draws. A scenario writes them in ``[graph]``; reading and
checking those fields is :mod:`toolkit.scenario.channel`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from toolkit.channel.delay import ConstantDelay, DelayModel
from toolkit.channel.loss import LossModel, NoLoss

DEFAULT_SEED = 0
"""Seed of the channel draws when a scenario gives none."""


@dataclass(frozen=True)
class EdgeChannel:
    """The channel of one edge.

    Attributes:
        delay: Delay model (its ``nominal`` is the edge's ``T``).
        loss: Loss model.
        send_every: A packet every this many integrator steps.
    """

    delay: DelayModel = field(default_factory=lambda: ConstantDelay(0.0))
    loss: LossModel = field(default_factory=NoLoss)
    send_every: int = 1

    @property
    def ideal(self) -> bool:
        """Constant delay, no loss, a packet every step: today's continuous channel."""
        return (
            isinstance(self.delay, ConstantDelay)
            and isinstance(self.loss, NoLoss)
            and (self.send_every == 1)
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain form: ``delay`` always, the others when not the default."""
        out: dict[str, Any] = {"delay": self.delay.to_dict()}
        if not isinstance(self.loss, NoLoss):
            out["loss"] = self.loss.to_dict()
        if self.send_every != 1:
            out["send_every"] = self.send_every
        return out


@dataclass(frozen=True)
class ChannelSpec:
    """Every edge's channel and the seed of their draws.

    Attributes:
        seed: Root seed of the delay and loss streams (:mod:`toolkit.channel.streams`).
        edges: ``(source, target) -> EdgeChannel`` as a tuple of pairs, in edge order.
    """

    seed: int = DEFAULT_SEED
    edges: tuple[tuple[tuple[str, str], EdgeChannel], ...] = field(default=())

    @property
    def ideal(self) -> bool:
        """Every edge ideal: the run takes today's interpolating channel."""
        return all(ch.ideal for _, ch in self.edges)

    def of(self, source: str, target: str) -> EdgeChannel:
        """The channel of edge ``source -> target`` (ideal zero-delay if not listed)."""
        for key, ch in self.edges:
            if key == (source, target):
                return ch
        return EdgeChannel()

    def describe(self) -> dict[str, Any]:
        """Plain form for a record's meta."""
        return {
            "seed": self.seed,
            "ideal": self.ideal,
            "edges": [{"from": s, "to": t, **ch.to_dict()} for (s, t), ch in self.edges],
        }
