"""The memory a run will need, from its scenario alone: the estimate against the arrays it
predicts and against hand values, and the refusal naming a field (toolkit.scenario.budget)."""

from __future__ import annotations

import dataclasses

import pytest
from conftest import shortened

from toolkit.control.graph import Edge
from toolkit.errors import ScenarioError
from toolkit.limits import CHUNK_NV, ENV_BUDGET
from toolkit.scenario import load_scenario, parse_scenario
from toolkit.scenario.budget import MAX_BLOCK, block_steps, check_memory, estimate_memory


def test_budget_chunking_matches_the_team_plant():
    from toolkit.plant.team import CHUNK_NV as TEAM_CHUNK_NV

    assert CHUNK_NV == TEAM_CHUNK_NV


def test_the_estimate_bounds_the_record_it_predicts():
    sc = load_scenario()
    sc = parse_scenario({**sc.to_dict(), "sim": {**sc.to_dict()["sim"], "horizon": 0.2}})
    from toolkit.sim.loop import run_once

    rec = run_once(sc)
    recorded = sum(a.nbytes for a in rec.signals.values())
    est = estimate_memory(sc)
    assert recorded <= est.record <= 3 * recorded
    assert est.total == sum(est)


def test_a_run_beyond_the_budget_is_refused_naming_the_field(monkeypatch):
    d = load_scenario().to_dict()
    monkeypatch.setenv(ENV_BUDGET, "10MB")
    with pytest.raises(ScenarioError) as err:
        parse_scenario(d)  # the paper's 20 s at 1 kHz records 18 MB, twice
    assert err.value.field == "sim.record_every"
    assert "more than the memory budget of 9.54 MiB" in str(err.value)
    assert ENV_BUDGET in str(err.value)
    d["sim"] = {**d["sim"], "record_every": 100}
    d["graph"]["edges"] = [{**e, "delay": 19.0} for e in d["graph"]["edges"]]
    monkeypatch.setenv(ENV_BUDGET, "3MB")
    with pytest.raises(ScenarioError) as err:
        parse_scenario(d)  # 19 s of 1 kHz packets of 4 followers
    assert err.value.field == "graph.edges" and "delay lines" in str(err.value)
    monkeypatch.setenv(ENV_BUDGET, "1GiB")
    assert check_memory(parse_scenario(d)).total < 2**30


@pytest.mark.parametrize("record_every", [1, 3])
def test_the_record_part_is_twice_the_signals_recorded(paper, record_every):
    from toolkit.sim.loop import run_once

    sc = shortened(paper, 0.2, record_every=record_every)
    rec = run_once(sc)
    recorded = sum(a.nbytes for name, a in rec.signals.items() if name != "t")
    assert estimate_memory(sc).record == 2 * recorded  # the buffers and their copies


def test_the_paper_teams_parts_by_hand(paper):
    est = estimate_memory(paper)
    # 8 joints in one chunk: 32 * 8^3 bytes of derivative tensors and 48 kB per joint
    assert est.plant == 32 * 8**3 + 48_000 * 8
    # 20 001 rows of 12 per-joint signals (8 joints), W_norm (4), eta (4 x 3), v (3): twice
    assert est.record == 2 * 20_001 * (12 * 8 + 4 + 4 * 3 + 3) * 8
    # blocks of 500 steps (0.5 s delays): the ring holds 500 + 2 * 500 + 3 steps of
    # 4 followers' packets (4 levels x 3), and the 4 follower edges one packet each
    assert est.delay_lines == 1503 * 4 * 4 * 3 * 8 + 4 * 4 * 3 * 8
    assert est.total == est.record + est.delay_lines + est.observer + est.plant


def test_block_steps_by_hand():
    assert block_steps(4, 3, 0.5, 1e-3) == MAX_BLOCK == 500  # 0.5 s of steps, capped
    assert block_steps(4, 3, 0.0123, 1e-3) == 12  # within the shortest delay
    assert block_steps(4, 3, float("inf"), 1e-3) == 500  # no delayed edge
    assert block_steps(4, 3, 0.5, 1e-3, max_block=40) == 40
    assert block_steps(1000, 1000, 0.5, 1e-3) == 1  # 8 MB per step: one step at a time
    assert block_steps(100, 100, 0.5, 1e-3) == 50  # 4e6 // (8 * 100 * 100)


def test_the_estimate_grows_with_the_horizon(paper):
    parts = [estimate_memory(shortened(paper, h)) for h in (0.2, 1.0, 5.0, 20.0)]
    records = [p.record for p in parts]
    assert records == sorted(records) and len(set(records)) == 4
    # the delay lines hold at most the horizon: fewer steps than the 0.5 s delay at 0.2 s
    assert parts[0].delay_lines < parts[1].delay_lines == parts[2].delay_lines
    assert {p.plant for p in parts} == {parts[0].plant}


def test_the_estimate_grows_with_the_team(paper):
    def team(n: int):
        followers = tuple(
            dataclasses.replace(paper.followers[k % 4], name=f"g{k}") for k in range(n)
        )
        edges = (Edge("leader", "g0", 0.5), *(Edge(f"g{k - 1}", f"g{k}", 0.5) for k in range(1, n)))
        eta0 = (paper.observer.eta0[0],) * n
        return dataclasses.replace(
            paper,
            followers=followers,
            edges=edges,
            observer=dataclasses.replace(paper.observer, eta0=eta0),
        )

    parts = [estimate_memory(team(n)) for n in (1, 2, 4, 16, 40)]
    for field in ("record", "delay_lines", "observer", "plant"):
        values = [getattr(p, field) for p in parts]
        assert values == sorted(values) and len(set(values)) == len(values), field
    # 40 two-joint arms: 80 joints, in two chunks (64 + 16)
    assert parts[-1].plant == 32 * (64**3 + 16**3) + 48_000 * 80


def test_no_delay_line_without_a_delayed_follower_edge(paper):
    edges = tuple(Edge(e.source, e.target, 0.0 if e.source != "leader" else 0.5)
                  for e in paper.edges)  # fmt: skip
    assert estimate_memory(dataclasses.replace(paper, edges=edges)).delay_lines == 0


def test_check_memory_refuses_naming_the_largest_part(paper):
    est = estimate_memory(paper)
    assert check_memory(paper, budget=est.total) == est
    with pytest.raises(ScenarioError) as err:
        check_memory(paper, budget=est.total - 1)
    largest = max(est._fields, key=lambda k: getattr(est, k))
    assert largest == "record" and err.value.field == "sim.record_every"
    assert all(part.replace("_", " ") in str(err.value) for part in est._fields)


# ------------------------------------------------ what a networked, scheduled, sampled run keeps


def _data(horizon: float = 2.0, record_every: int = 100) -> dict:
    d = load_scenario().to_dict()
    d["sim"].update(horizon=horizon, record_every=record_every)
    d["controller"]["laws"] = ["algorithm1"]
    return d


def _jittery(d: dict, low: float = 0.02, high: float = 0.03, **channel) -> dict:
    for e in d["graph"]["edges"]:
        e.update(delay={"kind": "uniform", "low": low, "high": high}, **channel)
    return d


def _scheduled(d: dict, entries: int, period: float | None = None) -> dict:
    d["graph"]["schedule"] = [{"at": 0.001 * k, "edges": d["graph"]["edges"]}
                              for k in range(entries)]  # fmt: skip
    if period is not None:
        d["graph"]["schedule_period"] = period
    return d


def test_the_estimate_grows_with_each_counted_term():
    est = lambda d: estimate_memory(parse_scenario(d))  # noqa: E731
    plain = est(_data())
    assert (plain.packets, plain.links, plain.sensors) == (0, 0, 0)
    jitter = est(_jittery(_data()))
    assert jitter.packets > 0
    # packets: the delay window, the send rate, the edges; not the horizon beyond the window
    assert est(_jittery(_data(), high=0.5)).packets > jitter.packets
    assert est(_jittery(_data(), send_every=5)).packets < jitter.packets
    more = _jittery(_data())
    more["graph"]["edges"].append({**more["graph"]["edges"][-1], "from": "f1", "to": "f2"})
    assert est(more).packets > jitter.packets
    long = [est(_jittery(_data(h, 10_000))).packets for h in (20.0, 200.0)]
    assert long[0] == long[1] > jitter.packets  # a chunk of draws, once the run has one
    # the shared ring spans the delay bound: a longer bound, a larger ring
    assert est(_jittery(_data(), high=0.5)).delay_lines > jitter.delay_lines
    # schedule links: each entry's observer, and on an ideal network its own delay line
    links = [est(_scheduled(_data(), k)) for k in (1, 2, 8)]
    assert [p.links for p in links] == sorted(p.links for p in links) and links[0].links > 0
    assert links[2].delay_lines > links[1].delay_lines > links[0].delay_lines
    shared = [est(_scheduled(_jittery(_data()), k)) for k in (1, 8)]
    assert shared[0].delay_lines == shared[1].delay_lines  # one ring for every link
    # a sampled run: what the laws measured, and a chunk of noise if there is noise
    rate = _data()
    rate["controller"]["rate"] = 1000.0
    noisy = _data()
    noisy["controller"]["sensor"] = {"q_std": 1e-3}
    assert 0 < est(rate).sensors < est(noisy).sensors


def test_a_wide_jitter_window_on_many_edges_is_refused_naming_the_edges(monkeypatch):
    d = _jittery(_data(2000.0, 10_000), low=0.01, high=1000.0)
    names = [f["name"] for f in d["followers"]]
    present = {(e["from"], e["to"]) for e in d["graph"]["edges"]}
    channel = {k: v for k, v in d["graph"]["edges"][-1].items() if k not in ("from", "to")}
    d["graph"]["edges"] += [{"from": a, "to": b, **channel} for a in names for b in names
                            if a != b and (a, b) not in present]  # fmt: skip
    monkeypatch.setenv(ENV_BUDGET, "1000GiB")
    sc = parse_scenario(d)
    est = estimate_memory(sc)
    assert est.packets > 16 * 16 * 10**6  # 16 edges keep up to 1000 s of 1 kHz packets
    assert est.delay_lines > 1000 * 1000 * 4 * 4 * 3 * 8  # the ring spans the 1000 s bound
    with pytest.raises(ScenarioError) as err:
        check_memory(sc, budget=2**29)
    assert err.value.field == "graph.edges" and "packets 276 MiB" in str(err.value)


# Each input that once allocated gigabytes before stepping (issue 25): built at that size
# with a 2 GiB budget, and stepped a few blocks, in one child process.
_CLASSES_CHILD = r"""
import json, sys
import numpy as np
from toolkit.errors import ScenarioError
from toolkit.scenario import parse_scenario
from toolkit.sim.assemble import assemble, per_joint
from toolkit.sim.sensors import Sensors
from toolkit.sim.stream import ReferenceStream

out = {}
for name, d in json.loads(sys.stdin.read()).items():
    try:
        sc = parse_scenario(d)
    except ScenarioError as err:
        out[name] = "refused: " + str(err)[:60]
        continue
    loop = assemble(sc)
    stream = ReferenceStream(loop)
    for _ in range(3):
        stream.next_block(sc.sim.n_steps)
    if sc.controller.sampled:
        s = Sensors(sc.controller.sensor, [f.name for f in sc.followers], loop.team.offsets,
                    sc.sim.n_steps + 1, per_joint)
        s.measure(5, np.zeros(s.nv), np.zeros(s.nv))
    out[name] = "built"
# its own peak [kB]: VmHWM belongs to this process's memory alone, while ru_maxrss (SELF or,
# in the test, CHILDREN) keeps the high-water mark of pytest's process at the fork
with open("/proc/self/status") as fh:
    peak = next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:"))
print(json.dumps({"outcome": out, "peak": peak}))
"""


def _classes() -> dict:
    classes = {}
    d = _jittery(_data(20_000.0, 10**6))  # 16 jittery edges, 2e7 steps
    names = [f["name"] for f in d["followers"]]
    present = {(e["from"], e["to"]) for e in d["graph"]["edges"]}
    channel = {k: v for k, v in d["graph"]["edges"][-1].items() if k not in ("from", "to")}
    d["graph"]["edges"] += [{"from": a, "to": b, **channel} for a in names for b in names
                            if a != b and (a, b) not in present]  # fmt: skip
    classes["jitter: 16 edges x 2e7 steps"] = d
    classes["pre-zero: a 2000 s delay bound, 1 s run"] = _jittery(_data(1.0), 0.05, 2000.0)
    gilbert = {"kind": "gilbert", "p_gb": 0.5, "p_bg": 1e-7}
    classes["ring: stuck in the bad state, 2e7 steps"] = _jittery(
        _data(20_000.0, 10**6), 0.4, 0.6, loss=gilbert
    )
    classes["schedule: 200 entries, 20 s delays"] = _scheduled(
        _jittery(_data(20.0), 0.4, 20.0), 200
    )
    classes["period: 4 ms over 2e7 steps"] = _scheduled(_data(20_000.0, 10**6), 2, 0.004)
    sensed = _data(20_000.0, 10**6)
    sensed["controller"]["rate"] = 1000.0
    classes["sensors: zero noise, 2e7 samples"] = sensed
    return classes


def test_each_class_that_blew_up_is_refused_or_builds_in_little_memory(tmp_path):
    """Before: 2 GB to several hundred GB each (draws, rings, lists and noise made up
    front). Now each is refused with one ScenarioError or is built, its observer side
    stepped a few blocks, all six in one child whose peak RSS stays under 800 MB (an
    interpreter with the toolkit imported is about 320 MB)."""
    import json
    import os
    import subprocess
    import sys

    env = dict(os.environ, **{ENV_BUDGET: "2GiB"})
    proc = subprocess.run([sys.executable, "-c", _CLASSES_CHILD], input=json.dumps(_classes()),
                          capture_output=True, text=True, env=env, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    outcome, peak = report["outcome"], report["peak"] * 1024
    assert len(outcome) == 6 and all(
        v == "built" or v.startswith("refused") for v in outcome.values()
    )
    assert peak < 800 * 2**20, (peak, outcome)


# ------------------------------------------------------- the estimate against measured peaks

_RUNNER = r"""
import json, resource, subprocess, sys
child = (
    "import json, sys\n"
    "from toolkit.scenario import parse_scenario\n"
    "from toolkit.scenario.budget import estimate_memory\n"
    "from toolkit.sim.loop import run_once\n"
    "sc = parse_scenario(json.loads(sys.stdin.read()))\n"
    "run_once(sc)\n"
    "print(estimate_memory(sc).total)\n"
)
p = subprocess.run([sys.executable, "-c", child], input=sys.stdin.read(), capture_output=True,
                   text=True)
rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
print(json.dumps({"rc": p.returncode, "rss": rss, "out": p.stdout, "err": p.stderr[-1500:]}))
"""

FACTOR = 2
"""The measured peak RSS stays within FACTOR x the estimate + CONSTANT."""
CONSTANT = 700 * 2**20
"""An interpreter with the toolkit imported (and numba's first compilation) [bytes]."""


def _random_scenario(draw) -> dict:
    from hypothesis import strategies as st

    d = _data(draw(st.sampled_from([0.2, 0.5, 1.0])), draw(st.sampled_from([1, 5, 50])))
    kind = draw(st.sampled_from(["constant", "uniform"]))
    low = draw(st.sampled_from([0.01, 0.05, 0.3]))
    width = draw(st.sampled_from([0.0, 0.2, 2.0]))
    delay = low if kind == "constant" else {"kind": "uniform", "low": low, "high": low + width}
    loss = draw(st.sampled_from([None, {"kind": "bernoulli", "p": 0.3},
                                 {"kind": "gilbert", "p_gb": 0.3, "p_bg": 0.001}]))  # fmt: skip
    every = draw(st.sampled_from([1, 3, 10]))
    for e in d["graph"]["edges"]:
        e["delay"] = delay
        if loss is not None:
            e["loss"] = loss
        if every > 1:
            e["send_every"] = every
    entries = draw(st.integers(0, 3))
    if entries:
        period = draw(st.sampled_from([None, 0.004, 0.1]))
        span = period if period is not None else d["sim"]["horizon"]
        d["graph"]["schedule"] = [{"at": span * k / entries, "edges": d["graph"]["edges"]}
                                  for k in range(entries)]  # fmt: skip
        if period is not None:
            d["graph"]["schedule_period"] = period
    rate = draw(st.sampled_from([None, 1000.0, 200.0]))
    if rate is not None:
        d["controller"]["rate"] = rate
    std = draw(st.sampled_from([0.0, 1e-3]))
    if std:
        d["controller"]["sensor"] = {"q_std": std, "qd_std": 10 * std}
    d["observer"]["compensate"] = draw(st.sampled_from([False, True, "age"]))
    return d


@pytest.mark.slow
def test_the_measured_peak_stays_within_the_estimate():
    """Random small runs across jitter, loss, send rates, schedules, periods, sample rates
    and sensor noise, each in its own child: peak RSS <= FACTOR x estimate + CONSTANT."""
    import json
    import os
    import subprocess
    import sys

    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    @settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck))
    @given(st.composite(_random_scenario)())
    def check(d):
        env = dict(os.environ, **{ENV_BUDGET: "8GiB"})
        proc = subprocess.run([sys.executable, "-c", _RUNNER], input=json.dumps(d),
                              capture_output=True, text=True, env=env, timeout=900)  # fmt: skip
        got = json.loads(proc.stdout)
        assert got["rc"] == 0, got["err"]
        estimate = int(got["out"].split()[-1])
        assert got["rss"] <= FACTOR * estimate + CONSTANT, (got["rss"], estimate)

    check()
