"""Measured packet timing replayed in the simulator: the ``trace`` delay model.

A trace is the send and delivery time of every packet of every edge, measured
elsewhere (a deployment, a network emulator). An edge whose delay is a trace
sees exactly those packets: each is sent at its traced send time and delivered
at its traced delivery time, or lost if it has none. The trace stands in for the
edge's delay, loss and send schedule together.

**Snapping.** The packet channel sends packets at integrator steps (a packet
carries the sender's estimate at a step), so each send time ``t_s`` is snapped to
the nearest step, ``k = round(t_s / h)`` (half-way rounds to even, as
:func:`numpy.rint`); the delivery time is kept as traced (``t_d / h`` steps, not
necessarily whole), so a packet's age at delivery is ``t_d - k h``. Packets sent
before ``t = 0`` are the history before the run (a follower sender's initial
estimate, the leader's past), as with every other delay model.

Packets are ordered by snapped send step (stable); the receiver keeps the newest by
send time among those arrived (:mod:`toolkit.channel.store`), so a packet that
overtakes another is handled as under random jitter.

Reading trace files (CSV or results files) is :mod:`toolkit.scenario.channel`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PACKET_BYTES = 17
"""Bytes a trace holds per packet: send step (8), delivery step (8), lost flag (1)."""


@dataclass(frozen=True, eq=False)
class TraceDelay:
    """The traced packets of one edge, on the step grid (see the module docstring).

    Two traces are equal when they name the same file and hold the same packets on
    the same grid (a scenario read twice gives equal channels).

    Attributes:
        file: The trace file as the scenario names it.
        step: Integrator step ``h`` [s] the packets are snapped to.
        sent: Send step of each packet, non-decreasing. Shape (N,), int64.
        arrival: Delivery time of each packet [steps]; ``inf`` for a lost one. Shape (N,).
        lost: Whether each packet is lost. Shape (N,), bool.
        nominal_value: The delay ``e^{S T}`` compensation assumes [s], if given.
    """

    file: str
    step: float
    sent: np.ndarray
    arrival: np.ndarray
    lost: np.ndarray
    nominal_value: float | None = None

    random = True  # packets may overtake each other: no rate condition applies

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TraceDelay):
            return NotImplemented
        return (
            (self.file, self.step, self.nominal_value)
            == (other.file, other.step, other.nominal_value)
            and np.array_equal(self.sent, other.sent)
            and np.array_equal(self.arrival, other.arrival)
            and np.array_equal(self.lost, other.lost)
        )

    def __hash__(self) -> int:
        return hash((self.file, self.step, self.count))

    @classmethod
    def from_times(
        cls,
        file: str,
        step: float,
        send: np.ndarray,
        delivery: np.ndarray,
        nominal: float | None = None,
    ) -> TraceDelay:
        """Snap traced times [s] onto the step grid. ``delivery``: ``nan`` = lost."""
        send = np.asarray(send, dtype=float)
        delivery = np.asarray(delivery, dtype=float)
        sent = np.rint(send / step).astype(np.int64)
        order = np.argsort(sent, kind="stable")
        sent, delivery = sent[order], delivery[order]
        lost = np.isnan(delivery)
        arrival = np.where(lost, np.inf, delivery / step)
        for a in (sent, arrival, lost):
            a.setflags(write=False)
        return cls(file, float(step), sent, arrival, lost, nominal)

    @property
    def count(self) -> int:
        """Packets of the edge (lost ones included)."""
        return int(self.sent.size)

    @property
    def nbytes(self) -> int:
        """Bytes the trace holds."""
        return PACKET_BYTES * self.count

    @property
    def delays(self) -> np.ndarray:
        """Delay of each delivered packet, delivery minus snapped send [s]."""
        keep = ~self.lost
        return (self.arrival[keep] - self.sent[keep]) * self.step

    @property
    def bounds(self) -> tuple[float, float]:
        """``(lo, hi)`` [s] over the delivered packets (one step each if none is)."""
        d = self.delays
        if d.size == 0:
            return (self.step, self.step)
        return (float(d.min()), float(d.max()))

    @property
    def nominal(self) -> float:
        """The delay ``e^{S T}`` compensation assumes [s] (default: midpoint of the bounds)."""
        lo, hi = self.bounds
        return 0.5 * (lo + hi) if self.nominal_value is None else self.nominal_value

    def sample(self, t_sent: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Not available: a trace fixes its own send times (the packet stores read
        :attr:`sent`, :attr:`arrival` and :attr:`lost` directly).

        Raises:
            TypeError: always.
        """
        raise TypeError("a trace delay has its own send times; read TraceDelay.sent/arrival")

    def to_dict(self) -> dict:
        """Plain form, as written in a scenario."""
        out: dict = {"kind": "trace", "file": self.file}
        if self.nominal_value is not None:
            out["nominal"] = self.nominal_value
        return out
