"""The naive loop: the same closed loop written by hand agrees with the toolkit."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.bench.floor import run_toolkit
from toolkit.bench.naive import SteppedObserver, arms_of, run_naive
from toolkit.bench.teams import arm_team, ur5_team
from toolkit.sim.loop import build


@pytest.mark.parametrize("make", [arm_team, ur5_team])
def test_naive_loop_is_the_toolkit_to_round_off(make):
    sc = make(2, 0.02)
    loop = build(sc)
    _, q = run_toolkit(sc, loop)
    n, every = sc.sim.n_steps, sc.sim.record_every
    out = run_naive(loop, n)
    assert out.steps == n
    assert np.max(np.abs(out.q - q[n // every])) <= 1e-9


def test_one_plant_and_law_per_arm():
    loop = build(arm_team(3, 0.01))
    arms = arms_of(loop)
    assert [a.index for a in arms] == [0, 1, 2]
    assert [(a.joints.start, a.joints.stop) for a in arms] == [(0, 2), (2, 4), (4, 6)]
    for a in arms:
        assert a.model.nv == 2 and a.effort.shape == (2,)


def test_stepped_observer_starts_at_eta0_and_moves():
    sc = arm_team(2, 0.01)
    obs = SteppedObserver(build(sc))
    e0, half, e1 = obs.step(0, True)
    assert e0.shape == e1.shape == half.shape
    assert obs.step(1, False)[1] is None
    assert not np.array_equal(e0, e1)
