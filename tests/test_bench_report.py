"""The printout of ``elteam bench`` and its JSON file, on hand-made results."""

from __future__ import annotations

import json
import math

from toolkit.bench.report import (
    NOTES,
    format_end_to_end,
    format_report,
    format_table,
    format_targets,
    save_json,
)
from toolkit.bench.rows import FLOOR, NAIVE, TOOLKIT, Row


def rows() -> list[Row]:
    toolkit = Row("2-link", 4, 8, TOOLKIT, 2000, 1e-3, walls=[0.4], totals=[0.8], deviation=0.0)
    floor = Row("2-link", 4, 8, FLOOR, 2000, 1e-3, walls=[0.2])
    naive = Row("2-link", 4, 8, NAIVE, 500, 1e-3, walls=[5.0], deviation=2e-9, tolerance=1e-8)
    skipped = Row("2-link", 4, 8, "mujoco mj_step only", 2000, 1e-3, note="skipped: why")
    return [toolkit, floor, naive, skipped]


def cells(line: str) -> list[str]:
    return [c.strip() for c in line.replace("\\|", "/").strip("|").split("|")]


def test_table_shape_and_cells():
    lines = format_table(rows()).splitlines()
    assert len(lines) == 2 + 4
    head = cells(lines[0])
    assert len(head) == 12 and head[0] == "team" and head[-1] == "ok"
    assert lines[1] == "|" + "---|" * 12
    assert all(len(cells(line)) == 12 for line in lines[2:])
    toolkit, floor, naive, skipped = (cells(line) for line in lines[2:])
    assert toolkit[3:9] == ["toolkit", "2000", "0.400 (total 0.80)", "200.0", "5.00", "2.00"]
    assert floor[8] == "1.00" and floor[9] == "–" and floor[11] == ""
    assert naive[4] == "500" and naive[6] == "10000.0" and naive[8] == "100.00"
    assert naive[9:] == ["2.0e-09", "1e-08", "yes"]
    assert skipped[4:11] == ["–"] * 7 and skipped[11] == "skipped: why"


def test_table_without_a_floor_has_no_ratio():
    lines = format_table(rows()[:1]).splitlines()
    assert cells(lines[2])[8] == "–"


def test_targets_block():
    text = format_targets(
        [
            {"target": "a <= 1", "measured": 0.5, "limit": 1.0, "met": True},
            {"target": "b <= 1", "measured": 2.0, "limit": 1.0, "met": False},
            {"target": "c >= 10", "measured": math.nan, "limit": 10.0, "met": None},
        ]
    )
    assert text.splitlines() == [
        "- a <= 1: measured 0.50 -> met",
        "- b <= 1: measured 2.00 -> NOT MET",
        "- c >= 10: measured – -> not measured",
    ]


E2E = {
    "command": "elteam run",
    "total": 4.0,
    "phases": {"import": 1.0, "simulate": 3.0},
    "phase_sum": 4.0,
    "imports": [("numba", 0.5), ("scipy", 0.25)],
}


def test_end_to_end_block():
    lines = format_end_to_end(E2E).splitlines()
    assert lines[0].startswith("`elteam run`: **4.00 s** end to end")
    assert "add up to 4.00 s" in lines[0]
    assert lines[4:6] == ["| simulate | 3.00 | 75 % |", "| import | 1.00 | 25 % |"]
    assert lines[-1].endswith("numba 0.50 s, scipy 0.25 s")


def result(**extra) -> dict:
    return {
        "_rows": rows(),
        "teams": [
            {
                "team": "2-link",
                "n": 4,
                "mujoco_model": "ArmParameters",
                "mujoco_model_error": 1e-14,
                "mujoco_per_arm_vs_compiled": 5e-13,
            }
        ],
        "checks": [
            {"check": "good", "value": 1e-9, "tolerance": 1e-8, "ok": True},
            {"check": "bad", "value": 0.5, "tolerance": 0.1, "ok": False},
        ],
        "notes": list(NOTES),
        "targets": [],
        "end_to_end": None,
        "peak_memory": None,
        **extra,
    }


def test_report_sections():
    text = format_report(result())
    assert text.startswith(format_table(rows()))
    assert (
        "- 2-link x 4: MuJoCo model from ArmParameters, max relative |qacc - aba| 1.0e-14" in text
    )
    assert "Checks: 1 of 2 within tolerance\n  FAILED: bad: 5.00e-01 > 1e-01" in text
    assert "\nNotes:\n- Times are medians" in text
    assert "\nTargets:\n" in text
    assert "end to end" not in text and "Peak memory" not in text


def test_report_with_end_to_end_and_memory():
    memory = {
        "arms": 256,
        "horizon": 20.0,
        "record_every": 10,
        "peak_mib": 660.4,
        "rss_loop_mib": 600.0,
        "record_mib": 90.0,
        "loop_s": 30.0,
        "total_s": 40.0,
    }
    text = format_report(result(end_to_end=E2E, peak_memory=memory))
    assert format_end_to_end(E2E) in text
    assert text.splitlines()[-1].startswith(
        "Peak memory of a 256-arm × 20 s run (record_every = 10, subprocess, RUSAGE_CHILDREN): "
        "660 MiB max RSS; 600 MiB once built"
    )


def test_json_leaves_out_the_rows_objects(tmp_path):
    data = {"meta": {"repeats": 1}, "rows": [{"wall_median": math.nan}], "_rows": rows()}
    path = save_json(data, tmp_path / "b.json")
    text = path.read_text(encoding="utf-8")
    assert text.endswith("\n")
    back = json.loads(text)
    assert set(back) == {"meta", "rows"}
    assert math.isnan(back["rows"][0]["wall_median"])
