"""Tests of toolkit.scenario.controller: ``[controller]``, its laws, gains, RBF network
and nominal model; every refusal names the field."""

from __future__ import annotations

import copy

import pytest
from conftest import mutate

from toolkit.control.laws import get_law
from toolkit.errors import ScenarioError
from toolkit.scenario import MAX_LIST, NOMINAL_KEYS, NetworkSpec, NominalSpec, parse_scenario

# ----------------------------------------------------------------------- moved from test_scenario


def test_unknown_law_without_laws_list_names_law(paper_data):
    d = mutate(paper_data, "controller/laws", delete=True)
    d["controller"]["law"] = "pid"
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert info.value.field == "controller.law"
    d["controller"]["law"] = "sign"
    assert parse_scenario(d).controller.laws == ("sign",)


# ----------------------------------------------------------------------- laws and gains


def controller(paper_data, **fields):
    """The paper's ``[controller]`` with ``fields`` replaced, parsed."""
    d = copy.deepcopy(paper_data)
    d["controller"].update(fields)
    return parse_scenario(d).controller


def refused(paper_data, **fields) -> ScenarioError:
    d = copy.deepcopy(paper_data)
    d["controller"].update(fields)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert "\n" not in str(info.value)
    return info.value


def test_the_law_defaults_to_the_first_listed(paper_data):
    d = mutate(paper_data, "controller/law", delete=True)
    d["controller"]["laws"] = ["sign", "pd"]
    c = parse_scenario(d).controller
    assert c.law == "sign" and c.laws == ("sign", "pd")


def test_a_law_listed_twice_is_refused(paper_data):
    err = refused(paper_data, laws=["algorithm1", "pd", "algorithm1"])
    assert err.field == "controller.laws[2]" and "once" in str(err)


def test_unknown_law_lists_the_registered_ones(paper_data):
    err = refused(paper_data, law="lqr")
    assert err.field == "controller.law"
    assert "'algorithm1'" in str(err) and "--plugin" in str(err)


def test_gains_for_falls_back_to_the_law_defaults(paper_data):
    c = controller(paper_data, gains={"sign": {"iota": 40.0}})
    assert c.gains_for("sign").iota == 40.0
    assert c.gains_for("sign").k1 == get_law("sign").gains().k1  # the rest: defaults
    assert c.gains_for("pd") == get_law("pd").gains()  # no table: the law's defaults


def test_per_joint_gains_are_tuples_and_written_back_as_lists(paper_data):
    c = controller(paper_data, gains={"algorithm1": {"K2": [20, "10*2.5"]}})
    assert c.gains["algorithm1"].K2 == (20.0, 25.0)
    d = copy.deepcopy(paper_data)
    d["controller"]["gains"] = {"algorithm1": {"K2": [20, 25]}}
    s = parse_scenario(d)
    assert s.to_dict()["controller"]["gains"]["algorithm1"]["K2"] == [20.0, 25.0]


def test_a_gain_list_is_bounded(paper_data):
    err = refused(paper_data, gains={"pd": {"kp": [1.0] * (MAX_LIST + 1)}})
    assert err.field == "controller.gains.pd.kp"
    err = refused(paper_data, gains={"pd": {"kp": []}})
    assert err.field == "controller.gains.pd.kp"


def test_a_bad_entry_of_a_gain_list_names_its_index(paper_data):
    err = refused(paper_data, gains={"pd": {"kd": [1.0, 2.0, -3.0]}})
    assert err.field == "controller.gains.pd.kd[2]"


# ----------------------------------------------------------------------- network


def test_network_defaults_and_fields(paper_data):
    d = mutate(paper_data, "controller/network", delete=True)
    assert parse_scenario(d).controller.network == NetworkSpec(6, 2.0, "paper")
    net = controller(paper_data, network={"nodes": 9, "centers": "scaled"}).network
    assert net == NetworkSpec(9, 2.0, "scaled")


@pytest.mark.parametrize(
    ("network", "field"),
    [
        ({"nodes": 10_001}, "controller.network.nodes"),
        ({"width": 0}, "controller.network.width"),
        ({"centers": "grid"}, "controller.network.centers"),
        ({"depth": 2}, "controller.network.depth"),
    ],
)
def test_bad_network_names_the_field(paper_data, network, field):
    assert refused(paper_data, network=network).field == field


# ----------------------------------------------------------------------- nominal model


def test_nominal_fields(paper_data):
    c = controller(paper_data, nominal={"robot": "follower_2", "mass_scale": 1.2})
    assert c.nominal == NominalSpec(robot="follower_2", mass_scale=1.2)
    assert c.nominal.describe() == {"robot": "follower_2", "printed": False, "mass_scale": 1.2}
    assert NOMINAL_KEYS == ("robot", "urdf", "printed", "mass_scale", "inertia_scale")


@pytest.mark.parametrize(
    ("nominal", "field", "words"),
    [
        ({"robot": "ur5", "urdf": "arm.urdf"}, "controller.nominal", "at most one"),
        ({"urdf": "arm.urdf", "printed": True}, "controller.nominal", "at most one"),
        ({"printed": "yes"}, "controller.nominal.printed", "true or false"),
        ({"mass_scale": 0.0}, "controller.nominal.mass_scale", "> 0"),
        ({"robot": ""}, "controller.nominal.robot", "non-empty"),
        ({"scale": 2.0}, "controller.nominal.scale", "unknown"),
    ],
)
def test_bad_nominal_names_the_field(paper_data, nominal, field, words):
    err = refused(paper_data, nominal=nominal)
    assert err.field == field and words in str(err)


def test_nominal_must_be_a_table(paper_data):
    assert refused(paper_data, nominal="ur5").field == "controller.nominal"


# ----------------------------------------------------------------------- sampled-data control


def test_rate_makes_the_controller_sampled(paper_data):
    assert not controller(paper_data).sampled
    c = controller(paper_data, rate=100.0)
    assert c.rate == 100.0 and c.sampled
    assert refused(paper_data, rate=-5.0).field == "controller.rate"
