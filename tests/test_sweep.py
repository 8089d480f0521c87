"""Sweeps: expansion, engines (process pool and loopback Dask), resume, faults, summary."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from toolkit.cli import main
from toolkit.errors import ScenarioError
from toolkit.sweep import (
    RunTask,
    load_sweep,
    local_dask_cluster,
    parse_sweep,
    read_table,
    run_sweep,
    run_task,
    scale_urdf_masses,
)

ROOT = Path(__file__).resolve().parents[1]
TIMES = ("wall_time", "worker_time")


def small(horizon: float = 0.3, **extra) -> dict:
    """8 runs: 2 delays x 2 laws x 2 replicates of initial-state noise."""
    spec = {
        "name": "small",
        "base": "paper",
        "seed": 7,
        "replicates": 2,
        "set": {"sim.horizon": horizon},
        "grid": {"graph.delay": [0.0, 0.5], "controller.law": ["algorithm1", "algorithm2"]},
        "random": {"followers.*.q0": {"normal": 0.05}},
    }
    spec.update(extra)
    return spec


def raw_rows(folder: Path) -> list[dict[str, str]]:
    """Rows as the CSV cells (NaN-safe to compare), timing columns dropped, sorted by id."""
    with (folder / "runs.csv").open(newline="") as fh:
        rows = [{k: v for k, v in r.items() if k not in TIMES} for r in csv.DictReader(fh)]
    return sorted(rows, key=lambda r: r["run_id"])


# ----------------------------------------------------------------------------- expansion


def test_expansion_is_deterministic_with_common_random_numbers():
    a, b = parse_sweep(small()), parse_sweep(small())
    runs_a, runs_b = list(a.runs()), list(b.runs())
    assert a.n_runs == len(runs_a) == 8
    assert [r.run_id for r in runs_a] == [r.run_id for r in runs_b]
    assert len({r.run_id for r in runs_a}) == 8
    q0 = [np.array([f["q0"] for f in r.data["followers"]]) for r in runs_a]
    # replicate-major: the 4 grid points of a replicate share its draws, replicates differ
    assert all(np.array_equal(q0[0], q) for q in q0[1:4])
    assert not np.allclose(q0[0], q0[4])
    paper_q0 = np.array([f["q0"] for f in a.base["followers"]])
    assert 0 < np.abs(q0[0] - paper_q0).max() < 0.3
    # another seed gives other draws and other ids
    c = parse_sweep(small(seed=8))
    assert {r.run_id for r in c.runs()}.isdisjoint(r.run_id for r in runs_a)


def test_special_paths_delay_topology_and_follower_names():
    spec = parse_sweep(
        {
            "set": {"followers.f3.qd0": [0.1, 0.0], "controller.gains.*.k1": 12.0},
            "grid": {"graph.topology": ["paper", "chain"], "graph.delay": [0.2]},
            "topologies": {
                "paper": [["leader", "f1"], ["leader", "f2"], ["f1", "f3"], ["f2", "f4"]],
                "chain": [["leader", "f1"], ["f1", "f2"], ["f2", "f3"], ["f3", "f4", 0.7]],
            },
        }
    )
    runs = list(spec.runs())
    assert spec.base["followers"][2]["qd0"] == [0.1, 0.0]
    assert {g["k1"] for g in spec.base["controller"]["gains"].values()} == {12.0}
    chain = runs[1].data["graph"]["edges"]
    assert [(e["from"], e["to"]) for e in chain][-1] == ("f3", "f4")
    assert {e["delay"] for e in chain} == {0.2}  # the swept delay applies to every edge


@pytest.mark.parametrize(
    ("spec", "field"),
    [
        ({"grid": {"sim.nonexistent": [1.0]}}, 'grid."sim.nonexistent"'),
        ({"grid": {"graph.delay": [0.0, 0.0005]}}, 'grid."graph.delay"[1]: graph.edges[0].delay'),
        ({"grid": {"controller.law": ["algorithm9"]}}, 'grid."controller.law"[0]: controller.law'),
        ({"random": {"sim.disturbance": {"gauss": 1}}}, 'random."sim.disturbance"'),
        ({"random": {"controller.law": {"normal": 0.1}}}, 'random."controller.law"'),
        ({"metrics": ["rms_z9"]}, "metrics[0]"),
        ({"grid": {"followers.*.mass_scale": [1.0, -2.0]}}, "followers[0].mass_scale"),
        ({"grid": {"graph.topology": ["ring"]}}, 'grid."graph.topology"[0]'),
        ({"seed": -1}, "seed"),
        ({"griid": {}}, "griid"),
    ],
)
def test_bad_spec_fields_are_named(spec, field):
    with pytest.raises(ScenarioError) as err:
        parse_sweep(spec)
    assert field in err.value.field


def test_mass_scale_scales_every_inertial():
    from toolkit.urdf_gen import TABLE2, arm_urdf_text

    text = arm_urdf_text(TABLE2[0])
    scaled = scale_urdf_masses(text, 2.0)
    from toolkit.plant.robot import load_robot

    a, b = load_robot(text), load_robot(scaled)
    for ia, ib in zip(a.model.inertias[1:], b.model.inertias[1:], strict=True):
        assert ib.mass == pytest.approx(2 * ia.mass)
        assert np.allclose(ib.inertia, 2 * ia.inertia)
        assert np.allclose(ib.lever, ia.lever)


def test_mass_scale_is_model_mismatch_in_the_plant(tmp_path):
    spec = parse_sweep(
        {
            "set": {"sim.horizon": 0.2},
            "grid": {"followers.f1.mass_scale": [1.0, 1.5]},
            "metrics": ["rms_leader_error_tail"],
        }
    )
    rows = [run_task(RunTask(p.run_id, p.data, spec.base_dir, spec.metrics)) for p in spec.runs()]
    assert [r["status"] for r in rows] == ["complete", "complete"]
    assert rows[0]["rms_leader_error_tail"] != rows[1]["rms_leader_error_tail"]


# ----------------------------------------------------------------------------- engines


def test_local_dask_cluster_binds_loopback_only():
    cluster = local_dask_cluster(1)
    try:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        workers = cluster.scheduler_info["workers"]
        assert workers and all(w.startswith("tcp://127.0.0.1:") for w in workers)
        assert cluster.dashboard_link is None or "127.0.0.1" in str(cluster.dashboard_link)
    finally:
        cluster.close()


def test_process_pool_and_dask_give_identical_tables(tmp_path):
    spec = parse_sweep(small())
    pool = run_sweep(spec, tmp_path / "pool", workers=2, figures=False)
    dask = run_sweep(spec, tmp_path / "dask", dask_local=2, figures=False)
    assert (pool.done, pool.failed, dask.done, dask.failed) == (8, 0, 8, 0)
    assert dask.engine.startswith("dask tcp://127.0.0.1:")
    a, b = raw_rows(tmp_path / "pool"), raw_rows(tmp_path / "dask")
    assert len(a) == 8 and a == b
    assert {r["status"] for r in a} == {"complete"}


# ----------------------------------------------------------------------------- resume, faults


class Stop(Exception):
    pass


def test_interrupted_sweep_resumes_without_redoing_runs(tmp_path):
    spec = parse_sweep(small(horizon=0.1))
    seen: list[str] = []

    def stop_after_three(row):
        seen.append(row["run_id"])
        if len(seen) == 3:
            raise Stop

    with pytest.raises(Stop):
        run_sweep(spec, tmp_path, workers=0, on_row=stop_after_three, figures=False)
    first = (tmp_path / "runs.csv").read_text().splitlines()
    assert [r["run_id"] for r in read_table(tmp_path / "runs.csv")] == seen
    with (tmp_path / "runs.csv").open("a") as fh:  # a crash mid-write leaves a torn line
        fh.write(f"{seen[0][:8]},0,7,0.5,algo")
    again: list[str] = []
    res = run_sweep(spec, tmp_path, workers=0, on_row=lambda r: again.append(r["run_id"]))
    assert (res.skipped, res.done) == (3, 5)
    assert set(again).isdisjoint(seen)
    rows = read_table(tmp_path / "runs.csv")
    assert sorted(r["run_id"] for r in rows) == sorted(p.run_id for p in spec.runs())
    assert (tmp_path / "runs.csv").read_text().splitlines()[:4] == first  # rows untouched
    # a third call has nothing to do
    assert run_sweep(spec, tmp_path, workers=0, figures=False).done == 0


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
    res = run_sweep(spec, tmp_path, workers=0)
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
    run_sweep(parse_sweep(small(horizon=0.05, replicates=1)), tmp_path, workers=0, figures=False)
    with pytest.raises(ScenarioError, match="another base scenario"):
        run_sweep(parse_sweep(small(horizon=0.1)), tmp_path, workers=0)


# ----------------------------------------------------------------------------- CLI, summary


def test_cli_sweep_writes_table_summary_and_plots(tmp_path, capsys):
    spec_path = tmp_path / "study.toml"
    spec_path.write_text(
        'name = "study"\nseed = 3\n[set]\n"sim.horizon" = 0.2\n'
        '[grid]\n"graph.delay" = [0.0, 0.25]\n"observer.compensate" = [false, true]\n'
        '"sim.disturbance" = [0.0, 0.1]\n'
    )
    assert main(["sweep", str(spec_path), "--dry-run"]) == 0
    assert "8 runs = 2 x 2 x 2 x 1 replicates" in capsys.readouterr().out
    out = tmp_path / "out"
    rc = main(["sweep", str(spec_path), "--out", str(out), "--workers", "0", "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "graph.delay" in text and "success" in text and "lead.err p95" in text
    for name in ("runs.csv", "sweep.json", "summary.md", "error_vs_delay.png"):
        assert (out / name).is_file(), name
    assert (out / "violations_vs_disturbance.png").is_file()
    assert len(read_table(out / "runs.csv")) == 8
    assert main(["sweep", str(spec_path), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    assert "0 runs written (0 failed), 8 resumed" in capsys.readouterr().out


def test_keep_records_saves_one_record_per_run(tmp_path):
    from toolkit.sim.record import Record

    spec = parse_sweep(small(horizon=0.05, replicates=1))
    run_sweep(spec, tmp_path, workers=0, keep_records=True, figures=False)
    files = sorted((tmp_path / "records").glob("*.npz"))
    assert [f.stem for f in files] == sorted(p.run_id for p in spec.runs())
    assert Record.load(files[0]).meta["status"] == "complete"


def test_example_delay_study_expands_as_documented():
    spec = load_sweep(ROOT / "examples" / "delay_study.toml")
    assert spec.n_runs == 7 * 3 * 2 * 8
    assert spec.base["sim"]["horizon"] == 20.0
    assert os.path.isdir(spec.base_dir) or spec.base_dir == "."


def test_crashed_runs_are_written_then_redone_on_resume(tmp_path, monkeypatch):
    import toolkit.sim.loop

    spec = parse_sweep(small(horizon=0.05, replicates=1))

    def broken(*args, **kwargs):
        raise RuntimeError("out of memory")

    with monkeypatch.context() as m:
        m.setattr(toolkit.sim.loop, "simulate", broken)
        res = run_sweep(spec, tmp_path, workers=0, figures=False)
    assert (res.done, res.failed) == (4, 4)
    rows = read_table(tmp_path / "runs.csv")
    assert {(r["status"], r["fault_kind"]) for r in rows} == {("crash", "RuntimeError")}
    res = run_sweep(spec, tmp_path, workers=0, figures=False)
    assert (res.skipped, res.done, res.failed) == (0, 4, 0)
    rows = read_table(tmp_path / "runs.csv")
    assert len(rows) == 4 and {r["status"] for r in rows} == {"complete"}
