"""Algorithm 1 of the paper, eq. (20)-(21): BLF backstepping with an adaptive RBF network.

Per joint, with ``Z1, X, r, r', Z2`` of :mod:`toolkit.control.laws.blf`::

    tau = -K2 Z2 - X Z1 - W^T phi(z),   W' = alpha (phi Z2^T - mu W),   z = [q, q', r, r']
"""

from __future__ import annotations

from dataclasses import dataclass

from toolkit.control.laws import rbf
from toolkit.control.laws.base import Law, LawGains, gain
from toolkit.control.laws.layout import D_Z1, D_Z2
from toolkit.control.laws.native import law_kernel


@dataclass(frozen=True)
class Algorithm1Gains(LawGains):
    """Gains of Algorithm 1 (defaults: Section 4.2 of the paper)."""

    k1: float = gain(10.0, "1/s", "BLF gain k1 of the virtual control r")
    K2: float = gain(20.0, "N·m·s/rad", "velocity-error gain K2")
    alpha: float = gain(1.0, "-", "adaptation rate (paper: gamma)")
    mu: float = gain(10.0, "1/s", "leakage of the weights (paper: nu)", strict=False)
    beta: float = gain(1.0, "1/s²", "constant beta of the barrier gain K̄1, eq. (15)")


K1, K2, ALPHA, MU, BETA = Algorithm1Gains.rows("k1", "K2", "alpha", "mu", "beta")


@law_kernel
def algorithm1(t, q, qd, ref, env, gains, consts, state, nominal, tau, dstate, diag, work):
    """Algorithm 1 for one follower (see the module docstring)."""
    p = q.shape[0]
    nodes = consts.shape[0]
    phi, xs = rbf.blf_features(q, qd, ref, env, gains, K1, BETA, consts, diag, work)
    for j in range(p):
        z2 = diag[D_Z2, j]
        tau[j] = -gains[K2, j] * z2 - xs[j] * diag[D_Z1, j] - rbf.output(state, phi, j, p)
        alpha, mu = gains[ALPHA, j], gains[MU, j]
        for a in range(nodes):
            k = a * p + j
            dstate[k] = alpha * (phi[a] * z2 - mu * state[k])


LAW = Law(
    "algorithm1",
    Algorithm1Gains,
    algorithm1,
    summary="paper Algorithm 1: BLF backstepping, RBF network with leakage (eq. 20-21)",
    barrier=True,
    constants=rbf.network_constants,
    state_size=rbf.weights_size,
    scratch_size=rbf.features_scratch,
)
