"""Rows of the benchmark table, the checks and the targets, on hand-made rows."""

from __future__ import annotations

import math

import pytest

from toolkit.bench.rows import (
    FLOOR,
    MJ_COMPILED,
    MJ_STAGES,
    MODEL_TOL,
    NAIVE,
    NAIVE_TOL,
    NATIVE_FLOOR,
    ONCE_TOL,
    TOOLKIT,
    TOOLKIT_ONCE,
    Row,
    checks,
    law_variant,
    ratio,
    row_dict,
    targets,
)


def row(variant: str, us: float | None, team: str = "2-link", n: int = 4, **kw) -> Row:
    """A row of 1000 steps at h = 1 ms whose median is ``us`` µs per step."""
    r = Row(team, n, 2 * n, variant, 1000, 1e-3, **kw)
    if us is not None:
        r.walls = [us * 1e-3 * 2, us * 1e-3, us * 1e-3 * 0.5]  # median: us * 1e-3 s
    return r


def test_row_medians_and_rates():
    r = row(TOOLKIT, 200.0)
    assert r.wall == pytest.approx(0.2)
    assert r.us_per_step == pytest.approx(200.0)
    assert r.rtf == pytest.approx(5.0)
    empty = row(FLOOR, None)
    assert math.isnan(empty.wall) and math.isnan(empty.us_per_step) and math.isnan(empty.rtf)


def test_row_ok_only_when_checked():
    assert row(NAIVE, 1.0).ok is None
    assert row(NAIVE, 1.0, deviation=1e-9, tolerance=1e-8).ok is True
    assert row(NAIVE, 1.0, deviation=1e-7, tolerance=1e-8).ok is False
    assert row(NAIVE, 1.0, deviation=1e-9).ok is None


def test_row_dict_has_the_file_fields():
    d = row_dict(row(TOOLKIT, 100.0, totals=[0.5, 0.4]))
    assert d["wall_median"] == pytest.approx(0.1) and d["total_first_run"] == 0.5
    assert d["us_per_step"] == pytest.approx(100.0) and d["ok"] is None
    d = row_dict(row(FLOOR, None))
    assert d["wall_median"] is None and d["us_per_step"] is None and d["total_first_run"] is None


def test_checks_cover_rows_and_mujoco_teams():
    rows = [
        row(NAIVE, 1.0, deviation=1e-10, tolerance=NAIVE_TOL),
        row(MJ_COMPILED, 1.0, deviation=0.5, tolerance=0.1),
        row(TOOLKIT, 1.0, deviation=0.0),
    ]
    teams = [
        {
            "team": "2-link",
            "n": 4,
            "mujoco_model_error": 1e-14,
            "mujoco_per_arm_vs_compiled": 1e-7,
            "mujoco_once_vs_toolkit_once": 1e-9,
        },
        {"team": "ur5", "n": 4},
    ]
    out = checks(rows, teams)
    assert [c["check"] for c in out] == [
        "2-link x 4: naive loop final q vs toolkit",
        "2-link x 4: mujoco + compiled law, once per step final q vs toolkit",
        "2-link x 4: MuJoCo qacc vs pinocchio aba (relative)",
        "2-link x 4: MuJoCo law per arm vs compiled law final q",
        "2-link x 4: mujoco + compiled law, once per step vs toolkit, once per step final q",
    ]
    assert [c["ok"] for c in out] == [True, False, True, False, True]
    assert [c["tolerance"] for c in out] == [NAIVE_TOL, 0.1, MODEL_TOL, NAIVE_TOL, ONCE_TOL]


def test_targets_are_ratios_of_the_same_run():
    rows = [
        row(TOOLKIT, 100.0),
        row(FLOOR, 200.0),
        row(NATIVE_FLOOR, 50.0),
        row(MJ_STAGES, None),
        row(TOOLKIT_ONCE, 40.0),
        row(MJ_COMPILED, 50.0),
        row(TOOLKIT, 10.0, n=16),
        row(NAIVE, 150.0, n=16),
    ]
    out = {t["target"]: t for t in targets(rows)}
    assert set(next(iter(out.values()))) == {"target", "measured", "limit", "met"}
    t = out["2-link x 4: toolkit / aba floor <= 1.0"]
    assert t["measured"] == pytest.approx(0.5) and t["met"] is True
    t = out["2-link x 4: toolkit / native aba floor <= 1.25"]
    assert t["measured"] == pytest.approx(2.0) and t["met"] is False
    assert out["2-link x 4: toolkit / mujoco rk4 + compiled law, every stage < 1"]["met"] is None
    t = out["2-link x 4: toolkit, once per step / mujoco + compiled law, once per step < 1"]
    assert t["measured"] == pytest.approx(0.8) and t["met"] is True
    t = out["2-link x 16: naive loop / toolkit >= 10"]
    assert t["measured"] == pytest.approx(15.0) and t["met"] is True
    assert out["2-link x 256: naive loop / toolkit >= 10"]["met"] is None
    # one native-floor and one MuJoCo target per team size, the 2-link ones first
    assert [k for k in out if "native" in k] == [
        "2-link x 4: toolkit / native aba floor <= 1.25",
        "2-link x 16: toolkit / native aba floor <= 1.25",
    ]


def test_ratio_and_law_variant():
    assert ratio(3.0, 2.0) == 1.5
    assert math.isnan(ratio(1.0, 0.0)) and math.isnan(ratio(math.nan, 1.0))
    assert law_variant("pd") == "toolkit, pd"
