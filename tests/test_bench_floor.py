"""The toolkit's own run and the ``aba`` floors, on a 2-arm team."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.bench.floor import run_floor, run_native_floor, run_toolkit
from toolkit.bench.teams import arm_team
from toolkit.sim.loop import build


@pytest.fixture(scope="module")
def team():
    sc = arm_team(2, 0.02)
    return sc, build(sc)


def test_toolkit_run_is_the_record(team):
    sc, loop = team
    out, q, path = run_toolkit(sc, loop, with_path=True)
    assert out.steps == sc.sim.n_steps == 20
    assert q.shape == (21, loop.team.plant.nv)  # record_every = 1: t = 0 and 20 steps
    assert np.array_equal(out.q, q[-1])
    assert out.total >= out.wall > 0
    assert path in ("native", "python-aba")
    _, q2 = run_toolkit(sc, loop)
    assert np.array_equal(q2, q)  # same loop, same answer


def test_floors_take_every_step(team):
    _, loop = team
    out = run_floor(loop, 7)
    assert out.steps == 7 and out.q is None and out.wall > 0 and out.total is None
    native = run_native_floor(loop, 7)
    if loop.team.plant.native_dynamics() is None:
        assert native is None
    else:
        assert native.steps == 7 and native.q is None and native.wall > 0
