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
