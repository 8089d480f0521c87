"""toolkit.sweep.table: runs.csv written and read back, list columns, torn lines, resume."""

from __future__ import annotations

import csv
import math

import pytest

from toolkit.errors import ScenarioError
from toolkit.files import UnsafePathError
from toolkit.sweep.table import RunTable, read_table, resume_table, shape_of, table_columns

COLUMNS = ("run_id", "status", "fault_kind", "q0", "rms", "law")


def test_list_columns_get_one_real_column_per_element():
    assert table_columns(["a", "q", "b"], {"q": (2, 3)}) == [
        "a",
        *(f"q[{i}][{j}]" for i in (1, 2) for j in (1, 2, 3)),
        "b",
    ]
    assert shape_of([[1.0, 2.0], [3.0, 4.0]]) == (2,)
    assert shape_of([[[1, 2], [3, 4]]]) == (2, 2)
    assert shape_of([[1.0], [1.0, 2.0]]) == ()  # mixed shapes: no layout
    assert shape_of([1.0, 2.0]) == ()


def test_rows_read_back_as_written(tmp_path):
    path = tmp_path / "runs.csv"
    table = RunTable(path, COLUMNS, {"q0": (2,)})
    table.write(
        {"run_id": "0a", "status": "complete", "q0": [0.1, -0.2], "rms": 1e-3, "law": "sign"}
    )
    table.write({"run_id": "1b", "status": "fault", "fault_kind": "barrier", "q0": [1, 2, 3]})
    table.close()
    header = next(csv.reader(path.open()))
    assert header == ["run_id", "status", "fault_kind", "q0[1]", "q0[2]", "rms", "law"]
    rows = read_table(path)
    assert rows[0] == {
        "run_id": "0a",
        "status": "complete",
        "fault_kind": None,
        "q0": [0.1, -0.2],
        "rms": 1e-3,
        "law": "sign",
    }
    assert rows[1]["q0"] == [1, 2, 3]  # did not fit the layout: kept as JSON, read back whole
    assert rows[1]["rms"] is None and rows[1]["fault_kind"] == "barrier"


def test_non_finite_numbers_and_booleans_survive(tmp_path):
    path = tmp_path / "runs.csv"
    table = RunTable(path, ("run_id", "x", "flag"))
    table.write({"run_id": "r", "x": float("nan"), "flag": True})
    table.close()
    (row,) = read_table(path)
    assert math.isnan(row["x"]) and row["flag"] is True


def test_a_torn_last_line_is_ignored_then_cut_on_reopen(tmp_path):
    path = tmp_path / "runs.csv"
    table = RunTable(path, ("run_id", "status"))
    table.write({"run_id": "a", "status": "complete"})
    table.close()
    with path.open("a") as fh:
        fh.write("b,compl")  # a crash mid-row: no newline
    assert [r["run_id"] for r in read_table(path)] == ["a"]
    table = RunTable(path, ("run_id", "status"))  # reopening cuts the torn line
    table.write({"run_id": "c", "status": "complete"})
    table.close()
    assert path.read_text().splitlines() == ["run_id,status", "a,complete", "c,complete"]


def test_a_table_of_other_columns_is_refused(tmp_path):
    path = tmp_path / "runs.csv"
    RunTable(path, ("run_id", "status")).close()
    with pytest.raises(ScenarioError, match="other axes or metrics") as info:
        RunTable(path, ("run_id", "status", "extra"))
    assert info.value.value == ["run_id", "status"]


def test_resume_drops_crashes_malformed_rows_and_repeated_ids(tmp_path):
    path = tmp_path / "runs.csv"
    path.write_text(
        "run_id,status\n"
        "a,complete\n"
        "b,crash\n"
        "a,fault\n"  # a repeated id: the first row is kept
        "c,error,extra cell\n"
        "d,fault\n"
    )
    assert resume_table(path, ["run_id", "status"]) == {"a", "d"}
    assert path.read_text().splitlines() == ["run_id,status", "a,complete", "d,fault"]


def test_resume_of_a_missing_or_empty_table_is_empty(tmp_path):
    assert resume_table(tmp_path / "runs.csv", ["run_id", "status"]) == set()
    (tmp_path / "runs.csv").write_text("")
    assert resume_table(tmp_path / "runs.csv", ["run_id", "status"]) == set()


def test_a_symlinked_table_is_neither_read_nor_written(tmp_path):
    target = tmp_path / "precious.csv"
    target.write_text("run_id,status\nx,complete\n")
    link = tmp_path / "runs.csv"
    link.symlink_to(target)
    with pytest.raises(UnsafePathError):
        read_table(link)
    with pytest.raises(UnsafePathError):
        RunTable(link, ("run_id", "status"))
    assert target.read_text() == "run_id,status\nx,complete\n"


def test_resume_refuses_a_table_larger_than_a_sweep_can_write(tmp_path, monkeypatch):
    """A planted (sparse) giant runs.csv is refused before it is read."""
    from toolkit.errors import ScenarioError
    from toolkit.sweep import table as table_module

    path = tmp_path / "runs.csv"
    with open(path, "wb") as fh:
        fh.truncate(table_module.MAX_TABLE_BYTES + 1)
    with pytest.raises(ScenarioError, match="more than a sweep's table may be"):
        table_module.resume_table(path, ["run_id", "status"])
