"""Directed communication graph with a virtual leader (paper Section 2.1).

Nodes are the followers, named by strings, and the leader, named ``"leader"``.
An edge ``(source, target, delay)`` means *target receives from source*,
``delay`` seconds late. Following the paper, ``a_ij = 1`` when follower ``i``
receives from node ``j`` and ``d_i = 1 / sum_j a_ij``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from toolkit.errors import GraphError

LEADER = "leader"


@dataclass(frozen=True)
class Edge:
    """One directed link: ``target`` receives the packets of ``source``.

    Attributes:
        source: Sending node, a follower name or ``"leader"``.
        target: Receiving follower name.
        delay: Constant communication delay [s], non-negative.
    """

    source: str
    target: str
    delay: float = 0.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.delay) or self.delay < 0.0:
            raise GraphError(
                f"edge {self.source}->{self.target}: delay must be a finite number >= 0 s, "
                f"got {self.delay!r}"
            )
        if self.target == LEADER:
            raise GraphError(
                f"edge {self.source}->{self.target}: the leader receives nothing; "
                "swap source and target"
            )
        if self.source == self.target:
            raise GraphError(f"edge {self.source}->{self.target}: self-loops are not allowed")


@dataclass(frozen=True)
class CommunicationGraph:
    """Directed graph over ``followers`` plus the leader, validated for Assumption 1.

    Attributes:
        followers: Follower names, in team order.
        edges: The directed edges.
        adjacency: ``a_ij``. Shape (n, n + 1); column ``n`` is the leader.
        delays: Edge delays [s], ``nan`` where there is no edge. Shape (n, n + 1).
        d: ``d_i = 1 / sum_j a_ij``. Shape (n,).
        a_bar: Row-normalised follower-to-follower weights ``d_i a_ij``. Shape (n, n).
        leader_weight: ``d_i a_i,leader``. Shape (n,).
    """

    followers: tuple[str, ...]
    edges: tuple[Edge, ...]
    adjacency: np.ndarray = field(init=False, repr=False)
    delays: np.ndarray = field(init=False, repr=False)
    d: np.ndarray = field(init=False, repr=False)
    a_bar: np.ndarray = field(init=False, repr=False)
    leader_weight: np.ndarray = field(init=False, repr=False)
    unreachable: tuple[str, ...] = field(init=False, repr=False)

    def __init__(
        self, followers: Sequence[str], edges: Sequence[Edge], require_reachable: bool = True
    ) -> None:
        """Build and check the graph.

        Args:
            followers: Follower names, in team order.
            edges: The directed edges.
            require_reachable: Refuse a graph violating Assumption 1. ``False``
                builds it anyway (one interval of a switching topology, see
                :mod:`toolkit.control.switching`): a follower hearing nobody gets
                ``d_i = 0``, and :attr:`unreachable` names the followers no path reaches.
        """
        followers = tuple(followers)
        edges = tuple(edges)
        object.__setattr__(self, "followers", followers)
        object.__setattr__(self, "edges", edges)
        if not followers:
            raise GraphError("the graph has no follower")
        if len(set(followers)) != len(followers):
            dup = sorted({f for f in followers if followers.count(f) > 1})
            raise GraphError(f"follower names must be unique, repeated: {dup}")
        if LEADER in followers:
            raise GraphError(f"{LEADER!r} is reserved for the virtual leader")
        index = {name: i for i, name in enumerate(followers)}
        n = len(followers)
        adjacency = np.zeros((n, n + 1))
        delays = np.full((n, n + 1), np.nan)
        for e in edges:
            for node in (e.source, e.target):
                if node != LEADER and node not in index:
                    raise GraphError(
                        f"edge {e.source}->{e.target}: unknown node {node!r}; "
                        f"known nodes: {[*followers, LEADER]}"
                    )
            i = index[e.target]
            j = n if e.source == LEADER else index[e.source]
            if adjacency[i, j]:
                raise GraphError(f"edge {e.source}->{e.target} is given twice")
            adjacency[i, j] = 1.0
            delays[i, j] = e.delay
        in_degree = adjacency.sum(axis=1)
        lonely = tuple(followers[i] for i in np.flatnonzero(in_degree == 0))
        unreachable = _unreachable(adjacency, followers)
        if lonely and require_reachable:
            raise GraphError(
                f"followers {list(lonely)} receive from nobody; add an edge into each "
                "(Assumption 1 needs a path from the leader to every follower)",
                unreachable=unreachable,
            )
        if unreachable and require_reachable:
            raise GraphError(
                f"Assumption 1 fails: no directed path from the leader reaches "
                f"{list(unreachable)}; add an edge from the leader or from a reached follower",
                unreachable=unreachable,
            )
        d = np.divide(1.0, in_degree, out=np.zeros(n), where=in_degree > 0)
        object.__setattr__(self, "unreachable", unreachable)
        object.__setattr__(self, "adjacency", adjacency)
        object.__setattr__(self, "delays", delays)
        object.__setattr__(self, "d", d)
        object.__setattr__(self, "a_bar", d[:, None] * adjacency[:, :n])
        object.__setattr__(self, "leader_weight", d * adjacency[:, n])

    @property
    def n(self) -> int:
        """Number of followers."""
        return len(self.followers)

    @property
    def max_delay(self) -> float:
        """Largest edge delay [s]."""
        return max((e.delay for e in self.edges), default=0.0)

    def hops(self) -> np.ndarray:
        """Shortest number of edges from the leader to each follower. Shape (n,)."""
        n = self.n
        dist = np.full(n, -1, dtype=int)
        frontier = [i for i in range(n) if self.adjacency[i, n]]
        for i in frontier:
            dist[i] = 1
        while frontier:
            nxt = []
            for j in frontier:
                for i in np.flatnonzero(self.adjacency[:, j]):
                    if dist[i] < 0:
                        dist[i] = dist[j] + 1
                        nxt.append(int(i))
            frontier = nxt
        return dist


def _unreachable(adjacency: np.ndarray, followers: tuple[str, ...]) -> tuple[str, ...]:
    n = len(followers)
    reached = np.zeros(n, dtype=bool)
    frontier = list(np.flatnonzero(adjacency[:, n]))
    reached[frontier] = True
    while frontier:
        j = frontier.pop()
        for i in np.flatnonzero(adjacency[:, j]):
            if not reached[i]:
                reached[i] = True
                frontier.append(int(i))
    return tuple(followers[i] for i in np.flatnonzero(~reached))
