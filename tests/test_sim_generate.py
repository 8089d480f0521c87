"""Tests of toolkit.sim.generate: ``elteam new``'s scenario, first try."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from toolkit.errors import ScenarioError
from toolkit.plant.sources import resolve_robot
from toolkit.records.metrics import compute_metrics
from toolkit.scenario import parse_scenario
from toolkit.sim.assemble import assemble, assemble_team
from toolkit.sim.generate import GRAPHS, graph_edges, hold_posture, kept_joints, new_scenario
from toolkit.sim.loop import simulate


def test_ur5_loads_and_runs_first_try():
    text = new_scenario("ur5", horizon=2.0, laws=("algorithm1",))
    sc = parse_scenario(tomllib.loads(text))
    assert [f.name for f in sc.followers] == ["ur5_1", "ur5_2", "ur5_3", "ur5_4"]
    assert sc.controller.is_auto("algorithm1") and sc.observer.compensate
    record = simulate(assemble(sc))
    m = compute_metrics(record)
    assert m.status == "complete" and m.barrier_violations == 0
    assert record.meta.extra["auto_gains"]["law"] == "algorithm1"


def test_fingers_are_locked_and_named():
    text = new_scenario("panda", followers=2, laws=("algorithm2",))
    assert (
        "# locked at 0 (clipped into their limits): panda_finger_joint1, panda_finger_joint2"
        in text
    )
    sc = parse_scenario(tomllib.loads(text))
    assert all(len(f.q0) == 7 for f in sc.followers)
    assert sc.controller.laws == ("algorithm2",)


def test_kept_joints_takes_one_arm():
    baxter = resolve_robot("baxter", "robot", name="b")
    kept, locked = kept_joints(baxter)
    assert kept == ["left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2"]
    assert "head_pan" in locked and "right_s0" in locked


def test_posture_is_held_and_inside_the_leader_room():
    ur5 = resolve_robot("ur5", "robot", name="u")
    q, ratio = hold_posture(ur5, 0.3)
    assert ratio < 0.5
    assert np.all(q - 0.3 > np.clip(ur5.limits.lower, -np.pi, np.pi) + 0.1)
    assert np.all(q + 0.3 < np.clip(ur5.limits.upper, -np.pi, np.pi) - 0.1)


@pytest.mark.parametrize("graph", GRAPHS)
def test_every_graph_is_a_valid_scenario(graph):
    text = new_scenario("so101", followers=5, graph=graph, delay=0.1, horizon=2.0)
    sc = parse_scenario(tomllib.loads(text))
    assert len(sc.followers) == 5 and all(e.delay == 0.1 for e in sc.edges)
    assemble_team(sc)  # the envelope and the leader are feasible


def test_graph_shapes():
    names = ["a", "b", "c", "d"]
    assert graph_edges("chain", names)[1:] == [["a", "b"], ["b", "c"], ["c", "d"]]
    assert graph_edges("star", names)[1:] == [["a", "b"], ["a", "c"], ["a", "d"]]
    assert graph_edges("tree", names)[1:] == [["a", "b"], ["a", "c"], ["b", "d"]]
    assert graph_edges("ring", names)[-1] == ["d", "a"]


def test_bad_options_are_refused():
    with pytest.raises(ScenarioError) as info:
        new_scenario("ur5", graph="mesh")
    assert info.value.field == "graph"
    with pytest.raises(ScenarioError):
        new_scenario("ur5", followers=0)


# ------------------------------------------------- every arm: elteam new + elteam run

ARMS_FAST = ("ur5", "panda", "kinova")
ARMS_ALL = (
    "ur5", "ur10", "ur5_limited", "ur10_limited", "panda", "kinova", "z1", "b1_z1",
    "anymal_kinova", "xarm7", "so100", "so101", "talos_arm", "baxter", "tiago", "tiago_pro",
)  # fmt: skip


def _first_try(arm: str, tmp_path) -> None:
    import json

    from toolkit.cli import main

    scenario = tmp_path / f"{arm}.toml"
    scenario.write_text(new_scenario(arm))
    out = tmp_path / arm
    argv = ["run", str(scenario), "--out", str(out), "--quiet", "--no-figures", "--no-replay"]
    assert main(argv) == 0
    runs = json.loads((out / "metrics.json").read_text())
    assert len(runs) == 2
    for label, m in runs.items():
        assert m["status"] == "complete" and m["barrier_violations"] == 0, label
        assert m["rms_z1_steady"] <= 1e-2, label
        assert max(m["leader_error_steady"]) <= 5e-2, label


@pytest.mark.parametrize("arm", ARMS_FAST)
def test_three_arms_converge_first_try(arm, tmp_path):
    _first_try(arm, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("arm", [a for a in ARMS_ALL if a not in ARMS_FAST])
def test_every_arm_converges_first_try(arm, tmp_path):
    _first_try(arm, tmp_path)
