"""Each follower's law from the scenario: gains, overrides, limits, and a gain that does not
fit an arm named (toolkit.sim.controllers)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shortened

from toolkit.errors import ScenarioError
from toolkit.plant.sources import resolve_robot
from toolkit.scenario import parse_scenario
from toolkit.sim.controllers import follower_laws


def robots_of(scenario):
    return [resolve_robot(f.source, f.kind, name=f.name) for f in scenario.followers]


def scenario_with(paper, law: str, **gains):
    data = shortened(paper, 0.1).to_dict()
    data["controller"]["law"] = law
    data["controller"]["gains"][law].update(gains)
    return parse_scenario(data)


def test_every_follower_gets_the_scenarios_gains_and_its_arms_limits(paper):
    sc = scenario_with(paper, "algorithm2", k1=7.0)
    robots = robots_of(sc)
    law, laws = follower_laws(sc, robots)
    assert law.name == "algorithm2" and len(laws) == len(sc.followers)
    K1, K2 = law.gains.rows("k1", "K2")
    for fl, robot in zip(laws, robots, strict=True):
        assert fl.p == robot.nv == 2
        assert fl.gains.k1 == 7.0 and fl.gains.K2 == 20.0
        np.testing.assert_array_equal(fl.gain_matrix[K1], 7.0)
        np.testing.assert_array_equal(fl.gain_matrix[K2], 20.0)


def test_a_per_joint_gain_list_reaches_each_joint(paper):
    sc = scenario_with(paper, "algorithm2", K2=[30.0, 5.0])
    law, laws = follower_laws(sc, robots_of(sc))
    (K2,) = law.gains.rows("K2")
    for fl in laws:
        np.testing.assert_array_equal(fl.gain_matrix[K2], [30.0, 5.0])


def test_a_follower_override_changes_that_follower_only(paper):
    data = shortened(paper, 0.1).to_dict()
    data["controller"]["law"] = "algorithm1"
    data["followers"][1]["gains"] = {"algorithm1": {"k1": 3.0}}
    sc = parse_scenario(data)
    _, laws = follower_laws(sc, robots_of(sc))
    assert [fl.gains.k1 for fl in laws] == [10.0, 3.0, 10.0, 10.0]


def test_a_gain_list_that_does_not_fit_an_arm_is_refused_naming_the_field(paper):
    sc = scenario_with(paper, "algorithm2", K2=[30.0, 5.0, 1.0])  # the arms have two joints
    with pytest.raises(ScenarioError) as err:
        follower_laws(sc, robots_of(sc))
    assert err.value.field == "controller.gains.algorithm2.K2"
    assert "'f1' has 2 joints" in str(err.value) and "[followers.gains.algorithm2]" in str(
        err.value
    )
