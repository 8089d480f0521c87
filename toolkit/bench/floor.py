"""The floors: the toolkit's own run, bare ``pinocchio.aba`` calls, and the native shim's.

Each returns an :class:`~toolkit.bench.rows.Outcome`; the floors do nothing but
the four forward-dynamics calls per step an RK4 step needs.
"""

from __future__ import annotations

import time

import numpy as np

from toolkit.bench.rows import Outcome
from toolkit.scenario import Scenario


def run_toolkit(sc: Scenario, loop=None, with_path: bool = False):
    """The toolkit's :func:`~toolkit.sim.loop.simulate`.

    Returns:
        The outcome and the recorded ``q`` (one row per ``record_every`` steps), and
        with ``with_path`` the forward-dynamics path that ran (``record.meta.dynamics``).

    Raises:
        RuntimeError: if the run did not complete.
    """
    from toolkit.sim.loop import run_once, simulate

    t0 = time.perf_counter()
    rec = run_once(sc) if loop is None else simulate(loop)
    total = time.perf_counter() - t0
    if not rec.complete:
        raise RuntimeError(f"{sc.name}: toolkit run ended {rec.meta.status}: {rec.meta.fault}")
    q = np.array(rec["q"])
    out = Outcome(rec.meta.wall_time, rec.meta.steps_done, q[-1].copy(), total)
    return (out, q, rec.meta.dynamics) if with_path else (out, q)


def run_native_floor(loop, n_steps: int) -> Outcome | None:
    """``n_steps`` × 4 calls of the shim's ``aba`` in a compiled loop (``None`` on the
    Python ``aba`` path)."""
    from toolkit.plant.native.kernel import aba_floor

    dyn = loop.team.plant.native_dynamics()
    if dyn is None:
        return None
    nv = loop.team.plant.nv
    q = np.concatenate([f.q0 for f in loop.scenario.followers]).astype(float)
    qd, tau, out = np.zeros(nv), np.zeros(nv), np.zeros(nv)
    aba_floor(dyn.aba, dyn.handle, q, qd, tau, out, 1)  # compiled (or loaded) before timing
    t0 = time.perf_counter()
    bad = aba_floor(dyn.aba, dyn.handle, q, qd, tau, out, n_steps)
    wall = time.perf_counter() - t0
    if bad:
        raise RuntimeError(f"native aba floor: {bad} calls failed")
    return Outcome(wall, n_steps, None)


def run_floor(loop, n_steps: int) -> Outcome:
    """``n_steps`` × 4 bare ``pinocchio.aba`` calls on the merged team model."""
    aba, model, data, _ = loop.team.plant.forward_dynamics_call()
    nv = loop.team.plant.nv
    X = np.zeros(3 * nv)
    q, qd, tau = X[:nv], X[nv : 2 * nv], X[2 * nv :]
    q[:] = np.concatenate([f.q0 for f in loop.scenario.followers])
    t0 = time.perf_counter()
    for _ in range(n_steps):
        aba(model, data, q, qd, tau)
        aba(model, data, q, qd, tau)
        aba(model, data, q, qd, tau)
        aba(model, data, q, qd, tau)
    return Outcome(time.perf_counter() - t0, n_steps, None)
