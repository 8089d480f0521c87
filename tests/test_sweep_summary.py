"""Sweep summary: success rates and percentiles against hand-computed values, the
per-factor table (toolkit.sweep.summary)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit.sweep import SweepOptions, parse_sweep, read_table, run_sweep, summarize
from toolkit.sweep.summary import FactorTable

NAN = math.nan


def row(delay, status, fault_kind, rms, lead, **extra):
    return {"graph.delay": delay, "status": status, "fault_kind": fault_kind,
            "rms_z1_tail": rms, "leader_error_tail": lead, **extra}  # fmt: skip


ROWS = [
    row(0.0, "complete", None, 1.0, 2.0),
    row(0.0, "complete", None, 3.0, 4.0),
    row(0.0, "fault", "barrier", 100.0, 100.0),  # failed: left out of the percentiles
    row(0.5, "complete", None, 5.0, 6.0),
    row(0.5, "error", "ConstraintError", NAN, NAN),
    row(0.5, "complete", "saturation", 50.0, 50.0),  # complete, but a fault: failed
    row(0.5, "complete", None, NAN, 8.0),  # a NaN error is left out, the run still counts
]
"""Seven runs over two delays: four succeed (A, B, D, G), one barrier violation (C)."""


@pytest.fixture(scope="module")
def spec():
    return parse_sweep({"name": "hand", "set": {"sim.horizon": 2.0},
                        "grid": {"graph.delay": [0.0, 0.5]}})  # fmt: skip


def test_overall_and_per_value_statistics_match_a_hand_computation(spec):
    s = summarize(spec, ROWS)
    assert s.runs == 7 and s.success_rate == pytest.approx(4 / 7)
    assert s.tail_start == 1.0  # the steady window: half of the 2 s horizon
    (axis,) = s.axes
    assert axis.path == "graph.delay"
    zero, half = axis.rows
    # delay 0: successes A, B; RMS Z1 {1, 3}, leader error {2, 4}
    assert (zero["value"], zero["runs"]) == (0.0, 3)
    assert zero["success_rate"] == pytest.approx(2 / 3)
    assert zero["violation_rate"] == pytest.approx(1 / 3)
    assert zero["rms_z1_median"] == 2.0 and zero["rms_z1_p95"] == pytest.approx(1 + 0.95 * 2)
    assert zero["leader_error_median"] == 3.0
    assert zero["leader_error_p95"] == pytest.approx(2 + 0.95 * 2)
    # delay 0.5: successes D, G; RMS Z1 {5} (G's is NaN), leader error {6, 8}
    assert (half["value"], half["runs"], half["success_rate"]) == (0.5, 4, 0.5)
    assert half["violation_rate"] == 0.0
    assert half["rms_z1_median"] == half["rms_z1_p95"] == 5.0
    assert half["leader_error_median"] == 7.0
    assert half["leader_error_p95"] == pytest.approx(6 + 0.95 * 2)


def test_the_text_shows_the_overall_line_and_one_per_value(spec):
    text = summarize(spec, ROWS).text
    head, header, rule, overall, zero, half, *rest = text.splitlines()
    assert head.startswith("hand: 7 of 2 runs") and "t >= 1 s" in head
    assert header.split()[:4] == ["axis", "value", "runs", "success"]
    assert set(rule.replace(" ", "")) == {"-"}
    # overall: 4 of 7 succeed (57 %), 1 of 7 violates (14 %); medians RMS 3, leader 5
    assert overall.split() == ["(all)", "7", "57", "%", "14", "%", "3", "4.8", "5", "7.7"]
    assert zero.split() == ["graph.delay", "0.0", "3", "67", "%", "33", "%", "2", "2.9", "3", "3.9"]
    assert half.split()[:7] == ["graph.delay", "0.5", "4", "50", "%", "0", "%"]
    assert rest[0] == ""  # then the factor tables


def test_the_factor_table_has_the_median_per_law_and_delay(spec):
    s = summarize(spec, ROWS)
    assert [f.metric for f in s.factors] == ["leader_error_tail", "rms_z1_tail"]
    lead, rms = s.factors
    assert isinstance(lead, FactorTable)
    # law and compensation are not swept: the base scenario's (algorithm1, off)
    assert lead.header == ("law, compensation", "T = 0 s", "T = 0.5 s")
    assert lead.rows == (("algorithm1, off", "3", "7"),)
    assert rms.rows == (("algorithm1, off", "2", "5"),)
    assert "t >= 1 s" in lead.title and lead.text().splitlines()[0] == lead.title
    assert lead.text() in s.text


def test_factor_rows_per_swept_law_and_compensation():
    spec = parse_sweep(
        {"grid": {"controller.law": ["algorithm1", "sign"], "observer.compensate": [False, "age"]}}
    )
    rows = [
        {"controller.law": law, "observer.compensate": comp, "status": "complete",
         "fault_kind": None, "leader_error_tail": 0.001 * (k + 1), "rms_z1_tail": 0.5}
        for k, (law, comp) in enumerate([("sign", "age"), ("algorithm1", False), ("sign", False)])
    ]  # fmt: skip
    (lead, _rms) = summarize(spec, rows).factors
    assert lead.header == ("law, compensation", "all runs")  # no swept delay: one column
    assert lead.rows == (
        ("algorithm1, off", "0.002"),
        ("sign, age", "0.001"),
        ("sign, off", "0.003"),
    )


def test_a_summary_of_no_rows_has_no_rates(spec):
    s = summarize(spec, [])
    assert s.runs == 0 and math.isnan(s.success_rate) and s.factors == ()
    assert all(r["runs"] == 0 and math.isnan(r["success_rate"]) for r in s.axes[0].rows)
    assert "n/a" in s.text


def test_the_median_of_a_value_without_success_is_not_available(spec):
    failed = [row(0.0, "fault", "barrier", 1.0, 1.0), row(0.5, "complete", None, 2.0, 2.0)]
    s = summarize(spec, failed)
    zero = s.axes[0].rows[0]
    assert zero["success_rate"] == 0.0 and np.isnan(zero["leader_error_median"])
    assert s.factors[0].rows == (("algorithm1, off", "n/a", "2"),)


def test_list_values_are_real_columns_and_the_summary_has_the_factor_table(tmp_path):
    pd = pytest.importorskip("pandas")
    from toolkit.sweep import factor_table

    spec = parse_sweep(
        {
            "name": "cols",
            "base": "paper",
            "replicates": 1,
            "metrics": ["max_z1_transient", "leader_error_tail"],
            "set": {"sim.horizon": 2.0},
            "grid": {"controller.law": ["algorithm2"], "graph.delay": [0.0, 0.5]},
            "random": {"followers.*.q0": {"normal": 0.01}},
        }
    )
    assert spec.layout["max_z1_transient"] == (2,)
    assert spec.layout["followers.*.q0"] == (4, 2)
    result = run_sweep(spec, tmp_path, SweepOptions(workers=0))
    df = pd.read_csv(tmp_path / "runs.csv")
    assert {"max_z1_transient[1]", "max_z1_transient[2]", "followers.*.q0[4][2]"} <= set(df)
    assert df["max_z1_transient[2]"].dtype == float
    rows = read_table(tmp_path / "runs.csv")
    assert len(rows[0]["max_z1_transient"]) == 2
    assert np.asarray(rows[0]["followers.*.q0"]).shape == (4, 2)
    table = factor_table(spec, rows, "leader_error_tail")
    assert table.header == ("law, compensation", "T = 0 s", "T = 0.5 s")
    assert table.rows[0][0] == "algorithm2, off" and len(table.rows) == 1
    assert "T = 0.5 s" in result.summary.text
    assert "| law, compensation |" in (tmp_path / "summary.md").read_text()
