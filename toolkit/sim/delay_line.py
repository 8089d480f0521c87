"""The communication channel: delayed packets from history buffers.

Each follower broadcasts ``(eta, eta', eta'', eta''')`` at every step time
``t_k = k h``. A receiver on an edge with delay ``T`` reads the packet of time
``t - T``. Integrator stages fall between step times, and delays need not be
whole numbers of steps, so the channel **interpolates**: a cubic Hermite
interpolant on each step interval, built from the packet's value and its next
derivative level, which is fourth-order accurate like the RK4 integrator.
Before ``t = 0`` a follower's history is its initial estimate with zero
derivatives.

Delays must be ``0`` (handled by the observer as an algebraic loop) or at least
one step ``h``; shorter non-zero delays would need a packet from inside the
current step and are refused by the scenario.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from toolkit.errors import ScenarioError

STAGES = (0.0, 0.5, 1.0)
"""Fractions of a step at which RK4 evaluates the closed loop."""


def ring_size(delay: np.ndarray, step: float, block: int = 1, max_steps: int | None = None) -> int:
    """Steps of history a :class:`DelayLine` keeps: the longest lag, at most the horizon.

    Args:
        delay: Delays [s]. Shape (E,).
        step: Integrator step [s].
        block: Steps pushed at once.
        max_steps: The run's number of steps, or ``None``.
    """
    longest = float(np.max(delay, initial=0.0)) / step
    if max_steps is not None:
        longest = min(longest, float(max_steps))
    return int(np.ceil(longest)) + 2 * int(block) + 3


class DelayLine:
    """Ring buffer of broadcast packets with interpolated delayed reads.

    Args:
        source: Sending follower of each edge. Shape (E,).
        delay: Delay of each edge [s], each >= ``step``. Shape (E,).
        step: Integrator step ``h`` [s].
        initial: Packet each follower sends at ``t = 0`` (its history before 0 is
            level 0 of this, with zero derivatives). Shape (n, L, m).
        block: Largest number of steps pushed at once with :meth:`push_many`.
        max_steps: Steps the run will push at most (its horizon), or ``None``. A
            read older than ``t = 0`` comes from the initial history, so the ring
            never needs more than this many steps, however long the delay.
    """

    def __init__(
        self,
        source: np.ndarray,
        delay: np.ndarray,
        step: float,
        initial: np.ndarray,
        block: int = 1,
        max_steps: int | None = None,
    ):
        self.source = np.asarray(source, dtype=int)
        self.delay = np.asarray(delay, dtype=float)
        if np.any(self.delay < step * (1 - 1e-9)):
            bad = float(self.delay[self.delay < step].min())
            raise ScenarioError(
                "graph.delay",
                f"a non-zero delay must be at least one step ({step} s); use 0 or >= {step}",
                bad,
            )
        n, levels, m = initial.shape
        self.step = step
        self.levels = levels
        lag = self.delay / step
        self.size = ring_size(self.delay, step, block, max_steps)
        self.buffer = np.zeros((self.size, n, levels, m))
        self.history = np.zeros((len(self.source), levels - 1, m))
        self.history[:, 0] = initial[self.source, 0]
        # per stage and edge: integer offset to the left sample and Hermite weights
        self._plans = []
        for c in STAGES:
            s = c - lag
            off = np.floor(s + 1e-9).astype(int)
            theta = np.clip(s - off, 0.0, 1.0)
            theta[np.abs(theta) < 1e-9] = 0.0
            t2, t3 = theta * theta, theta**3
            w = np.stack(
                [
                    2 * t3 - 3 * t2 + 1,
                    (t3 - 2 * t2 + theta) * step,
                    -2 * t3 + 3 * t2,
                    (t3 - t2) * step,
                ]
            )
            self._plans.append((off, theta, w[:, :, None, None]))

    def push(self, k: int, packet: np.ndarray) -> None:
        """Store every follower's packet of step time ``t_k``. Shape (n, L, m)."""
        self.buffer[k % self.size] = packet

    def read_at(self, u: np.ndarray) -> np.ndarray:
        """Packets received at times ``u h`` on every edge, for many times at once.

        Args:
            u: Receive times in steps, e.g. ``k + 0.5``. Every ``u - T_e / h`` must be
                at most the newest pushed step. Shape (S,).

        Returns:
            ``eta_j^(k)(u h - T_e)``, levels as in :meth:`read`. Shape (S, E, L, m).
        """
        u = np.ascontiguousarray(u, dtype=float)
        out = np.empty((u.size, self.source.size, self.levels, self.buffer.shape[-1]))
        read_many(self.buffer, self.source, self.delay / self.step, u, self.step, self.history, out)
        return out

    def push_many(self, k0: int, packets: np.ndarray) -> None:
        """Store packets of steps ``k0, k0 + 1, ...``. Shape (B, n, L, m)."""
        idx = (k0 + np.arange(packets.shape[0])) % self.size
        self.buffer[idx] = packets

    def read(self, k: int, stage: int) -> np.ndarray:
        """Packets received at ``t_k + STAGES[stage] h`` on every edge.

        Returns:
            ``eta_j^(k)(t - T_e)`` for every level; the top level, which has no
            derivative to build a Hermite interpolant from, is interpolated
            linearly. Shape (E, L, m).
        """
        off, theta, w = self._plans[stage]
        left = k + off
        i0 = left % self.size
        p0 = self.buffer[i0, self.source]
        p1 = self.buffer[(left + 1) % self.size, self.source]
        top = self.levels - 1
        out = np.zeros_like(p0)
        out[:, :top] = w[0] * p0[:, :top] + w[1] * p0[:, 1:] + w[2] * p1[:, :top] + w[3] * p1[:, 1:]
        out[:, top] = (1.0 - theta)[:, None] * p0[:, top] + theta[:, None] * p1[:, top]
        before = left + theta < 0
        if before.any():
            out[before] = 0.0
            out[before, :top] = self.history[before]
        return out


@njit(cache=True)
def read_many(buffer, source, lag, u, h, history, out):
    """Hermite reads of ``buffer`` at steps ``u - lag`` for every edge (``DelayLine.read_at``
    calls it; so does the native block).

    Args:
        buffer: The ring of pushed packets. Shape (size, n, L, m).
        source: Sending follower of each edge. Shape (E,).
        lag: Each edge's delay in steps ``T_e / h``. Shape (E,).
        u: Receive times in steps. Shape (S,).
        h: Step [s] (the Hermite weights of the derivative levels).
        history: What an edge receives before ``t = 0``. Shape (E, L - 1, m).
        out: Written: the packets received. Shape (S, E, L, m).
    """
    size = buffer.shape[0]
    levels = buffer.shape[2]
    m = buffer.shape[3]
    top = levels - 1
    for si in range(u.size):
        for e in range(source.size):
            s = u[si] - lag[e]
            left = int(np.floor(s + 1e-9))
            theta = s - left
            if theta < 1e-9:
                theta = 0.0
            elif theta > 1.0:
                theta = 1.0
            if left + theta < 0:
                for lv in range(levels):
                    for a in range(m):
                        out[si, e, lv, a] = history[e, lv, a] if lv < top else 0.0
                continue
            t2 = theta * theta
            t3 = t2 * theta
            w00 = 2 * t3 - 3 * t2 + 1
            w10 = (t3 - 2 * t2 + theta) * h
            w01 = -2 * t3 + 3 * t2
            w11 = (t3 - t2) * h
            i0 = left % size
            i1 = (left + 1) % size
            j = source[e]
            for lv in range(top):
                for a in range(m):
                    out[si, e, lv, a] = (
                        w00 * buffer[i0, j, lv, a]
                        + w10 * buffer[i0, j, lv + 1, a]
                        + w01 * buffer[i1, j, lv, a]
                        + w11 * buffer[i1, j, lv + 1, a]
                    )
            for a in range(m):
                out[si, e, top, a] = (1.0 - theta) * buffer[i0, j, top, a] + theta * buffer[
                    i1, j, top, a
                ]
