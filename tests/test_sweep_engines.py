"""Execution engines of a sweep: one table whatever runs it, and the engine choice checked
(toolkit.sweep.engines)."""

from __future__ import annotations

import csv
import multiprocessing
import os
import sys
from pathlib import Path

import pytest
from test_sweep import small

from toolkit.errors import ScenarioError
from toolkit.sweep import SweepOptions, default_workers, parse_sweep, read_table, run_sweep
from toolkit.sweep.engines import process_pool

TIMES = ("wall_time", "worker_time")


def raw_rows(folder: Path) -> list[dict[str, str]]:
    """Rows as the CSV cells (NaN-safe to compare), timing columns dropped, sorted by id."""
    with (folder / "runs.csv").open(newline="") as fh:
        rows = [{k: v for k, v in r.items() if k not in TIMES} for r in csv.DictReader(fh)]
    return sorted(rows, key=lambda r: r["run_id"])


def test_process_pool_and_dask_give_identical_tables(tmp_path):
    spec = parse_sweep(small())
    pool = run_sweep(spec, tmp_path / "pool", SweepOptions(workers=2, figures=False))
    dask = run_sweep(spec, tmp_path / "dask", SweepOptions(dask_local=2, figures=False))
    assert (pool.done, pool.failed, dask.done, dask.failed) == (8, 0, 8, 0)
    assert dask.engine.startswith("dask tls://127.0.0.1:")
    a, b = raw_rows(tmp_path / "pool"), raw_rows(tmp_path / "dask")
    assert len(a) == 8 and a == b
    assert {r["status"] for r in a} == {"complete"}


@pytest.mark.parametrize(
    ("choice", "field"),
    [
        ({"workers": 1, "dask_local": 1}, "engine"),
        ({"workers": 0, "scheduler": "tls://127.0.0.1:1"}, "engine"),
        ({"workers": -1}, "--workers"),
        ({"dask_local": 0}, "--dask-local"),
    ],
)
def test_a_bad_engine_choice_is_refused_naming_it(tmp_path, choice, field):
    spec = parse_sweep(small(horizon=0.05, replicates=1))
    with pytest.raises(ScenarioError) as err:
        run_sweep(spec, tmp_path, SweepOptions(figures=False, **choice))
    assert err.value.field == field
    assert read_table(tmp_path / "runs.csv") == []  # nothing ran


def test_a_sweep_with_nothing_left_starts_no_engine(tmp_path):
    spec = parse_sweep(small(horizon=0.05, replicates=1))
    assert run_sweep(spec, tmp_path, SweepOptions(workers=0, figures=False)).done == 4
    # an impossible choice is never looked at: every run is in the table already
    again = run_sweep(spec, tmp_path, SweepOptions(workers=-1, figures=False))
    assert (again.done, again.skipped, again.engine) == (0, 4, "inline")


def test_the_default_pool_has_one_worker_per_usable_cpu():
    assert default_workers() == len(os.sched_getaffinity(0))


def _safe_path() -> int:
    return sys.flags.safe_path


def test_pool_workers_start_without_the_working_folder_on_their_path(monkeypatch):
    """The forkserver and resource tracker start with ``PYTHONSAFEPATH=1``; the variable
    is not left behind in this process."""
    monkeypatch.delenv("PYTHONSAFEPATH", raising=False)
    pool = process_pool(1)
    try:
        assert pool.submit(_safe_path).result(timeout=120) == 1
    finally:
        pool.shutdown()
    if "forkserver" in multiprocessing.get_all_start_methods():
        assert "PYTHONSAFEPATH" not in os.environ
