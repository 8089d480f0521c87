"""One integrator step of the plant under a held torque.

The sampled-data simulator (:class:`toolkit.sim.drive_sampled.ZeroOrderHold`) and a
deployment's simulated plant (:class:`toolkit.deploy.plant.SimulatedPlant`) both
step the plant this way, so that a deployment replayed in virtual time reproduces
the simulator to round-off.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rk4_hold_step"]


def rk4_hold_step(aba, model, data, q: np.ndarray, v: np.ndarray, tau: np.ndarray, h: float):
    """One classical Runge-Kutta step of ``q'' = aba(model, data, q, q', tau)``, ``tau`` held.

    Args:
        aba: Forward dynamics, ``aba(model, data, q, q', tau) -> q''`` [rad/s²]; the
            array it returns may be overwritten by its next call (it is copied).
        model: Passed through to ``aba``.
        data: Passed through to ``aba``.
        q: Joint positions [rad]. Shape (nv,).
        v: Joint velocities [rad/s]. Shape (nv,).
        tau: The torque held over the step, as ``aba`` takes it [N·m]. Shape (nv,).
        h: The step [s].

    Returns:
        ``(q, q')`` after the step, new arrays.
    """
    a1 = aba(model, data, q, v, tau).copy()
    v2 = v + 0.5 * h * a1
    a2 = aba(model, data, q + 0.5 * h * v, v2, tau).copy()
    v3 = v + 0.5 * h * a2
    a3 = aba(model, data, q + 0.5 * h * v2, v3, tau).copy()
    v4 = v + h * a3
    a4 = aba(model, data, q + h * v3, v4, tau).copy()
    q_next = q + (h / 6.0) * (v + 2 * v2 + 2 * v3 + v4)
    v_next = v + (h / 6.0) * (a1 + 2 * a2 + 2 * a3 + a4)
    return q_next, v_next
