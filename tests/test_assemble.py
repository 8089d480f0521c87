"""The one assembly step (toolkit.sim.assemble): the team once, a closed loop per run."""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from conftest import shortened

from toolkit.errors import ConstraintError, ScenarioError
from toolkit.records.record import SIGNALS
from toolkit.scenario import ConstraintSpec, CurveSpec, FollowerSpec, load_scenario, parse_scenario
from toolkit.scenario.leader import LeaderSpec
from toolkit.sim import assemble as assemble_mod
from toolkit.sim.assemble import assemble, assemble_team, default_placements, group_by_joint_count
from toolkit.sim.loop import build, run_once, simulate


@pytest.fixture
def count_exosystems(monkeypatch):
    """How many times ``LeaderSpec.exosystem()`` is called from here on."""
    calls = []
    original = LeaderSpec.exosystem

    def counted(self):
        calls.append(1)
        return original(self)

    monkeypatch.setattr(LeaderSpec, "exosystem", counted)
    return calls


def test_the_leader_exosystem_is_built_once_per_assembly(paper, count_exosystems):
    loop = assemble(shortened(paper, 0.1))
    assert len(count_exosystems) == 1
    assert loop.observer.leader is loop.team.leader


def _packets_and_switching():
    text = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")
    base = tomllib.loads(text)
    base["sim"]["horizon"] = 0.6
    data = copy.deepcopy(base)
    data["graph"]["delay"] = {"kind": "uniform", "low": 0.3, "high": 0.7}
    data["graph"]["loss"] = {"kind": "bernoulli", "p": 0.1}
    data["observer"]["compensate"] = "age"
    packets = parse_scenario(data)
    data = copy.deepcopy(base)
    edges = [["leader", "f1"], ["f1", "f2"], ["f2", "f3"], ["f3", "f4"]]
    data["graph"]["schedule"] = [{"at": 0.0, "edges": data["graph"]["edges"]},
                                 {"at": 0.3, "edges": edges}]  # fmt: skip
    switching = parse_scenario(data)
    return packets, switching


def test_a_whole_run_builds_the_exosystem_once_with_packets_or_switching(count_exosystems):
    packets, switching = _packets_and_switching()
    assert packets.packet_mode and switching.switching is not None
    for sc in (packets, switching):
        count_exosystems.clear()
        rec = run_once(sc)
        assert rec.meta.status == "complete"
        assert len(count_exosystems) == 1, sc.packet_mode


def test_a_team_is_reused_across_laws_and_compensation(paper):
    sc = shortened(paper, 0.1)
    team = assemble_team(sc)
    a = assemble(sc.with_run(law="algorithm2", compensate=True), team)
    b = assemble(sc.with_run(law="pd"), team)
    assert a.team is b.team is team
    assert a.team.plant is b.team.plant is team.plant
    assert a.law.name == "algorithm2" and b.law.name == "pd"
    assert a.observer.compensate and not b.observer.compensate


def test_a_run_on_a_reused_team_gives_the_same_record(paper):
    sc = shortened(paper, 0.1)
    team = assemble_team(sc)
    assemble(sc.with_run(law="pd"), team)  # another run on the team first
    run = sc.with_run(law="algorithm2")
    a = simulate(assemble(run, team))
    b = run_once(run)
    for name in SIGNALS:
        assert np.array_equal(a[name], b[name]), name


def test_a_team_of_another_scenario_is_refused(paper):
    team = assemble_team(shortened(paper, 0.1))
    with pytest.raises(ValueError, match="another team"):
        assemble(shortened(paper, 0.2), team)


def test_team_fits_ignores_only_the_controller_and_the_compensation(paper):
    sc = shortened(paper, 0.1)
    team = assemble_team(sc)
    assert team.fits(sc.with_run(law="sign", compensate="age"))
    moved = dataclasses.replace(sc, followers=(*sc.followers[:3], dataclasses.replace(
        sc.followers[3], q0=(0.1, 0.2))))  # fmt: skip
    assert not team.fits(moved)


def test_the_loop_reads_its_team(paper):
    loop = build(shortened(paper, 0.1))
    team = loop.team
    assert loop.team.groups is team.groups and loop.team.envelope is team.envelope
    np.testing.assert_array_equal(loop.team.offsets, [0, 2, 4, 6, 8])
    assert loop.team.input_offsets == team.input_offsets
    assert loop.team.joint_labels[:3] == ["f1 joint 1", "f1 joint 2", "f2 joint 1"]
    assert len(team.robots) == 4 and len(team.placements) == 4


def test_default_placements_keep_arms_apart():
    out = default_placements(5, reaches=[1.0, 2.0])
    assert len(out) == 5 and out[0].shape == (4, 4)
    np.testing.assert_allclose(out[1][:3, 3], [4.5, 0.0, 0.0])  # 2 * 2.0 + 0.5
    np.testing.assert_allclose(out[3][:3, 3], [0.0, 4.5, 0.0])  # a 3-column grid
    assert default_placements(1)[0][0, 3] == 0.0
    assert default_placements(2)[1][0, 3] == assemble_mod.DEFAULT_SPACING


def test_group_by_joint_count_keeps_first_seen_order():
    groups = group_by_joint_count([2, 3, 2, 6])
    assert list(groups) == [2, 3, 6]
    np.testing.assert_array_equal(groups[2], [0, 2])


def test_per_joint_broadcasts_and_names_the_field():
    offsets = np.array([0, 2, 5])
    np.testing.assert_array_equal(assemble_mod.per_joint(1.5, offsets, "x"), [1.5] * 5)
    np.testing.assert_array_equal(
        assemble_mod.per_joint([1.0, [2.0, 3.0, 4.0]], offsets, "x"), [1, 1, 2, 3, 4]
    )
    with pytest.raises(ScenarioError, match=r"x\[1\]"):
        assemble_mod.per_joint([1.0, [2.0]], offsets, "x")
    with pytest.raises(ScenarioError, match="one entry per follower"):
        assemble_mod.per_joint([1.0], offsets, "x")


def test_heterogeneous_team_runs(paper, tmp_path):
    from toolkit.urdf_gen import ArmParameters, arm_urdf_text

    arm3 = ArmParameters(
        masses=(1.0, 0.8, 0.5), lengths=(0.6, 0.5, 0.4), inertias=(0.03, 0.02, 0.01), name="arm3"
    )
    path = tmp_path / "arm3.urdf"
    path.write_text(arm_urdf_text(arm3))
    F3 = ((0.0, 0.3, 1.0), (0.0, 0.5, 0.0), (0.0, 0.2, -0.3))
    f3 = FollowerSpec("f3", str(path), (1.0, 0.5, -0.3), (0.0, 0.0, 0.0), F3, kind="urdf")
    followers = (*paper.followers[:2], f3, paper.followers[3])
    sc = dataclasses.replace(shortened(paper, 0.3), followers=followers)
    loop = build(sc)
    assert sorted(g.p for g in loop.team.groups) == [2, 3]
    rec = run_once(sc)
    assert rec.meta.status == "complete"
    assert rec["q"].shape[1] == 9
    assert rec.follower_signal("q", 2).shape[1] == 3


def test_literal_eq62_as_bounds_is_refused(paper):
    rates = [0.8, 0.5, 0.35, 0.25]
    c = ConstraintSpec("bounds", CurveSpec(1.8, 15.0, rates), CurveSpec(2.2, 15.0, rates))
    with pytest.raises(ConstraintError, match=r"infeasible|outside"):
        build(dataclasses.replace(paper, constraint=c))


def test_per_follower_gains_reach_the_compiled_laws(paper, tmp_path):
    from toolkit.scenario import parse_scenario
    from toolkit.urdf_gen import ArmParameters, arm_urdf_text

    arm3 = ArmParameters(
        masses=(1.0, 0.8, 0.5), lengths=(0.6, 0.5, 0.4), inertias=(0.03, 0.02, 0.01), name="arm3"
    )
    path = tmp_path / "arm3.urdf"
    path.write_text(arm_urdf_text(arm3))
    data = shortened(paper, 0.2).to_dict()
    data["followers"][2] = {
        "name": "f3",
        "urdf": str(path),
        "q0": [1.0, 0.5, -0.3],
        "F": [[0.0, 0.3, 1.0], [0.0, 0.5, 0.0], [0.0, 0.2, -0.3]],
        "gains": {"algorithm2": {"K2": [30.0, 10.0, 4.0], "k1": 15.0}},
    }
    data["controller"]["law"] = "algorithm2"
    sc = parse_scenario(data)
    assert parse_scenario(sc.to_dict()) == sc
    loop = build(sc)
    law3 = loop.follower_laws[2]
    K1, K2 = law3.law.gains.rows("k1", "K2")
    np.testing.assert_array_equal(law3.gain_matrix[K2], [30.0, 10.0, 4.0])
    assert law3.gains.k1 == 15.0
    np.testing.assert_array_equal(law3.gain_matrix[K1], 15.0)
    assert loop.follower_laws[0].gains.k1 == paper.controller.gains["algorithm2"].k1
    assert run_once(sc).meta.status == "complete"
    # a K2 list that does not fit the arm is refused, naming the field
    data["followers"][2]["gains"]["algorithm2"]["K2"] = [30.0, 10.0]
    with pytest.raises(ScenarioError, match=r"followers\[2\]\.gains\.algorithm2\.K2"):
        parse_scenario(data)
    del data["followers"][2]["gains"]["algorithm2"]["K2"]  # f3 inherits a 2-joint K2
    data["controller"]["gains"]["algorithm2"]["K2"] = [20.0, 20.0]
    with pytest.raises(ScenarioError, match=r"controller\.gains\.algorithm2\.K2"):
        build(parse_scenario(data))


@pytest.fixture
def count_teams(monkeypatch):
    """Scenario names of every team assembled from here on (runner and CLI alike)."""
    import toolkit.run

    calls = []
    original = assemble_mod.assemble_team

    def counted(scenario):
        calls.append(scenario.name)
        return original(scenario)

    monkeypatch.setattr(assemble_mod, "assemble_team", counted)
    monkeypatch.setattr(toolkit.run, "assemble_team", counted)
    return calls


def test_run_scenario_assembles_the_team_once_for_every_run(paper, tmp_path, count_teams):
    from toolkit.run import RunOptions, run_scenario

    summary = run_scenario(
        shortened(paper, 0.05),
        RunOptions(
            tmp_path / "out",
            laws=["algorithm2", "pd"],
            compensation="both",
            figures=False,
            replay=False,
        ),
    )
    assert len(summary.runs) == 4 and summary.ok
    assert count_teams == ["paper"]


def test_run_scenario_reuses_a_team_it_is_given(paper, tmp_path, count_teams):
    from toolkit.run import RunOptions, run_scenario

    sc = shortened(paper, 0.05)
    team = assemble_team(sc)
    count_teams.clear()
    run_scenario(
        sc, RunOptions(tmp_path / "out", laws=["pd"], figures=False, replay=False, team=team)
    )
    assert count_teams == []


def test_run_view_assembles_the_team_once_for_the_view_and_the_runs(
    tmp_path, monkeypatch, count_teams
):
    """``elteam run --view``: one team feeds the live view's metadata and both runs."""
    import toolkit.viz.pacing
    import toolkit.viz.replay
    from toolkit.cli import main
    from toolkit.sim.run_meta import team_meta

    ROOT = Path(__file__).resolve().parents[1]
    text = (ROOT / "examples" / "two_followers.toml").read_text()
    text = text.replace("horizon = 10.0", "horizon = 0.05").replace(
        'urdf = "../urdf/', f'urdf = "{(ROOT / "urdf").as_posix()}/'
    )
    path = tmp_path / "s.toml"
    path.write_text(text)
    views = []

    class FakeView:
        url = "http://127.0.0.1:0/"

        def __init__(self, meta, package_dirs=()):
            views.append(meta)

        def update(self, t, q, force=False):
            pass

    monkeypatch.setattr(toolkit.viz.replay, "LiveView", FakeView)
    monkeypatch.setattr(toolkit.viz.pacing, "RealTimePacer", lambda: lambda t: None)
    out = tmp_path / "out"
    rc = main(["run", str(path), "--view", "--out", str(out), "--quiet", "--no-figures",
               "--no-replay"])  # fmt: skip
    assert rc == 0
    assert len(count_teams) == 1
    assert len(sorted(out.glob("*.npz"))) == 2  # two laws, one team
    sc = load_scenario(path)
    assert views == [team_meta(assemble_team(sc))]
