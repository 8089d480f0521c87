"""Ctrl-C and SIGTERM as a stop request: the one signal-handling helper of the toolkit.

A run must never be lost to a signal: the stepping loop
(:func:`toolkit.sim.loop.simulate`) notes the request and ends with a partial
record marked ``interrupted``; around it, :func:`toolkit.run.run_scenario` holds
the first signal until a run can take it, and lets a second one stop at once.
A sweep's pool workers ignore Ctrl-C between runs (:func:`ignore_interrupts`):
the parent stops the sweep. A step that cannot be held for a later stop (the
build of the native shim, a minute of g++) stops at once: its ``on_signal``
callback ends the child process, and the step then raises :class:`Interrupted`.

Handlers are installed from the main thread only (Python allows no other); in
another thread :class:`Interrupts` is a no-op context.

Example:
    >>> from toolkit.interrupts import Interrupts
    >>> with Interrupts() as stop:
    ...     pass  # step; check stop.requested now and then
    >>> stop.requested is None
    True
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable

__all__ = ["STOP_SIGNALS", "Interrupted", "Interrupts", "ignore_interrupts"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that ask for a stop."""


class Interrupted(KeyboardInterrupt):
    """A stop signal ended a step at once (e.g. the build of the native shim).

    A :class:`KeyboardInterrupt`, so it ends the process as Ctrl-C does (``elteam``
    exits 130) wherever nothing else takes it.

    Attributes:
        signal: Name of the signal (``"SIGINT"``, ``"SIGTERM"``).
    """

    def __init__(self, signal: str) -> None:
        self.signal = signal
        super().__init__(signal)


class Interrupts:
    """SIGINT and SIGTERM turned into a stop request while the context is active.

    Args:
        second_raises: A second signal raises :class:`KeyboardInterrupt` at once
            (the first is only noted). Off: every signal is only noted.
        on_signal: Called from the handler with the signal's name at every signal,
            e.g. to end a child process at once; it must not raise.
        keep_ignored: Leave a signal that is ignored on entry ignored (Ctrl-C in a
            sweep's pool worker: the parent stops the sweep).

    Attributes:
        requested: Name of the last signal received (``"SIGINT"``, ``"SIGTERM"``),
            ``None`` until one arrives.
        forwarded: :meth:`forward` has passed the request on.
    """

    def __init__(
        self,
        *,
        second_raises: bool = False,
        on_signal: Callable[[str], None] | None = None,
        keep_ignored: bool = False,
    ) -> None:
        self.requested: str | None = None
        self.forwarded = False
        self._second_raises = second_raises
        self._on_signal = on_signal
        self._keep_ignored = keep_ignored
        self._old: dict[int, object] = {}

    def _handler(self, signum, frame) -> None:
        again = self.requested is not None
        self.requested = signal.Signals(signum).name
        if self._on_signal is not None:
            self._on_signal(self.requested)
        if again and self._second_raises:
            raise KeyboardInterrupt(self.requested)

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            for s in STOP_SIGNALS:
                if not (self._keep_ignored and signal.getsignal(s) == signal.SIG_IGN):
                    self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> bool:
        for s, old in self._old.items():
            signal.signal(s, old)
        return False

    def raise_if_requested(self) -> None:
        """Raise :class:`Interrupted` if a signal came (after the context, handlers restored)."""
        if self.requested is not None:
            raise Interrupted(self.requested)

    def forward(self) -> None:
        """Re-raise a noted signal once, e.g. from inside a run's stepping loop."""
        if self.requested is not None and not self.forwarded:
            self.forwarded = True
            signal.raise_signal(signal.Signals[self.requested])


def ignore_interrupts() -> None:
    """Ignore Ctrl-C in this process (a sweep's pool workers; the parent stops the sweep)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
