"""Running a sweep: resume, faults as rows, the folder's lock and links, plans made as
runs are submitted (toolkit.sweep.runner)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_sweep import small

from toolkit.errors import ScenarioError
from toolkit.sweep import SweepOptions, parse_sweep, read_table, run_sweep

ROOT = Path(__file__).resolve().parents[1]


class Stop(Exception):
    pass


# ----------------------------------------------------------------------------- resume, faults


def test_interrupted_sweep_resumes_without_redoing_runs(tmp_path):
    spec = parse_sweep(small(horizon=0.1))
    seen: list[str] = []

    def stop_after_three(row):
        seen.append(row["run_id"])
        if len(seen) == 3:
            raise Stop

    with pytest.raises(Stop):
        run_sweep(spec, tmp_path, SweepOptions(workers=0, on_row=stop_after_three, figures=False))
    first = (tmp_path / "runs.csv").read_text().splitlines()
    assert [r["run_id"] for r in read_table(tmp_path / "runs.csv")] == seen
    with (tmp_path / "runs.csv").open("a") as fh:  # a crash mid-write leaves a torn line
        fh.write(f"{seen[0][:8]},0,7,0.5,algo")
    again: list[str] = []
    res = run_sweep(
        spec, tmp_path, SweepOptions(workers=0, on_row=lambda r: again.append(r["run_id"]))
    )
    assert (res.skipped, res.done) == (3, 5)
    assert set(again).isdisjoint(seen)
    rows = read_table(tmp_path / "runs.csv")
    assert sorted(r["run_id"] for r in rows) == sorted(p.run_id for p in spec.runs())
    assert (tmp_path / "runs.csv").read_text().splitlines()[:4] == first  # rows untouched
    # a third call has nothing to do
    assert run_sweep(spec, tmp_path, SweepOptions(workers=0, figures=False)).done == 0


def test_sigint_stops_the_cli_and_a_rerun_finishes(tmp_path):
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(
        'name = "sig"\nreplicates = 6\n[set]\n"sim.horizon" = 0.5\n'
        '[grid]\n"controller.law" = ["algorithm1", "algorithm2"]\n'
        '[random]\n"followers.*.q0" = { normal = 0.05 }\n'
    )
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "toolkit.cli", "sweep", str(spec_path), "--out", str(out)]
    proc = subprocess.Popen([*cmd, "--workers", "1", "--quiet", "--no-figures"], cwd=ROOT)
    deadline = time.monotonic() + 60
    while len(read_table(out / "runs.csv")) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 130
    done = (out / "runs.csv").read_text().splitlines()
    assert 3 <= len(done) < 13
    rc = subprocess.run([*cmd, "--workers", "0", "--quiet", "--no-figures"], cwd=ROOT).returncode
    assert rc == 0
    rows = read_table(out / "runs.csv")
    assert len(rows) == 12 and len({r["run_id"] for r in rows}) == 12
    assert (out / "runs.csv").read_text().splitlines()[: len(done)] == done


def test_faulting_runs_are_recorded_and_the_sweep_goes_on(tmp_path):
    spec = parse_sweep(
        {
            "set": {"sim.horizon": 0.3},
            # rate 20: the envelope shrinks under f4's Z1 (barrier fault);
            # amplitude 0: Z1(0) is outside the envelope (the run cannot start)
            "grid": {"constraint.*.rate": [0.8, 20.0], "constraint.*.amplitude": [15.0, 0.0]},
        }
    )
    res = run_sweep(spec, tmp_path, SweepOptions(workers=0))
    assert (res.done, res.failed, res.lost) == (4, 3, 0)
    rows = {(r["constraint.*.rate"], r["constraint.*.amplitude"]): r for r in res_rows(tmp_path)}
    assert rows[0.8, 15.0]["status"] == "complete"
    fault = rows[20.0, 15.0]
    assert (fault["status"], fault["fault_kind"], fault["barrier_violations"]) == (
        "fault",
        "barrier",
        1,
    )
    assert 0 < fault["fault_time"] < 0.3 and "barrier" in fault["fault_message"]
    assert rows[0.8, 0.0]["status"] == "error"
    assert rows[0.8, 0.0]["fault_kind"] == "ConstraintError"
    by_rate = {r["value"]: r for r in res.summary.axes[0].rows}
    assert by_rate[0.8]["success_rate"] == 0.5 and by_rate[20.0]["success_rate"] == 0.0
    assert by_rate[20.0]["violation_rate"] == 0.5


def res_rows(folder: Path) -> list[dict]:
    return read_table(folder / "runs.csv")


def test_other_sweep_in_the_same_folder_is_refused(tmp_path):
    run_sweep(
        parse_sweep(small(horizon=0.05, replicates=1)),
        tmp_path,
        SweepOptions(workers=0, figures=False),
    )
    with pytest.raises(ScenarioError, match="another base scenario"):
        run_sweep(parse_sweep(small(horizon=0.1)), tmp_path, SweepOptions(workers=0))


def test_keep_records_saves_one_record_per_run(tmp_path):
    from toolkit.records.record import Record

    spec = parse_sweep(small(horizon=0.05, replicates=1))
    run_sweep(spec, tmp_path, SweepOptions(workers=0, keep_records=True, figures=False))
    files = sorted((tmp_path / "records").glob("*.npz"))
    assert [f.stem for f in files] == sorted(p.run_id for p in spec.runs())
    assert Record.load(files[0]).meta.status == "complete"


# ----------------------------------------------------------------------------- shared folders


def _one_run(tmp_path: Path, **kw):
    return run_sweep(
        parse_sweep(small(horizon=0.05, replicates=1)),
        tmp_path,
        SweepOptions(workers=0, figures=False, **kw),
    )


@pytest.mark.parametrize("dangling", [False, True])
def test_a_symlinked_runs_csv_is_refused_and_its_target_untouched(dangling, tmp_path):
    from toolkit.files import UnsafePathError

    out = tmp_path / "out"
    out.mkdir()
    target = tmp_path / "precious.txt"
    if not dangling:
        target.write_text("precious line one\nprecious half line")
    (out / "runs.csv").symlink_to(target)
    with pytest.raises(UnsafePathError, match="symbolic link"):
        _one_run(out)
    if dangling:
        assert not target.exists()  # nothing was created through the link
    else:
        assert target.read_text() == "precious line one\nprecious half line"


@pytest.mark.parametrize("entry", ["records", "sweep.json", "summary.md"])
def test_other_symlinked_entries_are_refused(entry, tmp_path):
    from toolkit.files import UnsafePathError

    out = tmp_path / "out"
    out.mkdir()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / entry).symlink_to(elsewhere)
    with pytest.raises(UnsafePathError, match="symbolic link"):
        _one_run(out, keep_records=True)
    assert list(elsewhere.iterdir()) == []


def test_two_sweeps_cannot_write_into_one_folder_at_once(tmp_path):
    from toolkit.files import FolderLock, UnsafePathError

    with FolderLock(tmp_path, "sweep"), pytest.raises(UnsafePathError, match="another sweep"):
        _one_run(tmp_path)
    assert not (tmp_path / "runs.csv").exists()
    assert _one_run(tmp_path).done == 4  # the lock is gone with its holder


def test_two_sweep_processes_into_one_folder_run_each_run_once(tmp_path):
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(
        'name = "twice"\nreplicates = 3\n[set]\n"sim.horizon" = 0.2\n'
        '[grid]\n"controller.law" = ["algorithm1", "algorithm2"]\n'
    )
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "toolkit.cli", "sweep", str(spec_path), "--out", str(out)]
    cmd += ["--workers", "0", "--quiet", "--no-figures"]
    procs = [subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    codes = [p.wait(timeout=300) for p in procs]
    errors = [p.stderr.read() for p in procs]
    rows = read_table(out / "runs.csv")
    assert len(rows) == len({r["run_id"] for r in rows}) == 6
    # each process either ran the sweep or was turned away by the lock (or found it done)
    assert 0 in codes and all(c in (0, 2) for c in codes), errors
    assert all("another sweep" in e for c, e in zip(codes, errors, strict=True) if c == 2)


def test_duplicate_rows_are_dropped_on_resume(tmp_path):
    """A table written twice over (as two unlocked sweeps once did) is cleaned on resume."""
    _one_run(tmp_path)
    table = tmp_path / "runs.csv"
    lines = table.read_text().splitlines(keepends=True)
    table.write_text("".join(lines + lines[1:]))  # every run twice
    res = _one_run(tmp_path)
    assert (res.skipped, res.done) == (4, 0)
    assert res.summary.runs == 4 and res.summary.text.startswith("small: 4 of 4 runs")
    assert len(read_table(table)) == 4


# ----------------------------------------------------------------------------- spec limits


def test_plans_are_made_as_runs_are_submitted(tmp_path, monkeypatch):
    """The first run starts before the whole plan is expanded (count, not plan)."""
    import toolkit.sweep as sweep_module

    spec = parse_sweep(small(horizon=0.02, replicates=20_000, random={}))
    calls = [0]
    original = sweep_module.SweepSpec.runs

    def counting(self):
        for plan in original(self):
            calls[0] += 1
            yield plan

    monkeypatch.setattr(sweep_module.SweepSpec, "runs", counting)

    def stop(_row):
        raise Stop

    with pytest.raises(Stop):
        run_sweep(spec, tmp_path, SweepOptions(workers=0, figures=False, on_row=stop))
    assert calls[0] <= 2
