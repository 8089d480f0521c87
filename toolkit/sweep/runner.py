"""Running a sweep: lock the folder, resume, feed the engine, write rows, summarise."""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from toolkit.errors import ScenarioError
from toolkit.files import FolderLock, make_dir, refuse_symlink, write_text
from toolkit.sweep.engines import Engine, InlineEngine, make_engine
from toolkit.sweep.plots import FIGURES, write_sweep_figures
from toolkit.sweep.spec import RunPlan, SweepSpec
from toolkit.sweep.summary import SUMMARY, SweepSummary, succeeded, summarize, write_summary
from toolkit.sweep.table import TABLE, RunTable, read_table, resume_table
from toolkit.sweep.worker import RunTask

MANIFEST = "sweep.json"
"""The sweep's manifest in its folder: name, base fingerprint, columns, the spec."""
RECORDS = "records"
"""Folder of the kept records (``--keep-records``) in a sweep folder."""


@dataclass(frozen=True)
class SweepOptions:
    """How :func:`run_sweep` runs a sweep: the engine, what it keeps, what it reports.

    Choose the engine with at most one of ``workers`` (a local process pool;
    ``0`` runs in this process; default: one worker per CPU), ``scheduler``
    (the address of a running Dask scheduler, e.g. ``"tls://10.0.0.5:8786"``,
    secured as docs/sweeps.md says; its workers need ``elteam`` installed and any
    URDF files at the same paths), ``dask_local`` (a loopback-only Dask cluster of
    that many workers, over TLS with per-cluster credentials, see
    :mod:`toolkit.sweep.cluster`), or ``executor`` (an existing
    ``concurrent.futures`` executor or Dask client, not closed by the sweep). The
    choice is checked when an engine is started, i.e. only if a run is left.

    Attributes:
        workers: Local pool size.
        scheduler: Dask scheduler address.
        dask_local: Workers of a loopback Dask cluster.
        executor: An existing executor or Dask client.
        keep_records: Save each run's full record as ``records/<run_id>.npz``
            (workers write it; on a remote cluster the folder must be shared).
        progress: Show a tqdm bar (runs done, failed, remaining, ETA).
        figures: Write the summary plots.
        log: Called with progress lines.
        on_row: Called with each row after it is written.
    """

    workers: int | None = None
    scheduler: str | None = None
    dask_local: int | None = None
    executor: Any = None
    keep_records: bool = False
    progress: bool = False
    figures: bool = True
    log: Callable[[str], None] | None = None
    on_row: Callable[[dict[str, Any]], None] | None = None


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        out_dir: Output folder.
        table: ``runs.csv``.
        total: Runs in the spec.
        skipped: Runs already in the table (resumed).
        done: Rows written by this call.
        failed: Of those, runs that faulted or raised.
        lost: Runs without a row (interrupted, or lost by the engine); a rerun redoes them.
        interrupted: True when Ctrl-C (or SIGTERM) stopped the sweep.
        elapsed: Wall time from the first submission to the last row [s].
        startup: Time to start the engine [s].
        engine: Description of the engine.
        summary: The summary over every run of the spec found in the table.
        files: Summary and figure files written.
    """

    out_dir: Path
    table: Path
    total: int
    skipped: int
    done: int
    failed: int
    lost: int
    interrupted: bool
    elapsed: float
    startup: float
    engine: str
    summary: SweepSummary | None
    files: tuple[Path, ...]


def run_sweep(
    spec: SweepSpec, out_dir: str | os.PathLike, options: SweepOptions | None = None
) -> SweepResult:
    """Run every run of ``spec`` not yet in ``out_dir/runs.csv``, then summarise.

    Args:
        spec: The sweep.
        out_dir: Output folder: ``runs.csv``, ``sweep.json``, ``summary.md``, figures
            and, with ``keep_records``, ``records/<run_id>.npz``.
        options: The engine and what to keep and report (default: a local pool of
            one worker per CPU, figures, no records, no progress bar).

    Raises:
        ScenarioError: for a bad engine choice or an output folder that holds
            another sweep.
        UnsafePathError: another sweep holds the output folder's lock, or one of
            its entries (``runs.csv``, ``records/``, ...) is a symbolic link.
    """
    out = make_dir(out_dir)
    for entry in (TABLE, MANIFEST, SUMMARY, RECORDS, FolderLock.NAME, *FIGURES):
        refuse_symlink(out / entry)
    with FolderLock(out, "sweep"):
        return _run_locked(spec, out, options or SweepOptions())


@dataclass
class _Tally:
    """What the run loop counted: rows written, failed runs, lost runs, Ctrl-C."""

    done: int = 0
    failed: int = 0
    lost: int = 0
    interrupted: bool = False


@dataclass
class _Loop:
    """What the run loop writes to and reports through."""

    table: RunTable
    records_dir: str | None
    done_ids: set[str]
    planned: int
    say: Callable[[str], None]
    on_row: Callable[[dict[str, Any]], None] | None
    tally: _Tally = dataclasses.field(default_factory=_Tally)
    bar: Any = None


def _run_locked(spec: SweepSpec, out: Path, options: SweepOptions) -> SweepResult:
    """:func:`run_sweep` once the output folder is checked and locked."""
    _check_manifest(spec, out)
    say = options.log or (lambda _line: None)
    table_path = out / TABLE
    done_ids = resume_table(table_path, spec.table_header)
    resumed = frozenset(done_ids)
    # counted, not planned: the plans are made one by one as the runs are submitted
    planned = max(0, spec.n_runs - len(done_ids))
    records_dir = str(make_dir(out / RECORDS).resolve()) if options.keep_records else None
    table = RunTable(table_path, spec.columns, spec.layout)
    loop = _Loop(table, records_dir, done_ids, planned, say, options.on_row)
    seen_ids: set[str] = set()
    all_planned = [False]
    t0 = time.perf_counter()
    engine = None
    todo = _plans(spec, done_ids, seen_ids, all_planned)
    first = next(todo, None)  # an engine is started only if a run is left
    todo = itertools.chain([first] if first is not None else [], todo)
    try:
        engine = _start_engine(options, say) if first is not None else InlineEngine()
        startup = time.perf_counter() - t0
        say(
            f"{spec.name}: {spec.n_runs} runs, {len(done_ids)} already done, {planned} to run "
            f"on {engine.name}"
        )
        if options.progress and first is not None:
            from tqdm import tqdm

            loop.bar = tqdm(total=planned, unit="run", desc=spec.name, dynamic_ncols=True)
            loop.bar.set_postfix(failed=0, left=planned)
        t_run = time.perf_counter()
        _feed(spec, engine, todo, loop)
        elapsed = time.perf_counter() - t_run
    finally:
        if loop.bar is not None:
            loop.bar.close()
        table.close()
        if engine is not None:
            engine.close()
    tally = loop.tally
    if tally.interrupted:
        say(f"interrupted: {tally.done} runs written; rerun the same command to resume")
    # the rows of this spec's runs (or, if it stopped early, the ones it got to), one per id
    ids = seen_ids if all_planned[0] else seen_ids | done_ids
    rows = _rows_of(table_path, ids)
    skipped = len(resumed & ids)
    summary = summarize(spec, rows)
    files = [write_summary(out, spec, summary)]
    if options.figures:
        files += write_sweep_figures(spec, rows, out)
    return SweepResult(
        out_dir=out,
        table=table_path,
        total=spec.n_runs,
        skipped=skipped,
        done=tally.done,
        failed=tally.failed,
        lost=tally.lost,
        interrupted=tally.interrupted,
        elapsed=elapsed,
        startup=startup,
        engine=engine.name,
        summary=summary,
        files=tuple(files),
    )


def _start_engine(options: SweepOptions, say: Callable[[str], None]) -> Engine:
    """The engine ``options`` choose (checked here: only when a run is left)."""
    o = options
    return make_engine(o.workers, o.scheduler, o.dask_local, o.executor, say=say)


def _plans(
    spec: SweepSpec, done_ids: set[str], seen_ids: set[str], all_planned: list[bool]
) -> Iterator[RunPlan]:
    """The runs not yet in the table, made one by one; every id seen goes into ``seen_ids``."""
    for p in spec.runs():
        seen_ids.add(p.run_id)
        if p.run_id not in done_ids:
            yield p
    all_planned[0] = True


def _feed(spec: SweepSpec, engine: Engine, todo: Iterator[RunPlan], loop: _Loop) -> None:
    """Keep the engine full until ``todo`` is empty; write each row as its run ends.

    Ctrl-C (or SIGTERM) stops the loop: the runs in flight are cancelled and
    counted as lost.
    """
    tally, bar, say = loop.tally, loop.bar, loop.say
    pending: dict[Any, RunPlan] = {}
    try:
        while True:
            while len(pending) < engine.capacity():
                plan = next(todo, None)
                if plan is None:
                    break
                task = RunTask(
                    plan.run_id, plan.data, spec.base_dir, spec.metrics, loop.records_dir
                )
                pending[engine.submit(task)] = plan
            if not pending:
                break
            for fut in engine.wait_any(list(pending)):
                plan = pending.pop(fut)
                try:
                    res = fut.result()
                except Exception as exc:  # the engine lost it (worker died, ...)
                    tally.lost += 1
                    say(f"run {plan.run_id} lost: {type(exc).__name__}: {exc}")
                    continue
                if res["status"] == "interrupted":
                    tally.lost += 1
                    if isinstance(engine, InlineEngine):
                        raise KeyboardInterrupt
                    continue
                row = {
                    "run_id": plan.run_id,
                    "replicate": plan.replicate,
                    "seed": spec.seed,
                    **dict(plan.values),
                    **res,
                }
                loop.table.write(row)
                loop.done_ids.add(plan.run_id)
                tally.done += 1
                tally.failed += not succeeded(res)
                if bar is not None:
                    left = loop.planned - tally.done - tally.lost
                    bar.set_postfix(failed=tally.failed, left=left, refresh=False)
                    bar.update(1)
                if loop.on_row is not None:
                    loop.on_row(row)
    except KeyboardInterrupt:
        tally.interrupted = True
        tally.lost += len(pending)
        engine.cancel(list(pending))


def _rows_of(table_path: Path, ids: set[str]) -> list[dict[str, Any]]:
    """The table's rows of the runs ``ids``, the first row of each id."""
    rows, kept = [], set()
    for r in read_table(table_path):
        if r.get("run_id") in ids and r["run_id"] not in kept:
            kept.add(r["run_id"])
            rows.append(r)
    return rows


def _check_manifest(spec: SweepSpec, out: Path) -> None:
    path = out / MANIFEST
    manifest = {
        "name": spec.name,
        "base_fingerprint": spec.fingerprint,
        "columns": list(spec.columns),
        "spec": dict(spec.raw),
    }
    if path.is_file():
        try:
            old = json.loads(path.read_text("utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError):
            old = {}
        if old.get("base_fingerprint") != spec.fingerprint:
            raise ScenarioError(
                "--out",
                f"{out} holds a sweep over another base scenario (or [set]); "
                "use another output folder",
                old.get("name"),
            )
    write_text(path, json.dumps(manifest, indent=2))
