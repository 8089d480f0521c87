"""The runner behind ``elteam bench`` on tiny teams: no variant may be fast and wrong.

No timing is asserted here; performance is what ``elteam bench`` measures.
"""

from __future__ import annotations

import json

import pytest

from toolkit import bench
from toolkit.bench.runner import run_team
from toolkit.cli import main
from toolkit.errors import ScenarioError

CHECKED = (bench.NAIVE, bench.TOOLKIT_ONCE, bench.MJ_PER_ARM, bench.MJ_COMPILED, bench.MJ_STAGES)


@pytest.fixture(scope="module")
def result() -> dict:
    """Both team kinds, N = 2, 0.05 s, 1 repeat."""
    options = bench.BenchOptions((2,), (2,), repeats=1, horizon=0.05, e2e=False, memory=False)
    return bench.run_bench(options, say=lambda _line: None)


def test_every_variant_matches_the_toolkit(result):
    assert result["checks"]
    for c in result["checks"]:
        assert c["value"] <= c["tolerance"], c
    for row in result["rows"]:
        if row["variant"] in CHECKED and row["walls"]:
            assert row["deviation"] is not None, row
            assert row["ok"], row


def test_naive_loop_is_the_toolkit_to_round_off(result):
    naive = [r for r in result["rows"] if r["variant"] == bench.NAIVE]
    assert {r["team"] for r in naive} == {"2-link", "ur5"}
    for r in naive:
        assert r["deviation"] <= 1e-9, r


def test_mujoco_rows_run_or_say_why(result):
    mj = [r for r in result["rows"] if r["variant"].startswith("mujoco")]
    assert len(mj) == 8  # four variants on each of the two teams
    if bench.mujoco_available():
        assert all(r["walls"] for r in mj)
        for team in result["teams"]:
            assert team["mujoco_model_error"] <= bench.MODEL_TOL
    else:
        assert all(not r["walls"] and "not installed" in r["note"] for r in mj)


def test_json_has_the_expected_keys(result, tmp_path):
    data = json.loads(bench.save_json(result, tmp_path / "bench.json").read_text())
    assert set(data) == {
        "meta", "rows", "teams", "checks", "targets", "end_to_end", "peak_memory", "notes"
    }  # fmt: skip
    assert {r["variant"] for r in data["rows"]} == set(bench.VARIANTS)
    row_keys = {
        "team", "n", "nv", "variant", "steps", "h", "walls", "wall_median", "totals",
        "total_first_run", "us_per_step", "real_time_factor", "deviation", "tolerance", "ok",
        "note",
    }  # fmt: skip
    for row in data["rows"]:
        assert set(row) == row_keys
    for t in data["targets"]:
        assert set(t) == {"target", "measured", "limit", "met"}
    assert data["meta"]["repeats"] == 1


def test_cli_writes_the_json(tmp_path, capsys):
    path = tmp_path / "b.json"
    code = main(["bench", "--quick", "--sizes", "2", "--horizon", "0.02", "--json", str(path)])
    assert code == 0
    assert "Targets:" in capsys.readouterr().out
    data = json.loads(path.read_text())
    assert [r["n"] for r in data["rows"]] == [2] * len(bench.VARIANTS)
    assert data["end_to_end"] is None


def test_one_team_with_an_extra_law_and_no_mujoco():
    """The split runner: rows made on the first repeat, filled on every repeat, noted once."""
    sc = bench.arm_team(2, 0.02)
    lines = []
    rows, info = run_team("2-link", sc, 2, 100, lines.append, False, ("algorithm1",))
    assert [r.variant for r in rows] == [*bench.VARIANTS, "toolkit, algorithm1"]
    assert lines == ["  arm2x2: repeat 1/2", "  arm2x2: repeat 2/2"]
    assert info["team"] == "2-link" and info["n"] == 2 and info["nv"] == 4
    assert "mujoco_model" not in info
    by = {r.variant: r for r in rows}
    toolkit = by[bench.TOOLKIT]
    assert len(toolkit.walls) == len(toolkit.totals) == 2
    assert toolkit.totals[0] > toolkit.walls[0]  # the first total includes build
    assert toolkit.deviation == 0.0 and toolkit.note.startswith(info["dynamics"])
    assert len(by[bench.FLOOR].walls) == 2
    naive = by[bench.NAIVE]
    assert naive.steps == 20 and naive.note == "20 steps" and len(naive.walls) == 2
    assert naive.tolerance == bench.NAIVE_TOL and naive.deviation <= 1e-9
    extra = by["toolkit, algorithm1"]
    assert len(extra.walls) == 2 and extra.note and extra.deviation is None
    once = by[bench.TOOLKIT_ONCE]  # the law held over each step: a sampling error only
    assert len(once.walls) == 2 and "controller.rate = 1/step" in once.note
    assert once.deviation <= bench.MUJOCO_TOL
    for v in (bench.MJ_PER_ARM, bench.MJ_COMPILED, bench.MJ_STAGES, bench.MJ_FLOOR):
        assert by[v].walls == [] and by[v].note == bench.MUJOCO_HINT


def test_parse_sizes():
    assert bench.parse_sizes("4,16") == (4, 16)
    assert bench.parse_sizes(" 4 , 64,") == (4, 64)
    assert bench.parse_sizes("") == ()
    for bad in ("4,x", "0", "-2", "2.5"):
        with pytest.raises(ScenarioError, match="--sizes: must be team sizes"):
            bench.parse_sizes(bad, "--sizes")


def test_an_extra_law_reuses_the_team(monkeypatch):
    """Extra laws share the bench team's assembly: one team per bench team, not per law."""
    import toolkit.sim.assemble as assembly

    built = []
    real = assembly.assemble_team
    monkeypatch.setattr(assembly, "assemble_team", lambda sc: built.append(sc.name) or real(sc))
    sc = bench.arm_team(2, 0.02)
    run_team("2-link", sc, 1, 100, lambda _: None, False, ("algorithm1", "pd"))
    assert built == [sc.name]


# ------------------------------------------------- extreme horizons: one-line errors (issue 25)


@pytest.mark.parametrize(
    ("horizon", "words"),
    [
        (1e12, "above the limit"),
        (1e308, "above the limit"),
        (float("inf"), "finite"),
        (1e-300, "at least one step"),
        (0.0, "> 0"),
        (0.0015, "whole number of steps"),
    ],
)
def test_a_horizon_no_scenario_would_take_is_refused(horizon, words):
    with pytest.raises(ScenarioError, match=words) as info:
        bench.BenchOptions((4,), (), horizon=horizon)
    assert info.value.field == "horizon (--horizon)"


def test_the_bench_step_is_every_teams_step_and_one_step_is_a_horizon():
    from toolkit.bench.runner import BENCH_STEP

    assert bench.arm_team(2).sim.step == BENCH_STEP
    assert bench.BenchOptions((4,), (), horizon=BENCH_STEP).horizon_of("2-link", 4) == BENCH_STEP
    assert bench.BenchOptions((4,), ()).horizon is None


def test_a_horizon_beyond_the_memory_budget_is_refused_before_anything_runs(monkeypatch):
    import toolkit.bench.runner as runner

    monkeypatch.setenv("ELTEAM_MEMORY_BUDGET", "1GiB")
    monkeypatch.setattr(runner, "_warm_up", lambda: pytest.fail("ran before the check"))
    options = bench.BenchOptions((4,), (), repeats=1, horizon=40_000.0, e2e=False, memory=False)
    with pytest.raises(ScenarioError, match=r"2-link x 4: .*memory budget") as info:
        bench.run_bench(options, say=lambda _line: None)
    assert info.value.field == "horizon (--horizon)" and "\n" not in str(info.value)
