"""The MuJoCo peer: its model against Pinocchio's ``aba``, and its variants run.

Skipped without the ``bench`` extra, except for what a missing MuJoCo says.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from toolkit.bench import mujoco_peer
from toolkit.bench.floor import run_toolkit
from toolkit.bench.rows import MODEL_TOL, MUJOCO_TOL, NAIVE_TOL, STAGES_TOL
from toolkit.bench.teams import arm_team, ur5_team
from toolkit.sim.loop import build


def test_available_says_whether_mujoco_imports():
    assert mujoco_peer.mujoco_available() == (importlib.util.find_spec("mujoco") is not None)
    assert "not installed" in mujoco_peer.MUJOCO_HINT


@pytest.mark.parametrize(
    ("make", "how"), [(arm_team, "ArmParameters"), (ur5_team, "pinocchio inertias")]
)
def test_model_is_pinocchio_dynamics(make, how):
    pytest.importorskip("mujoco")
    loop = build(make(2, 0.02))
    model, source = mujoco_peer.mujoco_model(loop)
    assert source == how
    assert model.nv == loop.team.plant.nv and model.opt.timestep == loop.scenario.sim.step
    assert mujoco_peer.mujoco_model_error(loop, model) <= MODEL_TOL


def test_variants_track_the_toolkit():
    pytest.importorskip("mujoco")
    sc = arm_team(2, 0.05)
    loop = build(sc)
    _, q = run_toolkit(sc, loop)
    model, _ = mujoco_peer.mujoco_model(loop)
    n = sc.sim.n_steps
    per_arm = mujoco_peer.run_mujoco_per_arm(loop, model, n)
    compiled = mujoco_peer.run_mujoco_compiled(loop, model, n)
    assert per_arm.steps == compiled.steps == n
    assert np.max(np.abs(per_arm.q - q[-1])) <= MUJOCO_TOL
    assert np.max(np.abs(per_arm.q - compiled.q)) <= NAIVE_TOL
    stages = mujoco_peer.run_mujoco_stages(loop, model, n)
    assert stages.steps == n
    # the toolkit's own RK4 around MuJoCo's dynamics: the toolkit's q to round-off
    assert np.max(np.abs(stages.q - q[-1])) <= STAGES_TOL
    floor = mujoco_peer.run_mujoco_floor(loop, model, n)
    assert floor.steps == n and floor.q is None
