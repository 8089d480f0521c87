"""Tests of toolkit.scenario.caps: each part of a scenario is refused past its cap, where it
is parsed, naming the field."""

from __future__ import annotations

import copy

import pytest

from toolkit.errors import ScenarioError
from toolkit.scenario import caps
from toolkit.scenario.load import parse_scenario


@pytest.fixture(scope="module")
def paper_data() -> dict:
    import tomllib
    from importlib.resources import files

    return tomllib.loads((files("toolkit") / "scenarios" / "paper.toml").read_text("utf-8"))


def test_every_cap_is_a_positive_whole_number():
    for name in caps.__all__:
        value = getattr(caps, name)
        assert isinstance(value, int) and value > 0, name


def test_a_horizon_past_max_steps_is_refused_at_sim_horizon(paper_data):
    d = copy.deepcopy(paper_data)
    d["sim"]["horizon"] = (caps.MAX_STEPS + 1) * d["sim"]["step"]
    with pytest.raises(ScenarioError, match=r"sim\.horizon") as err:
        parse_scenario(d)
    assert str(caps.MAX_STEPS) in str(err.value) or f"{caps.MAX_STEPS:.0e}" in str(err.value)


def test_a_per_joint_list_past_max_list_is_refused(paper_data):
    d = copy.deepcopy(paper_data)
    d["controller"]["gains"]["algorithm1"]["K2"] = [1.0] * (caps.MAX_LIST + 1)
    with pytest.raises(ScenarioError, match=r"K2") as err:
        parse_scenario(d)
    assert f"1 to {caps.MAX_LIST} entries" in str(err.value)
