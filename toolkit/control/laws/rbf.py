"""The Gaussian RBF network of the paper's laws, as law constants and kernel helpers.

A follower's network is its constant block: one row per node, the node's centre
``c_a`` (4 p entries, for ``z = [q, q', r, r']``) followed by its width
``sigma_a``. Its weights ``W_hat`` (l, p), row-major, are the law's adaptive
state. Eq. (65)-(66): ``phi_a(z) = exp(-||z - c_a||^2 / sigma_a^2)``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from toolkit.control.laws.base import FollowerContext
from toolkit.control.laws.blf import blf_errors
from toolkit.control.rbf import RBFNetwork
from toolkit.errors import ControllerError


def network_constants(ctx: FollowerContext) -> np.ndarray:
    """The follower's network: centres and widths. Shape (l, 4 p + 1).

    ``centers = "paper"`` is the paper's box (``[q, q']`` in ±5, ``[r, r']`` in ±0.5,
    common width); ``"scaled"`` follows the arm's joint and speed limits.
    """
    net = ctx.network
    if net.centers == "paper":
        rbf = RBFNetwork.paper(ctx.p, nodes=net.nodes, width=net.width)
    elif net.centers == "scaled":
        rbf = RBFNetwork.scaled(ctx.lower, ctx.upper, ctx.velocity, nodes=net.nodes)
    else:
        raise ControllerError(f"network centres {net.centers!r}: use 'paper' or 'scaled'")
    return np.column_stack([rbf.centers, rbf.widths])


def weights_size(p: int, consts: np.ndarray) -> int:
    """Length of ``W_hat``: nodes times joints."""
    return consts.shape[0] * p


def features_scratch(p: int, consts: np.ndarray) -> int:
    """Scratch of the laws using :func:`features`: ``z`` (4 p), ``phi`` (l) and ``X`` (p)."""
    return 5 * p + consts.shape[0]


@njit(cache=True, inline="always")
def blf_features(q, qd, ref, env, gains, k1_row, beta_row, consts, diag, work):
    """The prologue of the paper's BLF laws (Algorithms 1 and 2, the sign variant).

    The BLF terms of every joint (:func:`toolkit.control.laws.blf.blf_errors`: ``Z1,
    Z2, r`` into ``diag``), then the network's features at ``z = [q, q', r, r']``.

    Args:
        q, qd, ref, env, gains, consts, diag, work: The law kernel's arguments
            (``work`` is the :func:`features_scratch` scratch).
        k1_row, beta_row: The rows of ``k1`` and ``beta`` in ``gains``.

    Returns:
        ``(phi, X)``: the features (l,) and each joint's barrier weight (p,), views of
        ``work``.
    """
    p = q.shape[0]
    nodes = consts.shape[0]
    z, phi, xs = work[: 4 * p], work[4 * p : 4 * p + nodes], work[4 * p + nodes :]
    blf_errors(q, qd, ref, env, gains, k1_row, beta_row, diag, z, xs)
    features(z, consts, phi)
    return phi, xs


@njit(cache=True, inline="always")
def features(z: np.ndarray, consts: np.ndarray, phi: np.ndarray) -> None:
    """``phi_a = exp(-||z - c_a||^2 / sigma_a^2)`` for every node a (written to ``phi``)."""
    dim = z.shape[0]
    for a in range(consts.shape[0]):
        s = 0.0
        for d in range(dim):
            e = z[d] - consts[a, d]
            s += e * e
        wa = consts[a, dim]
        phi[a] = np.exp(-s / (wa * wa))


@njit(cache=True, inline="always")
def output(W: np.ndarray, phi: np.ndarray, j: int, p: int) -> float:
    """Joint ``j`` of ``W_hat^T phi`` for weights ``W`` (l, p) stored row-major."""
    acc = 0.0
    for a in range(phi.shape[0]):
        acc += W[a * p + j] * phi[a]
    return acc
