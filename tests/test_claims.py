"""Tests of toolkit.claims: the paper's Section-4 claims computed from metrics, each bound
at its edge, and the recognition of the paper scenario."""

from __future__ import annotations

import dataclasses

import pytest
from conftest import paper_metrics as _metrics

from toolkit.claims import (
    CHATTER_RATIO,
    PAPER_THRESHOLDS,
    TORQUE_BOUND,
    TRACKING_BOUND,
    Z1_BOUND,
    Z2_BOUND,
    Claim,
    is_paper,
    paper_claims,
)
from toolkit.scenario import load_scenario

# ----------------------------------------------------------------------- moved from test_report


def test_paper_claims_from_the_numbers():
    runs = [
        _metrics("algorithm1"),
        _metrics("algorithm2", rms_z1_steady=0.00182, torque_tv_settled=63.5),
        _metrics("sign", torque_tv_settled=5.85e5),
        _metrics("algorithm1", True, leader_error_settled=[0.05, 0.05]),
    ]
    claims = {c.claim.split(" (")[0]: c for c in paper_claims(runs)}
    assert claims["Alg. 1: |Z1| < 0.1 rad after 3 s"].met == "yes"
    assert claims["Alg. 1: Z_i2 < 0.05 after 3 s"].met == "partly"  # joint 2 yes, Z2 no
    assert claims["Alg. 1: torques within 10 N·m"].met == "no"
    assert "18 / 8.8" in claims["Alg. 1: torques within 10 N·m"].measured
    track = claims["Alg. 1: followers track the leader after about 5 s"]
    assert track.met == "no" and "with delay compensation: 0.05 / 0.05" in track.measured
    assert claims["Constraints never violated"].met == "yes"
    assert claims["Sign variant chatters"].met == "yes"
    assert "9.21e+03×" in claims["Sign variant chatters"].measured
    assert claims["Alg. 2 more accurate than Alg. 1"].met == "yes"
    assert claims["Alg. 2 torques continuous"].met == "yes"


def test_claims_without_the_runs_or_windows_are_na():
    claims = paper_claims([_metrics("algorithm2", max_z1_transient=[float("nan")] * 2)])
    assert all(isinstance(c, Claim) for c in claims)
    by = {c.claim.split(" (")[0]: c.met for c in claims}
    assert by["Alg. 1: |Z1| < 0.1 rad after 3 s"] == "n/a"
    assert by["Sign variant chatters"] == "n/a"
    assert by["Constraints never violated"] == "yes"
    short = paper_claims([_metrics("algorithm1", max_z1_transient=[float("nan")] * 2)])
    assert short[0].met == "n/a" and "n/a" in short[0].measured


def test_is_paper():
    paper = load_scenario()
    assert is_paper(paper) and is_paper(paper.with_run(law="sign", compensate=True))
    longer = dataclasses.replace(paper, sim=dataclasses.replace(paper.sim, horizon=5.0))
    assert not is_paper(longer)


# ----------------------------------------------------------------------- each claim at its bound


def met(runs, prefix: str) -> str:
    """The ``met`` of the claim whose text starts with ``prefix``."""
    (claim,) = [c for c in paper_claims(runs) if c.claim.startswith(prefix)]
    return claim.met


PAPER_RUNS = ("algorithm1", "algorithm2", "sign")


def test_the_claims_in_the_papers_order():
    claims = paper_claims([_metrics(law) for law in PAPER_RUNS])
    assert [c.claim.split(":")[0].split(" (")[0] for c in claims] == [
        "Alg. 1", "Alg. 1", "Alg. 1", "Alg. 1", "Constraints never violated",
        "Sign variant chatters", "Alg. 2 more accurate than Alg. 1", "Alg. 2 torques continuous",
    ]  # fmt: skip
    assert all(c.met in {"yes", "no", "partly", "n/a"} for c in claims)


def test_the_bounds_and_the_thresholds_drawn():
    assert (Z1_BOUND, Z2_BOUND, TORQUE_BOUND, TRACKING_BOUND, CHATTER_RATIO) == (
        0.1, 0.05, 10.0, 0.1, 10.0
    )  # fmt: skip
    assert [(t.signal, t.value, t.start, t.joint) for t in PAPER_THRESHOLDS] == [
        ("Z1", Z1_BOUND, 3.0, None), ("Z1", Z2_BOUND, 3.0, 1), ("Z2", Z2_BOUND, 3.0, None)
    ]  # fmt: skip


@pytest.mark.parametrize(
    ("z1", "want"), [([0.0999, 0.01], "yes"), ([0.1, 0.01], "no"), ([0.01, 0.2], "no")]
)
def test_z1_bound_is_strict(z1, want):
    assert met([_metrics("algorithm1", max_z1_transient=z1)], "Alg. 1: |Z1|") == want


@pytest.mark.parametrize(
    ("z1", "z2", "want"),
    [
        ([0.01, 0.04], [0.01, 0.049], "yes"),
        ([0.01, 0.06], [0.01, 0.049], "partly"),
        ([0.01, 0.04], [0.9, 0.0], "partly"),
        ([0.01, 0.06], [0.05, 0.0], "no"),
        ([0.01], [0.01], "n/a"),  # no joint 2
    ],
)
def test_z_i2_two_readings(z1, z2, want):
    runs = [_metrics("algorithm1", max_z1_transient=z1, max_z2_transient=z2)]
    assert met(runs, "Alg. 1: Z_i2") == want


@pytest.mark.parametrize(("tau", "want"), [([10.0, 9.0], "yes"), ([10.0001, 1.0], "no")])
def test_torque_bound_is_inclusive(tau, want):
    assert met([_metrics("algorithm1", max_tau_transient=tau)], "Alg. 1: torques") == want


@pytest.mark.parametrize(("err", "want"), [([0.0999, 0.05], "yes"), ([0.1, 0.05], "no")])
def test_tracking_bound_is_strict(err, want):
    runs = [_metrics("algorithm1", leader_error_settled=err)]
    assert met(runs, "Alg. 1: followers track") == want


def test_one_violation_in_any_run_fails_the_constraint_claim():
    runs = [_metrics("algorithm1"), _metrics("pd", barrier_violations=1, min_barrier_margin=-0.2)]
    (c,) = [c for c in paper_claims(runs) if c.claim.startswith("Constraints")]
    assert c.met == "no" and "1 barrier violations in 2 runs" in c.measured
    assert "-0.2" in c.measured
    assert met([], "Constraints") == "n/a"


@pytest.mark.parametrize(("ratio", "want"), [(10.0, "yes"), (9.99, "no")])
def test_chatter_ratio_is_inclusive(ratio, want):
    runs = [_metrics("algorithm2", torque_tv_settled=50.0)]
    runs.append(_metrics("sign", torque_tv_settled=50.0 * ratio))
    assert met(runs, "Sign variant") == want


def test_chatter_without_a_finite_positive_reference_is_na():
    runs = [_metrics("algorithm2", torque_tv_settled=0.0), _metrics("sign")]
    assert met(runs, "Sign variant") == "n/a"


@pytest.mark.parametrize(("r2", "want"), [(0.0324, "yes"), (0.0325, "no")])
def test_accuracy_needs_a_smaller_rms(r2, want):
    runs = [_metrics("algorithm1", rms_z1_steady=0.0325), _metrics("algorithm2", rms_z1_steady=r2)]
    assert met(runs, "Alg. 2 more accurate") == want


@pytest.mark.parametrize(("tv2", "want"), [(200.0, "yes"), (200.1, "no")])
def test_continuity_allows_twice_algorithm1s_variation(tv2, want):
    runs = [_metrics("algorithm1", torque_tv_settled=100.0)]
    runs.append(_metrics("algorithm2", torque_tv_settled=tv2))
    assert met(runs, "Alg. 2 torques continuous") == want


def test_compensated_runs_do_not_stand_in_for_the_papers_observer():
    runs = [_metrics("algorithm1", True), _metrics("algorithm2", True)]
    claims = paper_claims(runs)
    assert [c.met for c in claims[:4]] == ["n/a"] * 4
    assert all("no uncompensated run" in c.measured for c in claims[:4])
    assert met(runs, "Alg. 2 more accurate") == "n/a"
    assert met(runs, "Constraints") == "yes"  # every run counts for the constraints


# ----------------------------------------------------------------------- is_paper


def test_is_paper_reads_a_plain_form_and_ignores_metric_windows():
    paper = load_scenario()
    assert is_paper(paper.to_dict())
    windows = dataclasses.replace(paper, metrics=dataclasses.replace(paper.metrics, steady=12.0))
    assert is_paper(windows)


def test_is_paper_refuses_another_team_or_garbage():
    paper = load_scenario()
    d = paper.to_dict()
    d["followers"][0]["q0"] = [0.0, 0.0]
    assert not is_paper(d)
    assert not is_paper({"name": "paper"}) and not is_paper({})
    assert isinstance(paper_claims([])[0], Claim)
