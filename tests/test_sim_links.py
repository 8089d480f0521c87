"""An observer and the channel feeding it: which observer compensates, the shortest delay,
and packets read ``T`` after they were pushed (toolkit.sim.links)."""

from __future__ import annotations

import dataclasses

import numpy as np
from conftest import shortened

from toolkit.channel.packets import PacketChannel
from toolkit.control.graph import Edge
from toolkit.control.observer import LEVELS
from toolkit.scenario import parse_scenario
from toolkit.sim.delay_line import DelayLine
from toolkit.sim.links import ObserverLink, make_observer, min_delay


def test_the_observer_compensates_itself_only_on_an_ideal_network(paper):
    assert not make_observer(paper, paper.graph()).compensate
    on = paper.with_run(compensate=True)
    assert not on.packet_mode and make_observer(on, on.graph()).compensate
    age = paper.with_run(compensate="age")  # timestamped packets: the receivers advance them
    assert age.packet_mode and not make_observer(age, age.graph()).compensate


def test_the_shortest_delay_of_the_follower_edges(paper):
    obs = make_observer(paper, paper.graph())
    assert min_delay(paper, obs) == 0.5
    edges = (*paper.edges[:4], Edge("f3", "f4", 0.2), Edge("f4", "f3", 0.3))
    sc = dataclasses.replace(paper, edges=edges)
    assert min_delay(sc, make_observer(sc, sc.graph())) == 0.2
    # leader edges do not count; without a delayed follower edge there is none
    leader_only = dataclasses.replace(
        paper,
        edges=tuple(
            Edge(e.source, e.target, 0.0 if e.source != "leader" else 0.5) for e in paper.edges
        ),
    )
    assert min_delay(leader_only, make_observer(leader_only, leader_only.graph())) == float("inf")


def test_the_shortest_delay_of_a_delay_model_is_its_lower_bound(paper):
    data = paper.to_dict()
    data["graph"]["edges"][4]["delay"] = {"kind": "uniform", "low": 0.3, "high": 0.7}
    sc = parse_scenario(data)
    assert sc.packet_mode
    assert min_delay(sc, make_observer(sc, sc.graph())) == 0.3


def test_an_ideal_link_reads_the_packets_pushed_one_delay_earlier(paper):
    sc = shortened(paper, 1.0)
    obs = make_observer(sc, sc.graph())
    link = ObserverLink(sc, obs, block=100)
    assert isinstance(link.channel, DelayLine) and link.packets is None
    n, m = obs.n, obs.m
    rng = np.random.default_rng(0)
    slope = rng.normal(size=(n, m))
    base = rng.normal(size=(n, m))

    def estimates(k0: int, count: int) -> np.ndarray:
        """eta_i(t) = base + slope t: exact under the channel's interpolation."""
        t = (k0 + np.arange(count))[:, None, None] * sc.sim.step
        est = np.zeros((count, n, LEVELS, m))
        est[:, :, 0] = base + slope * t
        est[:, :, 1] = slope
        return est

    for k0 in range(0, 600, 100):
        link.push_many(k0, estimates(k0, 100))
    xi, v = rng.normal(size=(n, m)), rng.normal(size=m)
    k = 600  # 0.5 s delays: the packets of step 100
    sent = estimates(100, 1)[0]
    want = obs.estimate(xi, sent[obs.follower_edges.source], obs.leader_packets(v))
    np.testing.assert_allclose(link.estimate_at(k, xi, v), want, rtol=1e-12, atol=1e-12)


def test_the_first_innovation_of_an_ideal_link_is_the_observers_initial_one(paper):
    obs = make_observer(paper, paper.graph())
    link = ObserverLink(paper, obs, block=10)
    eta = np.random.default_rng(1).normal(size=(obs.n, obs.m))
    np.testing.assert_array_equal(link.innovation(0, eta, None), obs.initial_innovation(eta))


def test_a_packet_link_holds_a_timestamped_channel(paper):
    age = paper.with_run(compensate="age")
    link = ObserverLink(age, make_observer(age, age.graph()), block=10)
    assert isinstance(link.packets, PacketChannel) and link.channel is None


def test_the_links_of_a_schedule_share_one_history_and_one_store_per_edge(paper):
    from toolkit.control.switching import Switching
    from toolkit.sim.links import packet_history

    age = paper.with_run(compensate="age")
    names = tuple(f.name for f in age.followers)
    half = age.edges[:4]
    sw = Switching(names, age.edges, (0.0, 1.0), (half, age.edges), period=2.0)
    observers = [make_observer(age, g) for g in sw.graphs()]
    history = packet_history(age, observers, block=10)
    links = [ObserverLink(age, o, 10, history) for o in observers]
    assert {id(link.sink) for link in links} == {id(history)}  # one ring, pushed once
    assert links[0].packets.f_stores[0] is links[2].packets.f_stores[0]  # the same draws
    follower_edges = {(e.source, e.target) for e in age.edges if e.source != "leader"}
    assert len(history.sources) == len(follower_edges)
