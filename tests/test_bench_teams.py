"""The benchmark's teams: the paper scenario grown to N arms, and UR5 rings."""

from __future__ import annotations

from toolkit import bench
from toolkit.control.graph import LEADER
from toolkit.scenario import load_scenario


def test_four_arm_team_is_the_paper():
    paper = load_scenario()
    team = bench.arm_team(4, 1.0)
    assert team.edges == paper.edges
    assert [(f.source, f.q0) for f in team.followers] == [(f.source, f.q0) for f in paper.followers]
    assert team.constraint == paper.constraint
    assert team.controller.law == "algorithm2"


def test_a_grown_team_cycles_the_paper_arms():
    paper = load_scenario()
    team = bench.arm_team(8, 0.5, law="algorithm1")
    assert team.name == "arm2x8" and team.sim.horizon == 0.5
    assert team.controller.law == "algorithm1"
    assert [f.source for f in team.followers] == [f.source for f in paper.followers] * 2
    edges = {(e.source, e.target) for e in team.edges}
    # the leader feeds the first half, f5..f8 listen to f1..f4 and form a ring
    assert {(LEADER, f"f{i}") for i in range(1, 5)} <= edges
    assert {(f"f{k}", f"f{k + 4}") for k in range(1, 5)} <= edges
    assert {("f5", "f6"), ("f6", "f7"), ("f7", "f8"), ("f8", "f5")} <= edges
    assert len(edges) == len(team.edges) == 12
    assert list(team.constraint.low.rate) == [*bench.teams.PAPER_RATES] * 2
    assert len(team.observer.eta0) == 8


def test_ur5_team_is_a_ring_behind_the_leader():
    team = bench.ur5_team(3, 0.2)
    assert team.name == "ur5x3" and team.sim.horizon == 0.2 and team.sim.record_every == 10
    assert [f.name for f in team.followers] == ["u1", "u2", "u3"]
    assert all(f.kind == "urdf" and f.source == bench.ur5_urdf_path() for f in team.followers)
    assert [f.q0 for f in team.followers] == list(bench.teams.UR5_POSTURES[:3])
    assert [(e.source, e.target) for e in team.edges] == [
        (LEADER, "u1"), ("u1", "u2"), ("u2", "u3"), ("u3", "u1")
    ]  # fmt: skip
    assert all(e.delay == 0.2 for e in team.edges)
    assert team.controller.gains["algorithm2"].K2 == (30.0, 30.0, 15.0, 5.0, 5.0, 2.0)
    assert team.observer.compensate  # delay compensation on


def test_a_single_ur5_has_no_ring():
    team = bench.ur5_team(1)
    assert [(e.source, e.target) for e in team.edges] == [(LEADER, "u1")]
    assert team.sim.horizon == bench.SHORT_HORIZON
