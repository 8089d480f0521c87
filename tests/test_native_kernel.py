"""The plant's compiled physics through the shim's address: saturation, disturbance, ``aba``
(toolkit.plant.native.kernel). Native path only: these skip on the Python path."""

from __future__ import annotations

import numpy as np
import pinocchio
import pytest
from conftest import native_or_skip

from toolkit.plant import TeamPlant, resolve_robot
from toolkit.plant.native.kernel import aba_floor, accelerate


@pytest.fixture(scope="module")
def team():
    return TeamPlant(
        [resolve_robot("follower_1", name="a"), resolve_robot("ur5", name="b")], disturbance=0.1
    )


def state(team, seed: int):
    rng = np.random.default_rng(seed)
    q = pinocchio.randomConfiguration(team.model)
    return q, rng.normal(size=team.nv), rng.normal(size=team.nv)


def test_accelerate_saturates_disturbs_and_calls_pinocchios_aba(team):
    native_or_skip()
    dyn = team.native_dynamics()
    assert dyn.scale == pytest.approx(1 / (1 - 0.1))
    q, qd, _ = state(team, 1)
    tau_cmd = np.where(np.arange(team.nv) % 2 == 0, 3.0, -3.0) * dyn.effort  # beyond the limits
    tau_cmd[0] = 0.5 * dyn.effort[0]  # one within them
    applied, plant, qdd = (np.empty(team.nv) for _ in range(3))
    code = accelerate(
        dyn.aba, dyn.handle, dyn.effort, dyn.scale, q, qd, tau_cmd, applied, plant, qdd
    )
    assert code == 0
    np.testing.assert_array_equal(applied, np.clip(tau_cmd, -dyn.effort, dyn.effort))
    assert applied[0] == 0.5 * dyn.effort[0] and applied[1] == -dyn.effort[1]
    np.testing.assert_array_equal(plant, applied * dyn.scale)
    want = pinocchio.aba(team.model, team.model.createData(), q, qd, plant)
    np.testing.assert_array_equal(qdd, want)
    np.testing.assert_allclose(qdd, team.acceleration(q, qd, applied), rtol=1e-12, atol=1e-12)


def test_the_floor_loop_calls_aba_without_failing(team):
    native_or_skip()
    dyn = team.native_dynamics()
    q, qd, tau = state(team, 2)
    qdd = np.empty(team.nv)
    assert aba_floor(dyn.aba, dyn.handle, q, qd, tau, qdd, 5) == 0
    np.testing.assert_array_equal(
        qdd, pinocchio.aba(team.model, team.model.createData(), q, qd, tau)
    )


def test_aba_takes_only_contiguous_float_arrays(team):
    native_or_skip()
    from numba.core.errors import TypingError

    dyn = team.native_dynamics()
    q, qd, tau = state(team, 3)
    wide = np.empty(2 * team.nv)
    with pytest.raises(TypingError):  # every second entry: not C-contiguous
        aba_floor(dyn.aba, dyn.handle, q, qd, tau, wide[::2], 1)
    with pytest.raises(TypingError):
        aba_floor(dyn.aba, dyn.handle, q, qd, tau.astype(np.float32), np.empty(team.nv), 1)
