"""The paper's sign variant (Section 4.3): Algorithm 1 plus a discontinuous robust term.

Per joint, with ``Z1, X, r, r', Z2`` of :mod:`toolkit.control.laws.blf`::

    tau = -K2 Z2 - X Z1 - W^T phi(z) - iota sgn(Z2),   W' = alpha (phi Z2^T - mu W)

It chatters: that is what the paper shows it for.
"""

from __future__ import annotations

from dataclasses import dataclass

from toolkit.control.laws import rbf
from toolkit.control.laws.base import Law, LawGains, gain
from toolkit.control.laws.layout import D_Z1, D_Z2
from toolkit.control.laws.native import law_kernel


@dataclass(frozen=True)
class SignGains(LawGains):
    """Gains of the sign variant (defaults: Section 4.3 of the paper)."""

    k1: float = gain(20.0, "1/s", "BLF gain k1 of the virtual control r")
    K2: float = gain(20.0, "N·m·s/rad", "velocity-error gain K2")
    alpha: float = gain(1.0, "-", "adaptation rate (paper: gamma)")
    mu: float = gain(10.0, "1/s", "leakage of the weights (paper: nu)", strict=False)
    beta: float = gain(1.0, "1/s²", "constant beta of the barrier gain K̄1, eq. (15)")
    iota: float = gain(80.0, "N·m", "robust gain iota", strict=False)


K1, K2, ALPHA, MU, BETA, IOTA = SignGains.rows("k1", "K2", "alpha", "mu", "beta", "iota")


@law_kernel
def sign(t, q, qd, ref, env, gains, consts, state, nominal, tau, dstate, diag, work):
    """The sign variant for one follower (see the module docstring)."""
    p = q.shape[0]
    nodes = consts.shape[0]
    phi, xs = rbf.blf_features(q, qd, ref, env, gains, K1, BETA, consts, diag, work)
    for j in range(p):
        z2 = diag[D_Z2, j]
        u = -gains[K2, j] * z2 - xs[j] * diag[D_Z1, j] - rbf.output(state, phi, j, p)
        tau[j] = u - gains[IOTA, j] * (1.0 if z2 > 0 else (-1.0 if z2 < 0 else 0.0))
        alpha, mu = gains[ALPHA, j], gains[MU, j]
        for a in range(nodes):
            k = a * p + j
            dstate[k] = alpha * (phi[a] * z2 - mu * state[k])


LAW = Law(
    "sign",
    SignGains,
    sign,
    summary="paper sign variant: Algorithm 1 + iota sgn(Z2) (chatters)",
    barrier=True,
    constants=rbf.network_constants,
    state_size=rbf.weights_size,
    scratch_size=rbf.features_scratch,
)
