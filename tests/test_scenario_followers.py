"""Tests of toolkit.scenario.followers: the ``[[followers]]`` tables, parsed, written back
and turned into robot options from one field table; every refusal names the field."""

from __future__ import annotations

import copy

import pytest

from toolkit.errors import ScenarioError
from toolkit.scenario import FollowerSpec, parse_scenario

# ----------------------------------------------------------------------- moved from test_scenario


def _every_field(paper_data) -> dict:
    """The paper with follower 0 setting every optional follower field."""
    d = copy.deepcopy(paper_data)
    d["followers"][0].update(
        {
            "qd0": [0.1, -0.2],
            "F": [[0, 1, 0], [0, 0, 1]],
            "base": [[1, 0, 0, 2], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
            "joints": ["joint1", "joint2"],
            "lock": {},
            "package_dirs": ["meshes"],
            "effort": [30.0, 20.0],
            "velocity": 5.0,
            "lower": -3.0,
            "upper": 3.0,
            "armature": [0.01, 0.0],
            "gains": {"algorithm1": {"K2": [25.0, 15.0], "k1": 12.0}},
            "nominal": {"mass_scale": 1.1},
        }
    )
    return d


def test_follower_fields_are_the_spec_fields():
    import dataclasses

    from toolkit.scenario import FOLLOWER_FIELDS, FOLLOWER_KEYS, FOLLOWER_KINDS, FollowerSpec

    assert [f.name for f in FOLLOWER_FIELDS] == [f.name for f in dataclasses.fields(FollowerSpec)]
    # the TOML keys: every attribute but source and kind, which are one of the three kinds
    attrs = {f.name for f in dataclasses.fields(FollowerSpec)} - {"source", "kind"}
    assert attrs | set(FOLLOWER_KINDS) == FOLLOWER_KEYS


def test_every_follower_field_round_trips(paper_data):
    s = parse_scenario(_every_field(paper_data))
    f = s.followers[0]
    assert f.qd0 == (0.1, -0.2) and f.base[0][3] == 2.0 and f.joints == ("joint1", "joint2")
    assert f.effort == (30.0, 20.0) and f.velocity == 5.0 and f.armature == (0.01, 0.0)
    assert f.gain_overrides("algorithm1") == {"K2": (25.0, 15.0), "k1": 12.0}
    assert dict(f.nominal) == {"mass_scale": 1.1}
    written = s.to_dict()["followers"][0]
    assert set(written) == {
        "name", "robot", "q0", "qd0", "F", "base", "joints", "package_dirs",
        "effort", "velocity", "lower", "upper", "armature", "gains", "nominal",
    }  # fmt: skip
    assert written["gains"] == {"algorithm1": {"K2": [25.0, 15.0], "k1": 12.0}}
    assert parse_scenario(s.to_dict()) == s
    # the unset fields of the others are left out of their plain form
    assert set(s.to_dict()["followers"][1]) == {"name", "robot", "q0", "qd0"}


def test_robot_options_come_from_the_table(paper_data):
    d = _every_field(paper_data)
    d["followers"][0]["joints"] = ["joint1"]
    d["followers"][0]["q0"] = [0.5]
    d["followers"][0]["qd0"] = [0.0]
    d["followers"][0]["F"] = [[0, 1, 0]]
    d["followers"][0]["lock"] = {"joint2": 0.25}
    d["followers"][0]["effort"] = 30.0
    d["followers"][0]["armature"] = 0.01
    d["followers"][0]["gains"] = {}
    f = parse_scenario(d).followers[0]
    assert f.robot_options() == {
        "joints": ("joint1",),
        "lock": {"joint2": 0.25},
        "package_dirs": ("meshes",),
        "effort": 30.0,
        "velocity": 5.0,
        "lower": -3.0,
        "upper": 3.0,
        "armature": 0.01,
    }


def test_unknown_follower_key_lists_the_table_keys(paper_data):
    from toolkit.scenario import FOLLOWER_KEYS

    d = copy.deepcopy(paper_data)
    d["followers"][2]["stiffness"] = 3.0
    with pytest.raises(ScenarioError, match=r"followers\[2\]\.stiffness") as info:
        parse_scenario(d)
    assert str(sorted(FOLLOWER_KEYS)) in str(info.value)


def test_follower_gain_lengths_follow_the_law_rule(paper_data):
    """A follower's own per-joint gain fits as the law's matrix takes it: one entry
    (for every joint) or one per joint; another length is refused at parse time."""
    d = copy.deepcopy(paper_data)
    d["followers"][1]["gains"] = {"algorithm1": {"K2": [25.0]}}
    assert parse_scenario(d).followers[1].gain_overrides("algorithm1") == {"K2": (25.0,)}
    d["followers"][1]["gains"] = {"algorithm1": {"K2": [25.0, 15.0, 5.0]}}
    with pytest.raises(ScenarioError, match=r"followers\[1\]\.gains\.algorithm1\.K2.*per joint"):
        parse_scenario(d)


# ----------------------------------------------------------------------- one table each


def followers(paper_data, i: int = 0, **fields) -> tuple[FollowerSpec, ...]:
    d = copy.deepcopy(paper_data)
    d["followers"][i].update(fields)
    return parse_scenario(d).followers


def refused(paper_data, i: int = 0, drop=(), **fields) -> ScenarioError:
    d = copy.deepcopy(paper_data)
    d["followers"][i].update(fields)
    for key in drop:
        del d["followers"][i][key]
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert "\n" not in str(info.value)
    return info.value


def test_defaults_of_an_unset_follower(paper_data):
    d = copy.deepcopy(paper_data)
    del d["followers"][3]["name"]
    f = parse_scenario(d).followers[3]
    assert f.name == "f4"  # f{i + 1}
    assert f.kind == "robot" and f.source == "follower_4"
    assert f.qd0 == (0.0, 0.0) and f.F is None and f.base is None and f.joints is None
    assert f.lock == () and f.gains == () and f.nominal == ()
    assert f.gain_overrides("algorithm1") == {}


def test_the_three_kinds_of_source(paper_data):
    text = "<robot name='x'/>"
    d = copy.deepcopy(paper_data)
    del d["followers"][0]["robot"]
    d["followers"][0]["urdf_text"] = "  " + text
    assert parse_scenario(d).followers[0].kind == "urdf_text"
    d["followers"][0] = {"name": "f1", "urdf": "arm.urdf", "q0": [0, 0]}
    f = parse_scenario(d).followers[0]
    assert (f.kind, f.source) == ("urdf", "arm.urdf")


@pytest.mark.parametrize(
    ("fields", "drop", "field", "words"),
    [
        ({"urdf": "arm.urdf"}, (), "followers[0]", "exactly one"),
        ({}, ("robot",), "followers[0]", "exactly one"),
        ({"urdf_text": "robot"}, ("robot",), "followers[0].urdf_text", "URDF XML"),
        ({"joints": ["a", "a"], "q0": [0, 0]}, (), "followers[0].joints", "unique"),
        ({"joints": []}, (), "followers[0].joints", "at least one"),
        ({"joints": ["a", "b"], "q0": [0, 0, 0]}, (), "followers[0].q0", "2 entries"),
        (
            {"joints": ["a", "b"], "lock": {"b": 0.1}},
            (),
            "followers[0].lock.b",
            "both kept",
        ),
        ({"lock": [1, 2]}, (), "followers[0].lock", "table"),
        ({"lock": {"c": "x"}}, (), "followers[0].lock.c", "cannot read"),
        ({"effort": 0.0}, (), "followers[0].effort", "> 0"),
        ({"velocity": [5.0, -1.0]}, (), "followers[0].velocity[1]", "> 0"),
        ({"armature": -0.1}, (), "followers[0].armature", ">= 0"),
        ({"upper": []}, (), "followers[0].upper", "non-empty"),
        ({"gains": {"pid": {}}}, (), "followers[0].gains.pid", "unknown law"),
        ({"gains": {"pd": {"kp": -1.0}}}, (), "followers[0].gains.pd.kp", "kp"),
        ({"gains": []}, (), "followers[0].gains", "table of tables"),
        ({"nominal": {"mass_scale": -1.0}}, (), "followers[0].nominal.mass_scale", "> 0"),
    ],
)
def test_bad_follower_fields_name_the_field(paper_data, fields, drop, field, words):
    err = refused(paper_data, 0, drop, **fields)
    assert err.field == field, str(err)
    assert words in str(err)


def test_limit_overrides_keep_number_or_tuple(paper_data):
    f = followers(paper_data, 1, effort=[30, "pi"], lower=-2.0, armature=0)[1]
    assert f.effort == (30.0, pytest.approx(3.14159265)) and f.lower == -2.0
    assert f.armature == 0.0 and f.upper is None


def test_common_package_dirs_come_after_a_followers_own(paper_data):
    d = copy.deepcopy(paper_data)
    d["package_dirs"] = ["common", "shared"]
    d["followers"][0]["package_dirs"] = ["own", "shared"]
    fs = parse_scenario(d, base_dir=".").followers
    assert fs[0].package_dirs == ("own", "shared", "common")
    assert fs[1].package_dirs == ("common", "shared")


def test_lock_is_written_back_as_a_table(paper_data):
    d = copy.deepcopy(paper_data)
    d["followers"][0].update({"joints": ["joint1"], "q0": [0.1], "F": [[0, 1, 0]]})
    d["followers"][0]["lock"] = {"joint2": "pi/4"}
    s = parse_scenario(d)
    assert s.followers[0].lock == (("joint2", pytest.approx(0.785398163)),)
    written = s.to_dict()["followers"][0]
    assert written["lock"] == {"joint2": s.followers[0].lock[0][1]}
    assert parse_scenario(s.to_dict()) == s


def test_too_many_or_no_followers(paper_data):
    for bad in ([], None, "f1"):
        d = copy.deepcopy(paper_data)
        d["followers"] = bad
        with pytest.raises(ScenarioError) as info:
            parse_scenario(d)
        assert info.value.field == "followers"
