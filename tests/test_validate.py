"""Tests of toolkit.plant.validate: closed forms, eq. (61), Properties 1 and 2."""

from __future__ import annotations

import math

import example_robot_data
import numpy as np
import pytest

from toolkit.errors import RobotModelError
from toolkit.plant import Robot, load_robot
from toolkit.plant.validate import (
    CLOSED_FORM_TOLERANCE,
    ValidationReport,
    analytic_two_link,
    check_property1,
    check_property2,
    compare_closed_form,
    format_report,
    validate_robot,
)
from toolkit.urdf_gen import TABLE2, ArmParameters, arm_urdf_text


@pytest.fixture(scope="module")
def followers() -> list[Robot]:
    return [load_robot(arm_urdf_text(p)) for p in TABLE2]


@pytest.fixture(scope="module")
def industrial() -> dict[str, Robot]:
    return {n: load_robot(example_robot_data.load(n).urdf) for n in ("ur5", "panda")}


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_pinocchio_matches_closed_form(followers: list[Robot], k: int) -> None:
    result = compare_closed_form(followers[k], TABLE2[k], n_samples=1000, seed=k)
    assert result.n_samples == 1000
    assert result.m_error < CLOSED_FORM_TOLERANCE
    assert result.c_error < CLOSED_FORM_TOLERANCE
    assert result.g_error < CLOSED_FORM_TOLERANCE
    assert result.passed
    # The printed eq. (61) is not the exact model (missing m1 l1^2/4, g, cos q1' ...).
    assert result.eq61_m_worst > 1e-2
    assert result.eq61_g_worst > 1e-2
    assert result.eq61_g_median > 1e-2
    # ... but its C has the exact structure and coefficient (Xi3 = m2 l1 l2 / 2).
    assert result.eq61_c_worst < 1e-12


def test_closed_form_detects_wrong_parameters(followers: list[Robot]) -> None:
    result = compare_closed_form(followers[0], TABLE2[1], n_samples=50)
    assert not result.passed and result.m_error > 1e-3


def test_closed_form_refuses_other_arms(followers: list[Robot]) -> None:
    three = ArmParameters(masses=(1, 1, 1), lengths=(1, 1, 1), inertias=(0.1, 0.1, 0.1))
    with pytest.raises(RobotModelError, match="2-link"):
        analytic_two_link(three, np.zeros(3), np.zeros(3))
    with pytest.raises(RobotModelError, match="2-link"):
        compare_closed_form(load_robot(arm_urdf_text(three)), TABLE2[0], n_samples=5)


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_properties_followers(followers: list[Robot], k: int) -> None:
    p1 = check_property1(followers[k], n_samples=300, seed=k)
    assert p1.passed, p1
    p2 = check_property2(followers[k], n_samples=1000, seed=k)
    assert p2.passed and 0 < p2.b_lower < p2.b_upper


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_properties_industrial(industrial: dict[str, Robot], name: str) -> None:
    p1 = check_property1(industrial[name], n_samples=300)
    assert p1.passed, p1
    p2 = check_property2(industrial[name], n_samples=1000)
    assert p2.passed and 0 < p2.b_lower < p2.b_upper


def test_property2_bounds_are_eigenvalue_bounds(followers: list[Robot]) -> None:
    p = TABLE2[0]
    p2 = check_property2(followers[0], n_samples=2000)
    # The 2-link M depends on q2 only; compare with a dense sweep of the closed form.
    lo, hi = math.inf, -math.inf
    for q2 in np.linspace(-math.pi, math.pi, 2001):
        eig = np.linalg.eigvalsh(analytic_two_link(p, np.array([0.0, q2]), np.zeros(2)).M)
        lo, hi = min(lo, eig[0]), max(hi, eig[-1])
    assert lo <= p2.b_lower < lo * 1.01
    assert hi * 0.99 < p2.b_upper <= hi


def test_validate_robot_report(followers: list[Robot]) -> None:
    report = validate_robot(followers[0], TABLE2[0], n_samples=200)
    assert isinstance(report, ValidationReport)
    assert report.passed
    names = [c.name for c in report.checks]
    assert names == [
        "closed_form.M",
        "closed_form.C",
        "closed_form.g",
        "eq61.M",
        "eq61.C",
        "eq61.g",
        "property1.quadratic",
        "property1.symmetric",
        "property2.B_lower",
        "property2.B_upper",
    ]
    assert report["eq61.g"].threshold is None and report["eq61.g"].value > 1e-2
    text = format_report(report)
    assert "follower_1" in text and "overall: PASS" in text
    assert "closed_form.M" in text and "info" in text
    failing = validate_robot(followers[0], TABLE2[2], n_samples=20)
    assert not failing.passed
    assert "FAIL" in format_report(failing)


def test_validate_robot_without_params(industrial: dict[str, Robot]) -> None:
    report = validate_robot(industrial["ur5"], n_samples=100)
    assert report.passed
    assert report.checks[0].name == "property1.quadratic"
