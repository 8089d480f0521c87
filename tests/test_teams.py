"""Teams of arbitrary arms: posture leaders, layouts, bad input, and end-to-end runs.

Measured on the example scenarios (10 s, 5 % disturbance, delay compensation on):

======================  ==========  =====================  ===========  ==============
scenario                law         RMS Z1 after 5 s        max |Z1|     max |q - q_L|
                                    (worst follower) [rad]  [rad]        after 5 s [rad]
======================  ==========  =====================  ===========  ==============
ur5_team (4 UR5, ring)  algorithm1  0.0020                 0.070        0.013
ur5_team                algorithm2  0.0015                 0.060        0.011
mixed_team              algorithm1  0.0011 (UR5)           0.060        0.0032
mixed_team              algorithm2  0.0002 (UR5)           0.055        0.0007
======================  ==========  =====================  ===========  ==============

The slow tests assert bounds about twice these.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from toolkit.control.leader import LeaderError, LeaderLimitError, posture_leader
from toolkit.errors import ScenarioError
from toolkit.scenario import load_scenario, parse_scenario
from toolkit.sim.loop import build, default_placements, run_once
from toolkit.urdf_gen import ArmParameters, arm_urdf_text

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
UR5_Q0 = [0.0, -1.2, 1.5, -1.9, -1.57, 0.0]


def team(followers: list[dict], **leader) -> dict:
    """A scenario dict: the followers on a chain from the leader, posture leader by default."""
    names = [f["name"] for f in followers]
    edges = [["leader", names[0]], *([a, b] for a, b in itertools.pairwise(names))]
    return {
        "name": "t",
        "sim": {"horizon": 1.0, "step": 0.001, "record_every": 10, "disturbance": 0.05},
        "followers": followers,
        "graph": {"delay": 0.0, "edges": edges},
        "leader": leader or {"posture": {"amplitude": 0.2, "omega": 0.5}},
        "constraint": {
            "kind": "envelope",
            "ka": {"offset": 0.1, "amplitude": 0.3, "rate": 0.5},
            "kb": {"offset": 0.1, "amplitude": 0.3, "rate": 0.5},
        },
        "controller": {"laws": ["algorithm1"], "network": {"centers": "scaled"}},
    }


def envelope_margin(rec) -> float:
    """Smallest distance of Z1 to its barrier over the run [rad]."""
    Z1 = rec["Z1"]
    return float(np.min(np.minimum(rec["ka"] + Z1, rec["kb"] - Z1)))


def per_follower(rec, name: str, t_from: float = 5.0) -> dict[str, float]:
    late = rec["t"] >= t_from
    out = {}
    for i, f in enumerate(rec.meta.followers):
        Z1 = rec.follower_signal("Z1", i)
        err = rec.follower_signal("q", i) - rec.follower_signal("q_leader", i)
        out[f] = {
            "rms": float(np.sqrt(np.mean(Z1[late] ** 2))),
            "max": float(np.abs(Z1).max()),
            "lead": float(np.abs(err[late]).max()),
        }[name]
    return out


# --------------------------------------------------------------------------- posture leader


def test_posture_leader_starts_at_the_nominal_and_stays_in_range() -> None:
    nominal = [np.array([0.5, -1.0]), np.array([0.1, 0.2, 0.3])]
    exo, F = posture_leader(nominal, [0.2, [0.1, 0.2, 0.3]], [0.5, [0.5, 1.0, 0.5]], phase=0.0)
    assert exo.m == 5  # two frequencies and a constant
    assert [f.shape for f in F] == [(2, 5), (3, 5)]
    for f, x in zip(F, nominal, strict=True):
        np.testing.assert_allclose(f @ exo.v0, x, atol=1e-15)
    t = np.linspace(0, 4 * math.pi, 400)
    q = exo.state(t) @ F[1].T
    amp, omega = np.array([0.1, 0.2, 0.3]), np.array([0.5, 1.0, 0.5])
    np.testing.assert_allclose(q, nominal[1] + amp * np.sin(omega * t[:, None]), atol=1e-9)


def test_posture_leader_refuses_to_leave_the_limits() -> None:
    lower, upper = [np.array([-1.0, -1.0])], [np.array([1.0, 0.3])]
    with pytest.raises(LeaderLimitError, match=r"'arm' joint 'elbow'.*\[0, 0\.4\]") as info:
        posture_leader(
            [[0.0, 0.2]],
            0.2,
            0.5,
            lower,
            upper,
            0.05,
            names=["arm"],
            joint_names=[["shoulder", "elbow"]],
        )
    e = info.value
    assert (e.follower, e.joint, e.follower_name, e.joint_name) == (0, 1, "arm", "elbow")
    assert (e.low, e.high, e.upper, e.margin) == pytest.approx((0.0, 0.4, 0.3, 0.05))
    posture_leader([[0.0, 0.0]], 0.2, 0.5, lower, upper, 0.05)  # inside: accepted
    with pytest.raises(LeaderLimitError, match="velocity limit"):
        posture_leader([[0.0, 0.0]], 0.2, 5.0, velocity=[np.array([10.0, 0.5])])
    with pytest.raises(LeaderError, match="> 0"):
        posture_leader([[0.0]], 0.2, 0.0)
    with pytest.raises(LeaderError, match="one value per joint"):
        posture_leader([[0.0, 0.0]], [[0.1]], 0.5)


def test_posture_scenario_gives_each_follower_its_own_F() -> None:
    data = team(
        [
            {"name": "u", "robot": "ur5", "q0": UR5_Q0},
            {"name": "f", "robot": "follower_1", "q0": [0.5, 0.5]},
        ]
    )
    sc = parse_scenario(data)
    assert sc.output_map(0).shape == (6, 3) and sc.output_map(1).shape == (2, 3)
    v0 = np.array(sc.leader.v0)
    np.testing.assert_allclose(sc.output_map(0) @ v0, UR5_Q0)
    np.testing.assert_allclose(np.array(sc.observer.eta0), [v0, v0])  # eta0 defaults to v0
    assert parse_scenario(sc.to_dict()) == sc
    loop = build(sc)
    assert sorted(g.p for g in loop.team.groups) == [2, 6]


# --------------------------------------------------------------------------- bad input


def test_unknown_robot_name_lists_the_names_offered() -> None:
    sc = parse_scenario(team([{"name": "u", "robot": "ur55", "q0": UR5_Q0}]))
    with pytest.raises(ScenarioError, match="unknown robot name") as info:
        build(sc)
    assert info.value.field == "followers[0].robot" and info.value.value == "ur55"
    assert "follower_1" in str(info.value) and "'ur5'" in str(info.value)


def test_joints_entry_not_in_the_model_lists_its_joints() -> None:
    f = {"name": "p", "robot": "panda", "joints": ["panda_joint1", "panda_joint8"], "q0": [0, 0]}
    with pytest.raises(ScenarioError, match="'panda_joint8' is not a movable joint") as info:
        build(parse_scenario(team([f])))
    assert info.value.field == "followers[0].joints"
    assert "panda_finger_joint1" in str(info.value)
    f = {"name": "p", "robot": "panda", "lock": {"panda_fingr_joint1": 0.0}, "q0": [0] * 8}
    with pytest.raises(ScenarioError, match="cannot lock 'panda_fingr_joint1'") as info:
        build(parse_scenario(team([f])))
    assert info.value.field == "followers[0].lock"
    # joints fixes the joint count, so a q0 of another length fails at parse time
    f = {"name": "p", "robot": "panda", "joints": ["panda_joint1"], "q0": [0, 0]}
    with pytest.raises(ScenarioError, match=r"followers\[0\]\.q0: must have 1 entries"):
        parse_scenario(team([f]))


def test_output_map_that_does_not_match_the_arm() -> None:
    leader = {"S": [[0, 0.5, 0], [-0.5, 0, 0], [0, 0, 0]], "v0": [0, 1, 1]}
    F6 = [[0, 0.1, q] for q in UR5_Q0]
    ok = {"name": "u", "robot": "ur5", "q0": UR5_Q0, "F": F6}
    sc = team([ok], **leader, F=F6)
    sc["observer"] = {"eta0": [0, 1, 1]}  # Z1(0) = 0 (the default eta0 = 0 gives Z1(0) = q0)
    build(parse_scenario(sc))
    short = dict(ok, F=F6[:2])  # 2 rows for a 6-joint arm
    with pytest.raises(ScenarioError, match="must have 6 rows") as info:
        parse_scenario(team([short], **leader, F=F6))
    assert info.value.field == "followers[0].F"
    wide = dict(ok, F=[[*r, 0.0] for r in F6])  # 4 columns for a 3-state leader
    with pytest.raises(ScenarioError, match=r"shape \(6, 3\)") as info:
        parse_scenario(team([wide], **leader, F=F6))
    assert info.value.field == "followers[0].F"
    # q0 and F agree with each other (2 joints) but the arm has 6
    two = {"name": "u", "robot": "ur5", "q0": [0, 0], "F": [[0, 0.1, 0], [0, 0.1, 0]]}
    with pytest.raises(ScenarioError, match="has 6 joints") as info:
        build(parse_scenario(team([two], **leader, F=F6[:2])))
    assert info.value.field == "followers[0].q0"
    with pytest.raises(ScenarioError, match=r"come from \[leader\.posture\]"):
        parse_scenario(team([ok]))


def test_leader_leaving_the_joint_limits_is_refused_before_the_run() -> None:
    # UR5 elbow limits are ±pi: 3.0 + 0.2 > pi - 0.1
    q0 = [0.0, -1.2, 3.0, -1.9, -1.57, 0.0]
    sc = parse_scenario(team([{"name": "u", "robot": "ur5", "q0": q0}]))
    with pytest.raises(ScenarioError, match=r"'u' joint 'elbow_joint' spans \[2\.8, 3\.2\]") as e:
        build(sc)
    assert e.value.field == "leader.posture"
    assert isinstance(e.value.__cause__, LeaderLimitError)
    assert e.value.__cause__.upper == pytest.approx(math.pi)


def test_duplicate_follower_names_are_refused() -> None:
    f = {"name": "u", "robot": "ur5", "q0": UR5_Q0}
    with pytest.raises(ScenarioError, match="unique") as info:
        parse_scenario(team([f, dict(f)]))
    assert info.value.field == "followers[1].name"


def test_follower_fields_are_checked_at_parse_time() -> None:
    base = {"name": "u", "robot": "ur5", "q0": UR5_Q0}
    for extra, match in [
        ({"urdf": "x.urdf"}, "exactly one of"),
        ({"effort": -1.0}, "effort: must be > 0"),
        ({"armature": [-0.1]}, r"armature\[0\]: must be >= 0"),
        ({"lock": [1, 2]}, "must be a table"),
        ({"joints": []}, "keep at least one joint"),
        ({"package_dirs": "meshes"}, "list of strings"),
        ({"colour": 1}, "unknown field"),
    ]:
        with pytest.raises(ScenarioError, match=match):
            parse_scenario(team([{**base, **extra}]))


def test_scenario_options_reach_the_robot(tmp_path: Path) -> None:
    (tmp_path / "meshes").mkdir()
    data = team(
        [
            {
                "name": "p",
                "robot": "panda",
                "lock": {"panda_finger_joint1": 0.01, "panda_finger_joint2": 0.01},
                "armature": 0.02,
                "effort": 20.0,
                "q0": [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785],
            },
            {
                "name": "d",
                "robot": "double_pendulum",
                "effort": 3.0,
                "velocity": 8.0,
                "lower": -3.0,
                "upper": 3.0,
                "q0": [0.3, 0.2],
            },
        ]
    )
    data["package_dirs"] = ["meshes"]
    sc = parse_scenario(data, base_dir=str(tmp_path))
    assert parse_scenario(sc.to_dict(), base_dir=str(tmp_path)) == sc
    loop = build(sc)
    panda, pendulum = loop.team.plant.robots
    assert panda.nv == 7 and panda.locked["panda_finger_joint2"] == 0.01
    np.testing.assert_array_equal(panda.limits.effort, 20.0)
    np.testing.assert_allclose(panda.model.armature, 0.02)
    assert panda.package_dirs[0] == str((tmp_path / "meshes").resolve())
    np.testing.assert_array_equal(pendulum.limits.upper, [3.0, 3.0])
    # the merged plant has the armature too
    np.testing.assert_allclose(loop.team.plant.model.armature[:7], 0.02)


# --------------------------------------------------------------------------- layout


def test_default_grid_keeps_arms_apart() -> None:
    sc = parse_scenario(team([{"name": f"u{k}", "robot": "ur5", "q0": UR5_Q0} for k in range(4)]))
    loop = build(sc)
    bases = [b[:3, 3] for b in loop.team.plant.base_placements]
    reach = [r.reach for r in loop.team.plant.robots]
    for i in range(4):
        for j in range(i + 1, 4):
            assert np.linalg.norm(bases[i] - bases[j]) >= reach[i] + reach[j] + 0.5 - 1e-12
    assert np.linalg.norm(bases[1] - bases[0]) < 3.5  # UR5s are not spaced like 2 m arms
    # the paper's Table-2 arms (reach 2.0 m) keep their 4.5 m grid
    paper = build(load_scenario())
    assert paper.team.plant.base_placements[1][0, 3] == pytest.approx(4.5)
    assert default_placements(2)[1][0, 3] == 4.5
    assert default_placements(2, 1.0)[1][0, 3] == 1.0


# --------------------------------------------------------------------------- runs


def own_arm_team(tmp_path: Path) -> dict:
    arm = ArmParameters(
        masses=(2.0, 1.5, 1.0),
        lengths=(0.5, 0.4, 0.3),
        inertias=(0.05, 0.03, 0.01),
        effort_limit=(40.0, 25.0, 10.0),
        velocity_limit=5.0,
        name="mine",
    )
    (tmp_path / "mine.urdf").write_text(arm_urdf_text(arm))
    data = team(
        [
            {"name": "m1", "urdf": "mine.urdf", "q0": [0.8, -0.6, 0.4]},
            {"name": "t1", "robot": "follower_1", "q0": [1.0, 0.5]},
            {"name": "m2", "urdf_text": arm_urdf_text(arm), "q0": [1.0, -0.9, 0.6]},
        ]
    )
    data["graph"]["delay"] = 0.1
    data["observer"] = {"compensate": True}
    data["controller"]["gains"] = {
        "algorithm1": {"k1": 20.0, "K2": 8.0, "alpha": 20.0, "mu": 0.01},
        "algorithm2": {"k1": 20.0, "K2": 8.0, "alpha": 20.0, "iota": 2.0},
    }
    return data


def test_user_urdf_team_runs(tmp_path: Path) -> None:
    sc = parse_scenario(own_arm_team(tmp_path), base_dir=str(tmp_path))
    rec = run_once(sc.with_run(law="algorithm2"))
    assert rec.meta.status == "complete", rec.meta.fault
    assert rec["q"].shape[1] == 3 + 2 + 3
    assert envelope_margin(rec) > 0.05


def test_example_scenarios_load_and_build() -> None:
    for name in ("ur5_team", "mixed_team"):
        sc = load_scenario(EXAMPLES / f"{name}.toml")
        loop = build(sc)  # robots, posture limits, envelope feasibility
        assert sc.sim.horizon == 10.0 and sc.sim.record_every in (10, 20)
        assert sc.controller.network.centers == "scaled"
        assert loop.team.plant.n_robots == 4


@pytest.mark.slow
@pytest.mark.parametrize("law", ["algorithm1", "algorithm2"])
def test_ur5_team_stays_inside_its_envelopes(law: str) -> None:
    sc = load_scenario(EXAMPLES / "ur5_team.toml").with_run(law=law)
    assert [(e.source, e.target, e.delay) for e in sc.edges] == [
        ("leader", "u1", 0.2),
        ("u1", "u2", 0.2),
        ("u2", "u3", 0.2),
        ("u3", "u4", 0.2),
        ("u4", "u1", 0.2),
    ]
    rec = run_once(sc)
    assert rec.meta.status == "complete", rec.meta.fault
    assert rec["t"][-1] == pytest.approx(10.0)
    assert envelope_margin(rec) > 0.05  # no violation, and not close
    assert max(per_follower(rec, "rms").values()) < 0.005
    assert max(per_follower(rec, "max").values()) < 0.15
    assert max(per_follower(rec, "lead").values()) < 0.03


@pytest.mark.slow
@pytest.mark.parametrize(("law", "bound"), [("algorithm1", 0.003), ("algorithm2", 0.001)])
def test_mixed_team_tracks(law: str, bound: float) -> None:
    sc = load_scenario(EXAMPLES / "mixed_team.toml").with_run(law=law)
    rec = run_once(sc)
    assert rec.meta.status == "complete", rec.meta.fault
    assert rec["t"][-1] == pytest.approx(10.0)
    assert envelope_margin(rec) > 0.05
    rms = per_follower(rec, "rms")
    assert set(rms) == {"panda", "ur5", "so100", "kinova"}
    assert all(v < bound for v in rms.values()), rms
    assert max(per_follower(rec, "lead").values()) < 3 * bound


@pytest.mark.slow
def test_own_arm_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sys.path.insert(0, str(EXAMPLES))
    try:
        import own_arm
    finally:
        sys.path.remove(str(EXAMPLES))
    sc = load_scenario(own_arm.write_inputs(tmp_path))
    for law in sc.controller.laws:
        rec = run_once(sc.with_run(law=law))
        assert rec.meta.status == "complete", rec.meta.fault
        assert envelope_margin(rec) > 0.05
        assert max(per_follower(rec, "rms").values()) < 0.005
    monkeypatch.setattr(sys, "argv", ["own_arm.py", "--out", str(tmp_path / "o"), "--no-replay"])
    with pytest.raises(SystemExit) as info:
        own_arm.main()
    assert info.value.code == 0


def test_heterogeneous_scenario_copies_are_independent() -> None:
    data = team([{"name": "u", "robot": "ur5", "q0": UR5_Q0}])
    before = copy.deepcopy(data)
    sc = parse_scenario(data)
    assert data == before  # parsing never mutates the input
    assert dataclasses.replace(sc, name="x").followers == sc.followers
