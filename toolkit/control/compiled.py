"""Compiled (numba) form of the control laws, for the simulator's hot path.

This computes exactly what :class:`toolkit.control.laws.ControlLaw` computes,
for a whole team at once, in one compiled call per integrator stage. Followers
may have different joint counts and network sizes. The per-follower layout
(offsets, gains, centres) is packed by :func:`pack` into a few flat arrays.
A test checks it against :class:`~toolkit.control.laws.ControlLaw` to round-off.

numba compiles on first use and caches the machine code next to this file
(``cache=True``), so a run pays the compile once per installation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

from toolkit.control.laws import LAWS, ControlLaw

LAW_CODES = {name: k for k, name in enumerate(LAWS)}
"""Integer code of each law name."""

# rows of the packed reference/envelope array RE, shape (9, nv)
Q_R, DQ_R, DDQ_R, KA, KB, DKA, DKB, DDKA, DDKB = range(9)
# columns of the integer layout, shape (n, 5)
I_JOINT, I_P, I_NODES, I_WOFF, I_LAW = range(5)
# columns of the float gains, shape (n, 6)
F_K1, F_ALPHA, F_MU, F_BETA, F_IOTA, F_DELTA = range(6)


class PackedLaws(NamedTuple):
    """Flat description of the team's control laws.

    Attributes:
        layout: Per follower: first flat joint, joints p, nodes l, offset of its
            ``W_hat`` block in the flat weights, law code. Shape (n, 5), int64.
        gains: Per follower: k1, alpha, mu (0 for Algorithm 2), beta, iota, delta.
            Shape (n, 6).
        K2: Diagonal of ``K2`` per flat joint. Shape (nv,).
        centers: RBF centres, zero-padded. Shape (n, l_max, 4 p_max).
        widths: RBF widths, padded with ones. Shape (n, l_max).
        n_weights: Length of the flat weight vector, ``sum_i l_i p_i``.
    """

    layout: np.ndarray
    gains: np.ndarray
    K2: np.ndarray
    centers: np.ndarray
    widths: np.ndarray
    n_weights: int


def pack(laws: Sequence[ControlLaw], joint_offsets: Sequence[int]) -> PackedLaws:
    """Pack one law per follower (in follower order) into flat arrays.

    Args:
        laws: ``laws[i]`` is follower ``i``'s law (laws may be shared objects).
        joint_offsets: Start of each follower's joints in flat vectors. Length n + 1.
    """
    n = len(laws)
    off = np.asarray(joint_offsets, dtype=np.int64)
    l_max = max(law.network.nodes for law in laws)
    d_max = max(law.network.dim for law in laws)
    layout = np.zeros((n, 5), dtype=np.int64)
    gains = np.zeros((n, 6))
    K2 = np.zeros(int(off[-1]))
    centers = np.zeros((n, l_max, d_max))
    widths = np.ones((n, l_max))
    woff = 0
    for i, law in enumerate(laws):
        p, nodes = law.p, law.network.nodes
        layout[i] = (off[i], p, nodes, woff, LAW_CODES[law.name])
        g = law.gains
        gains[i] = (g.k1, g.alpha, law.mu, g.beta, g.iota, g.delta)
        K2[off[i] : off[i] + p] = law.K2
        centers[i, :nodes, : 4 * p] = law.network.centers
        widths[i, :nodes] = law.network.widths
        woff += nodes * p
    return PackedLaws(layout, gains, K2, centers, widths, woff)


def work_arrays(packed: PackedLaws) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Scratch arrays for :func:`evaluate`: ``z``, ``phi``, ``X`` and ``r'``."""
    nv = packed.K2.size
    return (
        np.empty(packed.centers.shape[2]),
        np.empty(packed.centers.shape[1]),
        np.empty(nv),
        np.empty(nv),
    )


@njit(cache=True)
def evaluate(
    q,
    qd,
    W,
    RE,
    layout,
    gains,
    K2,
    centers,
    widths,
    tau,
    dW,
    Z1o,
    Z2o,
    ro,
    z,
    phi,
    xs,
    drs,
):
    """Evaluate every follower's law at one instant.

    Args:
        q: Joint positions [rad]. Shape (nv,).
        qd: Joint velocities [rad/s]. Shape (nv,).
        W: Flat weights ``W_hat``, follower blocks of shape (l, p), row-major.
        RE: Reference and envelope rows ``q_r, q_r', q_r'', ka, kb, ka', kb', ka'', kb''``.
            Shape (9, nv).
        layout, gains, K2, centers, widths: From :func:`pack`.
        tau: Out: commanded torques [N·m]. Shape (nv,).
        dW: Out: weight rates. Same shape as ``W``.
        Z1o: Out: ``Z1`` [rad]. Shape (nv,).
        Z2o: Out: ``Z2`` [rad/s]. Shape (nv,).
        ro: Out: virtual control ``r`` [rad/s]. Shape (nv,).
        z, phi, xs, drs: Scratch arrays from :func:`work_arrays`.

    Returns:
        ``-1``, or the flat index of the first joint whose ``Z1`` is on or outside
        its barrier (outputs are then incomplete).
    """
    n = layout.shape[0]
    for i in range(n):
        j0 = layout[i, I_JOINT]
        p = layout[i, I_P]
        nodes = layout[i, I_NODES]
        w0 = layout[i, I_WOFF]
        law = layout[i, I_LAW]
        k1 = gains[i, F_K1]
        beta = gains[i, F_BETA]
        for j in range(p):
            c = j0 + j
            z1 = q[c] - RE[Q_R, c]
            ka = RE[KA, c]
            kb = RE[KB, c]
            if z1 <= -ka or z1 >= kb:
                return c
            k = kb if z1 > 0 else ka
            xs[c] = 1.0 / (k * k - z1 * z1)
            ra = RE[DKA, c] / ka
            rb = RE[DKB, c] / kb
            kbar = np.sqrt(beta + ra * ra + rb * rb)
            dkbar = (ra * (RE[DDKA, c] / ka - ra * ra) + rb * (RE[DDKB, c] / kb - rb * rb)) / kbar
            gain = k1 + kbar
            r = RE[DQ_R, c] - gain * z1
            drs[c] = RE[DDQ_R, c] - gain * (qd[c] - RE[DQ_R, c]) - dkbar * z1
            Z1o[c] = z1
            ro[c] = r
            Z2o[c] = qd[c] - r
            z[j] = q[c]
            z[p + j] = qd[c]
            z[2 * p + j] = r
            z[3 * p + j] = drs[c]
        for a in range(nodes):
            s = 0.0
            for d in range(4 * p):
                e = z[d] - centers[i, a, d]
                s += e * e
            wa = widths[i, a]
            phi[a] = np.exp(-s / (wa * wa))
        alpha = gains[i, F_ALPHA]
        mu = gains[i, F_MU]
        iota = gains[i, F_IOTA]
        delta = gains[i, F_DELTA]
        for j in range(p):
            c = j0 + j
            acc = 0.0
            for a in range(nodes):
                acc += W[w0 + a * p + j] * phi[a]
            t = -K2[c] * Z2o[c] - xs[c] * Z1o[c] - acc
            if law == 1:  # algorithm2: continuous sat(Z2 / delta)
                v = Z2o[c] / delta
                v = 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)
                t -= iota * v
            elif law == 2:  # sign variant
                z2 = Z2o[c]
                t -= iota * (1.0 if z2 > 0 else (-1.0 if z2 < 0 else 0.0))
            tau[c] = t
            for a in range(nodes):
                idx = w0 + a * p + j
                dW[idx] = alpha * (phi[a] * Z2o[c] - mu * W[idx])
    return -1
