"""Tests of toolkit.sim.checks: the checks before the run name the follower, the joint
and the number with the mend, go into the record's metadata, and a fault's message
names the likely cause."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest

from toolkit.scenario import load_scenario, parse_scenario
from toolkit.sim import checks
from toolkit.sim.assemble import assemble
from toolkit.sim.generate import new_scenario
from toolkit.sim.loop import simulate

ROOT = Path(__file__).resolve().parent.parent
TALOS = [f"arm_left_{k}_joint" for k in range(2, 8)]


def _ur5_gains() -> dict:
    return tomllib.loads((ROOT / "examples" / "ur5_team.toml").read_text())["controller"]["gains"]


def _scenario(robot: str, horizon: float = 2.0, **sim) -> dict:
    d = tomllib.loads(new_scenario(robot, horizon=horizon))
    d["sim"].update(sim)
    return d


def test_generated_and_paper_scenarios_have_no_warning():
    assert not [f for f in assemble(parse_scenario(_scenario("ur5"))).checks if f.warn]
    assert assemble(load_scenario()).checks == ()


def test_step_rule_names_follower_joint_number_and_mend():
    d = _scenario("kinova")
    d["controller"]["gains"] = copy.deepcopy(_ur5_gains())
    found = [f for f in assemble(parse_scenario(d)).checks if f.kind == "step"]
    assert len(found) == 4 and all(f.warn for f in found)
    f = found[0]
    assert f.follower == "kinova_1" and f.joint.startswith("j2s6s200_joint_")
    assert f.value > checks.STEP_LIMIT
    assert f"{f.value:.2f}" in f.message and 'gains.algorithm1 = "auto"' in f.message
    assert "the step to" in f.message


def test_step_rule_follows_the_step():
    d = _scenario("ur10", step=0.0005)
    d["controller"]["gains"] = copy.deepcopy(_ur5_gains())
    fine = [f for f in assemble(parse_scenario(d)).checks if f.kind == "step" and f.warn]
    d["sim"]["step"] = 0.001
    coarse = [f for f in assemble(parse_scenario(d)).checks if f.kind == "step" and f.warn]
    assert not fine and len(coarse) == 4


def _heavy_talos(horizon: float = 3.0) -> dict:
    d = _scenario("talos_arm", horizon=horizon)
    for f in d["followers"]:
        f["q0"] = [0.9, 0.3, -1.0, 0.0, 0.0, 0.0]
    assert d["followers"][0]["joints"] == TALOS
    return d


def test_gravity_against_effort_along_the_leader():
    loop = assemble(parse_scenario(_heavy_talos()))
    grav = [f for f in loop.checks if f.kind == "gravity" and f.warn]
    assert {f.follower for f in grav} == {f"talos_arm_{i}" for i in range(1, 5)}
    f = grav[0]
    assert f.joint == "arm_left_2_joint" and f.value > 1.0
    assert "22.32 N·m" in f.message and "elteam new" in f.message
    lead = [f for f in loop.checks if f.kind == "envelope" and f.joint == "arm_left_2_joint"]
    assert lead and "slow the leader" in lead[0].message


def test_fault_names_the_likely_cause_and_metadata_holds_the_checks():
    record = simulate(assemble(parse_scenario(_heavy_talos())))
    fault = record.meta.fault
    assert fault is not None
    assert "likely cause: saturated torque" in fault.message
    kept = record.meta.extra["checks"]
    assert any(c["kind"] == "gravity" and c["warn"] for c in kept)
    assert {"follower", "joint", "value", "limit", "message"} <= set(kept[0])


def test_a_fast_leader_does_not_fit():
    d = _scenario("ur5")
    d["leader"]["posture"]["omega"] = 30.0
    d["followers"] = [{**f, "velocity": 100.0} for f in d["followers"]]
    found = [f for f in assemble(parse_scenario(d)).checks if "following the leader" in f.message]
    assert {f.follower for f in found if f.warn} == {f"ur5_{i}" for i in range(1, 5)}


def test_a_narrow_envelope_on_light_joints():
    d = _scenario("so101")
    for k in ("ka", "kb"):
        d["constraint"][k]["offset"] = 0.005
    found = [f for f in assemble(parse_scenario(d)).checks if "barrier a stiffness" in f.message]
    assert found and found[0].warn and "widen the envelope" in found[0].message


def _finding(follower, joint, value, warn=True, kind="gravity"):
    return checks.Finding(kind, follower, f"j{joint}", joint, value, 1.0, warn, "m", f"c{joint}")


def test_likely_cause_prefers_the_fault_joint():
    found = [_finding("a", 0, 2.0), _finding("a", 2, 0.7, warn=False), _finding("b", 2, 3.0)]
    assert checks.likely_cause(found, "a", 2) == "c2"
    assert checks.likely_cause(found, "a", 5) == "c0"
    assert checks.likely_cause(found, "c", 0) == ""


@pytest.mark.parametrize("law", ["pd", "computed_torque", "no_barrier", "sign"])
def test_every_law_is_checked(law):
    d = _scenario("ur5")
    d["controller"]["laws"] = [law]
    d["controller"]["gains"] = {law: "auto"}
    assert not [f for f in assemble(parse_scenario(d)).checks if f.warn]
