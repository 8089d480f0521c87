"""toolkit.plant.hold: the held-torque RK4 step, on closed-form motions."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.plant.hold import rk4_hold_step


def test_a_constant_acceleration_is_integrated_exactly():
    # q'' = tau / 2: RK4 is exact on a quadratic
    def aba(model, data, q, v, tau):
        return tau / 2.0

    q, v = rk4_hold_step(aba, None, None, np.array([0.3]), np.array([-1.0]), np.array([4.0]), 0.1)
    assert q[0] == pytest.approx(0.3 - 0.1 + 0.5 * 2.0 * 0.01, abs=1e-15)
    assert v[0] == pytest.approx(-1.0 + 0.2, abs=1e-15)


@pytest.mark.parametrize("h", [0.01, 0.02, 0.04])
def test_a_harmonic_oscillator_is_fourth_order_and_its_buffer_is_copied(h):
    # q'' = -w^2 q + tau, written into one reused buffer as Pinocchio's Data does
    w, tau = 3.0, np.array([0.5])
    out = np.zeros(1)

    def aba(model, data, q, v, tau):
        out[:] = -(w**2) * q + tau
        return out

    q, v = np.array([1.0]), np.array([0.0])
    steps = round(1.0 / h)
    for _ in range(steps):
        q, v = rk4_hold_step(aba, None, None, q, v, tau, h)
    c = tau[0] / w**2  # the rest point under the held torque
    exact_q = c + (1.0 - c) * np.cos(w * 1.0)
    exact_v = -(1.0 - c) * w * np.sin(w * 1.0)
    # the global error of RK4 is about (w h)^4 / 120 per unit of w t
    bound = 3.0 * (w * h) ** 4 / 120 * w
    assert abs(q[0] - exact_q) < bound
    assert abs(v[0] - exact_v) < bound * w
    assert abs(q[0] - exact_q) > 1e-3 * bound  # not exact: the bound is a real one
