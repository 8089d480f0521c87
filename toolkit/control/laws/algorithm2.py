"""Algorithm 2 of the paper, eq. (45)-(48): Algorithm 1 plus a continuous robust term.

Per joint, with ``Z1, X, r, r', Z2`` of :mod:`toolkit.control.laws.blf`::

    tau = -K2 Z2 - X Z1 - W^T phi(z) - iota sat(Z2 / delta),   W' = alpha phi Z2^T  (no leakage)
"""

from __future__ import annotations

from dataclasses import dataclass

from toolkit.control.laws import rbf
from toolkit.control.laws.base import Law, LawGains, gain
from toolkit.control.laws.layout import D_Z1, D_Z2
from toolkit.control.laws.native import law_kernel


@dataclass(frozen=True)
class Algorithm2Gains(LawGains):
    """Gains of Algorithm 2 (defaults: Section 4.3 of the paper)."""

    k1: float = gain(20.0, "1/s", "BLF gain k1 of the virtual control r")
    K2: float = gain(20.0, "N·m·s/rad", "velocity-error gain K2")
    alpha: float = gain(1.0, "-", "adaptation rate (paper: gamma)")
    beta: float = gain(1.0, "1/s²", "constant beta of the barrier gain K̄1, eq. (15)")
    iota: float = gain(80.0, "N·m", "robust gain iota", strict=False)
    delta: float = gain(0.5, "rad/s", "boundary-layer width delta of sat(Z2 / delta)")


K1, K2, ALPHA, BETA, IOTA, DELTA = Algorithm2Gains.rows(
    "k1", "K2", "alpha", "beta", "iota", "delta"
)


@law_kernel
def algorithm2(t, q, qd, ref, env, gains, consts, state, nominal, tau, dstate, diag, work):
    """Algorithm 2 for one follower (see the module docstring)."""
    p = q.shape[0]
    nodes = consts.shape[0]
    phi, xs = rbf.blf_features(q, qd, ref, env, gains, K1, BETA, consts, diag, work)
    for j in range(p):
        z2 = diag[D_Z2, j]
        u = -gains[K2, j] * z2 - xs[j] * diag[D_Z1, j] - rbf.output(state, phi, j, p)
        v = z2 / gains[DELTA, j]
        v = 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)
        tau[j] = u - gains[IOTA, j] * v
        alpha = gains[ALPHA, j]
        for a in range(nodes):
            dstate[a * p + j] = alpha * (phi[a] * z2)


LAW = Law(
    "algorithm2",
    Algorithm2Gains,
    algorithm2,
    summary="paper Algorithm 2: Algorithm 1 + iota sat(Z2/delta), weights without leakage",
    barrier=True,
    constants=rbf.network_constants,
    state_size=rbf.weights_size,
    scratch_size=rbf.features_scratch,
)
