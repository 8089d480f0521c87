"""Tests of toolkit.plant.closed_form: the textbook 2-link model and the printed eq. (61)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit.errors import RobotModelError
from toolkit.plant import closed_form, validate
from toolkit.plant.closed_form import analytic_two_link, paper_eq61
from toolkit.urdf_gen import TABLE2, ArmParameters


def test_analytic_two_link_known_values() -> None:
    p = TABLE2[0]
    m1, m2 = p.masses
    l1, l2 = p.lengths
    J1, J2 = p.inertias
    M, C, g = analytic_two_link(p, np.zeros(2), np.zeros(2), gravity=9.8)
    a = J1 + m1 * l1**2 / 4 + J2 + m2 * (l1**2 + l2**2 / 4)
    b = m2 * l1 * l2 / 2
    d = J2 + m2 * l2**2 / 4
    np.testing.assert_allclose(M, [[a + 2 * b, d + b], [d + b, d]])
    np.testing.assert_array_equal(C, np.zeros((2, 2)))
    np.testing.assert_allclose(
        g, [(m1 * l1 / 2 + m2 * l1) * 9.8 + m2 * l2 / 2 * 9.8, m2 * l2 / 2 * 9.8]
    )
    # arm pointing straight up: no gravity torque
    _, _, g_up = analytic_two_link(p, np.array([math.pi / 2, 0.0]), np.zeros(2))
    np.testing.assert_allclose(g_up, 0.0, atol=1e-12)


def test_paper_eq61_is_literal() -> None:
    p = TABLE2[0]
    m1, m2 = p.masses
    l1, l2 = p.lengths
    J1, J2 = p.inertias
    q = np.array([0.3, -0.4])
    qd = np.array([1.5, 0.2])
    M, C, g = paper_eq61(p, q, qd, gravity=9.8)
    xi1, xi2 = J1 + m2 * l1**2, 0.25 * m2 * l2**2 + J2
    xi3, xi4, xi5 = 0.5 * m2 * l1 * l2, (0.5 * m1 + m2) * l1, 0.5 * m2 * l2**2
    assert M[1, 1] == pytest.approx(xi2)
    assert M[0, 0] == pytest.approx(xi1 + xi2 + 2 * xi3 * math.cos(q[1]))
    assert C[1, 0] == pytest.approx(xi3 * math.sin(q[1]) * qd[0])
    # g1 uses the cosine of the joint *velocity* q1', as printed
    assert g[0] == pytest.approx(xi4 * math.cos(qd[0]) + xi5 * 9.8 * math.cos(q[0] + q[1]))
    assert g[1] == pytest.approx(xi5 * 9.8 * math.cos(q[0] + q[1]))


def test_both_forms_refuse_other_arms() -> None:
    three = ArmParameters(masses=(1, 1, 1), lengths=(1, 1, 1), inertias=(0.1, 0.1, 0.1))
    for form in (analytic_two_link, paper_eq61):
        with pytest.raises(RobotModelError, match="these parameters have 3 links"):
            form(three, np.zeros(3), np.zeros(3))


def test_the_forms_stay_importable_from_validate() -> None:
    for name in ("Dynamics", "analytic_two_link", "paper_eq61"):
        assert getattr(validate, name) is getattr(closed_form, name)
