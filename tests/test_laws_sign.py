"""Tests of toolkit.control.laws.sign: the paper's sign variant (Algorithm 1 plus
``iota sgn(Z2)``), against its equations by hand."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import P, call, env_rows, sample

from toolkit.control.laws import get_law, sign
from toolkit.control.laws.layout import D_Z2

# ----------------------------------------------------------------------- moved from test_laws


def test_sign_variant():
    q, qd, ref = sample(2)
    env = env_rows()
    W = np.random.default_rng(4).normal(size=6 * P)
    o1 = call("algorithm1", q, qd, ref, env, state=W, k1=20.0)
    sg = call("sign", q, qd, ref, env, state=W)
    np.testing.assert_allclose(sg.tau, o1.tau - 80.0 * np.sign(sg.diag[D_Z2]), rtol=1e-12)
    np.testing.assert_allclose(sg.dstate, o1.dstate)  # W' as Algorithm 1 (with leakage)


# ----------------------------------------------------------------------- by hand


@pytest.mark.parametrize("python", [False, True], ids=["compiled", "py_func"])
def test_sign_at_a_hand_computed_state(python):
    # the state of test_laws_algorithm1: Z2 = [1.5, -1.4], -K2 Z2 - X Z1 = [-31/6, 13/3]
    q, qd = np.array([0.5, -0.5]), np.array([0.0, 0.2])
    ref = np.array([[0.0, 0.0], [0.0, 0.1], [0.0, 0.0], [0.0, 0.0]])
    env = env_rows(ka=2.0, kb=1.0, dka=2.0, dkb=0.0, ddka=0.0, ddkb=0.0)
    gains = {"k1": 1.0, "K2": 3.0, "beta": 3.0, "iota": 10.0}
    out = call("sign", q, qd, ref, env, python=python, **gains)
    np.testing.assert_allclose(out.tau, [-31 / 6 - 10.0, 13 / 3 + 10.0], rtol=1e-14)


@pytest.mark.parametrize("python", [False, True], ids=["compiled", "py_func"])
def test_sgn_of_zero_is_zero(python):
    # constant envelope kb = 1, beta = 1: K̄1 = 1, r = -(k1 + 1) Z1 = [-1, 0]; q' = r: Z2 = 0
    q, qd, ref = np.array([0.5, 0.0]), np.array([-1.0, 0.0]), np.zeros((4, P))
    env = env_rows(1.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    out = call("sign", q, qd, ref, env, python=python, k1=1.0, K2=3.0, iota=10.0)
    np.testing.assert_array_equal(out.diag[D_Z2], 0.0)
    np.testing.assert_allclose(out.tau, [-0.5 / 0.75, 0.0], rtol=1e-15)  # -X Z1, no iota


def test_the_robust_term_jumps_by_two_iota_across_zero():
    q, qd, ref = sample(11)
    r = call("sign", q, qd, ref, env_rows()).diag[2]
    below, above = (call("sign", q, r + eps, ref, env_rows(), iota=80.0) for eps in (-1e-9, 1e-9))
    np.testing.assert_allclose(below.tau - above.tau, 2 * 80.0, rtol=1e-6)


def test_the_declaration():
    law = get_law("sign")
    assert law == sign.LAW and law.barrier and not law.needs_nominal
    assert tuple(range(6)) == (sign.K1, sign.K2, sign.ALPHA, sign.MU, sign.BETA, sign.IOTA)
