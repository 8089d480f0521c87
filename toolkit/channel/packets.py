"""Timestamped packets on every delayed edge, held by their receivers, advanced by their age.

Each sender broadcasts its estimate ``(eta, eta', eta'', eta''')`` at its send
steps (the leader sends ``S^k v``). Every packet carries its send time ``t_s``.
Its delay and whether it is lost are drawn from the edge's seeded streams, in
chunks as the run reaches them (:class:`LazyEdgeStore`: the same draws as
drawing every packet at once, :func:`edge_store`); the receiver holds the
newest packet by send time among those arrived (the last one received while
later ones are lost), :mod:`toolkit.channel.store`. Before any arrives, a follower's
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

Memory: an edge keeps only the packets that can still be held (those sent within
its delay bound of the block being read, and of those the ones not overtaken);
every follower's estimates are kept in one ring of :class:`PacketHistory`
spanning the longest delay bound (not the longest hold), and a packet held longer
(a loss burst, a slow send rate) is kept per edge. The links of a switching
schedule share the edge stores and the ring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolkit.channel.spec import ChannelSpec, EdgeChannel
from toolkit.channel.store import ARRIVAL_TOL, ReceiverStore
from toolkit.channel.streams import DELAY, LOSS, edge_name, stream
from toolkit.channel.trace import TraceDelay

CHUNK = 4096
"""Packets of one edge drawn at once."""

MODES = ("none", "nominal", "age")
"""How a receiver advances a held packet."""


def packet_range(ch: EdgeChannel, step: float, n_steps: int) -> tuple[int, int]:
    """Indices ``(first, last)`` of an edge's packets (packet ``k`` is sent at step
    ``k * send_every``): from far enough before ``t = 0`` that one has arrived by then,
    to the last that can arrive within the horizon. A traced edge's packets are its
    trace's, ``(0, count - 1)``."""
    if isinstance(ch.delay, TraceDelay):
        return 0, ch.delay.count - 1
    every = ch.send_every
    lo, hi = (b / step for b in ch.delay.bounds)
    first = -(math.ceil(hi / every) + 1)
    return first, max(math.floor((n_steps - lo) / every), first)  # later ones arrive after


def edge_store(ch: EdgeChannel, name: str, seed: int, step: float, n_steps: int) -> ReceiverStore:
    """Draw every packet of one edge over the horizon at once and build its receiver (the
    reference :class:`LazyEdgeStore` is checked against; a run draws lazily).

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
    if isinstance(ch.delay, TraceDelay):  # the traced packets, as they were
        tr = ch.delay
        return ReceiverStore(tr.sent, tr.arrival, tr.lost, initial=trace_initial(tr))
    every = ch.send_every
    first, last = packet_range(ch, step, n_steps)
    sent = np.arange(first, last + 1, dtype=np.int64) * every
    delay = ch.delay.sample(sent * step, stream(seed, name, DELAY))
    lost = ch.loss.lost(sent.size, stream(seed, name, LOSS))
    return ReceiverStore(sent, sent + delay / step, lost, initial=int(sent[0]) - every)


def trace_initial(trace: TraceDelay) -> int:
    """Send step of the packet a traced edge holds before any arrives: one step before
    its first packet (before ``t = 0`` in any case)."""
    return min(int(trace.sent[0]) if trace.count else 0, 0) - 1


class LazyEdgeStore:
    """The receiver of one edge, drawing its packets in chunks as reads reach them.

    The same draws as :func:`edge_store` (the same streams consumed in the same order),
    so the same packet is held at every time; but it keeps only what a later read can
    still use. Reads are expected at non-decreasing times (a run's blocks): a packet
    arrived by the earliest time of the last read is folded into one ``base`` packet
    (the newest of them), a packet overtaken by one arriving no later is dropped, and a
    packet arriving after the horizon is never kept. A read earlier than that starts
    the draws over (correct, only slower). A traced edge
    (:class:`~toolkit.channel.trace.TraceDelay`) reads its packets from the trace in
    the same chunks instead of drawing them.

    Args:
        ch: The edge's channel.
        name: The edge's name (keys its streams).
        seed: The scenario's channel seed.
        step: Integrator step [s].
        n_steps: Steps of the run (reads lie in ``[0, n_steps]``).
        chunk: Packets drawn at once (default :data:`CHUNK`).
    """

    def __init__(
        self,
        ch: EdgeChannel,
        name: str,
        seed: int,
        step: float,
        n_steps: int,
        chunk: int | None = None,
    ) -> None:
        self.ch, self.name, self.seed, self.step = ch, name, seed, step
        self.chunk = int(CHUNK if chunk is None else chunk)
        self.every = ch.send_every
        self.first, self.last = packet_range(ch, step, n_steps)
        self.trace = ch.delay if isinstance(ch.delay, TraceDelay) else None
        if self.trace is None:
            self.initial = self.first * self.every - self.every
        else:
            self.initial = trace_initial(self.trace)
        self.lo = ch.delay.bounds[0] / step  # [steps]
        self.limit = n_steps + 2.0  # a packet arriving later is never read
        self.restart(0.0)

    def restart(self, floor: float) -> None:
        """Start the draws over, for reads at ``floor`` [steps] or later."""
        count = self.last - self.first + 1
        if self.trace is None:
            self.delay_rng = stream(self.seed, self.name, DELAY)
            self.losses = self.ch.loss.lost_chunks(
                count, stream(self.seed, self.name, LOSS), self.chunk
            )
        self.next = self.first  # next packet index to draw
        self.floor = float(floor)
        self.base = self.initial  # newest packet arrived by the floor
        self.arrival = np.zeros(0)  # kept packets, by arrival; their send steps increase
        self.newest = np.zeros(0, dtype=np.int64)

    @property
    def kept(self) -> int:
        """Packets kept now (beyond the base)."""
        return int(self.arrival.size)

    def _draw_through(self, u_max: float) -> None:
        """Draw every packet that can arrive by ``u_max`` [steps]."""
        need = u_max + 2.0 - self.lo  # a packet sent later arrives after u_max
        while self.next <= self.last and self._send_step(self.next) <= need:
            c = min(self.chunk, self.last - self.next + 1)
            sent, arrival, lost = self._packets(self.next, c)
            keep = ~lost & (arrival <= self.limit)
            self._merge(sent[keep], arrival[keep])
            self.next += c

    def _send_step(self, k: int) -> int:
        """Send step of packet ``k``."""
        return int(self.trace.sent[k]) if self.trace is not None else k * self.every

    def _packets(self, k0: int, c: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(sent, arrival, lost)`` of packets ``k0 .. k0 + c - 1``: drawn, or traced."""
        if self.trace is not None:
            tr = self.trace
            return tr.sent[k0 : k0 + c], tr.arrival[k0 : k0 + c], tr.lost[k0 : k0 + c]
        sent = np.arange(k0, k0 + c, dtype=np.int64) * self.every
        delay = self.ch.delay.sample(sent * self.step, self.delay_rng)
        return sent, sent + delay / self.step, next(self.losses)

    def _merge(self, sent: np.ndarray, arrival: np.ndarray) -> None:
        """Add packets (sent after every kept one) and keep the staircase above the floor."""
        arr = np.concatenate([self.arrival, arrival])
        snt = np.concatenate([self.newest, sent])
        order = np.argsort(arr, kind="stable")
        arr, snt = arr[order], snt[order]
        run = np.maximum.accumulate(np.concatenate([[self.base], snt]))
        new = run[1:] > run[:-1]  # not overtaken by a packet arriving no later
        folded = np.searchsorted(arr, self.floor, "right")  # arrived by the floor
        if folded:
            self.base = int(run[folded])
        new[:folded] = False
        self.arrival, self.newest = arr[new], run[1:][new]

    def release(self, floor: float) -> None:
        """No read will come before ``floor`` [steps]: fold the packets arrived by then."""
        if floor > self.floor:
            self.floor = float(floor)
            folded = int(np.searchsorted(self.arrival, self.floor, "right"))
            if folded:  # kept packets are sorted by arrival, their send steps increasing
                self.base = int(self.newest[folded - 1])
                self.arrival, self.newest = self.arrival[folded:], self.newest[folded:]

    def held(self, u: np.ndarray) -> np.ndarray:
        """Send step of the packet held at each time ``u`` [steps]; then releases the
        packets arrived by ``min(u)``. Shape as ``u``."""
        u = np.asarray(u, dtype=float)
        if u.size == 0:
            return np.zeros(u.shape, dtype=np.int64)
        first = float(u.min())
        if first < self.floor:
            self.restart(first)
        self._draw_through(float(u.max()))
        idx = np.searchsorted(self.arrival, u + ARRIVAL_TOL, "right") - 1
        out = np.full(u.shape, self.base, dtype=np.int64)
        got = idx >= 0
        out[got] = self.newest[idx[got]]
        self.release(first)
        return out


class PacketHistory:
    """Every follower's estimates at the recent steps, shared by the links of a run.

    A ring of ``size`` steps of ``(n, 4, m)`` estimates, and per follower edge the packet
    it holds once that has left the ring (a hold longer than the ring: a loss burst or a
    slow send rate). Updated once per push; the edge stores are shared too, one per edge.

    Args:
        eta0: Initial estimates (the history before ``t = 0``). Shape (n, m).
        size: Steps the ring holds; longer than the longest follower-edge delay bound
            plus a block.
    """

    def __init__(self, eta0: np.ndarray, size: int) -> None:
        eta0 = np.asarray(eta0, dtype=float)
        n, m = eta0.shape
        self.size = int(size)
        self.ring = np.zeros((self.size, n, 4, m))
        self.initial = np.zeros((n, 4, m))
        self.initial[:, 0] = eta0
        self.stores: dict[str, LazyEdgeStore] = {}
        self.sources: dict[str, int] = {}  # follower edges: their sending follower
        self.held_k: dict[str, int] = {}
        self.held_value: dict[str, np.ndarray] = {}
        self.pushed = (0, -1)  # steps of the last push

    def store(self, ch: EdgeChannel, name: str, seed: int, step: float, n_steps: int):
        """The one :class:`LazyEdgeStore` of edge ``name``."""
        if name not in self.stores:
            self.stores[name] = LazyEdgeStore(ch, name, seed, step, n_steps)
        return self.stores[name]

    def follow(self, name: str, source: int) -> None:
        """Keep the packet follower edge ``name`` (from follower ``source``) holds."""
        self.sources[name] = int(source)
        self.held_k.setdefault(name, np.iinfo(np.int64).min)
        self.held_value.setdefault(name, self.initial[source].copy())

    def push_many(self, k0: int, packets: np.ndarray) -> None:
        """Store every follower's estimate at steps ``k0, k0 + 1, ...``. Shape (B, n, 4, m).

        Then each follower edge keeps the packet it holds at the last step pushed (where
        the next block starts) while that is still in the ring. A push repeating the last
        one's steps (another link pushing the same estimates) does nothing.
        """
        last = k0 + packets.shape[0] - 1
        if (k0, last) == self.pushed:
            return
        idx = (k0 + np.arange(packets.shape[0])) % self.size
        self.ring[idx] = packets
        self.pushed = (k0, last)
        for name, src in self.sources.items():
            k = int(self.stores[name].held(np.array([float(last)]))[0])
            if k >= 0 and k != self.held_k[name] and k > last - self.size:
                self.held_k[name] = k
                self.held_value[name] = self.ring[k % self.size, src].copy()

    def value(self, name: str, src: int, k: np.ndarray) -> np.ndarray:
        """Follower ``src``'s packets sent at steps ``k`` as edge ``name`` reads them.
        Shape (S, 4, m)."""
        out = self.ring[k % self.size, src]
        kept = k == self.held_k.get(name, np.iinfo(np.int64).min)
        if kept.any():
            out[kept] = self.held_value[name]
        before = k < 0
        if before.any():
            out[before] = self.initial[src]
        return out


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


def ring_steps(
    spec: ChannelSpec, edges: list[tuple[str, str]], step: float, n_steps: int, block: int
) -> int:
    """Steps of the :class:`PacketHistory` ring: the longest delay bound of the follower
    ``edges`` (``(source, target)`` pairs), at most the horizon, plus two blocks."""
    hi = max((spec.of(a, b).delay.bounds[1] for a, b in edges), default=0.0) / step
    return min(math.ceil(hi), n_steps) + 2 * int(block) + 4


class PacketChannel:
    """Per-edge packet inputs of the observers, block by block.

    Args:
        spec: Every edge's channel and the seed.
        edges: The observer's edges (senders, receivers, follower names).
        S: Leader matrix. Shape (m, m).
        v0: Leader state at ``t = 0``. Shape (m,).
        eta0: Initial estimates. Shape (n, m).
        timing: Step, horizon, block length and the receivers' advance mode.
        history: The estimates' history and edge stores shared with the other links of
            the run (:class:`PacketHistory`); default one of this channel's own, its ring
            sized by :func:`ring_steps`.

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
        history: PacketHistory | None = None,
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
        pairs = [(names[j], names[i]) for j, i in zip(f_source, f_target, strict=True)]
        if history is None:
            history = PacketHistory(eta0, ring_steps(spec, pairs, step, n_steps, timing.block))
        self.history = history
        f_ch = [spec.of(a, b) for a, b in pairs]
        l_ch = [spec.of("leader", names[i]) for i in edges.l_target]
        self.f_names = [edge_name(a, b) for a, b in pairs]
        self.f_stores = [
            history.store(c, name, spec.seed, step, n_steps)
            for c, name in zip(f_ch, self.f_names, strict=True)
        ]
        for name, j in zip(self.f_names, self.f_source, strict=True):
            history.follow(name, j)
        # leader edges with zero delay are ideal links: they deliver v(t) itself
        self.l_stores = [
            None
            if c.delay.bounds[1] == 0.0
            else history.store(c, edge_name("leader", names[i]), spec.seed, step, n_steps)
            for c, i in zip(l_ch, edges.l_target, strict=True)
        ]
        self.min_delay = min((c.delay.bounds[0] for c in f_ch), default=math.inf)
        nominal = [c.delay.nominal for c in f_ch], [c.delay.nominal for c in l_ch]
        self._nominal_f = self._transitions(np.array(nominal[0]))
        self._nominal_l = self._transitions(np.array(nominal[1]))

    @property
    def size(self) -> int:
        """Steps the estimates' ring holds."""
        return self.history.size

    @property
    def ring(self) -> np.ndarray:
        """The estimates' ring. Shape (size, n, 4, m)."""
        return self.history.ring

    @property
    def initial(self) -> np.ndarray:
        """Every follower's packet before ``t = 0``. Shape (n, 4, m)."""
        return self.history.initial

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
        self.history.push_many(k0, packets)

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
            val = self.history.value(self.f_names[e], self.f_source[e], k)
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
