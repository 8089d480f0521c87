"""Real-time pacing of the live view: every run is paced, not only the first."""

from __future__ import annotations

from pathlib import Path

import pytest

from toolkit.viz.pacing import RealTimePacer

ROOT = Path(__file__).resolve().parents[1]


class FakeClock:
    """A wall clock that only moves when the pacer sleeps (an infinitely fast simulator)."""

    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s


def test_pacer_holds_simulated_time_to_the_wall_clock():
    clock = FakeClock()
    pace = RealTimePacer(clock, clock.sleep)
    for t in (0.0, 0.5, 1.0, 1.5):
        pace(t)
    assert clock.now - 100.0 == pytest.approx(1.5)


def test_pacer_restarts_when_time_goes_back_even_without_t0():
    # the live-view callback of a run sees about 30 samples per second, starting after t = 0
    clock = FakeClock()
    pace = RealTimePacer(clock, clock.sleep)
    for t in (0.03, 0.5, 1.0):
        pace(t)
    first = clock.now
    for t in (0.03, 0.5, 1.0):  # the next law starts again near 0
        pace(t)
    assert pace.runs == 2
    assert clock.now - first == pytest.approx(1.0 - 0.03)  # the second run is paced too


def test_slow_simulation_is_never_delayed():
    clock = FakeClock()
    pace = RealTimePacer(clock, clock.sleep)
    pace(0.0)
    clock.now += 5.0  # the simulator is behind the wall clock
    pace(1.0)
    assert clock.slept == []


def test_every_law_of_a_run_is_paced(tmp_path):
    """The callback ``elteam run --view`` gets, for two laws: both are paced to real time."""
    from toolkit.run import RunOptions, run_scenario
    from toolkit.scenario import load_scenario

    text = (ROOT / "examples" / "two_followers.toml").read_text()
    text = text.replace("horizon = 10.0", "horizon = 0.5").replace(
        'urdf = "../urdf/', f'urdf = "{(ROOT / "urdf").as_posix()}/'
    )
    path = tmp_path / "s.toml"
    path.write_text(text)
    scenario = load_scenario(path)
    assert len(scenario.controller.laws) == 2
    clock = FakeClock()
    pace = RealTimePacer(clock, clock.sleep)
    seen = []

    def callback(t, q):
        seen.append(t)
        pace(t)

    run_scenario(
        scenario, RunOptions(tmp_path / "out", figures=False, replay=False, callback=callback)
    )
    assert 0.0 not in seen  # a pacer that restarts only at t = 0 paced the first law alone
    assert pace.runs == 2
    # each law took (at least) its 0.5 s of simulated time on the wall clock
    assert clock.now - 100.0 >= 2 * 0.45
