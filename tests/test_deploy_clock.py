"""toolkit.deploy.clock: absolute deadlines that never drift, skipped ticks counted, run time
mapped onto the monotonic clock. All on a fake clock: nothing here is timed."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.deploy.clock import Pacer, RunClock, Tick
from toolkit.errors import DeployError


class FakeTime:
    """A clock that moves only when slept on (or worked on); sleep(0) moves it 1 µs."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.sleeps.append(dt)
        self.t += max(dt, 1e-6)

    def work(self, dt: float) -> None:
        self.t += dt


def test_releases_stay_on_the_grid_whatever_the_work_takes():
    fake = FakeTime(-0.3)
    period = 0.005
    pacer = Pacer(fake, period, t0=0.0, spin=2e-4, sleep=fake.sleep)
    rng = np.random.default_rng(1)
    ticks = []
    for _ in range(2000):
        tick = pacer.next()
        ticks.append(tick)
        fake.work(rng.uniform(0, 0.9 * period))
        pacer.finish(tick)
    k = np.array([t.k for t in ticks])
    assert (k == np.arange(2000)).all()
    assert all(t.release == 0.0 + t.k * period for t in ticks)  # exactly, no accumulation
    starts = np.array([t.start for t in ticks])
    releases = np.array([t.release for t in ticks])
    assert (starts >= releases).all() and (starts - releases < 2e-6).all()
    assert pacer.skipped == 0 and pacer.missed == 0


def test_the_wait_sleeps_then_spins_the_last_part():
    fake = FakeTime(0.0)
    pacer = Pacer(fake, 0.01, t0=1.0, spin=2e-4, sleep=fake.sleep)
    tick = pacer.next()
    assert tick == Tick(0, 1.0, pytest.approx(1.0, abs=2e-6))
    assert fake.sleeps[0] == pytest.approx(1.0 - 2e-4)
    assert all(s == 0.0 for s in fake.sleeps[1:]) and len(fake.sleeps) > 1


def test_a_tick_more_than_a_period_late_skips_the_missed_releases():
    fake = FakeTime(0.0)
    pacer = Pacer(fake, 0.01, sleep=fake.sleep)
    first = pacer.next()
    fake.work(0.035)  # overran tick 0 by 2.5 periods: releases 1, 2 and 3 are past
    assert pacer.finish(first) == pytest.approx(0.035) and pacer.missed == 1
    late = pacer.next()
    assert (late.k, late.release) == (3, 0.03) and late.start == pytest.approx(0.035)
    assert pacer.skipped == 2
    nxt = pacer.next()
    assert nxt.k == 4 and nxt.release == 0.04 and pacer.skipped == 2


def test_a_tick_less_than_a_period_late_is_released_at_once_and_not_skipped():
    fake = FakeTime(0.0)
    pacer = Pacer(fake, 0.01, sleep=fake.sleep)
    pacer.next()
    fake.work(0.018)
    tick = pacer.next()
    assert tick.k == 1 and tick.start == pytest.approx(0.018) and pacer.skipped == 0
    assert pacer.finish(tick, 0.0199) == 0.0199 and pacer.missed == 0
    assert pacer.finish(tick, 0.0201) and pacer.missed == 1
    assert pacer.deadline(tick) == 0.02


def test_the_first_tick_waits_for_a_late_start():
    fake = FakeTime(-5.0)
    pacer = Pacer(fake, 0.002, t0=0.0, spin=0.0, sleep=fake.sleep)
    assert pacer.next().start == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(("period", "spin"), [(0.0, 0.0), (-1.0, 0.0), (np.nan, 0.0), (1.0, -1)])
def test_a_bad_period_or_spin_is_refused(period, spin):
    with pytest.raises(DeployError):
        Pacer(FakeTime(), period, spin=spin)


def test_run_time_maps_onto_the_monotonic_clock():
    mono = [1_000_000_000_000]  # [ns]
    epoch = 1_700_000_000_000_000_000

    def monotonic_ns():
        mono[0] += 10  # each read takes 10 ns
        return mono[0]

    real = epoch + 2_500_000_000  # the clock is made 2.5 s into the run
    clock = RunClock(epoch, realtime_ns=lambda: real, monotonic_ns=monotonic_ns, tries=1)
    # the realtime read sits between the two monotonic reads: at 1e12 + 15 ns
    assert clock.offset_ns == real - epoch - (1_000_000_000_000 + 15)
    assert clock.now() == pytest.approx(2.5 + 15e-9, abs=1e-12)
    mono[0] += 1_000_000_000
    assert clock.now() == pytest.approx(3.5, abs=1e-7)
    t = clock.now()
    assert clock.run_of(clock.mono_of(t)) == pytest.approx(t, abs=1e-9)
    assert clock.mono_of(2.5) == pytest.approx(1000.0, abs=1e-7)


def test_the_mapping_keeps_the_tightest_bracket_of_its_tries():
    # (before, after) monotonic reads [ns] of each try: the first is preempted for 3 ms
    # between its realtime read and the read after it, the second is bracketed in 40 ns
    brackets = [(0, 3_000_000), (3_001_000, 3_001_040)]
    brackets += [(4_000_000 + 1000 * k, 4_000_500 + 1000 * k) for k in range(6)]
    monos = iter([x for pair in brackets for x in pair])
    # realtime = monotonic + 7 s; the first try read it 10 ns into its bracket, the
    # others halfway through
    reals = iter([7_000_000_010] + [7_000_000_000 + (b + a) // 2 for a, b in brackets[1:]])
    clock = RunClock(
        1_000_000_000,
        realtime_ns=lambda: next(reals),
        monotonic_ns=lambda: next(monos),
        tries=len(brackets),
    )
    assert clock.uncertainty_ns == 20
    assert clock.offset_ns == 6_000_000_000  # realtime - epoch - monotonic


def test_a_preempted_mapping_read_is_not_kept_on_the_real_clocks():
    clock = RunClock(0)
    assert 0 <= clock.uncertainty_ns < 1_000_000  # well under a millisecond


def test_a_realtime_step_after_the_start_moves_nothing():
    real = [1_000_000_000]
    clock = RunClock(0, realtime_ns=lambda: real[0], monotonic_ns=lambda: 5_000_000_000)
    before = clock.now()
    real[0] += 3_600_000_000_000  # the realtime clock jumps an hour
    assert clock.now() == before == pytest.approx(1.0)


def test_the_real_clocks_agree_roughly():
    import time

    clock = RunClock(time.time_ns())
    assert abs(clock.now()) < 60.0  # the run started now (a loose sanity bound, not a timing)


_PRIORITY_CHILD = """
import os, threading
from toolkit.deploy.clock import realtime_priority
got = realtime_priority({prio})
seen = []
t = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))
t.start(); t.join()
print(got)
print(os.sched_getscheduler(0) == os.SCHED_FIFO, seen[0] == os.sched_getscheduler(0))
"""


def _priority_in_child(prio: int) -> list[str]:
    import subprocess

    from toolkit.interpreter import python_command, safe_env

    out = subprocess.run(
        python_command("-c", _PRIORITY_CHILD.format(prio=prio)),
        capture_output=True, text=True, env=safe_env(), timeout=60, check=True,
    )  # fmt: skip
    return out.stdout.splitlines()


def test_realtime_priority_says_what_the_process_got_and_new_threads_inherit_it():
    """In a child process (the policy is the whole process's from then on)."""
    said, state = _priority_in_child(3)
    fifo, inherited = state.split()
    if said == "SCHED_FIFO 3":
        assert fifo == "True"
    else:  # a system that refuses (no CAP_SYS_NICE, ulimit -r 0): said so, and why
        assert said.startswith("normal (SCHED_FIFO 3 refused") and fifo == "False"
    assert inherited == "True"  # a thread started afterwards (the transport's) shares it


def test_realtime_priority_out_of_range_is_refused_and_nothing_changes():
    said, state = _priority_in_child(0)
    assert said.startswith("normal (SCHED_FIFO 0 refused") and "ulimit -r" in said
    assert state.split()[0] == "False"
