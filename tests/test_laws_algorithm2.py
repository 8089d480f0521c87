"""Tests of toolkit.control.laws.algorithm2: Algorithm 2, eq. (45)-(48) (Algorithm 1 plus
``iota sat(Z2 / delta)``, weights without leakage), against its equations by hand."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import P, call, env_rows, paper_phi, sample

from toolkit.control.laws import algorithm2, get_law
from toolkit.control.laws.layout import D_Z2

# ----------------------------------------------------------------------- moved from test_laws


def test_algorithm2_saturation_and_no_leakage():
    q, qd, ref = sample(5)
    env = env_rows()
    W = np.random.default_rng(9).normal(size=6 * P)
    common = {"k1": 20.0, "K2": 20.0, "alpha": 2.0}
    o1 = call("algorithm1", q, qd, ref, env, state=W, mu=10.0, **common)
    o2 = call("algorithm2", q, qd, ref, env, state=W, iota=80.0, delta=0.5, **common)
    np.testing.assert_array_equal(o2.diag, o1.diag)
    sat = np.clip(o2.diag[D_Z2] / 0.5, -1, 1)
    np.testing.assert_allclose(o2.tau, o1.tau - 80.0 * sat, rtol=1e-12)
    phi = paper_phi(o2.work[: 4 * P])
    # Algorithm 2: W' = alpha phi Z2^T, no leakage (eq. 48)
    np.testing.assert_allclose(o2.dstate.reshape(6, P), 2.0 * phi[:, None] * o2.diag[D_Z2][None])


def test_sat_inside_and_outside_boundary_layer():
    env = env_rows(1.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    qd = np.array([0.2, -3.0])  # Z1 = 0, so Z2 = q'
    out = call("algorithm2", np.zeros(P), qd, np.zeros((4, P)), env, k1=1.0, K2=1.0, iota=10.0)
    np.testing.assert_allclose(out.tau, [-0.2 - 10 * 0.4, 3.0 + 10.0])


# ----------------------------------------------------------------------- one state, by hand

# The state of test_laws_algorithm1: Z2 = [1.5, -1.4], -K2 Z2 - X Z1 = [-31/6, 13/3].
Q = np.array([0.5, -0.5])
QD = np.array([0.0, 0.2])
REF = np.array([[0.0, 0.0], [0.0, 0.1], [0.0, 0.0], [0.0, 0.0]])
ENV = env_rows(ka=2.0, kb=1.0, dka=2.0, dkb=0.0, ddka=0.0, ddkb=0.0)
GAINS = {"k1": 1.0, "K2": 3.0, "alpha": 2.0, "beta": 3.0, "iota": 10.0}
Z2 = np.array([1.5, -1.4])
BLF = np.array([-31 / 6, 13 / 3])


@pytest.mark.parametrize("python", [False, True], ids=["compiled", "py_func"])
@pytest.mark.parametrize(
    ("delta", "sat"),
    [
        (0.5, [1.0, -1.0]),  # both outside the boundary layer
        (2.0, [0.75, -0.7]),  # both inside: Z2 / delta
        (1.5, [1.0, -1.4 / 1.5]),  # joint 1 exactly on its edge
    ],
)
def test_algorithm2_at_a_hand_computed_state(python, delta, sat):
    out = call("algorithm2", Q, QD, REF, ENV, python=python, delta=delta, **GAINS)
    np.testing.assert_allclose(out.diag[D_Z2], Z2, rtol=1e-14)
    np.testing.assert_allclose(out.tau, BLF - 10.0 * np.array(sat), rtol=1e-14)


def test_the_weights_have_no_leakage():
    W = np.linspace(-1, 1, 6 * P)
    zero = call("algorithm2", Q, QD, REF, ENV, delta=0.5, **GAINS)
    loaded = call("algorithm2", Q, QD, REF, ENV, state=W, delta=0.5, **GAINS)
    np.testing.assert_array_equal(loaded.dstate, zero.dstate)  # W' = alpha phi Z2^T only
    phi = paper_phi(loaded.work[: 4 * P])
    np.testing.assert_allclose(zero.dstate.reshape(6, P), 2.0 * np.outer(phi, Z2), rtol=1e-13)
    np.testing.assert_allclose(loaded.tau, zero.tau - W.reshape(6, P).T @ phi, rtol=1e-13)


def test_the_robust_term_is_continuous_across_zero():
    q, qd, ref = sample(11)
    r = call("algorithm2", q, qd, ref, env_rows()).diag[2]  # r does not depend on q'
    below, above = (call("algorithm2", q, r + eps, ref, env_rows()) for eps in (-1e-9, 1e-9))
    np.testing.assert_allclose(below.diag[D_Z2], -1e-9, rtol=1e-5)
    # sat(Z2 / delta) is Lipschitz: the torque moves by about (K2 + iota / delta) 2e-9
    assert np.abs(above.tau - below.tau).max() < 1e-6


def test_the_declaration():
    law = get_law("algorithm2")
    assert law == algorithm2.LAW and law.barrier and not law.needs_nominal
    assert "mu" not in {g.name for g in law.gains.describe()}
    rows = (algorithm2.K1, algorithm2.K2, algorithm2.ALPHA, algorithm2.BETA, algorithm2.IOTA)
    assert (*rows, algorithm2.DELTA) == (0, 1, 2, 3, 4, 5)
