"""Delayed neutral-type distributed observer, eq. (18) as read in ``docs/paper.md``.

Follower ``i`` estimates the leader state ``v`` with ``eta_i``::

    xi_i(t)   = eta_i(t) - d_i sum_j a_ij P_ij(t)
    eta_i'(t) = (S - I) xi_i(t) + d_i sum_j a_ij P_ij'(t)

where ``P_ij(t) = eta_j(t - T_ij)`` is the packet received from neighbour ``j``
(``eta_leader = v``). With *delay compensation*, which the paper lacks, the
receiver advances each packet by the known exosystem, ``P_ij = e^{S T_ij} eta_j(t - T_ij)``,
and then ``eta_i -> v`` exactly.

Both lines together say ``xi_i' = (S - I) xi_i``. The observer is therefore run in
this *innovation form*: its state ``xi`` is propagated exactly with
``e^{(S - I) dt}``, and ``eta_i`` and its time derivatives are read out
algebraically from ``xi_i`` and the packets::

    eta_i^(k) = (S - I)^k xi_i + d_i sum_j a_ij P_ij^(k),   k = 0, 1, 2, 3

This is the same trajectory as integrating (18), without integration error and
without needing delayed derivatives inside an integrator stage. Zero-delay edges
are solved as one linear system, which Assumption 1 keeps non-singular.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.linalg
from numba import njit

from toolkit.control.graph import CommunicationGraph
from toolkit.control.leader import Exosystem

LEVELS = 4
"""Derivative levels carried in a packet: ``eta, eta', eta'', eta'''``."""


class EdgeSet(NamedTuple):
    """Delayed edges of one kind, as flat arrays.

    Attributes:
        target: Receiving follower index. Shape (E,).
        source: Sending follower index (``-1`` for the leader). Shape (E,).
        delay: Delay [s]. Shape (E,).
    """

    target: np.ndarray
    source: np.ndarray
    delay: np.ndarray


def _apply_levels(stack_T: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``M_k x`` for k = 0..3 with ``stack_T`` = ``[M_0; ..; M_3]^T``. (..., m) -> (..., 4, m)."""
    m = x.shape[-1]
    return (x.reshape(-1, m) @ stack_T).reshape(*x.shape[:-1], LEVELS, m)


def _scatter(weights, packets: np.ndarray) -> np.ndarray:
    """``sum_e weights[n, e] packets[..., e, :, :]``. (..., E, L, m) -> (..., n, L, m).

    ``weights`` is a dense array, or a scipy sparse matrix for large teams.
    """
    lead, (E, L, m) = packets.shape[:-3], packets.shape[-3:]
    if isinstance(weights, np.ndarray):
        flat = packets.reshape(*lead, E, L * m)
        return np.matmul(weights, flat).reshape(*lead, weights.shape[0], L, m)
    # the width is spelled out: with no edge (E = 0), reshape(0, -1) is ambiguous
    front = np.moveaxis(packets, -3, 0).reshape(E, math.prod(lead) * L * m)
    out = np.asarray(weights @ front).reshape(weights.shape[0], *lead, L, m)
    return np.moveaxis(out, 0, -3)


SPARSE_FROM = 32
"""Teams of at least this many followers scatter packets with sparse matrices."""


def _scatter_matrix(n: int, targets: np.ndarray, d: np.ndarray):
    """Weights ``W[targets[e], e] = d[targets[e]]``. Shape (n, E); sparse for large teams."""
    E = targets.size
    if n < SPARSE_FROM:
        W = np.zeros((n, E))
        W[targets, np.arange(E)] = d[targets]
        return W
    import scipy.sparse

    return scipy.sparse.csr_matrix((d[targets], (targets, np.arange(E))), shape=(n, E))


class DistributedObserver:
    """The distributed observer of every follower of a team, vectorised.

    Follower ``i``'s read-out uses only ``xi_i`` and the packets on its own
    incoming edges.

    Args:
        graph: Communication graph with per-edge delays.
        leader: The exosystem; ``S`` is known to every follower (Remark 2).
        compensate: Advance each packet by ``e^{S T}`` before use.

    Attributes:
        follower_edges: The delayed follower edges (zero-delay ones are solved for).
        leader_edges: The leader's edges.
        A_powers, S_powers: ``(S - I)^k`` and ``S^k`` for k < 4. Shape (4, m, m).
        advance_f: Receiver-side advance of each delayed follower edge's packet,
            ``e^{S T}`` with compensation, else the identity. Shape (E_f, m, m).
        leader_map: What a leader edge receives as a function of ``v(t)``:
            ``e^{-S T}`` (``v(t - T)``), or the identity with compensation.
            Shape (E_l, m, m).
        has_zero_delay: Some follower edges have zero delay; then the read-out is
            multiplied by ``zero_delay_solve`` over the followers.
        zero_delay_solve: ``(I - A_0)^-1``, ``A_0`` the zero-delay edges' weights.
            Shape (n, n).
    """

    def __init__(self, graph: CommunicationGraph, leader: Exosystem, compensate: bool = False):
        self.graph = graph
        self.leader = leader
        self.compensate = bool(compensate)
        n, m = graph.n, leader.m
        self.n, self.m = n, m
        self.A = leader.S - np.eye(m)
        self.A_powers = np.stack([np.linalg.matrix_power(self.A, k) for k in range(LEVELS)])
        self.S_powers = np.stack([np.linalg.matrix_power(leader.S, k) for k in range(LEVELS)])

        tgt, src, dly = [], [], []
        a0 = np.zeros((n, n))
        lt, ld = [], []
        for i in range(n):
            for j in range(n + 1):
                if not graph.adjacency[i, j]:
                    continue
                T = float(graph.delays[i, j])
                if j == n:
                    lt.append(i)
                    ld.append(T)
                elif T == 0.0:
                    a0[i, j] = graph.d[i]
                else:
                    tgt.append(i)
                    src.append(j)
                    dly.append(T)
        self.follower_edges = EdgeSet(np.array(tgt, int), np.array(src, int), np.array(dly))
        self.leader_edges = EdgeSet(np.array(lt, int), np.full(len(lt), -1), np.array(ld))
        self._a0 = a0
        self.zero_delay_solve = np.linalg.inv(np.eye(n) - a0)
        # weights that scatter edge packets onto their targets. Shapes (n, E): dense
        # for small teams, sparse from SPARSE_FROM on (never dense first: n E floats)
        self._scatter_f = _scatter_matrix(n, np.array(tgt, int), graph.d)
        self._scatter_l = _scatter_matrix(n, np.array(lt, int), graph.d)
        # receiver-side advance of each packet, identity without compensation. Shape (E, m, m).
        eye = np.eye(m)
        self.advance_f = np.array(
            [leader.transition(T) if compensate else eye for T in dly]
        ).reshape(len(dly), m, m)
        # leader packets v(t - T) = e^{-S T} v(t); compensated, v(t).
        self.leader_map = np.array(
            [eye if compensate else leader.transition(-T) for T in ld]
        ).reshape(len(ld), m, m)

        # transposed stacks for batched matmuls
        self._A_stack_T = np.ascontiguousarray(self.A_powers.reshape(LEVELS * m, m).T)
        self._S_stack_T = np.ascontiguousarray(self.S_powers.reshape(LEVELS * m, m).T)
        self._advance_f_T = np.ascontiguousarray(self.advance_f.transpose(0, 2, 1))
        self._leader_map_T = np.ascontiguousarray(self.leader_map.transpose(0, 2, 1))
        self.has_zero_delay = bool(np.any(a0))

    def propagator(self, dt: float) -> np.ndarray:
        """Exact transition of ``xi`` over ``dt`` [s]: ``e^{(S - I) dt}``. Shape (m, m)."""
        return scipy.linalg.expm(self.A * dt)

    def initial_innovation(self, eta0: np.ndarray) -> np.ndarray:
        """``xi(0)`` for initial estimates ``eta0``.

        Before ``t = 0`` a follower's history is its initial estimate with zero
        derivatives; the leader's history is ``v(t)`` itself.

        Args:
            eta0: Initial estimates ``eta_i(0)``. Shape (n, m).

        Returns:
            ``xi(0)``. Shape (n, m).
        """
        eta0 = np.asarray(eta0, dtype=float)
        hist = np.zeros((len(self.follower_edges.target), LEVELS, self.m))
        hist[:, 0] = eta0[self.follower_edges.source]
        return self._innovation(eta0, hist, self.leader_packets(self.leader.v0))

    def _innovation(self, eta: np.ndarray, fpk: np.ndarray, lpk: np.ndarray) -> np.ndarray:
        return eta - self._received(fpk, lpk, 0) - self._a0 @ eta

    def estimate_block(
        self,
        xi0: np.ndarray,
        E_obs: np.ndarray,
        v0: np.ndarray,
        E_leader: np.ndarray,
        follower_packets: np.ndarray,
    ) -> np.ndarray:
        """:meth:`estimate` at many times ``t_s`` of a block, compiled.

        Args:
            xi0: Innovation state at the block start. Shape (n, m).
            E_obs: ``e^{(S - I)(t_s - t_0)}``. Shape (S, m, m).
            v0: Leader state at the block start. Shape (m,).
            E_leader: ``e^{S (t_s - t_0)}``. Shape (S, m, m).
            follower_packets: As sent, per time and delayed edge. Shape (S, E_f, 4, m).

        Returns:
            ``eta^(k)(t_s)``. Shape (S, n, 4, m).
        """
        S = E_obs.shape[0]
        out = np.empty((S, self.n, LEVELS, self.m))
        fe, le = self.follower_edges, self.leader_edges
        estimate_block_kernel(
            np.ascontiguousarray(xi0, dtype=float),
            E_obs,
            np.ascontiguousarray(v0, dtype=float),
            E_leader,
            self.A_powers,
            self.S_powers,
            fe.target,
            self.graph.d[fe.target],
            self.advance_f,
            np.ascontiguousarray(follower_packets),
            le.target,
            self.graph.d[le.target],
            self.leader_map,
            out,
        )
        if self.has_zero_delay:
            out = _scatter(self.zero_delay_solve, out)
        return out

    def estimate_received(
        self, xi0: np.ndarray, E_obs: np.ndarray, follower_packets: np.ndarray, leader_packets
    ) -> np.ndarray:
        """:meth:`estimate` at many times ``t_s`` of a block, from packets as *received*.

        The entry of the packet channel (:mod:`toolkit.channel.packets`): the
        packets come already held and advanced by the receiver, so this observer
        must not advance them again (build it with ``compensate=False``).

        Args:
            xi0: Innovation state at the block start. Shape (n, m).
            E_obs: ``e^{(S - I)(t_s - t_0)}``. Shape (S, m, m).
            follower_packets: Per time and delayed follower edge. Shape (S, E_f, 4, m).
            leader_packets: Per time and leader edge. Shape (S, E_l, 4, m).

        Returns:
            ``eta^(k)(t_s)``. Shape (S, n, 4, m).
        """
        if self.compensate:
            raise ValueError(
                "estimate_received: the packets are advanced already; "
                "build the observer with compensate=False"
            )
        xi = np.einsum("sab,nb->sna", E_obs, np.asarray(xi0, dtype=float))
        return self.estimate(xi, follower_packets, leader_packets)

    def innovation_from(self, eta0: np.ndarray, follower_packets, leader_packets) -> np.ndarray:
        """``xi`` for estimates ``eta0`` given the packets received at that time.

        Args:
            eta0: Estimates. Shape (n, m).
            follower_packets: Shape (E_f, 4, m).
            leader_packets: Shape (E_l, 4, m).
        """
        return self._innovation(np.asarray(eta0, dtype=float), follower_packets, leader_packets)

    @property
    def min_delay_steps(self) -> float:
        """Smallest non-zero follower-edge delay, in seconds; ``inf`` if none."""
        d = self.follower_edges.delay
        return float(d.min()) if d.size else float("inf")

    def leader_packets(self, v: np.ndarray) -> np.ndarray:
        """Packets the leader's edges deliver when the leader state is ``v(t)``.

        Args:
            v: Current leader state ``v(t)``. Shape (..., m).

        Returns:
            ``S^k v(t - T_e)`` for each leader edge ``e`` and level ``k``.
            Shape (..., E_l, 4, m).
        """
        v = np.asarray(v, dtype=float)
        delayed = np.matmul(v[..., None, None, :], self._leader_map_T)[..., 0, :]  # (..., E_l, m)
        return _apply_levels(self._S_stack_T, delayed)

    def _received(self, fpk: np.ndarray, lpk: np.ndarray, levels: int | slice) -> np.ndarray:
        if self.compensate and fpk.shape[-3]:
            fpk = np.matmul(fpk, self._advance_f_T)
        out = _scatter(self._scatter_f, fpk) + _scatter(self._scatter_l, lpk)
        return out[..., levels, :]

    def estimate(
        self, xi: np.ndarray, follower_packets: np.ndarray, leader_packets: np.ndarray
    ) -> np.ndarray:
        """Read out ``eta_i`` and its derivatives.

        Any leading axes (e.g. time) are carried through.

        Args:
            xi: Innovation state. Shape (..., n, m).
            follower_packets: ``eta_j^(k)(t - T_e)`` on each delayed follower edge, as
                sent (not yet advanced). Shape (..., E_f, 4, m).
            leader_packets: From :meth:`leader_packets`. Shape (..., E_l, 4, m).

        Returns:
            ``eta^(k)`` for ``k = 0..3``. Shape (..., n, 4, m).
        """
        own = _apply_levels(self._A_stack_T, np.asarray(xi, dtype=float))
        total = own + self._received(follower_packets, leader_packets, slice(None))
        if self.has_zero_delay:
            total = _scatter(self.zero_delay_solve, total)
        return total


@njit(cache=True)
def estimate_block_kernel(
    xi0, E_obs, v0, E_leader, A_pow, S_pow, f_tgt, f_w, f_adv, fpk, l_tgt, l_w, l_map, out
):
    """Compiled read-out of ``eta^(k)`` at every time of a block, before the zero-delay
    solve (:meth:`DistributedObserver.estimate_block` calls it; so does the native block).

    Args:
        xi0: Innovation state at the block start. Shape (n, m).
        E_obs: ``e^{(S - I)(t_s - t_0)}`` per time. Shape (S, m, m).
        v0: Leader state at the block start. Shape (m,).
        E_leader: ``e^{S (t_s - t_0)}`` per time. Shape (S, m, m).
        A_pow, S_pow: ``DistributedObserver.A_powers``, ``S_powers``. Shape (4, m, m).
        f_tgt: Target follower of each delayed follower edge. Shape (E_f,).
        f_w: Its weight ``d_i``. Shape (E_f,).
        f_adv: ``DistributedObserver.advance_f``. Shape (E_f, m, m).
        fpk: Follower packets as sent, per time and edge. Shape (S, E_f, 4, m).
        l_tgt: Target follower of each leader edge. Shape (E_l,).
        l_w: Its weight ``d_i``. Shape (E_l,).
        l_map: ``DistributedObserver.leader_map``. Shape (E_l, m, m).
        out: Written: ``eta^(k)(t_s)``. Shape (S, n, 4, m).
    """
    S, n, levels, m = out.shape
    x = np.empty(m)
    y = np.empty(m)
    vs = np.empty(m)
    for s in range(S):
        for i in range(n):
            for a in range(m):
                acc = 0.0
                for b in range(m):
                    acc += E_obs[s, a, b] * xi0[i, b]
                x[a] = acc
            for k in range(levels):
                for a in range(m):
                    acc = 0.0
                    for b in range(m):
                        acc += A_pow[k, a, b] * x[b]
                    out[s, i, k, a] = acc
        for e in range(f_tgt.size):
            i = f_tgt[e]
            w = f_w[e]
            for k in range(levels):
                for a in range(m):
                    acc = 0.0
                    for b in range(m):
                        acc += f_adv[e, a, b] * fpk[s, e, k, b]
                    out[s, i, k, a] += w * acc
        if l_tgt.size:
            for a in range(m):
                acc = 0.0
                for b in range(m):
                    acc += E_leader[s, a, b] * v0[b]
                vs[a] = acc
        for e in range(l_tgt.size):
            i = l_tgt[e]
            w = l_w[e]
            for a in range(m):
                acc = 0.0
                for b in range(m):
                    acc += l_map[e, a, b] * vs[b]
                y[a] = acc
            for k in range(levels):
                for a in range(m):
                    acc = 0.0
                    for b in range(m):
                        acc += S_pow[k, a, b] * y[b]
                    out[s, i, k, a] += w * acc
