"""The signal helper: a stop request is noted, a second one may raise, handlers come back."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading

import pytest

from toolkit.interrupts import STOP_SIGNALS, Interrupted, Interrupts, ignore_interrupts


@pytest.mark.parametrize("sig", STOP_SIGNALS)
def test_a_signal_is_noted_not_raised(sig):
    with Interrupts() as stop:
        signal.raise_signal(sig)
        signal.raise_signal(sig)  # without second_raises, a second one is noted too
    assert stop.requested == signal.Signals(sig).name


def test_the_second_signal_raises_when_asked():
    with Interrupts(second_raises=True) as held:
        signal.raise_signal(signal.SIGTERM)
        assert held.requested == "SIGTERM"
        with pytest.raises(KeyboardInterrupt, match="SIGINT"):
            signal.raise_signal(signal.SIGINT)


def test_the_previous_handlers_are_restored():
    before = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    with Interrupts():
        assert all(signal.getsignal(s) != before[s] for s in STOP_SIGNALS)
    assert {s: signal.getsignal(s) for s in STOP_SIGNALS} == before


def test_exceptions_pass_through_and_handlers_still_come_back():
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(RuntimeError, match="boom"), Interrupts():
        raise RuntimeError("boom")
    assert signal.getsignal(signal.SIGINT) == before


def test_forward_passes_a_held_signal_on_exactly_once():
    with Interrupts(second_raises=True) as held:
        signal.raise_signal(signal.SIGINT)
        with Interrupts() as inner:  # e.g. the stepping loop of the next run
            held.forward()
            held.forward()  # a second forward is a no-op
        assert inner.requested == "SIGINT"
        assert held.forwarded
    assert held.requested == "SIGINT"


def test_forward_without_a_request_does_nothing():
    held = Interrupts()
    held.forward()
    assert not held.forwarded and held.requested is None


def test_outside_the_main_thread_no_handler_is_installed():
    before = signal.getsignal(signal.SIGINT)
    seen = []

    def body():
        with Interrupts() as stop:
            seen.append(signal.getsignal(signal.SIGINT))
        seen.append(stop._old)

    t = threading.Thread(target=body)
    t.start()
    t.join()
    assert seen == [before, {}]


def test_ignore_interrupts_makes_a_process_survive_ctrl_c():
    code = (
        "import signal, sys\n"
        "from toolkit.interrupts import ignore_interrupts\n"
        "ignore_interrupts()\n"
        "signal.raise_signal(signal.SIGINT)\n"
        "print('alive')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert (out.returncode, out.stdout.strip()) == (0, "alive")


def test_ignore_interrupts_sets_sig_ign_here():
    before = signal.getsignal(signal.SIGINT)
    try:
        ignore_interrupts()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)


@pytest.mark.parametrize("sig", STOP_SIGNALS)
def test_on_signal_is_told_at_once_and_the_step_raises_the_interrupt_after(sig):
    told: list[str] = []
    with Interrupts(on_signal=told.append) as stop:
        signal.raise_signal(sig)
        assert told == [signal.Signals(sig).name]  # from the handler, before the block goes on
    with pytest.raises(Interrupted, match=signal.Signals(sig).name) as err:
        stop.raise_if_requested()
    assert isinstance(err.value, KeyboardInterrupt) and err.value.signal == told[0]
    Interrupts().raise_if_requested()  # no signal: nothing raised


def test_an_ignored_signal_stays_ignored_when_asked():
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)  # a sweep's pool worker
    try:
        with Interrupts(keep_ignored=True) as stop:
            assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
            signal.raise_signal(signal.SIGINT)
            signal.raise_signal(signal.SIGTERM)
        assert stop.requested == "SIGTERM" and signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)
