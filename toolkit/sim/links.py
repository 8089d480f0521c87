"""One observer and the channel that feeds it: the observer side of one topology.

A run has one :class:`ObserverLink` per edge set (one, or one per entry of a
switching topology, :mod:`toolkit.control.switching`). The history of every
follower's estimates is kept for every link (all links are pushed the same
estimates), so switching to another link finds its packets ready:

* an ideal network: the interpolating :class:`~toolkit.sim.delay_line.DelayLine`,
  and the observer advances packets by ``e^{S T}`` itself when compensating;
* otherwise the timestamped :class:`~toolkit.channel.packets.PacketChannel`,
  whose receivers hold and advance the packets. The links of a schedule share one
  :class:`~toolkit.channel.packets.PacketHistory` (:func:`packet_history`): one
  ring of estimates and one store of draws per edge, whichever links use it.
"""

from __future__ import annotations

import numpy as np

from toolkit.channel.packets import (
    PacketChannel,
    PacketEdges,
    PacketHistory,
    PacketTiming,
    ring_steps,
)
from toolkit.control.graph import CommunicationGraph
from toolkit.control.leader import Exosystem
from toolkit.control.observer import LEVELS, DistributedObserver
from toolkit.sim.delay_line import DelayLine


def packet_history(scenario, observers: list[DistributedObserver], block: int) -> PacketHistory:
    """The estimates' history the packet channels of ``observers`` share: its ring spans
    the longest delay bound of any of their follower edges."""
    names = [f.name for f in scenario.followers]
    pairs = [
        (names[j], names[i])
        for o in observers
        for j, i in zip(o.follower_edges.source, o.follower_edges.target, strict=True)
    ]
    size = ring_steps(scenario.channel, pairs, scenario.sim.step, scenario.sim.n_steps, block)
    return PacketHistory(np.array(scenario.observer.eta0, dtype=float), size)


def packet_channel(
    scenario, observer: DistributedObserver, block: int = 1, history: PacketHistory | None = None
) -> PacketChannel:
    """The timestamped-packet channel of ``observer``'s edges (:mod:`toolkit.channel.packets`).

    The leader's ``S`` and ``v0`` are those of the observer's exosystem (the team's one
    instance, :mod:`toolkit.sim.assemble`); ``history`` the one shared with the run's other
    links (:func:`packet_history`), default the channel's own.
    """
    leader = observer.leader
    edges = PacketEdges(
        [f.name for f in scenario.followers],
        observer.follower_edges.source,
        observer.follower_edges.target,
        observer.leader_edges.target,
    )
    timing = PacketTiming(scenario.sim.step, scenario.sim.n_steps, block, scenario.observer.mode)
    eta0 = np.array(scenario.observer.eta0, dtype=float)
    return PacketChannel(scenario.channel, edges, leader.S, leader.v0, eta0, timing, history)


def make_observer(
    scenario, graph: CommunicationGraph, leader: Exosystem | None = None
) -> DistributedObserver:
    """The observer of ``graph``; with timestamped packets the receivers advance them.

    Args:
        scenario: The run's scenario.
        graph: One edge set.
        leader: The leader exosystem to share (the assembled team's); default built
            from ``scenario.leader``.
    """
    comp = scenario.observer.compensate and not scenario.packet_mode
    if leader is None:
        leader = scenario.leader.exosystem()
    return DistributedObserver(graph, leader, comp)


def min_delay(scenario, observer: DistributedObserver) -> float:
    """Shortest delay any packet of ``observer``'s follower edges may see [s] (``inf``: none)."""
    if not scenario.packet_mode:
        return observer.min_delay_steps
    names = [f.name for f in scenario.followers]
    fe = observer.follower_edges
    lows = [
        scenario.channel.of(names[j], names[i]).delay.bounds[0]
        for j, i in zip(fe.source, fe.target, strict=True)
    ]
    return min(lows, default=float("inf"))


class ObserverLink:
    """An observer with its channel.

    Args:
        scenario: The run's scenario.
        observer: The observer of one edge set.
        block: Most steps per block.
        history: With timestamped packets, the history shared with the run's other links
            (:func:`packet_history`); default the link's own.
    """

    def __init__(
        self,
        scenario,
        observer: DistributedObserver,
        block: int,
        history: PacketHistory | None = None,
    ) -> None:
        self.obs = observer
        n, m = observer.n, observer.m
        eta0 = np.array(scenario.observer.eta0, dtype=float)
        self.packets = (
            packet_channel(scenario, observer, block, history) if scenario.packet_mode else None
        )
        self.channel = None
        if self.packets is None:
            init = np.zeros((n, LEVELS, m))
            init[:, 0] = eta0
            self.channel = DelayLine(
                observer.follower_edges.source,
                observer.follower_edges.delay,
                scenario.sim.step,
                init,
                block=block,
                max_steps=scenario.sim.n_steps,
            )

    def _packets_at(self, k: float, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The packets the observer uses at step ``k``, leader state ``v`` then."""
        if self.packets is not None:
            fpk, lpk = self.packets.received(np.array([float(k)]))
            return fpk[0], lpk[0]
        return self.channel.read_at(np.array([float(k)]))[0], self.obs.leader_packets(v)

    def innovation(self, k: int, eta: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``xi`` at step ``k`` for estimates ``eta`` (shape (n, m)): this observer takes over."""
        if self.packets is None and k == 0:
            return self.obs.initial_innovation(eta)
        return self.obs.innovation_from(eta, *self._packets_at(k, v))

    def estimate_at(self, k: int, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``eta^(k)`` at step ``k``. Shape (n, 4, m)."""
        return self.obs.estimate(xi, *self._packets_at(k, v))

    def estimate_block(self, xi, E_obs, v, E_leader, u: np.ndarray) -> np.ndarray:
        """``eta^(k)`` at the half steps ``u`` of a block. Shape (S, n, 4, m)."""
        if self.packets is not None:  # timestamped packets, held and advanced by receivers
            return self.obs.estimate_received(xi, E_obs, *self.packets.received(u))
        return self.obs.estimate_block(xi, E_obs, v, E_leader, self.channel.read_at(u))

    @property
    def sink(self):
        """What :meth:`push_many` stores into: the shared history with timestamped packets,
        else the link's delay line (push each distinct sink once per block)."""
        return self.packets.history if self.packets is not None else self.channel

    def push_many(self, k0: int, est: np.ndarray) -> None:
        """Store every follower's estimates at steps ``k0, k0 + 1, ...``. Shape (B, n, 4, m)."""
        if self.packets is not None:
            self.packets.push_many(k0, est)
        else:
            self.channel.push_many(k0, est)
