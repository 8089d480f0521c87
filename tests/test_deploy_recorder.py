"""The recorder without a transport: synthetic messages fed to its handlers build a record of
the simulator's schema that loads, gives metrics, and reads back as a packet trace."""

from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources

import numpy as np
import pytest

from toolkit.deploy.keys import new_run_id
from toolkit.deploy.recorder import RecorderAgent, held_index, percentiles, take_held
from toolkit.deploy.telemetry import TickRecord, pack_sent, pack_tick, pack_ticks
from toolkit.deploy.wire import LEADER, PLANT, RECORDER, Kind, Message, Stop, encode
from toolkit.errors import DeployError
from toolkit.records.metrics import compute_metrics
from toolkit.records.record import Record
from toolkit.scenario import parse_scenario
from toolkit.scenario.trace import read_npz_trace
from toolkit.sim.assemble import assemble

HORIZON, STEP, RATE, DELAY = 1.0, 1e-3, 200.0, 0.5
END = 1.5  # the messages run past the horizon, as a real run's do until its stop


def _paper(**sim) -> dict:
    text = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")
    d = copy.deepcopy(tomllib.loads(text))
    d["sim"].update({"horizon": HORIZON, "record_every": 10, **sim})
    d["controller"]["rate"] = RATE
    d.setdefault("observer", {})["compensate"] = "age"
    return d


@pytest.fixture(scope="module")
def loop():
    return assemble(parse_scenario(_paper()))


class Feed:
    """Encodes messages of a run and hands them to the recorder."""

    def __init__(self, rec: RecorderAgent):
        self.rec, self.keys, self.seq = rec, rec.keys, 0

    def send(self, key, kind, sender, t, data, now):
        self.seq += 1
        msg = Message(kind, sender, self.seq, t, np.asarray(data, dtype=float))
        self.rec.on_message(key, encode(self.keys.run, msg), now)


def _q(i: int, t: float) -> np.ndarray:
    return np.array([0.1 * i + np.sin(t), -0.2 * i + 0.5 * t])


def _feed_run(rec: RecorderAgent, loop) -> Feed:
    """A synthetic 1.5 s run: states every plant step, ticks at 200 Hz, packets 0.5 s late;
    f1 misses one deadline, f2's ticks stop from 0.5 s to 0.7 s, f3's watchdog fires from
    0.4 s to 0.5 s, two f1 -> f3 packets are dropped."""
    feed, keys = Feed(rec), rec.keys
    names = rec.names
    for role in rec.expected_roles():
        feed.send(keys.control(f"ready/{role}"), Kind.CONTROL, 0, 0.0, [], math.nan)
    edges = rec.packet_edges
    e13 = edges.index(["f1", "f3"])
    dropped = {(e13, 60), (e13, 61)}
    n_extra = len(loop.law.signals)
    gathered = []
    for k in range(round(END / STEP) + 1):
        t = k * STEP
        for i, name in enumerate(names):
            q, qd = _q(i, t), np.array([np.cos(t), 0.5])
            tau = np.array([float(i), -1.0]) * (k // 5)
            flag = 1.0 if name == "f3" and 0.4 <= t + 1e-12 < 0.5 else 0.0
            data = np.concatenate([q, qd, tau, [flag]])
            feed.send(keys.state(name), Kind.STATE, PLANT, t, data, t + 2e-4)
        if k % 5:
            continue
        j = k // 5
        release = j / RATE
        for i, name in enumerate(names):
            if name == "f2" and 0.5 <= release < 0.7 - 1e-12:
                continue
            received = [
                (e, (j - 100) / RATE, release)
                for e, (s, dst) in enumerate(edges)
                if dst == name and j >= 100 and (e, j - 100) not in dropped
            ]
            finish = release + (0.007 if (name == "f1" and j == 40) else 3e-4)
            q_r = _q(i, release) - 0.01
            tick = TickRecord(
                j, release, release + 1e-4, finish, release, _q(i, release), np.zeros(2),
                q_r, np.ones(2), _q(i, release) - q_r, np.full(2, 0.2), np.full(2, 0.3),
                np.full(2, 4.0 + i), np.full(2, 3.0 + i), eta=np.array([0.0, 1.0, 1.0]) * i,
                w_norm=0.5 * i, extra=np.full((n_extra, 2), 7.0), received=np.array(received),
            )  # fmt: skip
            if name == "f4":  # f4 sends its ticks two to a message, as followers gather them
                gathered.append(pack_tick(tick))
                if len(gathered) == 2:
                    tele = pack_ticks(gathered)
                    feed.send(keys.telemetry(name), Kind.TELEMETRY, i, release, tele, finish + 2e-4)
                    gathered.clear()
            else:
                tele = pack_tick(tick)
                feed.send(keys.telemetry(name), Kind.TELEMETRY, i, release, tele, finish + 2e-4)
            feed.send(keys.command(name), Kind.COMMAND, i, finish, np.zeros(2), finish + 1e-4)
        feed.send(keys.leader("f1"), Kind.LEADER, LEADER, release, np.zeros(3), release + DELAY)
    feed.send(keys.link_log("f1"), Kind.LINKS, 0, 0.9, pack_sent(e13, [0.3, 0.305]), 0.9)
    return feed


@pytest.fixture(scope="module")
def built(loop, tmp_path_factory):
    rec = RecorderAgent(loop, new_run_id(), lost_after=0.5)
    _feed_run(rec, loop)
    assert rec.check_stop(END) is None  # the horizon plus the grace (longest delay + 0.25 s)
    assert rec.check_stop(HORIZON + DELAY + 0.25) == Stop.DONE
    record = rec.build_record(wall=1.5)
    path = record.save(tmp_path_factory.mktemp("rec") / "deploy.npz")
    return rec, record, path


def test_the_record_has_the_simulators_schema_on_the_plant_grid(built, loop):
    _rec, _record, path = built
    again = Record.load(path)
    assert again.meta.status == "complete" and not again.meta.partial
    t = again.t
    assert t.shape == (101,) and t[-1] == pytest.approx(HORIZON)
    np.testing.assert_allclose(again["q"][:, 2:4], np.array([_q(1, x) for x in t]))
    # the follower signals are held from the last tick released at or before the row
    row = 7  # t = 0.07 s: tick 14 (release 0.07)
    np.testing.assert_allclose(again["q_r"][row, :2], _q(0, 0.07) - 0.01)
    np.testing.assert_allclose(again["Z1"], again["q"] - again["q_r"])
    np.testing.assert_allclose(again["tau_cmd"][:, 6:8], 7.0)
    # f2 silent from 0.5 s to 0.7 s: its last tick before the gap is held
    at = np.flatnonzero(np.isclose(t, 0.6))[0]
    np.testing.assert_allclose(again["q_meas"][at, 2:4], _q(1, 0.495))
    assert again["eta"].shape == (101, 4, 3) and again["W_norm"].shape == (101, 4)
    np.testing.assert_allclose(again["v"][:, 1], np.cos(0.1 * np.pi * t), atol=1e-12)
    np.testing.assert_allclose(
        again["q_leader"][:, 1], 2 * np.pi / 3 * np.cos(0.1 * np.pi * t), atol=1e-12
    )
    # ka from the envelope at the row time (paper: 1.8 + 15 e^{-0.8 t} for f1)
    np.testing.assert_allclose(again["ka"][:, 0], 1.8 + 15 * np.exp(-0.8 * t))
    # tau_tv: the total variation of the applied torque over every state message
    tau = -1.0 * (np.arange(1001) // 5)  # f1, joint 2
    want = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(tau)))])[::10]
    np.testing.assert_allclose(again["tau_tv"][:, 1], want)
    for name in loop.law.signals:
        assert again[name.name].shape == (101, 8)
    assert again.meta.extra["controller_rate"] == RATE and again.meta.dynamics == "deploy"


def test_the_record_gives_metrics(built):
    _, _, path = built
    rec = Record.load(path)
    m = compute_metrics(rec)
    assert m.status == "complete" and m.law == "algorithm1"
    assert np.isfinite(m.min_barrier_margin) and 0 < m.min_relative_margin <= 1
    assert m.barrier_violations == 0 and m.duration == pytest.approx(HORIZON)
    assert m.min_barrier_margin == pytest.approx(
        float(np.min(np.minimum(rec["Z1"] + rec["ka"], rec["kb"] - rec["Z1"])))
    )


def test_the_event_tables_and_the_deploy_summary(built):
    rec, record, _ = built
    send, recv, edge = record["packet_send"], record["packet_recv"], record["packet_edge"]
    assert send.shape == recv.shape == edge.shape == record["packet_age"].shape
    assert edge.dtype.kind == "i"
    lost = np.isnan(recv)
    e13 = rec.packet_edges.index(["f1", "f3"])
    assert lost.sum() == 2 and set(edge[lost]) == {e13}
    np.testing.assert_allclose(send[lost], [0.3, 0.305])
    np.testing.assert_allclose(record["packet_age"][~lost], DELAY)
    # f1 reported leader packets sent up to 1.0 s; the later ones only the recorder saw
    assert send[edge == 0].max() == pytest.approx(END) and np.sum(edge == 0) == 301
    n_ticks = record["tick_release"].size
    assert all(
        record[f"tick_{k}"].shape == (n_ticks,) for k in ("follower", "start", "finish", "missed")
    )
    assert int(record["tick_missed"].sum()) == 1
    d = record.meta.extra["deploy"]
    assert d["deadline_misses"] == {"f1": 1, "f2": 0, "f3": 0, "f4": 0}
    assert d["rate"] == RATE and d["transport"] == "zenoh"
    assert d["tick_jitter"]["p50"] == pytest.approx(1e-4)
    assert d["state_age"]["max"] == pytest.approx(0.0)
    assert d["hop_latency"]["max"] == pytest.approx(2e-4)
    # f4's ticks came two to a message (its odd last one never went): every one sent is
    # kept, one hop per message counted
    assert d["ticks"]["f3"] == 301 and d["ticks"]["f4"] == 300
    assert d["hop_latency"]["count"] == d["ticks"]["f1"] + d["ticks"]["f2"] + 301 + 150
    assert d["watchdog_events"] == [["f3", pytest.approx(0.4), pytest.approx(0.5)]]
    assert d["outages"] == [["f2", pytest.approx(0.495), pytest.approx(0.7)]]
    assert d["dropped"] == {} and d["stop_reason"] == "done" and d["follower_faults"] == []
    assert record.meta.extra["packet_edges"][0] == ["leader", "f1"]


def test_the_record_reads_as_a_trace(built, tmp_path):
    """``delay = { kind = "trace", file = ... }`` takes the deployment record."""
    _, _record, path = built
    packets = read_npz_trace(path, "graph.delay.file")
    assert set(packets) == {
        ("leader", "f1"),
        ("leader", "f2"),
        ("f1", "f3"),
        ("f2", "f4"),
        ("f3", "f4"),
        ("f4", "f3"),
    }
    _s, d = packets[("f1", "f3")]
    assert np.isnan(d).sum() == 2
    d = _paper()
    d["graph"]["delay"] = {"kind": "trace", "file": path.name}
    sc = parse_scenario(d, base_dir=str(path.parent))
    assert sc.packet_mode
    assemble(sc)  # every edge's traced packets are found and checked


def test_bad_messages_are_counted_and_dropped(loop):
    rec = RecorderAgent(loop, new_run_id())
    feed, keys = Feed(rec), rec.keys
    rec.on_message(keys.state("f1"), b"junk", 0.1)
    rec.on_message("elteam/" + "0" * 32 + "/state/f1", b"junk", 0.1)
    feed.send(keys.state("zz"), Kind.STATE, PLANT, 0.0, np.zeros(7), 0.1)
    feed.send(keys.state("f1"), Kind.STATE, PLANT, 0.0, np.zeros(6), 0.1)
    feed.send(keys.telemetry("f1"), Kind.TELEMETRY, 0, 0.0, np.zeros(5), 0.1)
    feed.send(keys.link_log("f1"), Kind.LINKS, 0, 0.0, [99.0, 0.0], 0.1)
    other = Message(Kind.STATE, PLANT, 0, 0.0, np.zeros(7))
    rec.on_message(keys.state("f1"), encode(new_run_id(), other), 0.1)
    feed.send(keys.telemetry("leader"), Kind.TELEMETRY, LEADER, 0.1, np.zeros(3), 0.1)  # beat
    feed.send(keys.observer("f1", "f2"), Kind.OBSERVER, 0, 0.1, np.zeros(12), 0.2)  # no edge
    feed.send(keys.control("fault/f2"), Kind.CONTROL, 1, 0.3, [-3.0, 1.0], 0.3)
    assert rec.last_leader == 0.1 and rec.faults == [["f2", 0.3, -3.0, 1.0]]
    got = rec.dropped_total
    assert got["malformed"] == 1 and got["unknown_key"] == 1 and got["unknown_follower"] == 1
    assert got["wrong_size"] == 2 and got["unknown_edge"] == 2 and got["other_run"] == 1
    assert sum(got.values()) == 8


def test_a_lost_plant_or_leader_stops_the_run_with_a_clear_message(loop):
    rec = RecorderAgent(loop, new_run_id(), lost_after=0.5)
    feed = Feed(rec)
    feed.send(rec.keys.state("f1"), Kind.STATE, PLANT, 0.0, np.zeros(7), 0.01)
    feed.send(rec.keys.leader("f1"), Kind.LEADER, LEADER, 0.0, np.zeros(3), 0.6)
    assert rec.check_stop(0.4) is None
    assert rec.check_stop(0.52) == Stop.PLANT_LOST
    assert "the plant sent nothing since t = 0.010 s" in rec.stop_message
    record = rec.build_record()
    assert record.meta.status == "fault" and record.meta.fault.kind == "lost"
    assert "plant" in record.meta.fault.message
    rec = RecorderAgent(loop, new_run_id(), lost_after=0.5)
    feed = Feed(rec)
    for k in range(10):
        feed.send(rec.keys.state("f1"), Kind.STATE, PLANT, k * 0.1, np.zeros(7), k * 0.1)
    # the leader's first packets arrive after its edges' delay (0.5 s): not lost before 1.0 s
    assert rec.check_stop(0.9) is None
    assert rec.check_stop(1.01) == Stop.LEADER_LOST
    assert "the leader never sent anything" in rec.stop_message


def test_a_stop_request_and_missing_roles(loop):
    rec = RecorderAgent(loop, new_run_id(), ready_timeout=0.05)
    feed = Feed(rec)
    feed.send(rec.keys.control("ready/plant"), Kind.CONTROL, PLANT, 0.0, [], math.nan)
    feed.send(rec.keys.control("ready/follower:f2"), Kind.CONTROL, 1, 0.0, [], math.nan)
    assert rec.missing_roles() == ["leader", "follower:f1", "follower:f3", "follower:f4"]
    with pytest.raises(DeployError, match="leader, follower:f1, follower:f3, follower:f4"):
        rec.wait_ready(0.01)
    feed.send(rec.keys.control("stop"), Kind.CONTROL, RECORDER, 0.0, [0.0], 0.1)  # its own
    assert rec.requested is None
    feed.send(rec.keys.control("stop"), Kind.CONTROL, 0xFFFC, 0.0, [1.0], 0.1)
    assert rec.check_stop(0.1) == Stop.INTERRUPTED
    assert rec.build_record().meta.interrupted_by == "stop request"
    rec = RecorderAgent(loop, new_run_id())
    Feed(rec).send(rec.keys.control("fault/plant"), Kind.CONTROL, PLANT, 0.2, [0.25], 0.2)
    assert rec.check_stop(0.3) == Stop.FAULT
    assert rec.stop_message == "the plant failed at plant time 0.250 s (its log says why)"
    record = rec.build_record()
    assert record.meta.fault.kind == "lost" and "plant failed" in record.meta.fault.message


def test_a_packets_transit_runs_from_its_senders_hand_over_to_its_receipt(loop):
    """f1 -> f3 is a follower edge (transit known from f1's ``sent``); leader -> f1 is not."""
    rec = RecorderAgent(loop, new_run_id())
    edges = rec.packet_edges
    e13, e_l1 = edges.index(["f1", "f3"]), edges.index(["leader", "f1"])

    def tick(k, sent, received=()):
        z = np.zeros(2)
        return TickRecord(k=k, release=k / RATE, start=k / RATE, finish=k / RATE + 3e-4,
                          state_time=k / RATE, sent=sent, q_meas=z, qd_meas=z, q_r=z, dq_r=z,
                          Z1=z, Z2=z, r=z, tau_cmd=z, tau=z, eta=np.zeros(3),
                          received=np.array(received, dtype=float).reshape(-1, 3))  # fmt: skip

    rec.ticks["f1"][4] = tick(4, 4 / RATE + 2e-4, [(e_l1, 4 / RATE, 4 / RATE + 1e-3)])
    rec.ticks["f1"][5] = tick(5, math.nan)  # sent nothing
    rec.ticks["f3"][6] = tick(
        6,
        math.nan,
        [
            (e13, 4 / RATE, 4 / RATE + 9e-4),  # f1's tick 4
            (e13, 5 / RATE, 5 / RATE + 5e-4),  # no hand-over
            (e13, 9 / RATE, 9 / RATE + 5e-4),
        ],
    )  # not received
    assert rec.packet_transits() == pytest.approx([7e-4])  # 0.9 ms age, 0.2 ms before the send
    assert rec.summary(rec.event_tables(), 1.0)["packet_transit"]["p50"] == pytest.approx(7e-4)


def test_helpers():
    assert percentiles([]) == {"p50": None, "p99": None, "max": None, "count": 0}
    assert percentiles([1.0, 2.0, 3.0])["max"] == 3.0
    idx = held_index(np.array([0.0, 0.5, 1.0]), np.array([-0.1, 0.0, 0.7, 2.0]))
    assert idx.tolist() == [-1, 0, 1, 2]
    out = take_held(np.array([[1.0], [2.0], [3.0]]), idx)
    assert np.isnan(out[0, 0]) and out[1:, 0].tolist() == [1.0, 2.0, 3.0]


# ----------------------------------------------------------------- over Zenoh, in one process


def _fake_team(session, keys, names, stop_event):
    """The leader and the followers of a run, reduced to what the recorder and plant need:
    ready, then zero commands, ticks and leader packets at 200 Hz until ``stop``."""
    from toolkit.deploy.clock import Pacer, RunClock
    from toolkit.deploy.wire import read_start

    started = {}

    def on_ctl(sample):
        msg = decoder.decode(sample.payload.to_bytes(), Kind.CONTROL)
        key = str(sample.key_expr)
        if msg is not None and key == keys.control("start") and "epoch" not in started:
            started["epoch"] = read_start(msg.data)[0]
        if key == keys.control("stop"):
            stop_event.set()

    from toolkit.deploy.wire import Decoder

    decoder = Decoder(keys.run)
    sub = session.declare_subscriber(f"{keys.root}/ctl/**", on_ctl)
    seq = iter(range(10**9))

    def put(key, kind, sender, t, data):
        msg = Message(kind, sender, next(seq), t, np.asarray(data, dtype=float))
        session.put(key, encode(keys.run, msg))

    while "epoch" not in started and not stop_event.is_set():
        put(keys.control("ready/leader"), Kind.CONTROL, LEADER, 0.0, [])
        for i, n in enumerate(names):
            put(keys.control(f"ready/follower:{n}"), Kind.CONTROL, i, 0.0, [])
        stop_event.wait(0.05)
    clock = RunClock(started["epoch"])
    pacer = Pacer(clock, 1 / RATE)
    while not stop_event.is_set():
        tick = pacer.next()
        put(keys.leader("f1"), Kind.LEADER, LEADER, tick.release, np.zeros(3))
        for i, n in enumerate(names):
            z = np.zeros(2)
            put(keys.command(n), Kind.COMMAND, i, clock.now(), z)
            t = TickRecord(tick.k, tick.release, tick.start, clock.now(), tick.release,
                           z, z, z, z, z, z, z, z, z, np.zeros(3))  # fmt: skip
            put(keys.telemetry(n), Kind.TELEMETRY, i, t.release, pack_tick(t))
    sub.undeclare()


def test_a_run_over_zenoh_is_started_stopped_and_recorded():
    """The plant agent (the simulated paper team) and the recorder over a real session."""
    import threading

    pytest.importorskip("zenoh")
    from toolkit.deploy.plant import PlantAgent, SimulatedPlant
    from toolkit.deploy.session import Transport, open_session

    sc = parse_scenario(_paper(horizon=0.3, record_every=1))
    loop = assemble(sc)
    run = new_run_id()
    session = open_session(Transport())
    stop = threading.Event()
    try:
        rec = RecorderAgent(
            loop, run, session=session, lead=0.3, grace=1.5, lost_after=5.0, ready_timeout=10
        )
        plant = PlantAgent(SimulatedPlant(loop), run, session=session, watchdog=0.5)
        threads = [
            threading.Thread(target=plant.run, daemon=True),
            threading.Thread(
                target=_fake_team, args=(session, rec.keys, rec.names, stop), daemon=True
            ),
        ]  # fmt: skip
        for th in threads:
            th.start()
        record = rec.run()
        stop.set()
        for th in threads:
            th.join(10)
    finally:
        stop.set()
        session.close()
    assert rec.stop_reason == Stop.DONE, rec.stop_message
    assert record.meta.status == "complete", record.meta.interrupted_by
    assert record.t.size == 301 and record.t[-1] == pytest.approx(0.3)
    np.testing.assert_array_equal(record["q"][0], np.concatenate([f.q0 for f in sc.followers]))
    assert np.all(record["tau"] == 0) and not record.meta.extra["deploy"]["watchdog_events"]
    assert record.meta.extra["deploy"]["hop_latency"]["count"] > 0
    assert record["tick_release"].size > 0 and plant.stop_reason == 0.0
    assert "plant" in rec.done


def test_a_run_that_received_nothing_still_gives_a_record(loop):
    rec = RecorderAgent(loop, new_run_id(), lost_after=0.5)
    assert rec.check_stop(0.6) == Stop.PLANT_LOST
    record = rec.build_record()
    assert record.t.size == 0 and record["packet_send"].size == 0
    assert record.meta.status == "fault" and "never sent anything" in record.meta.fault.message
    assert record.meta.extra["deploy"]["outages"] == [[n, 0.0, None] for n in rec.names]


def test_a_follower_fault_stops_the_run_and_is_the_records_fault(loop):
    rec = RecorderAgent(loop, new_run_id())
    feed = Feed(rec)
    feed.send(rec.keys.control("fault/f3"), Kind.CONTROL, 2, 0.42, [1.0, 1.0], 0.42)
    feed.send(rec.keys.control("fault/f4"), Kind.CONTROL, 3, 0.43, [2.0, 0.0], 0.43)
    assert rec.check_stop(0.5) == Stop.FAULT
    assert rec.stop_message == "f3 joint 2: Z1 reached its barrier at t = 0.420 s"
    fault = rec.build_record().meta.fault
    assert (fault.kind, fault.follower, fault.joint) == ("barrier", "f3", 1)
    assert [f[0] for f in rec.faults] == ["f3", "f4"]


def test_a_lagging_plant_is_waited_for_then_named(loop):
    rec = RecorderAgent(loop, new_run_id(), grace=0.5, plant_wait=2.0, lost_after=1.0)
    feed = Feed(rec)

    def states(t, now):
        for name in rec.names:
            feed.send(rec.keys.state(name), Kind.STATE, PLANT, t, np.zeros(7), now)
        feed.send(rec.keys.telemetry("leader"), Kind.TELEMETRY, LEADER, now, np.zeros(3), now)

    states(0.6, 1.5)  # the plant is 0.9 s behind
    assert rec.check_stop(1.5) is None  # the horizon plus the grace: wait for the plant
    states(0.9, 2.4)
    assert rec.check_stop(2.4) is None
    states(0.95, 3.45)
    assert rec.check_stop(3.5) == Stop.DONE
    assert "the plant only 0.950 s: it lagged behind real time" in rec.stop_message
    rec = RecorderAgent(loop, new_run_id(), grace=0.5, plant_wait=2.0)
    feed = Feed(rec)
    states(1.0, 1.4)
    assert rec.check_stop(1.5) == Stop.DONE and rec.stop_message.endswith("horizon 1 s")
