"""Switching topologies ([[graph.schedule]], toolkit.control.switching)."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import numpy as np
import pytest

from toolkit.errors import ScenarioError
from toolkit.report import network_lines
from toolkit.scenario import parse_scenario
from toolkit.sim.loop import run_once

PAPER = [["leader", "f1"], ["leader", "f2"], ["f1", "f3"], ["f2", "f4"], ["f3", "f4"], ["f4", "f3"]]
CHAIN = [["leader", "f1"], ["f1", "f2"], ["f2", "f3"], ["f3", "f4"]]
# neither half reaches every follower; together they do
HALF_A = [["leader", "f1"], ["f1", "f3"], ["f2", "f4"]]
HALF_B = [["leader", "f2"], ["f2", "f4"], ["f3", "f1"]]


@pytest.fixture(scope="module")
def paper_data() -> dict:
    text = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")
    d = tomllib.loads(text)
    d["controller"]["law"] = "algorithm2"
    d["observer"] = {"compensate": True}
    return d


def scheduled(data, horizon, entries, period=None, every=10) -> dict:
    d = copy.deepcopy(data)
    d["sim"]["horizon"] = horizon
    d["sim"]["record_every"] = every
    d["graph"]["schedule"] = [{"at": at, "edges": e} for at, e in entries]
    if period is not None:
        d["graph"]["schedule_period"] = period
    return d


@pytest.mark.fallback
def test_the_graph_switches_and_the_estimates_stay_continuous(paper_data):
    d = scheduled(paper_data, 16.0, [(0.0, PAPER), (1.3, CHAIN)], period=2.6, every=1)
    sc = parse_scenario(d)
    assert parse_scenario(sc.to_dict()) == sc
    rec = run_once(sc)
    assert rec.meta.status == "complete"
    held = rec.meta.extra["switching"]
    assert held["every_interval"] and held["jointly"] and held["periodic"]
    eta = rec["eta"]
    steps = np.abs(np.diff(eta, axis=0)).max(axis=(1, 2))
    switch_rows = [1300, 2600, 3900]
    assert steps[[r - 1 for r in switch_rows]].max() < 10 * np.median(steps)  # no jump
    err = np.abs(eta[-1] - rec["v"][-1]).max()
    assert err < 1e-4  # every interval reaches everyone, delays compensated: eta -> v
    # the chain really is used: f2 hears f1, not the leader, from 1.3 s to 2.6 s
    plain = run_once(parse_scenario(scheduled(paper_data, 16.0, [(0.0, PAPER)], every=1)))
    assert np.abs(plain["eta"][2000] - eta[2000]).max() > 1e-6


def test_jointly_reachable_halves_are_accepted_and_reported(paper_data):
    d = scheduled(paper_data, 4.0, [(0.0, HALF_A), (1.0, HALF_B)], period=2.0)
    sc = parse_scenario(d)
    held = sc.switching.assumption()
    assert not held["every_interval"] and held["jointly"]
    assert held["per_interval"][0]["unreachable"] == ["f2", "f4"]
    text = " ".join(network_lines(sc))
    assert "held jointly over each period" in text and "f2, f4 unreached" in text
    rec = run_once(sc)
    assert rec.meta.status == "complete"


BAD = [
    ([(1.0, PAPER), (0.5, CHAIN)], None, "graph.schedule[1].at"),  # unsorted
    ([(1.0, PAPER), (1.0, CHAIN)], None, "graph.schedule[1].at"),  # overlapping
    ([(0.0, PAPER), (2.5, CHAIN)], 2.0, "graph.schedule[1].at"),  # beyond the period
    ([(0.0, HALF_A)], None, "graph.schedule"),  # never reaches f2, f4
    ([(0.0, [["leader", "ghost"]])], None, "graph.schedule"),
    ([(0.0, [])], None, "graph.schedule[0].edges"),
]


@pytest.mark.parametrize(
    ("entries", "period", "field"), BAD, ids=[b[2] + str(i) for i, b in enumerate(BAD)]
)
def test_bad_schedules_name_the_field(paper_data, entries, period, field):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(scheduled(paper_data, 4.0, entries, period))
    assert info.value.field == field and "\n" not in str(info.value), str(info.value)


def test_switch_steps_come_one_at_a_time_by_period_arithmetic():
    """A fast period over a long horizon: the first switches without building the rest."""
    import itertools

    from toolkit.control.graph import Edge
    from toolkit.control.switching import Switching

    base = (Edge("leader", "f1", 0.5),)
    sw = Switching(("f1",), base, (0.0, 0.0013), (base, base), period=0.0026)
    first = list(itertools.islice(sw.iter_switch_steps(1e-3, 10**12), 5))
    assert first == [(0, 1), (1, 2), (3, 1), (4, 2), (5, 1)]
    assert sw.switch_steps(1e-3, 6) == first
    late = Switching(("f1",), base, (0.0025,), (base,))  # before its entry: the base set
    assert late.switch_steps(1e-3, 10) == [(0, 0), (2, 1)]
    assert late.intervals(1.0) == list(late.iter_intervals(1.0)) == [(0.0, 0), (0.0025, 1)]
