"""Tests of toolkit.plant.merge: merged models, robot groups and the team's argument checks."""

from __future__ import annotations

import numpy as np
import pinocchio
import pytest

from toolkit.errors import ScenarioError
from toolkit.plant import Robot, load_robot, team
from toolkit.plant.merge import (
    NAME_SEPARATOR,
    check_gravity,
    check_placement,
    check_placements,
    check_robots,
    group_robots,
    line_placements,
    merge_models,
    readonly,
)
from toolkit.urdf_gen import TABLE2, ArmParameters, arm_urdf_text


@pytest.fixture(scope="module")
def followers() -> list[Robot]:
    return [load_robot(arm_urdf_text(p)) for p in TABLE2]


def test_line_placements_step_along_y() -> None:
    out = line_placements(3, spacing=0.25)
    assert len(out) == 3
    for k, T in enumerate(out):
        expected = np.eye(4)
        expected[1, 3] = 0.25 * k
        np.testing.assert_array_equal(T, expected)


def test_readonly_copies_and_freezes() -> None:
    a = np.arange(3)
    b = readonly(a)
    assert b.dtype == float and not b.flags.writeable
    a[0] = 7
    assert b[0] == 0.0


def test_merge_prefixes_names_and_places_bases(followers: list[Robot]) -> None:
    placements = [pinocchio.SE3(np.eye(3), np.array([0.0, y, 0.0])) for y in (0.0, 2.0)]
    model, slices = merge_models(followers[:2], placements, 9.8)
    assert slices == (slice(0, 2), slice(2, 4))
    names = list(model.names[1:])
    assert names == [
        f"{r.name}{NAME_SEPARATOR}{n}" for r in followers[:2] for n in list(r.model.names[1:])
    ]
    np.testing.assert_array_equal(model.gravity.linear, [0.0, 0.0, -9.8])
    # the second robot's root joint sits 2 m along +y, its own placement composed on top
    root = model.getJointId(names[2])
    own = followers[1].model.jointPlacements[1]
    np.testing.assert_allclose(
        model.jointPlacements[root].translation, own.translation + np.array([0.0, 2.0, 0.0])
    )
    np.testing.assert_array_equal(
        model.effortLimit, np.concatenate([r.model.effortLimit for r in followers[:2]])
    )


def test_group_robots_respects_the_joint_limit(followers: list[Robot]) -> None:
    three = load_robot(
        arm_urdf_text(ArmParameters(masses=(1, 1, 1), lengths=(1, 1, 1), inertias=(0.1, 0.1, 0.1)))
    )
    robots = [followers[0], three, followers[1], followers[2]]  # 2, 3, 2, 2 joints
    assert group_robots(robots, 64) == [(0, 4)]
    assert group_robots(robots, 5) == [(0, 2), (2, 4)]
    assert group_robots(robots, 4) == [(0, 1), (1, 2), (2, 4)]
    # a robot larger than the limit still gets a group of its own
    assert group_robots(robots, 1) == [(0, 1), (1, 2), (2, 3), (3, 4)]
    assert group_robots([], 4) == []


def test_check_robots_names_the_offender(followers: list[Robot]) -> None:
    assert check_robots(iter(followers[:2])) == tuple(followers[:2])
    with pytest.raises(ScenarioError, match="at least one") as info:
        check_robots([])
    assert info.value.field == "TeamPlant.robots"
    with pytest.raises(ScenarioError, match="got str") as info:
        check_robots([followers[0], "arm.urdf"])
    assert info.value.field == "TeamPlant.robots[1]"
    with pytest.raises(ScenarioError, match="duplicate robot name 'follower_1'") as info:
        check_robots([followers[0], followers[1], followers[0]])
    assert info.value.field == "TeamPlant.robots[2]"


def test_check_placements_default_count_and_shape() -> None:
    default = check_placements(None, 3)
    np.testing.assert_array_equal(default[2].translation, [0.0, 1.0, 0.0])
    with pytest.raises(ScenarioError, match="has 1 entries for 2 robots"):
        check_placements([np.eye(4)], 2)
    with pytest.raises(ScenarioError, match=r"got shape \(3, 3\)") as info:
        check_placements([np.eye(4), np.eye(3)], 2)
    assert info.value.field == "TeamPlant.base_placements[1]"
    with pytest.raises(ScenarioError, match="proper rotation"):
        check_placement(0, np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ScenarioError, match="4x4 homogeneous transform"):
        check_placement(0, "not a matrix")


def test_check_gravity_converts_and_refuses() -> None:
    assert check_gravity(9, 0) == (9.0, 0.0)
    assert isinstance(check_gravity(9, 0)[0], float)
    with pytest.raises(ScenarioError, match="must be numbers"):
        check_gravity("down", 0.0)
    with pytest.raises(ScenarioError, match=r"got -1\.0") as info:
        check_gravity(-1.0, 0.0)
    assert info.value.field == "TeamPlant.gravity"
    with pytest.raises(ScenarioError, match=r"must be in \[0, 1\), got 1\.0") as info:
        check_gravity(9.8, 1.0)
    assert info.value.field == "TeamPlant.disturbance"


def test_names_stay_importable_from_team() -> None:
    assert team.line_placements is line_placements
    assert team.NAME_SEPARATOR == NAME_SEPARATOR == "/"
