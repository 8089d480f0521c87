"""Run time on a monotonic clock, and pacing by absolute deadlines.

Every process of a run shares one time axis, the *run time* ``t`` [s]:
``t = (time.time_ns() - epoch_ns) / 1e9``, with ``epoch_ns`` chosen by the run's
coordinator. A :class:`RunClock` reads the realtime clock when it is made (a few
times, keeping the read bracketed most tightly by monotonic reads), to map run
time onto this process's monotonic clock; from then on it reads only
the monotonic clock, so a step of the realtime clock (NTP, a user) cannot move
a deadline. Hosts of one run must agree on realtime (chrony, PTP): an offset
between two hosts' clocks shows up as packet age error, one to one.

A :class:`Pacer` releases ticks at absolute deadlines ``t_k = t0 + k * period``,
each computed from ``k`` (never by adding up periods, never by sleeping a period
after the work: work of any length does not drift the grid). It sleeps until
``spin`` seconds before a release, then spins (yielding the interpreter lock) to
the release. A tick released more than a whole period late skips the releases
it missed, counted in :attr:`Pacer.skipped`. The clock and the sleep are
injectable, so that tests run on a fake clock.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from toolkit.errors import DeployError

__all__ = [
    "MAPPING_TRIES",
    "SPIN",
    "Clock",
    "Pacer",
    "RunClock",
    "Tick",
    "fine_timer_slack",
    "realtime_priority",
]

SPIN = 8e-5
"""A pacer's default spin before each release [s]: a sleep overshoots by about 30 µs
(p99 55 µs) here once the timer slack is fine (:func:`fine_timer_slack`), by 80 µs
(p99 110 µs) with Linux's default 50 µs slack."""

_PR_SET_TIMERSLACK = 29

MAPPING_TRIES = 16
"""Attempts a :class:`RunClock` makes at mapping run time onto the monotonic clock."""


class Clock(Protocol):
    """What a :class:`Pacer` reads: the run time now [s]."""

    def now(self) -> float:
        """The run time now [s]."""
        ...


class RunClock:
    """The run time of a run whose epoch is ``epoch_ns``, read on the monotonic clock.

    Args:
        epoch_ns: Realtime (``time.time_ns()``) at run time 0 [ns].
        realtime_ns: The realtime clock [ns] (read once, now).
        monotonic_ns: The monotonic clock [ns].
        tries: Attempts at the mapping; the tightest bracket is kept.

    Attributes:
        epoch_ns: The run's epoch [ns].
        offset_ns: Run time minus monotonic time [ns], fixed when made.
        uncertainty_ns: How far :attr:`offset_ns` may be off [ns]: half the tightest
            bracket of two monotonic reads around a realtime read, over ``tries``
            attempts (a process preempted between the reads of one attempt would
            otherwise carry the preemption into every time it stamps).
    """

    def __init__(
        self,
        epoch_ns: int,
        realtime_ns: Callable[[], int] = time.time_ns,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
        tries: int = MAPPING_TRIES,
    ) -> None:
        self.epoch_ns = int(epoch_ns)
        self.monotonic_ns = monotonic_ns
        best = None
        for _ in range(max(int(tries), 1)):
            before = monotonic_ns()
            real = realtime_ns()
            after = monotonic_ns()
            if best is None or after - before < best[0]:
                best = (after - before, real - self.epoch_ns - (before + after) // 2)
        self.uncertainty_ns = (best[0] + 1) // 2
        self.offset_ns = best[1]

    def now(self) -> float:
        """The run time now [s]."""
        return (self.monotonic_ns() + self.offset_ns) / 1e9

    def mono_of(self, t: float) -> float:
        """The monotonic time [s] (``time.monotonic()`` scale) of run time ``t`` [s]."""
        return t - self.offset_ns / 1e9

    def run_of(self, mono: float) -> float:
        """The run time [s] of monotonic time ``mono`` [s]."""
        return mono + self.offset_ns / 1e9


@dataclass
class Tick:
    """One released tick of a :class:`Pacer`.

    Attributes:
        k: Its index on the grid (``release = t0 + k * period``).
        release: Its release time, run time [s].
        start: When it was actually released (read after the wait), run time [s].
    """

    k: int
    release: float
    start: float


class Pacer:
    """Releases ticks at ``t_k = t0 + k * period`` on ``clock``.

    Args:
        clock: The run clock (anything with ``now()`` [s]).
        period: The tick period [s], > 0.
        t0: The release of tick 0, run time [s].
        spin: The last part of each wait spent spinning instead of sleeping [s].
        sleep: The sleep function [s] (``time.sleep``); while spinning it is called
            with 0, which yields the interpreter lock to the transport's threads.

    Attributes:
        skipped: Releases skipped because the caller came back more than a period late.
        missed: Ticks :meth:`finish` found finishing after the next release.
    """

    def __init__(
        self,
        clock: Clock,
        period: float,
        t0: float = 0.0,
        spin: float = SPIN,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(period) and period > 0):
            raise DeployError(f"a tick period must be a positive number of seconds, got {period}")
        if not (math.isfinite(spin) and spin >= 0):
            raise DeployError(f"the spin time must be >= 0 [s], got {spin}")
        self.clock, self.period, self.t0 = clock, float(period), float(t0)
        self.spin, self.sleep = float(spin), sleep
        self.k = 0  # the next tick's index
        self.skipped = 0
        self.missed = 0

    def release_of(self, k: int) -> float:
        """The release time of tick ``k``, run time [s]: ``t0 + k * period``."""
        return self.t0 + k * self.period

    def next(self) -> Tick:
        """Wait for the next tick's release and return it.

        If the next release is already more than a period past, the releases missed
        are skipped (counted in :attr:`skipped`) and the newest past one is returned
        at once.
        """
        k, now = self.k, self.clock.now()
        release = self.release_of(k)
        if now - release > self.period:
            newest = max(k, math.floor((now - self.t0) / self.period))
            while self.release_of(newest) > now:  # floor rounding
                newest -= 1
            self.skipped += newest - k
            k, release = newest, self.release_of(newest)
        else:
            self.wait_until(release)
        self.k = k + 1
        return Tick(k, release, self.clock.now())

    def wait_until(self, t: float) -> None:
        """Sleep until ``spin`` before run time ``t`` [s], then spin until ``t``."""
        while True:
            left = t - self.clock.now()
            if left <= 0:
                return
            self.sleep(left - self.spin if left > self.spin else 0.0)

    def deadline(self, tick: Tick) -> float:
        """The deadline of ``tick``: the next release [s]."""
        return tick.release + self.period

    def finish(self, tick: Tick, finish: float | None = None) -> float:
        """Mark ``tick``'s work finished (now, or at ``finish`` [s]); count a miss.

        Returns:
            The finish time, run time [s]. It misses when ``finish > release + period``.
        """
        finish = self.clock.now() if finish is None else finish
        if finish > self.deadline(tick):
            self.missed += 1
        return finish


def fine_timer_slack() -> bool:
    """Ask Linux to wake this process's sleeps within 1 ns of their deadline.

    A sleep normally ends up to 50 µs late (the timer slack, which lets the kernel
    batch wake-ups); an agent paced at 500 Hz would spin that away every tick. This
    changes the whole process, so the agents call it as programs, never on import.

    Returns:
        Whether the slack was set (``False`` off Linux, or if the call was refused).
    """
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        return ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def realtime_priority(priority: int) -> str:
    """Ask the kernel to run this process's threads at ``SCHED_FIFO`` ``priority``.

    Only the calling thread changes, and every thread it starts afterwards inherits
    the policy: call it before the Zenoh session opens, so that the transport's own
    threads (and the threads that run the subscribers' callbacks) share it. A
    real-time thread that blocks gives the processor back at once, so an agent that
    waits for its next tick costs the rest of the machine nothing; Linux still keeps
    5 % of each second for ordinary processes (``kernel.sched_rt_runtime_us``).

    Args:
        priority: 1..99.

    Returns:
        What this process runs at: ``"SCHED_FIFO <priority>"``, or
        ``"normal (...)"`` with the reason when the system refused (not Linux, no
        ``CAP_SYS_NICE``, an ``RLIMIT_RTPRIO`` of 0: ``ulimit -r``).
    """
    import os

    if not hasattr(os, "sched_setscheduler"):
        return "normal (no SCHED_FIFO on this system)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (OSError, ValueError) as exc:
        return (
            f"normal (SCHED_FIFO {priority} refused: {exc}; allow it with CAP_SYS_NICE or a "
            "real-time limit, ulimit -r)"
        )
    return f"SCHED_FIFO {int(priority)}"
