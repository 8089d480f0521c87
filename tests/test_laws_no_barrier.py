"""Tests of toolkit.control.laws.no_barrier: Algorithm 1 without the barrier terms
(no ``X``, no ``K̄1``, no stop), by hand."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import P, call, env_rows, paper_phi, sample

from toolkit.control.laws import get_law, no_barrier

# ----------------------------------------------------------------------- moved from test_laws


def test_no_barrier_is_algorithm1_without_the_barrier_terms():
    q, qd, ref = sample(7)
    env = env_rows()
    W = np.random.default_rng(8).normal(size=6 * P)
    out = call("no_barrier", q, qd, ref, env, state=W, k1=4.0, K2=9.0, alpha=0.5, mu=2.0)
    Z1 = q - ref[0]
    r = ref[1] - 4.0 * Z1  # no K̄1
    Z2 = qd - r
    phi = paper_phi(out.work[: 4 * P])
    np.testing.assert_allclose(out.work[3 * P : 4 * P], ref[2] - 4.0 * (qd - ref[1]))  # r'
    Wm = W.reshape(6, P)
    np.testing.assert_allclose(out.tau, -9.0 * Z2 - Z1 - Wm.T @ phi, rtol=1e-12)  # X -> 1
    np.testing.assert_allclose(out.dstate.reshape(6, P), 0.5 * (phi[:, None] * Z2 - 2.0 * Wm))
    assert not get_law("no_barrier").barrier


# ----------------------------------------------------------------------- by hand


@pytest.mark.parametrize("python", [False, True], ids=["compiled", "py_func"])
def test_no_barrier_at_a_hand_computed_state(python):
    q, qd = np.array([0.5, -0.5]), np.array([0.0, 0.2])
    ref = np.array([[0.0, 0.0], [0.0, 0.1], [0.0, 0.0], [0.0, 0.0]])
    # r = q_r' - k1 Z1 = [-0.5, 0.6], Z2 = [0.5, -0.4]; tau = -K2 Z2 - Z1 = [-2.0, 1.7]
    out = call("no_barrier", q, qd, ref, env_rows(), python=python, k1=1.0, K2=3.0)
    np.testing.assert_allclose(out.diag[2], [-0.5, 0.6], rtol=1e-14)
    np.testing.assert_allclose(out.diag[1], [0.5, -0.4], rtol=1e-14)
    np.testing.assert_allclose(out.tau, [-2.0, 1.7], rtol=1e-14)
    # the network input: z = [q, q', r, r'] with r' = q_r'' - k1 (q' - q_r')
    z = np.array([0.5, -0.5, 0.0, 0.2, -0.5, 0.6, 0.0, -0.1])
    np.testing.assert_allclose(out.work[: 4 * P], z, atol=1e-15)
    np.testing.assert_allclose(out.dstate.reshape(6, P), np.outer(paper_phi(z), [0.5, -0.4]))


def test_no_barrier_ignores_the_envelope_and_is_finite_beyond_it():
    q, qd, ref = sample(3)
    a = call("no_barrier", q, qd, ref, env_rows())
    b = call("no_barrier", q, qd, ref, env_rows(9.0, 0.2, 1.0, -1.0, 3.0, 3.0))
    np.testing.assert_array_equal(a.tau, b.tau)
    far = call("no_barrier", ref[0] + np.array([5.0, -5.0]), qd, ref, env_rows(0.1, 0.1))
    assert np.all(np.isfinite(far.tau))


def test_the_declaration():
    law = get_law("no_barrier")
    assert law == no_barrier.LAW and not law.barrier and not law.needs_nominal
    assert {g.name for g in law.gains.describe()} == {"k1", "K2", "alpha", "mu"}
