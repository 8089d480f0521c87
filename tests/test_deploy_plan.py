"""toolkit.deploy.plan: importing it loads neither the plant, the simulator nor Pinocchio."""

from __future__ import annotations

import numpy as np
import pytest
from isolation import loaded_by

from toolkit.deploy.plan import (
    DEFAULT_RATE,
    DeployedRun,
    FollowerPlan,
    deploy_scenario,
    traced_twin,
)
from toolkit.errors import DeployError, ScenarioError
from toolkit.scenario.channel import is_trace


def test_importing_it_loads_no_plant():
    assert loaded_by("toolkit.deploy.plan") == []
    # the probe sees what a plant-side import loads
    assert {"pinocchio", "toolkit.plant"} <= set(loaded_by("toolkit.plant"))


# ---------------------------------------------------------------- the scenario as deployed


def test_overrides_and_the_default_rate():
    sc = deploy_scenario(DeployedRun(law="algorithm2", compensate="age", horizon=2.0))
    assert sc.controller.law == "algorithm2"
    assert sc.controller.rate == DEFAULT_RATE
    assert sc.observer.mode == "age"
    assert sc.sim.horizon == 2.0
    assert deploy_scenario(DeployedRun(rate=500.0)).controller.rate == 500.0


def test_a_bad_override_names_its_field():
    with pytest.raises(ScenarioError, match=r"controller\.rate"):
        deploy_scenario(DeployedRun(rate=3000.0))  # above 1 / step
    with pytest.raises(ScenarioError, match=r"sim\.horizon"):
        deploy_scenario(DeployedRun(horizon=float("nan")))


def test_what_a_deployment_cannot_run_is_refused_with_the_mend(tmp_path):
    with pytest.raises(DeployError, match="model-based"):
        deploy_scenario(DeployedRun(law="computed_torque"))
    text = tmp_path / "x.toml"
    paper = (
        __import__("importlib.resources")
        .resources.files("toolkit.scenarios")
        .joinpath("paper.toml")
        .read_text("utf-8")
    )
    text.write_text(paper.replace("delay = 0.5           # [s], every edge", "delay = 0.0"))
    with pytest.raises(DeployError, match="zero delay"):
        deploy_scenario(DeployedRun(str(text)))


def test_to_args_round_trips_through_the_agent_flags():
    from toolkit.deploy.agent import make_parser, run_of

    run = DeployedRun("s.toml", "sign", "age", 500.0, 3.0)
    args = make_parser().parse_args(["leader", "--run-id", "0" * 32, *run.to_args()])
    assert run_of(args) == run
    fast = DeployedRun(rate=500.0, timing="real-time")
    assert "--timing" in fast.to_args() and "--timing" not in run.to_args()
    args = make_parser().parse_args(["plant", "--run-id", "0" * 32, *fast.to_args()])
    assert run_of(args) == fast and run_of(args).waits.command < run.waits.command
    assert run_of(make_parser().parse_args(["plant", "--run-id", "0" * 32])) == DeployedRun()


def test_an_unknown_timing_is_refused_naming_the_choices():
    with pytest.raises(DeployError, match="agreement, real-time"):
        DeployedRun(timing="fast")


def test_traced_twin_takes_every_edge_from_the_trace(tmp_path):
    sc = deploy_scenario(DeployedRun(horizon=1.0))
    trace = tmp_path / "trace.csv"
    rows = ["send_time,source,target,delivery_time"]
    for e in sc.edges:
        rows += [f"{t:.3f},{e.source},{e.target},{t + 0.5:.3f}" for t in np.arange(0, 1.01, 0.005)]
    trace.write_text("\n".join(rows) + "\n")
    twin = traced_twin(sc, trace)
    data = twin.to_dict()["graph"]["edges"]
    assert all(is_trace(e["delay"]) for e in data)
    assert [e.delay for e in twin.edges] == [e.delay for e in sc.edges]  # nominal kept


def test_a_plan_that_is_not_one_is_refused():
    with pytest.raises(DeployError, match="not a follower plan"):
        FollowerPlan.from_json('{"format": "elteam-plan/0"}', "p.json")
    with pytest.raises(DeployError, match="not a follower plan"):
        FollowerPlan.from_json("[1, 2", "p.json")
