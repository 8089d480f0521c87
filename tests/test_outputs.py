"""The output helper process: the same files with or without it, errors raised as before."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pickle
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import shortened

from toolkit import outputs
from toolkit.outputs import OutputJobs, helper_wanted
from toolkit.records.record import Record
from toolkit.run import RunOptions, run_scenario


def _two_laws(paper, horizon: float = 1.0):
    sc = shortened(paper, horizon, record_every=10)
    return dataclasses.replace(
        sc, controller=dataclasses.replace(sc.controller, laws=("algorithm1", "sign"))
    )


def _digests(folder: Path, suffix: str) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob(f"*{suffix}"))
    }


def test_helper_and_main_process_write_the_same_files(paper, tmp_path):
    sc = _two_laws(paper)
    with_helper = run_scenario(sc, RunOptions(tmp_path / "a", replay=True, helper=True))
    alone = run_scenario(sc, RunOptions(tmp_path / "b", replay=True, helper=False))
    assert [r.label for r in with_helper.runs] == ["paper_algorithm1", "paper_sign"]
    assert [[p.relative_to(tmp_path / "a") for p in r.files] for r in with_helper.runs] == [
        [p.relative_to(tmp_path / "b") for p in r.files] for r in alone.runs
    ]
    first = with_helper.runs[0].files
    assert first[0].suffix == ".npz" and first[-1].name == "replay.html"
    assert [p.stem for p in first[1:-1]] == [
        "tracking",
        "z1",
        "z2",
        "torques",
        "weights",
        "observer",
    ]
    assert [p.name for p in with_helper.comparison] == ["compare.png"]
    # figures are drawn from the record alone: byte for byte the same in either process
    assert _digests(tmp_path / "a", ".png") == _digests(tmp_path / "b", ".png")
    for a, b in zip(with_helper.runs, alone.runs, strict=True):
        ra, rb = Record.load(a.record_path), Record.load(b.record_path)
        for name in ra.signals:
            assert np.array_equal(ra[name], rb[name]), name
    assert (tmp_path / "a" / "report.md").read_text().count("![") == (
        tmp_path / "b" / "report.md"
    ).read_text().count("![")


def _failing_figures(record, folder, fmt, thresholds):
    raise RuntimeError("boom from a figure job")


def test_a_job_that_fails_in_the_helper_is_run_again_here_and_raises(tmp_path, monkeypatch):
    jobs = OutputJobs(helper=True)
    try:
        # the helper runs the real job functions; here the main process's copy fails,
        # so the error can only come from the rerun in this process
        monkeypatch.setitem(outputs.JOBS, "figures", _failing_figures)
        jobs.add(("run", "figures"), {"not": "a record"}, tmp_path, "png", ())
        deadline = time.monotonic() + 120
        while not any(j.local_only for j in list(jobs._queue)):  # the helper failed it
            assert time.monotonic() < deadline, "the helper did not take the job"
            time.sleep(0.05)
        with pytest.raises(RuntimeError, match="boom from a figure job"):
            jobs.work()
    finally:
        jobs.close()
    assert jobs._proc is None or jobs._proc.proc.poll() is not None  # the helper has exited


def test_without_a_helper_every_job_runs_here(tmp_path):
    calls = []
    jobs = OutputJobs(helper=False)
    outputs.JOBS["_probe"] = lambda path: calls.append(path) or [path]
    try:
        jobs.add(("r", "_probe"), tmp_path / "x")
        jobs.work()
    finally:
        del outputs.JOBS["_probe"]
        jobs.close()
    assert calls == [tmp_path / "x"]
    assert [(j.key, j.where, j.result) for j in jobs.finished()] == [
        (("r", "_probe"), "main", [tmp_path / "x"])
    ]


class _HelperThatNeverStarts:
    """Stands in for the helper process: it never reports ready."""

    class proc:  # noqa: N801  (mimics subprocess.Popen)
        @staticmethod
        def poll():
            return None

    def ready(self):
        return False

    def close(self, wait):
        pass


def test_queued_jobs_are_dropped_after_a_signal_and_left_to_main_without_helper(
    tmp_path, monkeypatch
):
    monkeypatch.setattr(outputs, "_Helper", _HelperThatNeverStarts)
    jobs = OutputJobs(helper=True)
    jobs.add(("r", "figures"), None, tmp_path, "png", ())  # queued for the helper
    jobs.work(stopped=lambda: True)  # a signal came: not started, so dropped
    jobs.close()
    assert jobs.finished() == []

    calls = []
    monkeypatch.setitem(outputs.JOBS, "_probe", lambda x: calls.append(x) or [])
    jobs = OutputJobs(helper=True)
    jobs.add(("r", "_probe"), 1)
    jobs.add(("r", "_probe"), 2)
    jobs.work()  # the helper never came: this process runs them, in order
    jobs.close()
    assert calls == [1, 2]


def test_helper_is_chosen_by_env_and_by_a_free_core(monkeypatch):
    monkeypatch.setenv("ELTEAM_HELPER", "0")
    assert helper_wanted() is False
    monkeypatch.setenv("ELTEAM_HELPER", "1")
    assert helper_wanted() is True
    monkeypatch.delenv("ELTEAM_HELPER")
    import toolkit.outputs

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(toolkit.outputs, "idle_cores", lambda: 0.9)
    monkeypatch.setattr(os, "getloadavg", lambda: (1.8, 0.0, 0.0))
    assert helper_wanted() is True  # a core idle now, whatever the lagging load average
    monkeypatch.setattr(toolkit.outputs, "idle_cores", lambda: 0.3)
    monkeypatch.setattr(os, "getloadavg", lambda: (0.3, 0.0, 0.0))
    assert helper_wanted() is False  # busy now
    monkeypatch.setattr(toolkit.outputs, "idle_cores", lambda: None)  # no /proc/stat
    assert helper_wanted() is True  # two cores, one free
    monkeypatch.setattr(os, "getloadavg", lambda: (1.5, 0.0, 0.0))
    assert helper_wanted() is False  # both busy: a helper would only cost CPU
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)
    monkeypatch.setattr(os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    assert helper_wanted() is False  # one core


def test_idle_cores_sees_a_busy_core(monkeypatch):
    import threading

    from toolkit.outputs import idle_cores

    idle = idle_cores(0.2)
    if idle is None:
        pytest.skip("no /proc/stat here")
    cores = os.cpu_count() or 1
    assert 0.0 <= idle <= cores + 1e-9
    done = threading.Event()

    def spin() -> None:
        while not done.is_set():
            pass

    worker = threading.Thread(target=spin)
    worker.start()
    try:
        busy = idle_cores(0.2)
    finally:
        done.set()
        worker.join()
    assert busy <= cores - 0.5  # the spinning thread holds most of one core


def test_records_reach_the_helper_as_their_results_file(paper, tmp_path):
    import pickle

    from toolkit.sim.loop import run_once

    rec = run_once(shortened(paper, 0.2).with_run(law="algorithm1"))
    path = rec.save(tmp_path / "r.npz")
    ref = outputs.sendable(rec, path)
    sent = pickle.loads(pickle.dumps(ref))
    assert sent.record is None and sent.path == path
    assert len(pickle.dumps(ref)) < 1000  # the path, not 0.2 s of signals
    there = outputs.figures_job(sent, tmp_path / "there", "png", ())
    path.unlink()  # the main process draws from the record it holds
    here = outputs.figures_job(ref, tmp_path / "here", "png", ())
    assert [p.stem for p in there][:2] == ["tracking", "z1"]
    assert [p.read_bytes() for p in here] == [p.read_bytes() for p in there]


def test_the_helper_answers_from_a_folder_with_a_planted_struct_py(tmp_path, monkeypatch):
    """Started with ``-P``: the helper imports no module of the working folder."""
    from test_interpreter import plant

    markers = plant(tmp_path)
    monkeypatch.chdir(tmp_path)
    jobs = OutputJobs(helper=True)
    try:
        jobs.add(("run", "figures"), {"not": "a record"}, tmp_path, "png", ())
        deadline = time.monotonic() + 120
        while not any(j.local_only for j in list(jobs._queue)):  # the helper answered
            assert time.monotonic() < deadline, "the helper did not take the job"
            time.sleep(0.05)
        jobs.cancel()
    finally:
        jobs.close()
    assert not list(markers.iterdir())


def test_the_parts_of_a_key_are_reported_once_merged_in_part_order(monkeypatch):
    monkeypatch.setitem(outputs.JOBS, "_probe", lambda name: [Path(name)])
    jobs = OutputJobs(helper=False)
    jobs.add(("run", "_probe"), "b.png", part=(2, 3))
    jobs.add(("run", "_probe"), "a.png", part=(1, 3))
    jobs.add(("other", "_probe"), "x.png")
    assert [(j.key, j.result) for j in jobs.finished()] == [(("other", "_probe"), [Path("x.png")])]
    jobs.add(("run", "_probe"), "c.png", part=(3, 3))
    (whole,) = jobs.finished()
    assert whole.key == ("run", "_probe") and whole.where == "main"
    assert whole.result == [Path("a.png"), Path("b.png"), Path("c.png")]
    assert whole.seconds == pytest.approx(sum(j.seconds for j in jobs.done[:2] + jobs.done[3:]))
    assert jobs.results() == {
        ("run", "_probe"): [Path("a.png"), Path("b.png"), Path("c.png")],
        ("other", "_probe"): [Path("x.png")],
    }


def test_drawing_a_saved_records_figures_imports_no_numba_scipy_or_pinocchio(paper, tmp_path):
    """What the helper runs: it starts in a second and never pays for the simulator's imports."""
    import subprocess

    from toolkit.claims import PAPER_THRESHOLDS
    from toolkit.interpreter import python_command, toolkit_path_code
    from toolkit.sim.loop import run_once

    rec = run_once(shortened(paper, 0.2).with_run(law="algorithm2"))
    path = rec.save(tmp_path / "r.npz")
    sent = pickle.dumps(("figures", (outputs.sendable(rec, path), tmp_path, "png",
                                     PAPER_THRESHOLDS, None)))  # fmt: skip
    (tmp_path / "job.pkl").write_bytes(sent)
    code = toolkit_path_code() + (
        "import pickle, sys, toolkit.outputs as o\n"
        f"name, args = pickle.loads(open({str(tmp_path / 'job.pkl')!r}, 'rb').read())\n"
        "print(len(o.JOBS[name](*args)))\n"
        "heavy = ('numba', 'scipy', 'pinocchio', 'yourdfpy')\n"
        "print(sorted(m for m in heavy if m in sys.modules))\n"
    )
    out = subprocess.run(python_command("-c", code), capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[:2] == ["6", "[]"], out.stderr
