"""Tests of toolkit.control.laws.algorithm1: Algorithm 1, eq. (20)-(21), against its
equations by hand, compiled and as its py_func reference."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import P, by_hand, call, env_rows, paper_phi, sample
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.control.laws import algorithm1, get_law
from toolkit.control.laws.layout import D_R, D_Z1, D_Z2

# ----------------------------------------------------------------------- moved from test_laws


def test_algorithm1_zero_weights_by_hand():
    q, qd, ref = sample(3)
    env = env_rows()
    out = call("algorithm1", q, qd, ref, env)
    Z1, r, Z2, X = by_hand(10.0, 1.0, q, qd, ref, env)
    np.testing.assert_allclose(out.diag[D_Z1], Z1)
    np.testing.assert_allclose(out.diag[D_R], r)
    np.testing.assert_allclose(out.diag[D_Z2], Z2)
    np.testing.assert_allclose(out.tau, -20.0 * Z2 - X * Z1, rtol=1e-12)
    phi = paper_phi(out.work[: 4 * P])  # z = [q, q', r, r'] is the scratch's head
    np.testing.assert_allclose(out.work[:P], q)
    np.testing.assert_allclose(out.work[2 * P : 3 * P], r)
    np.testing.assert_allclose(out.dstate.reshape(6, P), phi[:, None] * Z2[None, :], rtol=1e-12)


def test_x_uses_kb_for_positive_and_ka_for_negative_z1():
    q, qd, ref = np.array([0.5, -0.5]), np.zeros(P), np.zeros((4, P))
    env = env_rows(1.0, 2.0, 0.0, 0.0, 0.0, 0.0)
    out = call("algorithm1", q, qd, ref, env, k1=1.0, K2=1.0)
    X = np.array([1 / (2.0**2 - 0.25), 1 / (1.0**2 - 0.25)])
    Z2 = qd - (0 - (1.0 + 1.0) * q)  # K̄1 = sqrt(beta) for constant envelopes
    np.testing.assert_allclose(out.tau, -Z2 - X * q)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.floats(-3, 3), st.floats(0.01, 3))
def test_weights_enter_as_minus_w_transpose_phi(seed, wscale, mu):
    q, qd, ref = sample(seed)
    env = env_rows()
    W = wscale * np.random.default_rng(seed + 1).normal(size=6 * P)
    out = call("algorithm1", q, qd, ref, env, state=W, k1=5.0, K2=(3.0, 7.0), alpha=0.7, mu=mu)
    phi = paper_phi(out.work[: 4 * P])
    Z1, _, Z2, X = by_hand(5.0, 1.0, q, qd, ref, env)
    Wm = W.reshape(6, P)
    want = -np.array([3.0, 7.0]) * Z2 - X * Z1 - Wm.T @ phi
    np.testing.assert_allclose(out.tau, want, rtol=1e-10, atol=1e-12)
    # W' = alpha (phi Z2^T - mu W)  (eq. 21)
    np.testing.assert_allclose(
        out.dstate.reshape(6, P), 0.7 * (phi[:, None] * Z2[None, :] - mu * Wm), atol=1e-12
    )


def test_just_inside_the_barrier_the_barrier_term_grows():
    q = np.array([1.999, -1.499])
    out = call("algorithm1", q, np.zeros(P), np.zeros((4, P)), env_rows(1.5, 2.0))
    assert np.all(np.isfinite(out.tau))
    assert out.tau[0] < -100 and out.tau[1] > 100


# ----------------------------------------------------------------------- one state, by hand

# Joint 1 above the reference (Z1 = 0.5 > 0: kb = 1), joint 2 below (Z1 = -0.5: ka = 2).
# ka' / ka = 1, kb' = 0 and beta = 3: K̄1 = sqrt(3 + 1) = 2, K̄1' = (1 (0 - 1)) / 2 = -0.5.
Q = np.array([0.5, -0.5])
QD = np.array([0.0, 0.2])
REF = np.array([[0.0, 0.0], [0.0, 0.1], [0.0, 0.0], [0.0, 0.0]])  # q_r, q_r', q_r'', q_r'''
ENV = env_rows(ka=2.0, kb=1.0, dka=2.0, dkb=0.0, ddka=0.0, ddkb=0.0)
GAINS = {"k1": 1.0, "K2": 3.0, "alpha": 2.0, "mu": 0.5, "beta": 3.0}
# r = q_r' - (k1 + K̄1) Z1 = [-1.5, 1.6];  Z2 = q' - r = [1.5, -1.4]
# X = 1 / (k^2 - Z1^2) = [1 / 0.75, 1 / 3.75]
# tau = -K2 Z2 - X Z1 = [-4.5 - 2/3, 4.2 + 2/15] = [-31/6, 13/3]
# r' = q_r'' - (k1 + K̄1)(q' - q_r') - K̄1' Z1 = [0.25, -0.3 - 0.25]
R = np.array([-1.5, 1.6])
Z2 = np.array([1.5, -1.4])
TAU = np.array([-31 / 6, 13 / 3])
DR = np.array([0.25, -0.55])


@pytest.mark.parametrize("python", [False, True], ids=["compiled", "py_func"])
def test_algorithm1_at_a_hand_computed_state(python):
    out = call("algorithm1", Q, QD, REF, ENV, python=python, **GAINS)
    np.testing.assert_allclose(out.diag[D_Z1], Q, rtol=1e-15)
    np.testing.assert_allclose(out.diag[D_R], R, rtol=1e-14)
    np.testing.assert_allclose(out.diag[D_Z2], Z2, rtol=1e-14)
    np.testing.assert_allclose(out.tau, TAU, rtol=1e-14)
    np.testing.assert_allclose(out.work[: 4 * P], np.concatenate([Q, QD, R, DR]), atol=1e-14)
    # zero weights: W' = alpha phi Z2^T, one column per joint, phi in (0, 1]
    dW = out.dstate.reshape(6, P)
    phi = dW[:, 0] / (2.0 * Z2[0])
    np.testing.assert_allclose(dW[:, 1], 2.0 * phi * Z2[1], rtol=1e-13)
    np.testing.assert_allclose(phi, paper_phi(np.concatenate([Q, QD, R, DR])), rtol=1e-13)
    assert np.all((phi > 0) & (phi <= 1))


def test_algorithm1_leakage_pulls_the_weights_to_zero_at_zero_error():
    # Z1 = 0 and q' = r: no error, so W' = -alpha mu W and tau = -W^T phi
    q, ref = np.array([0.2, -0.1]), np.array([[0.2, -0.1], [0.3, 0.0], [0.0] * 2, [0.0] * 2])
    W = np.arange(1.0, 13.0) / 10
    out = call("algorithm1", q, ref[1], ref, env_rows(), state=W, alpha=2.0, mu=0.5)
    np.testing.assert_array_equal(out.diag[D_Z1], 0.0)
    np.testing.assert_array_equal(out.diag[D_Z2], 0.0)
    np.testing.assert_allclose(out.dstate, -2.0 * 0.5 * W, rtol=1e-15)
    phi = paper_phi(out.work[: 4 * P])
    np.testing.assert_allclose(out.tau, -W.reshape(6, P).T @ phi, rtol=1e-13)


def test_the_declaration():
    law = get_law("algorithm1")
    assert law == algorithm1.LAW and law.barrier and not law.needs_nominal
    assert (algorithm1.K1, algorithm1.K2, algorithm1.ALPHA, algorithm1.MU, algorithm1.BETA) == (
        0, 1, 2, 3, 4
    )  # fmt: skip
    out = call("algorithm1", *sample(0), env_rows())
    assert out.dstate.size == 6 * P and out.work.size == 5 * P + 6
