"""Tests of toolkit.control.laws.pd: the PD baseline ``tau = -kp (q - q_r) - kd (q' - q_r')
+ kff q_r''``, by hand."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import call, env_rows, sample

from toolkit.control.laws import get_law, pd
from toolkit.control.laws.layout import D_R, D_Z1, D_Z2

# ----------------------------------------------------------------------- moved from test_laws


def test_pd_by_hand():
    q, qd, ref = sample(1)
    out = call("pd", q, qd, ref, env_rows(), kp=50.0, kd=(4.0, 6.0), kff=0.3)
    want = -50.0 * (q - ref[0]) - np.array([4.0, 6.0]) * (qd - ref[1]) + 0.3 * ref[2]
    np.testing.assert_allclose(out.tau, want, rtol=1e-14)
    np.testing.assert_allclose(out.diag[D_Z1], q - ref[0])
    np.testing.assert_allclose(out.diag[D_R], ref[1])
    np.testing.assert_allclose(out.diag[D_Z2], qd - ref[1])
    assert out.dstate.size == 0 and not get_law("pd").needs_nominal


# ----------------------------------------------------------------------- by hand

Q = np.array([0.1, -0.2])
QD = np.array([0.3, 0.0])
REF = np.array([[0.0, 0.1], [0.1, 0.2], [1.0, -2.0], [5.0, 5.0]])  # q_r, q_r', q_r'', q_r'''


@pytest.mark.parametrize("python", [False, True], ids=["compiled", "py_func"])
def test_pd_at_a_hand_computed_state(python):
    # e = q - q_r = [0.1, -0.3], e' = [0.2, -0.2]
    # tau = -10 e - 2 e' + 0.5 q_r'' = [-1 - 0.4 + 0.5, 3 + 0.4 - 1] = [-0.9, 2.4]
    out = call("pd", Q, QD, REF, env_rows(), python=python, kp=10.0, kd=2.0, kff=0.5)
    np.testing.assert_allclose(out.tau, [-0.9, 2.4], rtol=1e-14)
    np.testing.assert_allclose(out.diag[D_Z1], [0.1, -0.3], rtol=1e-14)
    np.testing.assert_allclose(out.diag[D_Z2], [0.2, -0.2], rtol=1e-14)
    np.testing.assert_array_equal(out.diag[D_R], REF[1])


def test_pd_reads_no_envelope_and_has_no_barrier():
    a = call("pd", Q, QD, REF, env_rows())
    b = call("pd", Q, QD, REF, np.full((6, 2), np.nan))  # the envelope is not read
    np.testing.assert_array_equal(a.tau, b.tau)
    far = call("pd", np.array([9.0, -9.0]), QD, REF, env_rows(0.1, 0.1))  # far outside
    assert np.all(np.isfinite(far.tau))
    assert not get_law("pd").barrier


def test_pd_defaults():
    g = get_law("pd").gains()
    assert (g.kp, g.kd, g.kff) == (200.0, 10.0, 0.1)
    assert (pd.KP, pd.KD, pd.KFF) == (0, 1, 2)
    q, qd, ref = sample(4)
    want = -200.0 * (q - ref[0]) - 10.0 * (qd - ref[1]) + 0.1 * ref[2]
    np.testing.assert_allclose(call("pd", q, qd, ref, env_rows()).tau, want, rtol=1e-14)
