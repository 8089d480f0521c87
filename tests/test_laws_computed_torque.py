"""Tests of toolkit.control.laws.computed_torque: inverse dynamics on the nominal model
plus PD, ``tau = M_n a + h_n`` with ``a = q_r'' - kd e' - kp e``, by hand."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import P, call, env_rows, sample

from toolkit.control.laws import computed_torque, get_law

# ----------------------------------------------------------------------- moved from test_laws


def test_computed_torque_by_hand():
    q, qd, ref = sample(2)
    rng = np.random.default_rng(3)
    A = rng.normal(size=(P, P))
    M, h = A @ A.T + np.eye(P), rng.normal(size=P)
    nominal = np.vstack([M, h])  # rows M_n, then h_n
    out = call("computed_torque", q, qd, ref, env_rows(), nominal=nominal, kp=30.0, kd=7.0)
    a = ref[2] - 7.0 * (qd - ref[1]) - 30.0 * (q - ref[0])
    np.testing.assert_allclose(out.tau, M @ a + h, rtol=1e-13)
    np.testing.assert_allclose(out.diag[3], a)  # the declared signal a_cmd
    law = get_law("computed_torque")
    assert law.needs_nominal and law.signal_names == ("Z1", "Z2", "r", "a_cmd")


# ----------------------------------------------------------------------- by hand

M = np.array([[2.0, 0.5], [0.5, 1.0]])
H = np.array([1.0, -1.0])


@pytest.mark.parametrize("python", [False, True], ids=["compiled", "py_func"])
def test_computed_torque_at_a_hand_computed_state(python):
    q, qd = np.array([0.1, -0.2]), np.array([0.3, 0.0])
    ref = np.array([[0.0, 0.1], [0.1, 0.2], [1.0, -2.0], [0.0, 0.0]])
    # e = [0.1, -0.3], e' = [0.2, -0.2]; a = q_r'' - 3 e' - 4 e = [0, -0.2]
    # tau = M a + h = [-0.1 + 1, -0.2 - 1]
    out = call(
        "computed_torque", q, qd, ref, env_rows(), nominal=np.vstack([M, H]),
        python=python, kp=4.0, kd=3.0,
    )  # fmt: skip
    np.testing.assert_allclose(out.diag[computed_torque.A_CMD], [0.0, -0.2], atol=1e-15)
    np.testing.assert_allclose(out.tau, [0.9, -1.2], rtol=1e-14)


def test_with_the_true_model_the_arm_accelerates_as_commanded():
    """``M q'' + h = tau`` with the nominal model as the plant: ``q'' = a``, so the error
    obeys ``e'' + kd e' + kp e = 0``."""
    q, qd, ref = sample(6)
    out = call("computed_torque", q, qd, ref, env_rows(), nominal=np.vstack([M, H]))
    qdd = np.linalg.solve(M, out.tau - H)
    e, de = q - ref[0], qd - ref[1]
    kp, kd = get_law("computed_torque").gains().kp, get_law("computed_torque").gains().kd
    np.testing.assert_allclose((qdd - ref[2]) + kd * de + kp * e, 0.0, atol=1e-12)


def test_the_declaration():
    law = get_law("computed_torque")
    assert law == computed_torque.LAW and law.needs_nominal and not law.barrier
    assert computed_torque.A_CMD == 3 == law.signal_names.index("a_cmd")
    assert (computed_torque.KP, computed_torque.KD) == (0, 1)
    g = law.gains()
    assert (g.kp, g.kd) == (100.0, 20.0)
