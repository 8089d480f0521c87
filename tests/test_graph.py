"""Tests of toolkit.control.graph: Assumption 1, d_i, a_bar and hops."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.control.graph import LEADER, CommunicationGraph, Edge
from toolkit.errors import GraphError, ToolkitError

FOLLOWERS = ("f1", "f2", "f3", "f4")
PAPER_EDGES = [
    ("leader", "f1"),
    ("leader", "f2"),
    ("f1", "f3"),
    ("f2", "f4"),
    ("f3", "f4"),
    ("f4", "f3"),
]


def paper_graph(delay: float = 0.5) -> CommunicationGraph:
    return CommunicationGraph(FOLLOWERS, [Edge(s, t, delay) for s, t in PAPER_EDGES])


# ----------------------------------------------------------------------- paper topology


def test_paper_d_and_weights():
    g = paper_graph()
    np.testing.assert_array_equal(g.d, [1.0, 1.0, 0.5, 0.5])
    expected_a_bar = np.array(
        [
            [0, 0, 0, 0],
            [0, 0, 0, 0],
            [0.5, 0, 0, 0.5],
            [0, 0.5, 0.5, 0],
        ]
    )
    np.testing.assert_array_equal(g.a_bar, expected_a_bar)
    np.testing.assert_array_equal(g.leader_weight, [1.0, 1.0, 0.0, 0.0])
    rows = np.c_[g.a_bar, g.leader_weight].sum(axis=1)
    np.testing.assert_allclose(rows, 1.0)


def test_paper_adjacency_delays_and_hops():
    g = paper_graph(0.5)
    assert g.n == 4
    assert g.adjacency.shape == (4, 5)
    # a_ij = 1 when i receives from j; column n is the leader
    assert g.adjacency[0, 4] == 1 and g.adjacency[2, 0] == 1 and g.adjacency[2, 3] == 1
    assert g.adjacency[0, 2] == 0
    assert np.nansum(g.delays) == pytest.approx(0.5 * 6)
    assert np.isnan(g.delays[0, 0])
    assert g.max_delay == 0.5
    np.testing.assert_array_equal(g.hops(), [1, 1, 2, 2])


def test_hops_chain():
    names = [f"f{i}" for i in range(5)]
    edges = [Edge(LEADER, "f0")] + [Edge(names[i], names[i + 1]) for i in range(4)]
    g = CommunicationGraph(names, edges)
    np.testing.assert_array_equal(g.hops(), [1, 2, 3, 4, 5])
    # a shortcut from the leader shortens the path of f3 and f4
    g2 = CommunicationGraph(names, [*edges, Edge(LEADER, "f3")])
    np.testing.assert_array_equal(g2.hops(), [1, 2, 3, 1, 2])


# ----------------------------------------------------------------------- Assumption 1


def test_unreachable_follower_is_listed():
    # f3 <-> f4 form a cycle that hears nobody else: both have in-neighbours,
    # but no path from the leader reaches them.
    edges = [Edge(LEADER, "f1"), Edge("f1", "f2"), Edge("f3", "f4"), Edge("f4", "f3")]
    with pytest.raises(GraphError) as info:
        CommunicationGraph(FOLLOWERS, edges)
    assert set(info.value.unreachable) == {"f3", "f4"}
    assert "f3" in str(info.value) and "f4" in str(info.value)
    assert isinstance(info.value, ToolkitError)


def test_follower_without_in_neighbour():
    edges = [Edge(LEADER, "f1"), Edge("f1", "f2"), Edge("f2", "f3")]
    with pytest.raises(GraphError) as info:
        CommunicationGraph(FOLLOWERS, edges)
    assert info.value.unreachable == ("f4",)
    assert "f4" in str(info.value) and "nobody" in str(info.value)


def test_lonely_follower_also_reports_those_downstream():
    # f2 hears nobody, f3 hears only f2: both are unreachable (.unreachable's meaning)
    edges = [Edge(LEADER, "f1"), Edge("f2", "f3"), Edge("f1", "f4")]
    with pytest.raises(GraphError) as info:
        CommunicationGraph(FOLLOWERS, edges)
    assert set(info.value.unreachable) == {"f2", "f3"}
    assert "f2" in str(info.value)


def test_no_leader_edge_at_all():
    edges = [Edge("f1", "f2"), Edge("f2", "f1")]
    with pytest.raises(GraphError) as info:
        CommunicationGraph(["f1", "f2"], edges)
    assert set(info.value.unreachable) == {"f1", "f2"}


@pytest.mark.parametrize(
    "edges",
    [
        [Edge(LEADER, "f1"), Edge("ghost", "f1")],
        [Edge(LEADER, "f1"), Edge("f1", "ghost")],
    ],
)
def test_unknown_node(edges):
    with pytest.raises(GraphError, match="ghost"):
        CommunicationGraph(["f1"], edges)


def test_duplicate_edge():
    with pytest.raises(GraphError, match="twice"):
        CommunicationGraph(["f1"], [Edge(LEADER, "f1", 0.1), Edge(LEADER, "f1", 0.2)])


def test_self_loop():
    with pytest.raises(GraphError, match="self"):
        Edge("f1", "f1")


def test_edge_into_leader():
    with pytest.raises(GraphError):
        Edge("f1", LEADER)


@pytest.mark.parametrize("delay", [-0.1, -1e-12, math.nan, math.inf, -math.inf])
def test_bad_delay(delay):
    with pytest.raises(GraphError):
        Edge(LEADER, "f1", delay)


def test_bad_followers():
    with pytest.raises(GraphError):
        CommunicationGraph([], [])
    with pytest.raises(GraphError, match="unique"):
        CommunicationGraph(["f1", "f1"], [Edge(LEADER, "f1")])
    with pytest.raises(GraphError, match="reserved"):
        CommunicationGraph(["f1", LEADER], [Edge(LEADER, "f1")])


# ----------------------------------------------------------------------- random graphs


@st.composite
def spanning_graphs(draw):
    """A random graph with a spanning tree rooted at the leader, plus extra edges."""
    n = draw(st.integers(1, 8))
    names = [f"n{i}" for i in range(n)]
    order = draw(st.permutations(range(n)))
    edges: dict[tuple[str, str], float] = {}
    # tree: each follower in ``order`` hears from the leader or an earlier one
    for pos, i in enumerate(order):
        parent = draw(st.integers(-1, pos - 1))
        src = LEADER if parent < 0 else names[order[parent]]
        edges[(src, names[i])] = draw(st.sampled_from([0.0, 0.1, 0.5]))
    extra = draw(st.lists(st.tuples(st.integers(-1, n - 1), st.integers(0, n - 1)), max_size=12))
    for s, t in extra:
        src = LEADER if s < 0 else names[s]
        if src != names[t]:
            edges.setdefault((src, names[t]), 0.2)
    return names, [Edge(s, t, d) for (s, t), d in edges.items()]


@settings(max_examples=150, deadline=None)
@given(spanning_graphs())
def test_rows_sum_to_one_and_hops_finite(data):
    names, edges = data
    g = CommunicationGraph(names, edges)
    rows = np.c_[g.a_bar, g.leader_weight]
    np.testing.assert_allclose(rows.sum(axis=1), 1.0)
    np.testing.assert_allclose(g.d, 1.0 / g.adjacency.sum(axis=1))
    assert np.all(rows >= 0)
    hops = g.hops()
    assert np.all(hops >= 1)
    # a follower at hop k has an in-neighbour at hop k - 1 (the leader for k = 1)
    n = g.n
    for i in range(n):
        if hops[i] == 1:
            assert g.adjacency[i, n] == 1
        else:
            srcs = np.flatnonzero(g.adjacency[i, :n])
            assert hops[srcs].min() == hops[i] - 1
    # Assumption 1 makes I - a_bar invertible (spectral radius of a_bar < 1)
    assert np.abs(np.linalg.eigvals(g.a_bar)).max() < 1 - 1e-12
    assert g.max_delay == max(e.delay for e in edges)


@settings(max_examples=100, deadline=None)
@given(spanning_graphs())
def test_cutting_leader_edges_reports_every_follower(data):
    names, edges = data
    # remove every leader edge: then nobody is reachable, lonely or not
    cut = [e for e in edges if e.source != LEADER]
    with pytest.raises(GraphError) as info:
        CommunicationGraph(names, cut)
    assert set(info.value.unreachable) == set(names)
