"""Timestamped packets (toolkit.channel): models, receivers, age compensation, fields."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import numpy as np
import pytest

from toolkit.channel.delay import NormalDelay, SineDelay, UniformDelay
from toolkit.channel.loss import BernoulliLoss, GilbertElliott
from toolkit.channel.packets import PacketChannel, edge_store
from toolkit.channel.spec import EdgeChannel
from toolkit.channel.store import ReceiverStore
from toolkit.channel.streams import stream
from toolkit.errors import ScenarioError
from toolkit.scenario import parse_scenario
from toolkit.sim.links import packet_channel
from toolkit.sim.loop import build, simulate
from toolkit.sim.record import Record

JITTER = {"kind": "uniform", "low": 0.3, "high": 0.7}
LOSS = {"kind": "bernoulli", "p": 0.2}


@pytest.fixture(scope="module")
def paper_data() -> dict:
    text = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")
    return tomllib.loads(text)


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


# ----------------------------------------------------------------------- receivers


def test_out_of_order_packets_never_replace_newer_ones():
    # packet 2 overtakes packet 1; packet 1 arrives later and must be dropped
    sent = np.array([0, 1, 2, 3])
    arrival = np.array([10.0, 30.0, 20.0, 40.0])
    store = ReceiverStore(sent, arrival, np.zeros(4, bool), initial=-1)
    u = np.array([5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0])
    assert store.held(u).tolist() == [-1, 0, 0, 2, 2, 2, 2, 3]


def test_receiver_holds_the_newest_arrived_by_send_time_under_random_draws():
    rng = np.random.default_rng(3)
    sent = np.arange(400)
    arrival = sent + rng.uniform(5, 60, sent.size)  # heavy reordering
    lost = rng.random(sent.size) < 0.3
    store = ReceiverStore(sent, arrival, lost, initial=-1)
    u = np.linspace(0, 470, 3001)
    held = store.held(u)
    assert np.all(np.diff(held) >= 0)  # never goes back to an older packet
    for t, k in zip(u[::37], held[::37], strict=True):  # brute force
        arrived = sent[(arrival <= t + 1e-9) & ~lost]
        assert k == (arrived.max() if arrived.size else -1)
    ages = u - held
    assert store.max_age(470.0) >= ages.max() - 1e-6


def test_loss_models_reach_their_rates():
    n = 200_000
    assert abs(BernoulliLoss(0.2).lost(n, stream(1, "e", 1)).mean() - 0.2) < 0.01
    ge = GilbertElliott(0.05, 0.2, 0.0, 1.0)
    lost = ge.lost(n, stream(1, "e", 1))
    assert abs(lost.mean() - ge.rate) < 0.02
    runs = np.diff(np.flatnonzero(np.diff(lost.astype(int)) != 0))
    assert runs.mean() > 3  # bursts, not independent losses (mean run 1/(1 - 0.2) for iid)


def test_delay_models_stay_in_their_bounds():
    t = np.linspace(0, 20, 5001)
    for model in (
        UniformDelay(0.3, 0.7),
        NormalDelay(0.5, 0.2, 0.3, 0.8),
        SineDelay(0.5, 0.1, 4.0),
    ):
        d = model.sample(t, stream(5, "f1->f2", 0))
        lo, hi = model.bounds
        assert d.min() >= lo and d.max() <= hi and d.max() - d.min() > 0.5 * (hi - lo)


def test_streams_are_per_edge_and_seed():
    ch = EdgeChannel(UniformDelay(0.3, 0.7), BernoulliLoss(0.2))
    a = edge_store(ch, "f1->f2", 7, 1e-3, 2000)
    b = edge_store(ch, "f1->f2", 7, 1e-3, 2000)
    c = edge_store(ch, "f1->f3", 7, 1e-3, 2000)
    assert np.array_equal(a.arrival, b.arrival) and np.array_equal(a.newest, b.newest)
    assert not np.array_equal(a.arrival[:100], c.arrival[:100])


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
def test_age_based_estimates_under_jitter_and_loss_match_constant_delay(paper_data):
    def errors(d):
        rec = simulate(parse_scenario(d))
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
    a, b = simulate(parse_scenario(d)), simulate(parse_scenario(copy.deepcopy(d)))
    for name in ("q", "qd", "tau", "eta"):
        assert np.array_equal(a[name], b[name])
    d["graph"]["seed"] = 12
    c = simulate(parse_scenario(d))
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


NET_BAD = [
    # (graph fields, expected field)
    ({"delay": {"kind": "uniform", "low": -0.1, "high": 0.5}}, "graph.delay"),
    ({"delay": {"kind": "uniform", "low": 0.6, "high": 0.4}}, "graph.delay"),
    ({"delay": {"kind": "uniform", "low": 0.0004, "high": 0.4}}, "graph.delay"),
    (
        {"delay": {"kind": "normal", "mean": 0.5, "std": 0.1, "low": 0.7, "high": 0.3}},
        "graph.delay",
    ),
    ({"delay": {"kind": "sine", "mean": 0.5, "amplitude": 0.6, "period": 4.0}}, "graph.delay"),
    ({"delay": {"kind": "sine", "mean": 0.5, "amplitude": 0.3, "period": 1.0}}, "graph.delay"),
    ({"delay": {"kind": "table", "times": [0, 1], "delays": [0.2, 1.5]}}, "graph.delay"),
    ({"delay": {"kind": "table", "times": [1, 0], "delays": [0.2, 0.3]}}, "graph.delay.times"),
    ({"delay": {"kind": "gamma"}}, "graph.delay.kind"),
    ({"delay": {"kind": "uniform", "low": 0.3}}, "graph.delay.high"),
    ({"loss": {"kind": "bernoulli", "p": 1.0}}, "graph.loss.p"),
    ({"loss": {"kind": "bernoulli", "p": -0.1}}, "graph.loss.p"),
    ({"loss": {"kind": "gilbert", "p_gb": 0.1, "p_bg": 0.0}}, "graph.loss.p_bg"),
    ({"loss": {"kind": "gilbert", "p_gb": 1.5, "p_bg": 0.5}}, "graph.loss.p_gb"),
    ({"loss": 0.2}, "graph.loss"),
    ({"send_rate": 2000.0}, "graph.send_rate"),
    ({"send_rate": 300.0}, "graph.send_rate"),
    ({"send_every": 0}, "graph.send_every"),
    ({"send_every": 2, "send_rate": 100.0}, "graph.send_rate"),
    ({"seed": -1}, "graph.seed"),
]


@pytest.mark.parametrize(("fields", "field"), NET_BAD, ids=[str(f)[:60] for f, _ in NET_BAD])
def test_bad_channel_input_is_a_one_line_error_naming_the_field(paper_data, fields, field):
    d = copy.deepcopy(paper_data)
    d["graph"].update(fields)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert info.value.field == field, str(info.value)
    assert "\n" not in str(info.value) and str(info.value).startswith(field)


def test_a_lossy_zero_delay_edge_is_refused(paper_data):
    d = copy.deepcopy(paper_data)
    d["graph"]["edges"][2] = {"from": "f1", "to": "f3", "delay": 0.0, "loss": LOSS}
    with pytest.raises(ScenarioError, match="zero-delay") as info:
        parse_scenario(d)
    assert info.value.field == "graph.edges[2].delay"


@pytest.mark.slow
def test_networked_records_are_bit_identical_on_the_pool_on_dask_and_in_process(tmp_path):
    from toolkit.sweep import parse_sweep, run_sweep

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
    pool = run_sweep(spec, tmp_path / "pool", workers=2, keep_records=True, figures=False)
    dask = run_sweep(spec, tmp_path / "dask", dask_local=1, keep_records=True, figures=False)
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
    again = simulate(parse_scenario(rec.meta["scenario"]))
    assert np.array_equal(again["q"], rec["q"]) and np.array_equal(again["eta"], rec["eta"])
