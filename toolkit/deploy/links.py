"""Link emulation at the sender: the scenario's delay, loss and send rate on a real wire.

An :class:`EdgeSender` stands between a sender (a follower, the leader) and the
transport, one per edge. For each packet it draws a delay and a loss flag from
the edge's own models, with the simulator's seeded streams
(:func:`toolkit.channel.streams.stream`, purposes ``DELAY`` and ``LOSS``), and
holds the packet until ``send_time + delay`` (:meth:`EdgeSender.due` hands it over
then) or drops it, recording its send time.

**The same draws as the simulator.** The simulator numbers an edge's packets by
send slot: packet ``k`` is sent at step ``k * send_every`` (step ``step`` [s]),
from a first slot before ``t = 0`` (:func:`toolkit.channel.packets.packet_range`),
and draws them in that order, in chunks. The sender does the same: a packet
submitted at ``send_time`` takes slot ``k = floor(send_time / (step * send_every))``
and that slot's draws (slots nobody sends on are drawn and left unused), so a
deployment sending at the simulator's send steps sees the simulator's delays and
losses, packet by packet. A bursty (Gilbert-Elliott) loss draws its chain from a
count of packets fixed in advance; give the run's ``n_steps`` to match the
simulator's draws exactly (the statistics are the same without).

**The send rate.** At most one packet per slot is sent: a packet submitted in the
slot of the previous one is not sent (counted in :attr:`EdgeSender.skipped`), as
the simulator sends only every ``send_every`` steps.

``channel=None`` is the raw network (``--raw-network``): every packet goes at once.
A traced delay (``kind = "trace"``) replays a measured run inside the simulator and
cannot be emulated: it is refused.
"""

from __future__ import annotations

import heapq
import math
import threading

import numpy as np

from toolkit.channel.packets import CHUNK, packet_range
from toolkit.channel.spec import EdgeChannel
from toolkit.channel.streams import DELAY, LOSS, stream
from toolkit.channel.trace import TraceDelay
from toolkit.errors import DeployError

__all__ = ["SLOT_TOL", "EdgeSender"]

SLOT_TOL = 1e-6
"""A send time this close below a slot boundary [slots] is taken to be on it (rounding)."""

_UNBOUNDED = 2**40  # packets of a loss stream drawn for a run of unknown length


class EdgeSender:
    """Holds and drops one edge's packets as its channel says, at the sender.

    Args:
        channel: The edge's channel, or ``None`` for the raw network.
        name: The edge's name, ``"source->target"`` (:func:`toolkit.channel.streams.edge_name`);
            it keys the streams.
        seed: The scenario's channel seed.
        step: The scenario's integrator step [s] (the unit of ``send_every``).
        n_steps: The run's steps (horizon / step), to draw a bursty loss exactly as
            the simulator does; ``None``: an unbounded run.
        chunk: Packets drawn at once.

    Attributes:
        dropped: Send times [s] of the packets the loss model dropped, in order.
        sent: Packets accepted for delivery (held or handed over).
        skipped: Packets submitted in the slot of the previous one, not sent.

    Raises:
        DeployError: the channel's delay is a trace.
    """

    def __init__(
        self,
        channel: EdgeChannel | None,
        name: str,
        seed: int,
        step: float,
        n_steps: int | None = None,
        chunk: int = CHUNK,
    ) -> None:
        if channel is not None and isinstance(channel.delay, TraceDelay):
            raise DeployError(
                f"edge {name}: a trace delay replays a measured run in the simulator and "
                "cannot be emulated on a real link; give it a delay model (constant, "
                "uniform, normal, sine, table) or deploy with --raw-network"
            )
        if not (math.isfinite(step) and step > 0):
            raise DeployError(f"edge {name}: the step must be a positive time [s], got {step}")
        self.channel, self.name, self.seed, self.step = channel, name, int(seed), float(step)
        self.chunk = max(int(chunk), 1)
        self.dropped: list[float] = []
        self.sent = 0
        self.skipped = 0
        self.taken = 0  # drops handed out by take_dropped
        self.queue: list[tuple[float, int, bytes]] = []  # (delivery, order, payload)
        self.lock = threading.Lock()
        self.last_slot: int | None = None
        if channel is not None:
            self.slot = step * channel.send_every  # [s]
            self.first, last = packet_range(channel, step, n_steps if n_steps else 0)
            count = last - self.first + 1 if n_steps else _UNBOUNDED
            self.delay_rng = stream(self.seed, name, DELAY)
            self.loss_rng = stream(self.seed, name, LOSS)
            self.losses = channel.loss.lost_chunks(count, self.loss_rng, self.chunk)
            self.drawn_first = self.first  # slot of self.delays[0]
            self.delays = np.zeros(0)
            self.lost = np.zeros(0, dtype=bool)

    def slot_of(self, send_time: float) -> int:
        """The send slot of a packet sent at ``send_time`` [s]."""
        return math.floor(send_time / self.slot + SLOT_TOL)

    def draw(self, slot: int) -> tuple[float, bool]:
        """``(delay [s], lost)`` of slot ``slot``, drawing chunks as far as it (once each).

        Slots must be asked for in increasing order (earlier chunks are let go).
        """
        if slot < self.first:
            raise DeployError(
                f"edge {self.name}: slot {slot} is before the first packet of the run "
                f"(slot {self.first}); send times must be run times [s]"
            )
        while slot >= self.drawn_first + self.delays.size:
            self.drawn_first += self.delays.size
            c = self.chunk
            sent = np.arange(self.drawn_first, self.drawn_first + c, dtype=np.int64)
            sent *= self.channel.send_every
            self.delays = np.asarray(self.channel.delay.sample(sent * self.step, self.delay_rng))
            lost = next(self.losses, None)
            if lost is None or lost.size < c:  # the run outlived n_steps: keep drawing
                self.losses = self.channel.loss.lost_chunks(_UNBOUNDED, self.loss_rng, c)
                rest = next(self.losses)[: c - (0 if lost is None else lost.size)]
                lost = rest if lost is None else np.concatenate([lost, rest])
            self.lost = lost
        i = slot - self.drawn_first
        return float(self.delays[i]), bool(self.lost[i])

    def submit(self, send_time: float, payload: bytes) -> float | None:
        """Hand a packet sent at ``send_time`` (run time [s]) to the link.

        Returns:
            Its delivery time [s] (when :meth:`due` hands it over), or ``None`` when it
            is dropped (recorded in :attr:`dropped`) or not sent (a second packet in
            one send slot, counted in :attr:`skipped`).
        """
        with self.lock:
            if self.channel is None:
                heapq.heappush(self.queue, (send_time, self.sent, payload))
                self.sent += 1
                return send_time
            slot = self.slot_of(send_time)
            if self.last_slot is not None and slot <= self.last_slot:
                self.skipped += 1
                return None
            self.last_slot = slot
            delay, lost = self.draw(slot)
            if lost:
                self.dropped.append(send_time)
                return None
            deliver = send_time + delay
            heapq.heappush(self.queue, (deliver, self.sent, payload))
            self.sent += 1
            return deliver

    def due(self, now: float) -> list[bytes]:
        """The packets whose delivery time has come by ``now`` (run time [s]), in
        delivery order; they leave the queue."""
        out = []
        with self.lock:
            while self.queue and self.queue[0][0] <= now:
                out.append(heapq.heappop(self.queue)[2])
        return out

    @property
    def next_due(self) -> float | None:
        """The delivery time [s] of the next packet held, or ``None`` if none is."""
        with self.lock:
            return self.queue[0][0] if self.queue else None

    @property
    def pending(self) -> int:
        """Packets held, not yet due."""
        return len(self.queue)

    def take_dropped(self) -> list[float]:
        """The send times [s] of the packets dropped since the last call (for the link log)."""
        with self.lock:
            new = self.dropped[self.taken :]
            self.taken = len(self.dropped)
        return new
