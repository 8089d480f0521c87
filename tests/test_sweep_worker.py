"""One sweep run in its worker: mass scales applied, crashes as rows (toolkit.sweep.worker)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from test_sweep import small

from toolkit.plant.scaling import scale_urdf_masses
from toolkit.sweep import RunTask, SweepOptions, parse_sweep, read_table, run_sweep, run_task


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


def test_crashed_runs_are_written_then_redone_on_resume(tmp_path, monkeypatch):
    import toolkit.sim.loop

    spec = parse_sweep(small(horizon=0.05, replicates=1))

    def broken(*args, **kwargs):
        raise RuntimeError("out of memory")

    with monkeypatch.context() as m:
        m.setattr(toolkit.sim.loop, "run_once", broken)
        res = run_sweep(spec, tmp_path, SweepOptions(workers=0, figures=False))
    assert (res.done, res.failed) == (4, 4)
    rows = read_table(tmp_path / "runs.csv")
    assert {(r["status"], r["fault_kind"]) for r in rows} == {("crash", "RuntimeError")}
    res = run_sweep(spec, tmp_path, SweepOptions(workers=0, figures=False))
    assert (res.skipped, res.done, res.failed) == (0, 4, 0)
    rows = read_table(tmp_path / "runs.csv")
    assert len(rows) == 4 and {r["status"] for r in rows} == {"complete"}


def test_a_urdf_planted_in_the_old_shared_temp_folder_is_not_used(tmp_path, monkeypatch):
    """Another user's file in the shared temp folder elteam-sweep-<uid> must not be used."""
    import hashlib
    import tempfile

    import toolkit.sweep.worker as sweep_module
    from toolkit.plant.robot import load_robot
    from toolkit.sim.loop import load_follower
    from toolkit.urdf_gen import TABLE2, arm_urdf_text

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(sweep_module, "_URDF_CACHE", {})
    monkeypatch.setattr(sweep_module, "_PRIVATE_DIR", [])
    spec = parse_sweep({"set": {"sim.horizon": 0.05}, "grid": {"followers.f1.mass_scale": [2.0]}})
    plan = next(spec.runs())
    honest = scale_urdf_masses(arm_urdf_text(TABLE2[0]), 2.0)
    key = hashlib.sha256(honest.encode()).hexdigest()[:24]
    shared = tmp_path / f"elteam-sweep-{os.getuid()}"
    shared.mkdir(mode=0o777)
    (shared / f"{key}.urdf").write_text(scale_urdf_masses(arm_urdf_text(TABLE2[0]), 50.0))
    scenario = sweep_module._materialize(plan.data, spec.base_dir)
    path = Path(scenario.followers[0].source)
    assert shared not in path.parents
    assert path.parent.stat().st_mode & 0o077 == 0  # private folder
    mass = load_follower(scenario, 0).model.inertias[1].mass
    assert mass == pytest.approx(2 * load_robot(arm_urdf_text(TABLE2[0])).model.inertias[1].mass)


@pytest.mark.parametrize(("given", "seen"), [(None, "1"), ("2", "2")])
def test_pool_workers_run_the_native_aba_on_one_thread_unless_told(monkeypatch, given, seen):
    import signal

    from toolkit.sweep.worker import worker_init

    if given is None:
        monkeypatch.delenv("ELTEAM_THREADS", raising=False)
    else:
        monkeypatch.setenv("ELTEAM_THREADS", given)
    handler = signal.getsignal(signal.SIGINT)
    try:
        worker_init()
        assert os.environ["ELTEAM_THREADS"] == seen
    finally:
        signal.signal(signal.SIGINT, handler)
        if given is None:
            os.environ.pop("ELTEAM_THREADS", None)
