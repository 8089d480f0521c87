"""Timestamped packets on every delayed edge, held by their receivers, advanced by their age.

Each sender broadcasts its estimate ``(eta, eta', eta'', eta''')`` at its send
steps (the leader sends ``S^k v``). Every packet carries its send time ``t_s``.
Its delay and whether it is lost are drawn up front from the edge's seeded
streams; a :class:`~toolkit.channel.store.ReceiverStore` says which packet a
receiver holds at any time (the newest by send time among those arrived; the
last one received while later ones are lost). Before any arrives, a follower's
receiver holds the sender's initial estimate with zero derivatives, and a
leader edge a packet of the leader's (known) past.

On use the receiver advances the held packet::

    "none":    P = eta_j(t_s)                  (held as is)
    "nominal": P = e^{S T} eta_j(t_s)          (T the edge's nominal delay)
    "age":     P = e^{S (t - t_s)} eta_j(t_s)  (the packet's true age)

For the leader ``e^{S (t - t_s)} v(t_s) = v(t)`` exactly, under any delay,
jitter, loss or send rate; a follower's packet carries only the sender's own
decaying estimation error.

``e^{S age}`` is evaluated through the eigen-decomposition of ``S`` (simple
eigenvalues, Assumption 3), for every stage and edge of a block at once.
The shortest delay of the follower edges bounds the observer block (every
packet a block reads was sent before it starts), so the block structure of
:mod:`toolkit.sim.loop` is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolkit.channel.spec import ChannelSpec, EdgeChannel
from toolkit.channel.store import ReceiverStore
from toolkit.channel.streams import DELAY, LOSS, edge_name, stream

MODES = ("none", "nominal", "age")
"""How a receiver advances a held packet."""


def edge_store(ch: EdgeChannel, name: str, seed: int, step: float, n_steps: int) -> ReceiverStore:
    """Draw every packet of one edge over the horizon and build its receiver.

    Packets are sent at multiples of ``ch.send_every`` steps, from far enough
    before ``t = 0`` that one has arrived by then (their values are the initial
    history), to the last that can arrive within the horizon: ``(T + hi - lo) / period``
    packets, however long the delay itself.

    Args:
        ch: The edge's channel.
        name: The edge's name (keys its streams).
        seed: The scenario's channel seed.
        step: Integrator step [s].
        n_steps: Steps of the run.
    """
    every = ch.send_every
    lo, hi = (b / step for b in ch.delay.bounds)
    first = -(math.ceil(hi / every) + 1)
    last = max(math.floor((n_steps - lo) / every), first)  # later ones arrive after the end
    sent = np.arange(first, last + 1, dtype=np.int64) * every
    delay = ch.delay.sample(sent * step, stream(seed, name, DELAY))
    lost = ch.loss.lost(sent.size, stream(seed, name, LOSS))
    return ReceiverStore(sent, sent + delay / step, lost, initial=int(sent[0]) - every)


@dataclass(frozen=True, eq=False)
class PacketEdges:
    """The observer edges a :class:`PacketChannel` carries packets on.

    Attributes:
        names: Follower names, in team order. Length n.
        f_source: Sending follower of each delayed follower edge. Shape (E_f,).
        f_target: Receiving follower of each. Shape (E_f,).
        l_target: Receiving follower of each leader edge. Shape (E_l,).
    """

    names: list[str]
    f_source: np.ndarray
    f_target: np.ndarray
    l_target: np.ndarray


@dataclass(frozen=True)
class PacketTiming:
    """How a :class:`PacketChannel` is read over the run.

    Attributes:
        step: Integrator step ``h`` [s].
        n_steps: Steps of the run.
        block: Most steps per observer block.
        mode: How a receiver advances a held packet: ``"none"``, ``"nominal"`` or
            ``"age"`` (see the module docstring).
    """

    step: float
    n_steps: int
    block: int = 1
    mode: str = "none"


class PacketChannel:
    """Per-edge packet inputs of the observers, block by block.

    Args:
        spec: Every edge's channel and the seed.
        edges: The observer's edges (senders, receivers, follower names).
        S: Leader matrix. Shape (m, m).
        v0: Leader state at ``t = 0``. Shape (m,).
        eta0: Initial estimates. Shape (n, m).
        timing: Step, horizon, block length and the receivers' advance mode.

    Raises:
        ValueError: for an unknown ``timing.mode``.
    """

    def __init__(
        self,
        spec: ChannelSpec,
        edges: PacketEdges,
        S: np.ndarray,
        v0: np.ndarray,
        eta0: np.ndarray,
        timing: PacketTiming,
    ) -> None:
        mode, step, n_steps = timing.mode, timing.step, timing.n_steps
        names, f_source, f_target = edges.names, edges.f_source, edges.f_target
        if mode not in MODES:
            raise ValueError(f"PacketChannel: mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        self.S = np.asarray(S, dtype=float)
        self.v0 = np.asarray(v0, dtype=float)
        self.h = step
        m = self.S.shape[0]
        self.m = m
        self.levels = 4
        lam, V = np.linalg.eig(self.S.astype(complex))
        self._eig = (V, lam, np.linalg.inv(V))
        self.S_powers = np.stack([np.linalg.matrix_power(self.S, k) for k in range(self.levels)])
        self.f_source = np.asarray(f_source, dtype=np.int64)
        f_ch = [spec.of(names[j], names[i]) for j, i in zip(f_source, f_target, strict=True)]
        l_ch = [spec.of("leader", names[i]) for i in edges.l_target]
        self.f_stores = [
            edge_store(c, edge_name(names[j], names[i]), spec.seed, step, n_steps)
            for c, j, i in zip(f_ch, f_source, f_target, strict=True)
        ]
        # leader edges with zero delay are ideal links: they deliver v(t) itself
        self.l_stores = [
            None
            if c.delay.bounds[1] == 0.0
            else edge_store(c, edge_name("leader", names[i]), spec.seed, step, n_steps)
            for c, i in zip(l_ch, edges.l_target, strict=True)
        ]
        self.min_delay = min((c.delay.bounds[0] for c in f_ch), default=math.inf)
        stores = self.f_stores + [s for s in self.l_stores if s is not None]
        self.max_age = max((s.max_age(n_steps) for s in stores), default=0.0)  # [steps]
        nominal = [c.delay.nominal for c in f_ch], [c.delay.nominal for c in l_ch]
        self._nominal_f = self._transitions(np.array(nominal[0]))
        self._nominal_l = self._transitions(np.array(nominal[1]))
        n = np.asarray(eta0).shape[0]
        # a packet sent before t = 0 is the initial history: the ring spans the horizon at most
        self.size = min(math.ceil(self.max_age), n_steps) + 2 * int(timing.block) + 4
        self.ring = np.zeros((self.size, n, self.levels, m))
        self.initial = np.zeros((n, self.levels, m))
        self.initial[:, 0] = eta0

    def _transitions(self, dt: np.ndarray) -> np.ndarray:
        """``e^{S dt}`` for each ``dt`` [s]. Shape (len(dt), m, m).

        By the eigen-decomposition ``S = V diag(lambda) V^-1`` (Assumption 3: simple
        eigenvalues), vectorised; a batched ``expm`` is a hundred times slower.
        """
        dt = np.asarray(dt, dtype=float)
        if dt.size == 0:
            return np.zeros((0, self.m, self.m))
        V, lam, Vinv = self._eig
        out = (V[None] * np.exp(np.multiply.outer(dt, lam))[:, None, :]) @ Vinv
        return out.real

    def push_many(self, k0: int, packets: np.ndarray) -> None:
        """Store every follower's estimate at steps ``k0, k0 + 1, ...``. Shape (B, n, 4, m)."""
        idx = (k0 + np.arange(packets.shape[0])) % self.size
        self.ring[idx] = packets

    def _advance(self, held: np.ndarray, u: np.ndarray, nominal: np.ndarray) -> np.ndarray:
        """The matrices a receiver advances its held packets by. Shape (S, m, m)."""
        if self.mode == "none":
            return np.broadcast_to(np.eye(self.m), (u.size, self.m, self.m))
        if self.mode == "nominal":
            return np.broadcast_to(nominal, (u.size, self.m, self.m))
        return self._transitions((u - held) * self.h)

    def held(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Send steps of the packets held at times ``u`` [steps].

        Returns:
            ``(follower, leader)``, shapes (S, E_f) and (S, E_l); a zero-delay
            leader edge holds the packet of ``u`` itself.
        """
        u = np.asarray(u, dtype=float)
        f = np.stack([s.held(u) for s in self.f_stores], axis=1) if self.f_stores else None
        lead = [u if s is None else s.held(u) for s in self.l_stores]
        f = np.zeros((u.size, 0), np.int64) if f is None else f
        ell = np.stack(lead, axis=1) if lead else np.zeros((u.size, 0))
        return f, ell

    def received(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The advanced packets every receiver uses at times ``u`` [steps].

        Every held follower packet must be stored already (see :meth:`push_many`):
        true when ``u`` lies within one block of the last pushed step.

        Args:
            u: Read times in steps, half steps apart. Shape (S,).

        Returns:
            ``(follower_packets, leader_packets)``: shapes (S, E_f, 4, m) and
            (S, E_l, 4, m), ready for
            :meth:`toolkit.control.observer.DistributedObserver.estimate_received`.
        """
        u = np.asarray(u, dtype=float)
        held_f, held_l = self.held(u)
        fpk = np.empty((u.size, held_f.shape[1], self.levels, self.m))
        for e in range(held_f.shape[1]):
            k = held_f[:, e]
            src = self.f_source[e]
            val = np.where((k < 0)[:, None, None], self.initial[src], self.ring[k % self.size, src])
            adv = self._advance(k, u, self._nominal_f[e])
            fpk[:, e] = np.einsum("sab,skb->ska", adv, val)
        lpk = np.empty((u.size, held_l.shape[1], self.levels, self.m))
        for e in range(held_l.shape[1]):
            k = held_l[:, e]
            ideal = self.l_stores[e] is None
            v_sent = np.einsum("sab,b->sa", self._transitions(k * self.h), self.v0)
            adv = (
                np.broadcast_to(np.eye(self.m), (u.size, self.m, self.m))
                if ideal
                else self._advance(k, u, self._nominal_l[e])
            )
            v_used = np.einsum("sab,sb->sa", adv, v_sent)
            lpk[:, e] = np.einsum("kab,sb->ska", self.S_powers, v_used)
        return fpk, lpk
