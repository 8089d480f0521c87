"""Networks as they are: delay models, packet loss, send schedules, timestamped packets.

One concept per module:

* :mod:`~toolkit.channel.delay` — constant, sinusoidal, tabulated or random delays;
* :mod:`~toolkit.channel.loss` — Bernoulli or Gilbert–Elliott packet loss;
* :mod:`~toolkit.channel.streams` — seeded random streams per edge and purpose;
* :mod:`~toolkit.channel.store` — the receiver: newest packet by send time;
* :mod:`~toolkit.channel.spec` — every edge's channel and the seed of their draws
  (the scenario's fields are read by :mod:`toolkit.scenario.channel`);
* :mod:`~toolkit.channel.trace` — measured packet timing replayed (``kind = "trace"``);
* :mod:`~toolkit.channel.packets` — per-edge packet inputs of the observers,
  advanced by nothing, by ``e^{S T}`` or by their age ``e^{S (t - t_s)}``.

With an ideal channel everywhere (constant delay, no loss, a packet every step)
and no age-based compensation, the run keeps the interpolating
:class:`toolkit.sim.delay_line.DelayLine`, bit for bit as before.

The names in ``__all__`` are importable from :mod:`toolkit.channel` itself.
"""

from __future__ import annotations

from toolkit.channel.delay import (
    RATE_LIMIT,
    ConstantDelay,
    DelayModel,
    NormalDelay,
    SineDelay,
    TableDelay,
    UniformDelay,
)
from toolkit.channel.loss import BernoulliLoss, GilbertElliott, LossModel, NoLoss
from toolkit.channel.packets import MODES, LazyEdgeStore, PacketChannel, PacketHistory, edge_store
from toolkit.channel.spec import DEFAULT_SEED, ChannelSpec, EdgeChannel
from toolkit.channel.store import ARRIVAL_TOL, ReceiverStore
from toolkit.channel.streams import DELAY, LOSS, SENSOR, SENSOR_RATE, edge_name, name_key, stream
from toolkit.channel.trace import TraceDelay

__all__ = [
    "ARRIVAL_TOL",
    "DEFAULT_SEED",
    "DELAY",
    "LOSS",
    "MODES",
    "RATE_LIMIT",
    "SENSOR",
    "SENSOR_RATE",
    "BernoulliLoss",
    "ChannelSpec",
    "ConstantDelay",
    "DelayModel",
    "EdgeChannel",
    "GilbertElliott",
    "LazyEdgeStore",
    "LossModel",
    "NoLoss",
    "NormalDelay",
    "PacketChannel",
    "PacketHistory",
    "ReceiverStore",
    "SineDelay",
    "TableDelay",
    "TraceDelay",
    "UniformDelay",
    "edge_name",
    "edge_store",
    "name_key",
    "stream",
]
