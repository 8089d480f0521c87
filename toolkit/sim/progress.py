"""A run's progress line: what it is doing, and a time left only once it is known.

A run first loads its compiled kernels, or on the first run compiles them (the numba
cache is empty: tens of seconds), then steps. Compilation gives no progress to measure,
so while it lasts the line names the step ("compiling the native block, step 2 of 2:
the steps") and the time spent, never a time left. Stepping shows the steps done;
the time left appears once a rate has been measured over steps that ran after the
compiled code was loaded (from the second update of the loop proper on): the first
block still holds one-off costs, and a rate taken over compilation is minutes off.

:func:`progress_text` is the whole format, a pure function of its inputs;
:class:`StepProgress` writes it to a terminal stream, rewriting one line.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TextIO

__all__ = ["BAR_WIDTH", "CompileStep", "StepProgress", "compile_text", "progress_text"]

BAR_WIDTH = 10
"""Cells of the bar."""

_PARTS = " ▏▎▍▌▋▊▉█"


def _count(n: float) -> str:
    """``950``, ``8.5k``, ``20.0k``, ``1.2M``."""
    if n < 1000:
        return f"{n:.0f}"
    if n < 1e6:
        return f"{n / 1e3:.1f}k"
    return f"{n / 1e6:.1f}M"


def _clock(seconds: float) -> str:
    """``00:07``, ``17:03``, ``1:02:03``."""
    s = max(0, int(seconds))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


def _bar(fraction: float) -> str:
    eighths = round(min(max(fraction, 0.0), 1.0) * BAR_WIDTH * 8)
    full, part = divmod(eighths, 8)
    return ("█" * full + (_PARTS[part] if part else "")).ljust(BAR_WIDTH)


def progress_text(
    desc: str, done: int, total: int, elapsed: float, rate: float | None = None
) -> str:
    """The stepping line.

    Args:
        desc: The run's name (``"paper:algorithm1"``).
        done: Steps done.
        total: Steps to the horizon.
        elapsed: Seconds since the steps started.
        rate: Steps per second measured after the compiled code was loaded, or
            ``None`` while there is none: then no time left is shown.

    Returns:
        E.g. ``"paper:algorithm1:  42%|████▏     | 8.5k/20.0k steps [00:01, 00:02 left,
        16.7k steps/s]"``.
    """
    fraction = done / total if total > 0 else 1.0
    head = f"{desc}: {fraction * 100:3.0f}%|{_bar(fraction)}| {_count(done)}/{_count(total)} steps"
    if rate is None or rate <= 0:
        return f"{head} [{_clock(elapsed)}]"
    left = max(total - done, 0) / rate
    return f"{head} [{_clock(elapsed)}, {_clock(left)} left, {_count(rate)} steps/s]"


@dataclass(frozen=True)
class CompileStep:
    """One step of loading a run's compiled code.

    Attributes:
        what: The code (``"the native block"``).
        part: This step's part of it (``"the observers"``).
        index: 1-based.
        count: Steps in all.
        cached: The code comes from numba's cache (loading), else it is compiled.
    """

    what: str
    part: str
    index: int
    count: int
    cached: bool


def compile_text(desc: str, step: CompileStep, elapsed: float) -> str:
    """The line while a run's compiled code loads or compiles: what, which step, the
    time it has taken so far, and no time left.

    E.g. ``"paper:algorithm1: compiling the native block, step 2 of 2: the steps
    (first run only; cached afterwards) [00:12]"``.
    """
    verb = "loading" if step.cached else "compiling"
    note = "" if step.cached else " (first run only; cached afterwards)"
    return (
        f"{desc}: {verb} {step.what}, step {step.index} of {step.count}: {step.part}"
        f"{note} [{_clock(elapsed)}]"
    )


class StepProgress:
    """One progress line on a terminal stream, rewritten in place.

    Args:
        desc: The run's name.
        total: Steps to the horizon.
        stream: Where to write (default ``sys.stderr``).
        mininterval: Least seconds between two rewrites of the stepping line.
        clock: Seconds, monotonic (default :func:`time.perf_counter`; tests pass
            their own).
    """

    def __init__(
        self,
        desc: str,
        total: int,
        stream: TextIO | None = None,
        mininterval: float = 0.5,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.desc, self.total, self.n = desc, total, 0
        self.stream = stream if stream is not None else sys.stderr
        self.mininterval, self.clock = mininterval, clock
        self._t0 = clock()  # start of the current phase
        self._loop: tuple[float, int] | None = None  # (time, steps) when the rate clock began
        self._rate: float | None = None
        self._updates = 0
        self._shown = 0.0
        self._width = 0

    @property
    def rate(self) -> float | None:
        """Steps per second measured after the compiled code was loaded, or ``None``."""
        return self._rate

    def phase(self, step: CompileStep) -> None:
        """Say that compiled code loads or compiles now (shown at once)."""
        self._t0 = self.clock()
        self._write(compile_text(self.desc, step, 0.0))

    def started(self) -> None:
        """The loop proper starts: the compiled code is loaded."""
        self._t0 = self.clock()
        self._loop, self._rate, self._updates = None, None, 0
        self._write(progress_text(self.desc, self.n, self.total, 0.0))

    def update(self, done: int) -> None:
        """``done`` steps are complete; the rate clock starts at the first update, so
        the first block's one-off costs are not in the rate."""
        now = self.clock()
        self.n = done
        self._updates += 1
        if self._loop is None:
            self._loop = (now, done)
        elif now > self._loop[0] and done > self._loop[1]:
            self._rate = (done - self._loop[1]) / (now - self._loop[0])
        if now - self._shown >= self.mininterval or done >= self.total:
            self._write(progress_text(self.desc, done, self.total, now - self._t0, self._rate))

    def close(self) -> None:
        """Clear the line."""
        if self._width:
            self._raw("\r" + " " * self._width + "\r")
            self._width = 0

    def _write(self, text: str) -> None:
        self._shown = self.clock()
        pad = max(self._width - len(text), 0)
        self._raw("\r" + text + " " * pad)
        self._width = len(text)

    def _raw(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed stream: nothing to show
            pass
