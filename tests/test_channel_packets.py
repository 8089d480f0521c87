"""Timestamped packets (toolkit.channel.packets): per-edge stores, age compensation,
determinism and the scenario's channel fields. The delay and loss models, the receiver
store, the streams and the parsing have their own tests/test_channel_<module>.py."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from toolkit.channel.delay import ConstantDelay, NormalDelay, SineDelay, UniformDelay
from toolkit.channel.loss import BernoulliLoss, GilbertElliott
from toolkit.channel.packets import (
    LazyEdgeStore,
    PacketChannel,
    PacketEdges,
    PacketHistory,
    PacketTiming,
    edge_store,
    ring_steps,
)
from toolkit.channel.spec import ChannelSpec, EdgeChannel
from toolkit.records.record import Record
from toolkit.scenario import parse_scenario
from toolkit.sim.links import packet_channel
from toolkit.sim.loop import build, run_once

JITTER = {"kind": "uniform", "low": 0.3, "high": 0.7}
LOSS = {"kind": "bernoulli", "p": 0.2}


def networked(data: dict, horizon: float, delay=JITTER, loss=LOSS, comp=True, **graph) -> dict:
    d = copy.deepcopy(data)
    d["sim"]["horizon"] = horizon
    d["graph"]["delay"] = delay
    if loss is not None:
        d["graph"]["loss"] = loss
    d["graph"].update(graph)
    d.setdefault("observer", {})["compensate"] = comp
    d["controller"]["law"] = "algorithm2"
    return d


# ----------------------------------------------------------------------- per-edge stores


@pytest.mark.parametrize(
    "ch",
    [
        EdgeChannel(ConstantDelay(0.5)),
        EdgeChannel(UniformDelay(0.3, 0.7), send_every=7),
        EdgeChannel(SineDelay(0.2, 0.05, 3.0), send_every=3),
    ],
    ids=["constant", "uniform-every-7", "sine-every-3"],
)
def test_an_edge_store_covers_the_horizon(ch):
    """Without loss a packet has arrived by t = 0, and the last one sent that can arrive
    within the horizon is there at its end."""
    h, n_steps = 1e-3, 2000
    store = edge_store(ch, "f1->f2", 5, h, n_steps)
    assert store.held(np.zeros(1))[0] > store.initial  # the initial history is a packet
    lo, hi = (b / h for b in ch.delay.bounds)
    held_end = store.held(np.array([float(n_steps)]))[0]
    assert held_end % ch.send_every == 0
    assert n_steps - hi - ch.send_every <= held_end <= n_steps - lo + 1e-9
    assert np.all(np.diff(store.held(np.linspace(0, n_steps, 501))) >= 0)


LAZY = [
    EdgeChannel(ConstantDelay(0.5)),
    EdgeChannel(UniformDelay(0.3, 0.7), BernoulliLoss(0.3), send_every=7),
    EdgeChannel(NormalDelay(0.1, 0.05, 0.02, 0.4), GilbertElliott(0.1, 0.3)),
    EdgeChannel(SineDelay(0.2, 0.05, 3.0), GilbertElliott(0.5, 0.01), send_every=3),
    EdgeChannel(UniformDelay(0.05, 9.0)),  # a delay bound far beyond the horizon
]


@pytest.mark.parametrize("ch", LAZY, ids=["constant", "uniform", "normal", "sine", "long"])
@pytest.mark.parametrize("chunk", [5, 4096])
def test_a_lazy_store_holds_what_drawing_every_packet_at_once_holds(ch, chunk):
    """The same streams, drawn in chunks as blocks of reads reach them: the same packet
    held at every time, while only the packets a later read can hold are kept."""
    h, n_steps = 1e-3, 3000
    full = edge_store(ch, "f1->f2", 5, h, n_steps)
    lazy = LazyEdgeStore(ch, "f1->f2", 5, h, n_steps, chunk=chunk)
    lo, hi = (b / h for b in ch.delay.bounds)
    window = (min(hi - lo, n_steps) + 40 + 4) / ch.send_every + chunk
    k0 = 0
    while k0 < n_steps:
        u = k0 + 0.5 * np.arange(2 * min(20, n_steps - k0) + 1)
        np.testing.assert_array_equal(lazy.held(u), full.held(u))
        assert lazy.kept <= window
        k0 += 20
    u = np.linspace(0, n_steps, 777)  # a read back in time starts the draws over
    np.testing.assert_array_equal(lazy.held(u), full.held(u))


def test_a_ring_shorter_than_a_loss_burst_keeps_the_held_packet():
    """A Gilbert channel stuck in its bad state holds one packet for most of the run: the
    ring spans the delay bound only, the held packet is kept for the edge, and the
    receiver reads what a ring spanning the whole horizon would give."""
    names = ["f1", "f2"]
    bursty = EdgeChannel(UniformDelay(0.01, 0.02), GilbertElliott(0.2, 0.002))
    spec = ChannelSpec(3, ((("f1", "f2"), bursty), (("f2", "f1"), bursty)))
    edges = PacketEdges(names, np.array([0, 1]), np.array([1, 0]), np.zeros(0, np.int64))
    S = np.array([[0.0, 1.0], [-1.0, 0.0]])
    n_steps, block = 4000, 10
    timing = PacketTiming(1e-3, n_steps, block, "age")
    eta0 = np.array([[1.0, 0.0], [0.0, 1.0]])
    assert ring_steps(spec, [("f1", "f2")], 1e-3, n_steps, block) == 20 + 2 * block + 4
    short = PacketChannel(spec, edges, S, np.ones(2), eta0, timing)
    long = PacketChannel(spec, edges, S, np.ones(2), eta0, timing,
                         PacketHistory(eta0, n_steps + 2 * block + 4))  # fmt: skip
    assert short.size == 44 and long.size > n_steps
    rng = np.random.default_rng(0)
    ages = []
    first = rng.standard_normal((1, 2, 4, 2))
    short.push_many(0, first)
    long.push_many(0, first)
    for k0 in range(0, n_steps, block):
        u = k0 + 0.5 * np.arange(2 * block + 1)
        a, b = short.received(u), long.received(u)
        np.testing.assert_array_equal(a[0], b[0])
        ages.append((u - long.held(u)[0][:, 0]).max())
        est = rng.standard_normal((block + 1, 2, 4, 2))
        short.push_many(k0, est)
        long.push_many(k0, est)
    assert max(ages) > 10 * short.size  # a hold far longer than the ring


# ----------------------------------------------------------------------- age-based compensation


def test_a_leader_packet_advanced_by_its_age_is_the_leader_state(paper_data):
    sc = parse_scenario(networked(paper_data, 20.0, comp="age", send_rate=50.0))
    loop = build(sc)
    chan: PacketChannel = packet_channel(sc, loop.observer, block=300)
    leader = sc.leader.exosystem()
    u = np.arange(0, 2 * sc.sim.n_steps + 1) * 0.5  # every RK4 stage over the horizon
    _, lpk = chan.received(u)
    S_pow = np.stack([np.linalg.matrix_power(leader.S, k) for k in range(4)])
    v = np.stack([leader.transition(t) @ leader.v0 for t in u[::97] * sc.sim.step])
    want = np.einsum("kab,sb->ska", S_pow, v)
    held, _ = chan.held(u)
    assert len(np.unique(u - chan.held(u)[1][:, 0])) > 50  # ages really vary
    assert held.shape[1] == 4 and lpk.shape[1] == 2
    for e in range(lpk.shape[1]):
        np.testing.assert_allclose(lpk[::97, e], want, rtol=0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.fallback
def test_age_based_estimates_under_jitter_and_loss_match_constant_delay(paper_data):
    def errors(d):
        rec = run_once(parse_scenario(d))
        k = np.searchsorted(rec.t, 15.0 - 1e-9)
        return np.abs(rec["eta"][k] - rec["v"][k]).max(axis=1)  # per follower

    reference = errors(networked(paper_data, 15.0, delay=0.5, loss=None, comp=True))
    aged = errors(networked(paper_data, 15.0, comp="age"))
    nominal = errors(networked(paper_data, 15.0, comp=True))
    assert np.all(aged <= 10 * reference), (aged, reference)
    assert np.all(nominal > 100 * reference)  # e^{S T} cannot follow a jittered delay


# ----------------------------------------------------------------------- determinism


def test_the_same_networked_scenario_gives_a_bit_identical_record(paper_data):
    d = networked(paper_data, 1.5, comp="age", seed=11)
    a, b = run_once(parse_scenario(d)), run_once(parse_scenario(copy.deepcopy(d)))
    for name in ("q", "qd", "tau", "eta"):
        assert np.array_equal(a[name], b[name])
    d["graph"]["seed"] = 12
    c = run_once(parse_scenario(d))
    assert not np.array_equal(a["eta"], c["eta"])


# ----------------------------------------------------------------------- scenario fields


def test_channel_fields_round_trip(paper_data):
    d = networked(paper_data, 2.0, comp="age", send_rate=100.0, seed=3)
    d["graph"]["edges"][2] = {
        "from": "f1",
        "to": "f3",
        "delay": {"kind": "sine", "mean": 0.5, "amplitude": 0.1, "period": 4.0},
        "loss": {"kind": "gilbert", "p_gb": 0.05, "p_bg": 0.3},
    }
    sc = parse_scenario(d)
    again = parse_scenario(sc.to_dict())
    assert again == sc and again.packet_mode
    assert sc.channel.of("f1", "f3").loss == GilbertElliott(0.05, 0.3)
    assert sc.channel.of("f2", "f4").send_every == 10
    assert sc.observer.mode == "age"


def test_the_ideal_channel_keeps_todays_path(paper_data):
    sc = parse_scenario(paper_data)
    assert not sc.packet_mode and sc.channel.ideal
    assert sc.to_dict()["graph"]["edges"][0] == {"from": "leader", "to": "f1", "delay": 0.5}


@pytest.mark.slow
def test_networked_records_are_bit_identical_on_the_pool_on_dask_and_in_process(tmp_path):
    from toolkit.sweep import SweepOptions, parse_sweep, run_sweep

    spec = parse_sweep(
        {
            "name": "net_determinism",
            "base": "paper",
            "seed": 5,
            "replicates": 1,
            "metrics": ["leader_error_tail"],
            "set": {
                "sim.horizon": 1.0,
                "graph.delay": JITTER,
                "graph.loss": {"kind": "gilbert", "p_gb": 0.1, "p_bg": 0.3},
                "observer.compensate": "age",
                "controller.law": "algorithm2",
            },
            "grid": {"graph.seed": [1, 2]},
        }
    )
    pool = run_sweep(
        spec, tmp_path / "pool", SweepOptions(workers=2, keep_records=True, figures=False)
    )
    dask = run_sweep(
        spec, tmp_path / "dask", SweepOptions(dask_local=1, keep_records=True, figures=False)
    )
    assert (pool.done, dask.done, pool.failed, dask.failed) == (2, 2, 0, 0)
    files = sorted((tmp_path / "pool" / "records").glob("*.npz"))
    assert len(files) == 2
    seeds = []
    for f in files:
        a, b = Record.load(f), Record.load(tmp_path / "dask" / "records" / f.name)
        for key in ("q", "qd", "tau", "eta"):
            assert np.array_equal(a[key], b[key]), (f.name, key)
        seeds.append(a["eta"])
    assert not np.array_equal(seeds[0], seeds[1])  # the seed matters
    rec = Record.load(files[0])
    again = run_once(parse_scenario(rec.meta.scenario))
    assert np.array_equal(again["q"], rec["q"]) and np.array_equal(again["eta"], rec["eta"])
