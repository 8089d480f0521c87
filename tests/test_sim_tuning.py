"""Tests of toolkit.sim.tuning: ``gains.<law> = "auto"``, gains from the model.

Closed-form checks of the design rules on the paper team and a UR5 team, hand-set
values kept as set, and the derived values in the record's metadata."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest

from toolkit.errors import ControllerError, ScenarioError
from toolkit.scenario import load_scenario, parse_scenario
from toolkit.sim import tuning
from toolkit.sim.assemble import assemble, assemble_team
from toolkit.sim.generate import new_scenario
from toolkit.sim.loop import simulate

RK4_LIMIT = 2.8


def _auto(data: dict, laws=("algorithm1", "algorithm2")) -> dict:
    d = copy.deepcopy(data)
    d["controller"]["laws"] = list(laws)
    d["controller"]["law"] = laws[0]
    d["controller"]["gains"] = {law: "auto" for law in laws}
    return d


@pytest.fixture(scope="module")
def paper_team():
    d = _auto(tomllib.loads(_paper_text()))
    return assemble_team(parse_scenario(d))


@pytest.fixture(scope="module")
def ur5_team():
    return assemble_team(parse_scenario(tomllib.loads(new_scenario("ur5", horizon=2.0))))


def _paper_text() -> str:
    from importlib import resources

    return resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")


def _closed_form_velocity_gain(fig: tuning.ModelFigures, k1: float = 20.0) -> np.ndarray:
    m = np.asarray(fig.inertia)
    x = 1.0 / np.square(fig.half_width)
    K = np.maximum(tuning.OMEGA, 1.5 * np.sqrt(x / m)) * m
    K = np.maximum(K, (np.asarray(fig.gravity) / tuning.HOLD_ERROR - x) / k1)
    return np.minimum(K, np.asarray(fig.effort) / (k1 * np.minimum(fig.half_width, 0.1)))


@pytest.mark.parametrize("team_name", ["paper_team", "ur5_team"])
def test_algorithm1_closed_form(team_name, request):
    team = request.getfixturevalue(team_name)
    auto = tuning.auto_gains(team, "algorithm1")
    for vals, fig, ratio in zip(auto.values, auto.figures, auto.stability, strict=True):
        K2 = np.asarray(vals["K2"])
        m = np.asarray(fig.inertia)
        K = _closed_form_velocity_gain(fig)
        # the budget only lowers gains, and the achieved figure is within it
        assert np.all(K2 <= K * (1 + 1e-9))
        assert ratio <= tuning.BUDGET * 1.01 < RK4_LIMIT
        if ratio < tuning.BUDGET * 0.99:  # the budget did not bind: the rule itself
            np.testing.assert_allclose(K2, K, rtol=1e-12)
        np.testing.assert_allclose(vals["k1"], np.minimum(20.0, K2 / m / 3.0), rtol=1e-12)
        assert vals["mu"] == 0.01 and vals["beta"] == 1.0
        assert fig.lambda_min > 0 and fig.lambda_max >= fig.lambda_min
        assert np.all(np.asarray(fig.inertia) >= fig.lambda_min * (1 - 1e-12))


def test_paper_arms_budget_does_not_bind(paper_team):
    """2-link arms of 0.2 kg·m² at 1 ms are far from the step's bound: the rule holds."""
    auto = tuning.auto_gains(paper_team, "algorithm1")
    assert max(auto.stability) < tuning.BUDGET
    for vals, fig in zip(auto.values, auto.figures, strict=True):
        np.testing.assert_allclose(vals["K2"], _closed_form_velocity_gain(fig), rtol=1e-12)
        # the documented scalar rule, (K2 + iota/delta) h / lambda_min < 2.8, holds as well
        assert max(vals["K2"]) * paper_team.scenario.sim.step / fig.lambda_min < RK4_LIMIT


def test_algorithm2_splits_the_budget(ur5_team):
    a1 = tuning.auto_gains(ur5_team, "algorithm1")
    a2 = tuning.auto_gains(ur5_team, "algorithm2")
    for v1, v2 in zip(a1.values, a2.values, strict=True):
        K = np.asarray(v1["K2"])
        K2, iota, delta = (np.asarray(v2[k]) for k in ("K2", "iota", "delta"))
        np.testing.assert_allclose(K2, 2.0 / 3.0 * K, rtol=1e-12)
        np.testing.assert_allclose(K2 + iota / delta, K, rtol=1e-9)
        assert "mu" not in v2
    assert max(a2.stability) <= tuning.BUDGET * 1.01


def test_ur5_stability_rule_per_joint(ur5_team):
    auto = tuning.auto_gains(ur5_team, "algorithm2")
    fig, masses = tuning.team_figures(ur5_team)[0]
    law_gains = assemble(ur5_team.scenario.with_run(law="algorithm2"), ur5_team).follower_laws
    K = tuning.total_velocity_gain(_gains_of(law_gains[0]), 6)
    assert tuning.stiffness_ratio(masses, K, 0.001) == pytest.approx(auto.stability[0])
    # the per-joint form is never above the documented scalar bound
    assert auto.stability[0] <= K.max() * 0.001 / fig.lambda_min


def _gains_of(follower_law):
    return follower_law.gains


@pytest.mark.parametrize("law", tuning.AUTO_LAWS)
def test_every_builtin_law_has_a_design(ur5_team, law):
    auto = tuning.auto_gains(ur5_team, law)
    assert len(auto.values) == 4 and all(auto.values)
    assert max(auto.stability) < RK4_LIMIT
    if law == "computed_torque":
        v = auto.values[0]
        assert v["kd"] == pytest.approx(2.0 * np.sqrt(v["kp"]))


def test_hand_set_values_stay():
    d = tomllib.loads(new_scenario("ur5", horizon=2.0))
    d["controller"]["gains"]["algorithm1"] = {"auto": True, "k1": 15.0}
    d["followers"][1]["gains"] = {"algorithm1": {"K2": [9.0, 9.0, 9.0, 1.0, 1.0, 1.0]}}
    sc = parse_scenario(d)
    assert sc.controller.hand_set("algorithm1") == ("k1",)
    back = sc.to_dict()["controller"]["gains"]["algorithm1"]
    assert back == {"auto": True, "k1": 15.0}
    assert parse_scenario(sc.to_dict()).controller.auto == sc.controller.auto
    loop = assemble(sc.with_run(law="algorithm1"))
    gains = [f.gains for f in loop.follower_laws]
    assert all(g.k1 == 15.0 for g in gains)
    assert gains[1].K2 == (9.0, 9.0, 9.0, 1.0, 1.0, 1.0)
    assert loop.auto_gains.values[0]["K2"] == gains[0].K2
    assert "k1" not in loop.auto_gains.values[0] and "K2" not in loop.auto_gains.values[1]
    assert loop.auto_gains.hand_set == ("k1",)


def test_hand_set_scenario_without_auto_is_unchanged():
    sc = load_scenario()
    loop = assemble(sc)
    assert loop.auto_gains is None
    assert loop.follower_laws[0].gains == sc.controller.gains["algorithm1"]


def test_metadata_holds_the_auto_gains(ur5_team):
    sc = ur5_team.scenario
    d = sc.to_dict()
    assert d["controller"]["gains"]["algorithm1"] == "auto"
    assert parse_scenario(d).controller.auto == sc.controller.auto
    short = parse_scenario({**d, "sim": {**d["sim"], "horizon": 0.05}})
    record = simulate(assemble(short.with_run(law="algorithm2")))
    meta = record.meta.extra["auto_gains"]
    assert meta["law"] == "algorithm2" and len(meta["followers"]) == 4
    first = meta["followers"][0]
    assert set(first["gains"]) == {"k1", "K2", "alpha", "beta", "iota", "delta"}
    assert first["figures"]["lambda_min"] > 0 and first["stability"] < RK4_LIMIT
    assert record.meta.to_dict()["auto_gains"] == meta


def test_summary_names_each_follower(ur5_team):
    text = tuning.auto_gains(ur5_team, "algorithm1").summary()
    assert text.startswith("auto gains of algorithm1")
    assert all(name in text for name in ("ur5_1", "ur5_4", "λmin(M)", "< 2.8"))


def test_auto_refused_for_a_law_without_design(ur5_team):
    with pytest.raises(ControllerError, match="no design"):
        tuning.auto_gains(ur5_team, "my_law")


@pytest.mark.parametrize("bad", [{"auto": "yes"}, 3.0, "automatic"])
def test_bad_auto_values_are_refused(bad):
    d = tomllib.loads(new_scenario("ur5", horizon=2.0))
    d["controller"]["gains"]["algorithm1"] = bad
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert info.value.field.startswith("controller.gains.algorithm1")


def test_fit_budget_lowers_the_worst_mode_only():
    masses = np.array([np.diag([1.0, 1e-3])])
    K = tuning.fit_budget(masses, np.array([10.0, 10.0]), 1e-3, budget=1.0)
    assert K[0] == pytest.approx(10.0)
    assert K[1] == pytest.approx(1.0, rel=1e-2)


def test_paper_team_runs_on_auto_gains(paper_team):
    """The wide paper envelope (1.8 rad) does not shrink the gains: the effort cap reads
    at most 0.1 rad of error, and the run keeps inside its barriers."""
    sc = paper_team.scenario
    short = parse_scenario({**sc.to_dict(), "sim": {**sc.to_dict()["sim"], "horizon": 6.0}})
    record = simulate(assemble(short.with_run(law="algorithm2")))
    assert record.meta.status == "complete" and record.meta.fault is None
    assert min(record.meta.extra["auto_gains"]["followers"][0]["gains"]["K2"]) > 10.0
