"""Across the built-in laws: the paper's default gains, ``r'`` as the time derivative of
``r`` for every RBF law, and a kernel that cannot be cached. Each law against its own
equations is in tests/test_laws_<law>.py; the Law and LawGains declarations in
tests/test_laws_base.py."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import P, call

from toolkit.control.constraint import ErrorEnvelope, ExpCurve, OutputBounds
from toolkit.control.laws import (
    BUILTIN_LAWS,
    get_law,
    law_kernel,
)
from toolkit.control.laws.layout import D_R

RBF_LAWS = ("algorithm1", "algorithm2", "sign", "no_barrier")


# ----------------------------------------------------------------------- paper laws


def test_paper_gains_are_the_defaults():
    g1, g2, gs = (get_law(n).gains() for n in ("algorithm1", "algorithm2", "sign"))
    assert dataclasses.asdict(g1) == {"k1": 10, "K2": 20, "alpha": 1, "mu": 10, "beta": 1}
    assert (g2.k1, g2.K2, g2.iota, g2.delta) == (20, 20, 80, 0.5)
    assert (gs.k1, gs.mu, gs.iota) == (20, 10, 80)
    assert set(BUILTIN_LAWS) == {
        "algorithm1", "algorithm2", "sign", "pd", "computed_torque", "no_barrier"
    }  # fmt: skip


def trajectory(t):
    """A smooth trajectory: q, q' of the follower and q_r, q_r', q_r'' of the reference."""
    q = np.array([0.3 * math.sin(1.3 * t) + 0.1, -0.2 * math.cos(0.7 * t)])
    qd = np.array([0.39 * math.cos(1.3 * t), 0.14 * math.sin(0.7 * t)])
    qr = np.array([0.5 * math.cos(0.4 * t), 0.2 * math.sin(0.9 * t) + 0.05 * t])
    dqr = np.array([-0.2 * math.sin(0.4 * t), 0.18 * math.cos(0.9 * t) + 0.05])
    ddqr = np.array([-0.08 * math.cos(0.4 * t), -0.162 * math.sin(0.9 * t)])
    return q, qd, np.vstack([qr, dqr, ddqr, np.zeros(P)])


@pytest.mark.parametrize("name", RBF_LAWS)
@pytest.mark.parametrize("kind", ["envelope", "bounds"])
def test_dr_is_the_time_derivative_of_r(name, kind):
    if kind == "envelope":
        envelope = ErrorEnvelope(
            ExpCurve(np.full(P, 1.8), 15.0, np.full(P, 0.8)),
            ExpCurve(np.full(P, 2.2), 15.0, np.full(P, 0.5)),
        )
    else:
        envelope = OutputBounds(
            ExpCurve(np.full(P, -2.0), -5.0, np.full(P, 0.6)),
            ExpCurve(np.full(P, 2.5), 4.0, np.full(P, 0.3)),
        )

    def eval_at(t):
        q, qd, ref = trajectory(t)
        env = np.vstack(envelope.evaluate(t, ref[0], ref[1], ref[2]))
        return q, qd, call(name, q, qd, ref, env)

    eps = 1e-5
    for t in (0.05, 0.8, 2.0, 5.5, 11.0):
        q, qd, out = eval_at(t)
        z = out.work[: 4 * P]  # z = [q, q', r, r']
        np.testing.assert_allclose(z[:P], q)
        np.testing.assert_allclose(z[P : 2 * P], qd)
        np.testing.assert_allclose(z[2 * P : 3 * P], out.diag[D_R])
        fd = (eval_at(t + eps)[2].diag[D_R] - eval_at(t - eps)[2].diag[D_R]) / (2 * eps)
        np.testing.assert_allclose(z[3 * P : 4 * P], fd, rtol=1e-6, atol=1e-6)


# ----------------------------------------------------------------------- declarations


@law_kernel
def _kernel(t, q, qd, ref, env, gains, consts, state, nominal, tau, dstate, diag, work):
    for j in range(q.shape[0]):
        tau[j] = -gains[0, j] * (q[j] - ref[0, j])


def test_a_kernel_that_cannot_be_cached_still_compiles_and_says_so(monkeypatch):
    from toolkit.control.laws import native

    real = native.njit

    def no_cache(*args, **kw):
        if kw.get("cache"):
            raise RuntimeError("cannot cache function 'k': no locator available for file 'x'")
        return real(*args, **kw)

    monkeypatch.setattr(native, "njit", no_cache)
    with pytest.warns(RuntimeWarning, match="NUMBA_CACHE_DIR"):
        kernel = native.law_kernel(_kernel.py_func)
    assert native.is_law_kernel(kernel)
