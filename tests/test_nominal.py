"""Nominal models of model-based laws: a model of their own, from ``[controller.nominal]``."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from conftest import shortened

from toolkit.errors import ScenarioError
from toolkit.plant.validate import paper_eq61
from toolkit.scenario import NominalSpec, load_scenario, parse_scenario
from toolkit.sim.loop import build, run_once
from toolkit.urdf_gen import TABLE2


def paper_with(nominal: dict | None = None, law: str = "computed_torque", **follower) -> dict:
    data = load_scenario().to_dict()
    data["controller"]["law"] = law
    if nominal is not None:
        data["controller"]["nominal"] = nominal
    if follower:
        data["followers"][1]["nominal"] = follower
    return data


def states(nv: int, n: int = 5, seed: int = 0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield rng.uniform(-np.pi, np.pi, nv), rng.uniform(-2, 2, nv)


def plant_terms(plant, q, qd):
    return plant.mass_matrix(q), plant.coriolis_matrix(q, qd) @ qd + plant.gravity_vector(q)


def full(M: np.ndarray) -> np.ndarray:
    return np.triu(M) + np.triu(M, 1).T


def test_the_default_nominal_model_is_the_arm_but_not_the_plants_model():
    loop = build(parse_scenario(paper_with()))
    nominal, plant = loop.nominal, loop.team.plant
    plant_models = [plant.model, *(m for m, _ in plant.chunks), *(r.model for r in plant.robots)]
    assert nominal.models and all(
        m is not pm for m in nominal.models for pm in plant_models
    )  # never the same Pinocchio model
    for q, qd in states(plant.nv):
        M, h = nominal.terms(q, qd)
        M_p, h_p = plant_terms(plant, q, qd)
        np.testing.assert_allclose(full(M), M_p, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(h, h_p, rtol=1e-12, atol=1e-12)
    assert nominal.described[0] == {
        "follower": "f1", "model": "own description", "mass_scale": 1.0, "inertia_scale": 1.0
    }  # fmt: skip


def test_changing_the_nominal_model_leaves_the_plant_alone():
    loop = build(parse_scenario(paper_with({"mass_scale": 1.2})))
    plain = build(parse_scenario(paper_with()))
    for q, qd in states(loop.team.plant.nv, seed=1):
        M, h = loop.nominal.terms(q, qd)
        M0, h0 = plain.nominal.terms(q, qd)
        # masses and inertias scaled together: M and h are linear in them
        np.testing.assert_allclose(full(M), 1.2 * full(M0), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(h, 1.2 * h0, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            plant_terms(loop.team.plant, q, qd)[0], plant_terms(plain.team.plant, q, qd)[0], rtol=0
        )


def test_the_printed_eq61_nominal_model():
    loop = build(parse_scenario(paper_with({"printed": True})))
    for q, qd in states(loop.team.plant.nv, seed=2):
        M, h = loop.nominal.terms(q, qd)
        for i, params in enumerate(TABLE2):
            sl = slice(2 * i, 2 * i + 2)
            dyn = paper_eq61(params, q[sl], qd[sl], 9.8)
            np.testing.assert_allclose(M[sl, sl], dyn.M, rtol=1e-14)
            np.testing.assert_allclose(h[sl], dyn.C @ qd[sl] + dyn.g, rtol=1e-14)
    assert loop.nominal.described[3]["model"] == "paper eq. (61), as printed"


def test_a_follower_may_have_its_own_nominal_model():
    sc = parse_scenario(paper_with({"mass_scale": 1.1}, inertia_scale=0.9))
    assert dict(sc.followers[1].nominal) == {"inertia_scale": 0.9}
    assert parse_scenario(sc.to_dict()) == sc
    described = build(sc).nominal.described
    assert described[0]["inertia_scale"] == 1.1 and described[1]["inertia_scale"] == 0.9
    assert described[1]["mass_scale"] == 1.1


@pytest.mark.parametrize(
    ("nominal", "field"),
    [
        ({"printed": True, "robot": "ur5"}, "controller.nominal"),
        ({"mass_scale": 0.0}, "controller.nominal.mass_scale"),
        ({"mass_scale": "nan"}, "controller.nominal.mass_scale"),
        ({"printed": "yes"}, "controller.nominal.printed"),
        ({"density": 2.0}, "controller.nominal.density"),
    ],
)
def test_bad_nominal_fields_are_refused(nominal, field):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(paper_with(nominal))
    assert info.value.field == field


def test_a_nominal_model_that_does_not_fit_is_refused():
    with pytest.raises(ScenarioError, match="has 6 joints, the arm has 2"):
        build(parse_scenario(paper_with({"robot": "ur5"})))
    data = load_scenario(Path(__file__).parents[1] / "examples" / "ur5_team.toml").to_dict()
    data["controller"]["law"] = "computed_torque"
    data["controller"]["nominal"] = {"printed": True}
    with pytest.raises(ScenarioError, match=r"eq\. \(61\) describes the Table-2 arms"):
        build(parse_scenario(data))


def test_model_free_runs_build_no_nominal_model_and_say_so():
    sc = shortened(load_scenario(), 0.02)
    loop = build(sc)
    assert loop.nominal is None
    rec = run_once(sc)
    assert rec.meta.model_based is False and rec.meta.nominal is None
    rec = run_once(dataclasses.replace(sc).with_run(law="computed_torque"))
    assert rec.meta.model_based is True and len(rec.meta.nominal) == 4
    assert NominalSpec().describe() == {"printed": False, "mass_scale": 1.0}
