"""Packet traces in a scenario (toolkit.scenario.trace): a trace of a constant delay
reproduces the constant-delay packet run, losses drop exactly the traced packets, and
every bad trace is refused naming its field."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from toolkit.channel.trace import TraceDelay
from toolkit.errors import ScenarioError
from toolkit.scenario import parse_scenario
from toolkit.scenario.budget import estimate_memory
from toolkit.sim.links import packet_channel
from toolkit.sim.loop import build, run_once

HORIZON, STEP, DELAY = 1.0, 1e-3, 0.5
EDGES = [("leader", "f1"), ("leader", "f2"), ("f1", "f3"), ("f2", "f4"), ("f3", "f4"), ("f4", "f3")]


def constant_rows(edges=EDGES, lost=(), end=HORIZON):
    """Every step from before t = 0 (packets arriving by then) to ``end``, delay 0.5 s."""
    first = -round(DELAY / STEP) - 2
    rows = []
    for s, t in edges:
        for k in range(first, round(end / STEP) + 1):
            send = k * STEP
            rows.append((send, s, t, "" if (s, t, k) in lost else repr(send + DELAY)))
    return rows


def write_csv(path, rows, header="send_time,source,target,delivery_time"):
    path.write_text(header + "\n" + "".join(f"{a!r},{b},{c},{d}\n" for a, b, c, d in rows))
    return path


def scenario_data(paper_data, delay, comp="age", **graph) -> dict:
    d = copy.deepcopy(paper_data)
    d["sim"]["horizon"] = HORIZON
    d["graph"]["delay"] = delay
    d["graph"].update(graph)
    d.setdefault("observer", {})["compensate"] = comp
    return d


@pytest.fixture(scope="module")
def trace_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("trace")
    write_csv(folder / "constant.csv", constant_rows())
    return folder


@pytest.mark.parametrize(
    "comp, loss", [("age", None), (False, {"kind": "bernoulli", "p": 0.0})], ids=["age", "none"]
)
def test_a_constant_delay_trace_reproduces_the_constant_delay_packet_run(
    paper_data, trace_dir, comp, loss
):
    """The traced send and delivery times are the constant channel's, so every held packet
    and hence every signal agrees (``none``: a zero-probability loss takes the packet path)."""
    extra = {} if loss is None else {"loss": loss}
    ref = run_once(parse_scenario(scenario_data(paper_data, DELAY, comp, **extra)))
    sc = parse_scenario(
        scenario_data(paper_data, {"kind": "trace", "file": "constant.csv"}, comp),
        base_dir=str(trace_dir),
    )
    assert sc.packet_mode and isinstance(sc.channel.of("f1", "f3").delay, TraceDelay)
    rec = run_once(sc)
    assert np.array_equal(rec.t, ref.t)
    for name in ("q", "qd", "Z1", "tau", "eta"):
        np.testing.assert_allclose(rec[name], ref[name], rtol=0, atol=1e-12, err_msg=name)


def test_a_trace_with_losses_drops_exactly_those_packets(paper_data, tmp_path):
    lost = {("f1", "f3", k) for k in range(100, 300)} | {("leader", "f1", 40)}
    write_csv(tmp_path / "lossy.csv", constant_rows(lost=lost))
    d = scenario_data(paper_data, {"kind": "trace", "file": "lossy.csv"})
    sc = parse_scenario(d, base_dir=str(tmp_path))
    chan = packet_channel(sc, build(sc).observer, block=50)
    u = np.arange(0, sc.sim.n_steps + 1, dtype=float)
    f_held, l_held = chan.held(u)
    held = f_held[:, chan.f_names.index("f1->f3")]
    want = u.astype(int) - 500  # the packet sent 0.5 s before
    gap = (want >= 100) & (want < 300)
    assert np.array_equal(held[~gap], want[~gap])
    assert np.all(held[gap] == 99)  # the last one before the burst, held through it
    assert not np.isin(held, np.arange(100, 300)).any()
    lead = l_held[:, 0]
    assert lead[540] == 39 and np.array_equal(np.delete(lead, 540), np.delete(u - 500, 540))


def test_the_memory_estimate_counts_the_trace(paper_data, trace_dir):
    d = scenario_data(paper_data, {"kind": "trace", "file": "constant.csv"})
    traced = estimate_memory(parse_scenario(d, base_dir=str(trace_dir)))
    plain = estimate_memory(parse_scenario(scenario_data(paper_data, DELAY)))
    packets = len(EDGES) * (round(HORIZON / STEP) + round(DELAY / STEP) + 3)
    assert traced.total - plain.total >= 17 * packets


def test_a_traced_scenario_round_trips(paper_data, trace_dir):
    d = scenario_data(paper_data, {"kind": "trace", "file": "constant.csv"})
    sc = parse_scenario(d, base_dir=str(trace_dir))
    again = parse_scenario(sc.to_dict(), base_dir=str(trace_dir))
    assert again == sc
    assert sc.channel.describe()["edges"][0]["delay"] == {"kind": "trace", "file": "constant.csv"}


def test_a_results_file_trace_is_read_like_the_csv(paper_data, tmp_path):
    rows = constant_rows()
    names = [list(e) for e in EDGES]
    np.savez(
        tmp_path / "deploy.npz",
        signal_packet_send=np.array([r[0] for r in rows]),
        signal_packet_recv=np.array([float(r[3]) for r in rows]),
        signal_packet_edge=np.array([names.index([r[1], r[2]]) for r in rows]),
        meta_json=np.frombuffer(json.dumps({"packet_edges": names}).encode(), np.uint8),
    )
    write_csv(tmp_path / "same.csv", rows)
    a = parse_scenario(scenario_data(paper_data, {"kind": "trace", "file": "deploy.npz"}),
                       base_dir=str(tmp_path))  # fmt: skip
    b = parse_scenario(scenario_data(paper_data, {"kind": "trace", "file": "same.csv"}),
                       base_dir=str(tmp_path))  # fmt: skip
    for s, t in EDGES:
        x, y = a.channel.of(s, t).delay, b.channel.of(s, t).delay
        assert np.array_equal(x.sent, y.sent) and np.array_equal(x.arrival, y.arrival)


def refusal(paper_data, tmp_path, rows=None, text=None, **graph):
    if text is not None:
        (tmp_path / "t.csv").write_text(text)
    else:
        write_csv(tmp_path / "t.csv", constant_rows() if rows is None else rows)
    d = scenario_data(paper_data, {"kind": "trace", "file": "t.csv"}, **graph)
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(d, base_dir=str(tmp_path))
    return exc.value


def test_an_edge_missing_from_the_trace_is_refused(paper_data, tmp_path):
    exc = refusal(paper_data, tmp_path, rows=constant_rows(edges=EDGES[:-2]))
    assert exc.field == "graph.delay.file" and "edge(s) f3->f4, f4->f3 (it holds" in str(exc)


def test_a_trace_shorter_than_the_horizon_is_refused(paper_data, tmp_path):
    exc = refusal(paper_data, tmp_path, rows=constant_rows(end=0.8))
    assert exc.field == "graph.delay" and "horizon 1 s" in str(exc) and "0.8 s" in str(exc)


@pytest.mark.parametrize("key, value", [("loss", {"kind": "bernoulli", "p": 0.1}),
                                        ("send_rate", 100.0), ("send_every", 2)])  # fmt: skip
def test_a_trace_edge_with_loss_or_a_send_rate_is_refused(paper_data, tmp_path, key, value):
    exc = refusal(paper_data, tmp_path, **{key: value})
    assert exc.field == f"graph.{key}"
    d = scenario_data(paper_data, DELAY)
    d["graph"]["edges"][2] = {"from": "f1", "to": "f3", key: value,
                              "delay": {"kind": "trace", "file": "t.csv"}}  # fmt: skip
    with pytest.raises(ScenarioError) as e:
        parse_scenario(d, base_dir=str(tmp_path))
    assert e.value.field == f"graph.edges[2].{key}"


@pytest.mark.parametrize(
    "text, says",
    [
        ("send,source,target,delivery_time\n0,leader,f1,0.5\n", "header"),
        ("send_time,source,target,delivery_time\nx,leader,f1,0.5\n", "row 2: send_time"),
        ("send_time,source,target,delivery_time\n0,leader,f1,inf\n", "row 2: delivery_time"),
        ("send_time,source,target,delivery_time\n0,leader,f1,0.5,1\n", "row 2: 5 fields"),
        ("send_time,source,target,delivery_time\n1,leader,f1,0.5\n", "before send_time"),
        ("send_time,source,target,delivery_time\n0,,f1,0.5\n", "empty source"),
    ],
)
def test_a_bad_csv_row_is_refused_naming_the_row(paper_data, tmp_path, text, says):
    exc = refusal(paper_data, tmp_path, text=text)
    assert exc.field == "graph.delay.file" and says in str(exc)


def test_a_missing_trace_file_and_a_folder_are_refused(paper_data, tmp_path):
    d = scenario_data(paper_data, {"kind": "trace", "file": "none.csv"})
    with pytest.raises(ScenarioError, match="no such trace file"):
        parse_scenario(d, base_dir=str(tmp_path))
    (tmp_path / "dir.csv").mkdir()
    d["graph"]["delay"]["file"] = "dir.csv"
    with pytest.raises(ScenarioError, match="folder"):
        parse_scenario(d, base_dir=str(tmp_path))


def test_one_edge_may_replay_a_trace_beside_modelled_ones(paper_data, trace_dir):
    d = scenario_data(paper_data, DELAY, loss={"kind": "bernoulli", "p": 0.1})
    d["graph"]["edges"][2] = {"from": "f1", "to": "f3", "loss": {"kind": "none"},
                              "delay": {"kind": "trace", "file": "constant.csv"}}  # fmt: skip
    with pytest.raises(ScenarioError) as exc:  # the [graph] loss would apply to it
        parse_scenario(d, base_dir=str(trace_dir))
    assert exc.value.field == "graph.edges[2].loss"
    del d["graph"]["loss"], d["graph"]["edges"][2]["loss"]
    sc = parse_scenario(d, base_dir=str(trace_dir))
    assert isinstance(sc.channel.of("f1", "f3").delay, TraceDelay)
    assert sc.channel.of("f2", "f4").delay.to_dict() == DELAY


def test_a_results_file_without_the_packet_signals_is_refused(paper_data, tmp_path):
    np.savez(tmp_path / "run.npz", signal_t=np.zeros(3), meta_json=np.zeros(2, np.uint8))
    d = scenario_data(paper_data, {"kind": "trace", "file": "run.npz"})
    with pytest.raises(ScenarioError, match="no signal_packet_send") as exc:
        parse_scenario(d, base_dir=str(tmp_path))
    assert exc.value.field == "graph.delay.file"
