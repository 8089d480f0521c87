"""Tests of toolkit.scenario.model: the Scenario, its to_dict (read back by parse_scenario),
with_run, the graph and the output maps."""

from __future__ import annotations

import copy
import dataclasses
import json

import numpy as np
import pytest

from toolkit.control.graph import CommunicationGraph
from toolkit.errors import ScenarioError
from toolkit.scenario import Scenario, parse_scenario

# ----------------------------------------------------------------------- moved from test_scenario


def test_round_trip(scenario):
    assert parse_scenario(scenario.to_dict()) == scenario
    again = parse_scenario(copy.deepcopy(scenario.to_dict()))
    assert again.to_dict() == scenario.to_dict()


def test_round_trip_of_variants(scenario):
    s = scenario.with_run(law="sign", compensate=True)
    assert parse_scenario(s.to_dict()) == s
    assert s.controller.law == "sign" and s.observer.compensate


def test_round_trip_with_per_follower_options(paper_data):
    d = copy.deepcopy(paper_data)
    d["followers"][0]["F"] = [[0, 1, 0], [0, 0, 1]]
    d["followers"][1]["base"] = [[1, 0, 0, 2], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    d["controller"]["gains"]["algorithm1"]["K2"] = [20, 30]
    d["observer"]["eta0"] = [0, 1, 1]
    s = parse_scenario(d)
    assert s.followers[1].base[0][3] == 2.0
    assert s.controller.gains["algorithm1"].K2 == (20.0, 30.0)
    assert parse_scenario(s.to_dict()) == s


def test_with_run_refuses_unknown_law(scenario):
    with pytest.raises(ScenarioError) as info:
        scenario.with_run(law="pid")
    assert info.value.field == "controller.law"


# ----------------------------------------------------------------------- to_dict


def plain_types(x) -> set[str]:
    """Type names of every leaf and container in ``x``."""
    if isinstance(x, dict):
        assert all(isinstance(k, str) for k in x), list(x)
        return {"dict"}.union(*(plain_types(v) for v in x.values()))
    if isinstance(x, list):
        return {"list"}.union(*(plain_types(v) for v in x))
    return {type(x).__name__}


def test_to_dict_is_plain_data_and_survives_json(scenario):
    d = scenario.to_dict()
    assert plain_types(d) <= {"dict", "list", "str", "float", "int", "bool", "NoneType"}
    assert set(d) == {
        "name", "followers", "graph", "leader", "constraint", "controller", "observer", "sim",
        "metrics",
    }  # fmt: skip
    again = parse_scenario(json.loads(json.dumps(d)))
    assert again == scenario


def test_to_dict_writes_the_parsed_values_not_the_strings(scenario):
    d = scenario.to_dict()
    assert d["followers"][0]["q0"] == pytest.approx([np.pi / 5, -np.pi / 3], rel=1e-15)
    assert d["leader"]["S"][0][1] == pytest.approx(0.1 * np.pi, rel=1e-15)
    assert d["graph"]["edges"][2] == {"from": "f1", "to": "f3", "delay": 0.5}
    assert d["controller"]["law"] == "algorithm1"


def test_to_dict_of_a_copy_is_independent(scenario):
    d = scenario.to_dict()
    d["followers"][0]["q0"][0] = 99.0
    d["graph"]["edges"].clear()
    assert scenario.to_dict()["followers"][0]["q0"][0] == pytest.approx(np.pi / 5)
    assert len(scenario.to_dict()["graph"]["edges"]) == 6


def test_base_dir_is_not_part_of_equality(scenario):
    moved = dataclasses.replace(scenario, base_dir="elsewhere")
    assert moved == scenario and moved.base_dir == "elsewhere"


# ----------------------------------------------------------------------- with_run


def test_with_run_returns_a_copy_and_leaves_the_original(scenario):
    s = scenario.with_run(law="pd")
    assert s.controller.law == "pd" and scenario.controller.law == "algorithm1"
    assert s.controller.laws == scenario.controller.laws  # only the single-run law moves
    assert s.followers == scenario.followers and s.edges == scenario.edges
    assert scenario.with_run() == scenario


def test_with_run_age_compensation_switches_to_packets(scenario):
    assert not scenario.packet_mode
    s = scenario.with_run(compensate="age")
    assert s.observer.compensate and s.observer.mode == "age"
    assert s.packet_mode  # age-based compensation reads timestamped packets
    assert parse_scenario(s.to_dict()) == s
    off = s.with_run(compensate=False)
    assert not off.observer.compensate and not off.packet_mode


def test_with_run_refuses_a_bad_compensation(scenario):
    with pytest.raises(ScenarioError) as info:
        scenario.with_run(compensate="sometimes")
    assert "compensate" in info.value.field


# ----------------------------------------------------------------------- graph and output maps


def test_graph_is_the_validated_graph_of_the_followers(scenario):
    g = scenario.graph()
    assert isinstance(g, CommunicationGraph)
    np.testing.assert_array_equal(g.d, [1, 1, 0.5, 0.5])


def test_output_map_is_the_followers_own_or_the_leaders(paper_data):
    d = copy.deepcopy(paper_data)
    d["followers"][2]["F"] = [[1, 0, 0], [0, 0, 2]]
    s = parse_scenario(d)
    np.testing.assert_array_equal(s.output_map(2), [[1, 0, 0], [0, 0, 2]])
    np.testing.assert_array_equal(s.output_map(0), np.array(s.leader.F))
    assert s.output_map(0).shape == (2, 3) and s.output_map(0).dtype == float


def test_scenario_is_frozen(scenario):
    assert isinstance(scenario, Scenario)
    with pytest.raises(dataclasses.FrozenInstanceError):
        scenario.name = "other"
