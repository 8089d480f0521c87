"""The receiver of one edge: which packet it holds at any time.

A packet ``k`` is sent at step ``s_k`` and, unless lost, arrives at time
``a_k`` (in steps, not necessarily whole). At time ``u`` the receiver holds,
among the packets arrived by ``u``, the one **sent last**: a packet that
overtook it is kept, an older one arriving later is dropped. Before any packet
arrives it holds the *initial* packet (send step :attr:`ReceiverStore.initial`).

All of it is computed at once from the per-packet draws: the arrived packets
sorted by arrival, and the running maximum of their send steps.
"""

from __future__ import annotations

import numpy as np

ARRIVAL_TOL = 1e-9
"""A packet arriving within this many steps after a read is already there."""


class ReceiverStore:
    """Newest-by-send-time packet held by a receiver.

    Args:
        sent: Send step of each packet, increasing. Shape (N,).
        arrival: Arrival time of each packet [steps]. Shape (N,).
        lost: Whether each packet is lost. Shape (N,).
        initial: Send step of the packet held before any arrives (smaller than
            every ``sent``).
    """

    def __init__(self, sent: np.ndarray, arrival: np.ndarray, lost: np.ndarray, initial: int):
        sent = np.asarray(sent, dtype=np.int64)
        arrival = np.asarray(arrival, dtype=float)
        keep = ~np.asarray(lost, dtype=bool)
        order = np.argsort(arrival[keep], kind="stable")
        self.initial = int(initial)
        self.arrival = arrival[keep][order]
        self.newest = np.maximum.accumulate(sent[keep][order]) if order.size else sent[:0]

    def held(self, u: np.ndarray) -> np.ndarray:
        """Send step of the packet held at each time ``u`` [steps]. Shape as ``u``."""
        idx = np.searchsorted(self.arrival, np.asarray(u, dtype=float) + ARRIVAL_TOL, "right") - 1
        out = np.full(np.shape(u), self.initial, dtype=np.int64)
        got = idx >= 0
        out[got] = self.newest[idx[got]]
        return out

    def max_age(self, end: float) -> float:
        """Oldest a held packet gets over ``[0, end]`` [steps]: just before each change, and at
        ``end``."""
        changes = np.flatnonzero(np.diff(self.newest, prepend=self.initial))
        changes = changes[self.arrival[changes] > 0]
        before = self.held(self.arrival[changes] - 2 * ARRIVAL_TOL) if changes.size else []
        ages = [end - float(self.held(np.array([end]))[0]), -float(self.held(np.zeros(1))[0])]
        ages += list(self.arrival[changes] - before)
        return max(ages)
