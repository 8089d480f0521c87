"""Sweeps: expansion, engines (process pool and loopback Dask), resume, faults, summary."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import signal
import socket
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


def test_local_dask_cluster_binds_loopback_only_with_tls_and_no_http():
    from toolkit.viz.replay import listening_sockets

    cluster = local_dask_cluster(1)
    try:
        assert cluster.scheduler_address.startswith("tls://127.0.0.1:")
        workers = cluster.scheduler_info["workers"]
        assert workers and all(w.startswith("tls://127.0.0.1:") for w in workers)
        assert cluster.security.require_encryption
        assert "dashboard" not in cluster.scheduler.services
        sockets = listening_sockets(os.getpid())  # scheduler and nannies live here
        assert sockets and all(a == "127.0.0.1" for a, _ in sockets)
        assert 8787 not in {port for _, port in sockets}
        for _, port in sockets:  # none of them speaks plain HTTP
            with socket.create_connection(("127.0.0.1", port), timeout=2) as conn:
                conn.settimeout(2)
                conn.sendall(b"GET /json/identity.json HTTP/1.0\r\n\r\n")
                with contextlib.suppress(OSError):
                    assert not conn.recv(64).startswith(b"HTTP/")
    finally:
        cluster.close()


ATTACK = """
import json, sys
from pathlib import Path
from distributed import Client
from distributed.security import Security

address, marker = sys.argv[1], sys.argv[2]
port = address.rsplit(":", 1)[1]
out = {}
for label, addr, security in [
    ("plain tcp", f"tcp://127.0.0.1:{port}", None),
    ("tls without credentials", address, Security(require_encryption=True)),
    ("tls with credentials of its own", address, Security.temporary()),
]:
    try:
        client = Client(addr, security=security, timeout="4s")
    except Exception as exc:
        out[label] = "refused: " + type(exc).__name__
        continue
    try:
        client.submit(Path(marker).touch, pure=False).result(timeout=10)
        out[label] = "RAN CODE"
    except Exception as exc:
        out[label] = "failed: " + type(exc).__name__
    finally:
        client.close()
print(json.dumps(out))
"""


def test_a_client_without_the_credentials_cannot_submit_work_to_a_dask_local_sweep(tmp_path):
    """Another local process connects while the sweep runs: it gets no foothold."""
    spec = parse_sweep(small(horizon=0.05, replicates=1))
    lines: list[str] = []
    attempts: list[dict] = []
    marker = tmp_path / "pwned"

    def attack(_row):
        if attempts:
            return
        address = re.search(r"on dask (\S+)", "\n".join(lines)).group(1)
        proc = subprocess.run(
            [sys.executable, "-c", ATTACK, address, str(marker)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        attempts.append(json.loads(proc.stdout.strip().splitlines()[-1]))

    res = run_sweep(
        spec, tmp_path / "out", dask_local=1, figures=False, log=lines.append, on_row=attack
    )
    assert len(attempts[0]) == 3
    assert all(v.startswith("refused") for v in attempts[0].values()), attempts
    assert not marker.exists()
    assert res.engine.startswith("dask tls://127.0.0.1:") and res.done == 4


def test_process_pool_and_dask_give_identical_tables(tmp_path):
    spec = parse_sweep(small())
    pool = run_sweep(spec, tmp_path / "pool", workers=2, figures=False)
    dask = run_sweep(spec, tmp_path / "dask", dask_local=2, figures=False)
    assert (pool.done, pool.failed, dask.done, dask.failed) == (8, 0, 8, 0)
    assert dask.engine.startswith("dask tls://127.0.0.1:")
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


# ----------------------------------------------------------------------------- shared folders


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


def _one_run(tmp_path: Path, **kw):
    return run_sweep(
        parse_sweep(small(horizon=0.05, replicates=1)), tmp_path, workers=0, figures=False, **kw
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


@pytest.mark.parametrize("name", ["..", ".", ".hidden", "a/b", "x" * 101, ""])
def test_sweep_names_must_be_plain_file_names(name):
    with pytest.raises(ScenarioError) as err:
        parse_sweep({"name": name})
    assert err.value.field == "name"


# ----------------------------------------------------------------------------- spec limits


def test_a_ten_million_run_spec_is_refused_at_once():
    with pytest.raises(ScenarioError, match="more than 100000; split the study"):
        parse_sweep({"replicates": 1_000_000, "grid": {"controller.law": ["sign", "algorithm1"]}})


def test_plans_are_made_as_runs_are_submitted(tmp_path, monkeypatch):
    """The first run starts before the whole plan is expanded (count, not plan)."""
    import toolkit.sweep as sweep_module

    spec = parse_sweep(small(horizon=0.02, replicates=20_000, random={}))
    calls = [0]
    original = sweep_module.SweepSpec._plan

    def counting(self, *args):
        calls[0] += 1
        return original(self, *args)

    monkeypatch.setattr(sweep_module.SweepSpec, "_plan", counting)

    def stop(_row):
        raise Stop

    with pytest.raises(Stop):
        run_sweep(spec, tmp_path, workers=0, figures=False, on_row=stop)
    assert calls[0] <= 2


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("seed = " + "9" * 5000, "too long"),
        ("seed = 1" + "0" * 400, "seed"),
        ('[set]\n"controller.gains.algorithm1.k1" = 1' + "0" * 400, "beyond"),
        ('[set]\n"sim.horizon" = ' + "[" * 3000 + "]" * 3000, "nested"),
        ('[set]\n"sim.horizon" = ' + "[" * 20 + "1" + "]" * 20, "nested more than"),
    ],
)
def test_hostile_spec_numbers_and_nesting_are_one_line_errors(text, match, tmp_path, capsys):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=match):
        load_sweep(path)
    assert main(["sweep", str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_huge_spec_file_is_refused_before_it_is_parsed(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text("# " + "x" * (2 * 2**20))
    with pytest.raises(ScenarioError, match="larger than a sweep spec may be"):
        load_sweep(path)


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
    result = run_sweep(spec, tmp_path, workers=0)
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


def test_old_metric_names_say_what_they_became():
    with pytest.raises(ScenarioError, match="renamed 'rms_z1_steady'"):
        parse_sweep({"name": "x", "base": "paper", "metrics": ["rms_z1_after_10s"]})
