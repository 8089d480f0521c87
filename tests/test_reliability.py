"""Reliability: numerical faults, interruption and determinism, with nothing lost.

Each numerical fault (non-finite state, barrier, saturation, plant error) is
provoked on purpose; the record must keep every sample up to the fault and say
when, which follower, which joint and what. SIGINT and SIGTERM, sent to a real
``elteam run`` process or raised in-process at awkward moments, must leave every
results file complete or absent.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import shortened

from toolkit.cli import main
from toolkit.plant.team import TeamPlant
from toolkit.records.metrics import compute_metrics
from toolkit.records.record import SIGNALS, Record
from toolkit.run import RunOptions, run_scenario
from toolkit.scenario import parse_scenario
from toolkit.sim.loop import run_once
from toolkit.urdf_gen import TABLE2, arm_urdf_text

ROOT = Path(__file__).resolve().parents[1]
FAULT_KEYS = {"kind", "time", "follower", "joint", "message"}


def tiny(n: int = 2, horizon: float = 0.2, step: float = 2e-3) -> dict:
    """A small scenario on the built-in 2-link followers, as parsed TOML."""
    return {
        "name": "tiny",
        "sim": {"horizon": horizon, "step": step, "record_every": 1},
        "followers": [
            {"name": f"f{i + 1}", "robot": f"follower_{i + 1}", "q0": [0.5, 0.1]} for i in range(n)
        ],
        "graph": {
            "delay": 0.0,
            "edges": [["leader", "f1"]] + [[f"f{i}", f"f{i + 1}"] for i in range(1, n)],
        },
        "leader": {"S": [[0, 1], [-1, 0]], "v0": [0, 1], "F": [[0, 0.5], [0.1, 0.0]]},
        "constraint": {
            "kind": "envelope",
            "ka": {"offset": 1.0, "amplitude": 2.0, "rate": 1.0},
            "kb": {"offset": 1.0, "amplitude": 2.0, "rate": 1.0},
        },
        "controller": {"law": "algorithm2", "laws": ["algorithm2"]},
    }


def diverging_gains() -> dict:
    """Algorithm 1 with mu = 1e4 at a 2 ms step: RK4 on W' = -alpha mu W is unstable."""
    d = tiny(horizon=1.0)
    d["controller"] = {
        "law": "algorithm1",
        "laws": ["algorithm1"],
        "gains": {"algorithm1": {"mu": 1e4, "alpha": 1.0}},
    }
    return d


def exploding_plant() -> dict:
    """qd0 = 1e5 rad/s inside an envelope of 1e300 rad: the Coriolis term overflows."""
    d = tiny()
    for key in ("ka", "kb"):
        d["constraint"][key]["offset"] = 1e300
    for f in d["followers"]:
        f["qd0"] = [1e5, 1e5]
    return d


def tight_envelope() -> dict:
    """A constant 0.05 rad envelope that an arm thrown at 20 rad/s cannot hold."""
    d = tiny(horizon=0.5)
    for key in ("ka", "kb"):
        d["constraint"][key] = {"offset": 0.05, "amplitude": 0.0, "rate": 0.0}
    for f in d["followers"]:
        f["q0"] = [0.0, 0.0]
        f["qd0"] = [20.0, 20.0]
    return d


def heavy_arm(tmp_path: Path, on_fault: str = "stop", horizon: float = 1.0) -> dict:
    """One arm of 10^4 kg links: the 50 N·m joints saturate for good."""
    params = dataclasses.replace(TABLE2[0], masses=(1e4, 1e4), inertias=(1e3, 1e3), name="heavy")
    urdf = tmp_path / "heavy.urdf"
    urdf.write_text(arm_urdf_text(params))
    d = tiny(n=1, horizon=horizon)
    d["followers"][0] = {"name": "f1", "urdf": str(urdf), "q0": [0.5, 0.1]}
    d["sim"].update(max_saturation=0.2, on_fault=on_fault)
    for key in ("ka", "kb"):
        d["constraint"][key]["offset"] = 100.0
    return d


def check_kept_up_to_fault(rec: Record, kind: str) -> dict:
    """The record stops at its fault, which says when, who, which joint and what."""
    meta = rec.meta
    assert meta.status == "fault"
    assert meta.partial is True
    fault = meta.fault
    assert set(fault.to_dict()) >= FAULT_KEYS
    assert fault.kind == kind, fault
    assert fault in meta.faults
    assert isinstance(fault.message, str) and fault.message
    horizon = meta.scenario["sim"]["horizon"]
    assert 0.0 <= fault.time < horizon
    if kind != "plant":
        assert fault.follower in meta.followers
        assert fault.joint in (0, 1)
        assert fault.message.startswith(f"{fault.follower} joint {fault.joint + 1}")
    # every sample up to the fault, and none after it
    T = len(rec.t)
    assert T >= 1
    assert rec.t[-1] <= fault.time + 1e-12
    step = meta.step * meta.record_every
    assert fault.time - rec.t[-1] <= step + 1e-12
    for name in SIGNALS:
        assert rec[name].shape[0] == T, name
    # the state itself is always finite in the record
    for name in ("q", "qd", "Z1", "q_r", "ka", "kb"):
        assert np.isfinite(rec[name]).all(), name
    return fault


def round_trip(rec: Record, tmp_path: Path) -> Record:
    back = Record.load(rec.save(tmp_path / "r.npz"))
    assert back.meta.fault == rec.meta.fault
    assert back.meta.faults == rec.meta.faults
    for name in SIGNALS:
        np.testing.assert_array_equal(back[name], rec[name])
    return back


# ------------------------------------------------------------------ numerical faults


def test_diverging_gains_stop_with_a_non_finite_fault(tmp_path):
    rec = run_once(parse_scenario(diverging_gains()))
    fault = check_kept_up_to_fault(rec, "non_finite")
    assert "non-finite" in fault.message
    assert rec.meta.steps_done < 500  # long before the 1 s horizon
    round_trip(rec, tmp_path)


def test_no_non_finite_sample_before_a_non_finite_fault():
    """A diverging W_hat is caught before it reaches the torques or the record."""
    rec = run_once(parse_scenario(diverging_gains()))
    assert rec.meta.fault.kind == "non_finite"
    for name in SIGNALS:
        assert np.isfinite(rec[name]).all(), name


def test_exploding_plant_is_a_non_finite_fault_with_every_sample_finite(tmp_path):
    rec = run_once(parse_scenario(exploding_plant()))
    check_kept_up_to_fault(rec, "non_finite")
    for name in SIGNALS:
        assert np.isfinite(rec[name]).all(), name
    round_trip(rec, tmp_path)


def test_envelope_too_tight_is_a_barrier_fault_kept_on_disk(tmp_path):
    rec = round_trip(run_once(parse_scenario(tight_envelope())), tmp_path)
    check_kept_up_to_fault(rec, "barrier")
    assert np.all(-rec["ka"] < rec["Z1"]) and np.all(rec["Z1"] < rec["kb"])


def test_saturation_longer_than_max_saturation_is_a_fault(tmp_path):
    rec = run_once(parse_scenario(heavy_arm(tmp_path)))
    fault = check_kept_up_to_fault(rec, "saturation")
    assert fault.follower == "f1"
    assert 0.2 - 1e-9 <= fault.time <= 0.21
    assert "0.2 s" in fault.message
    # the joint was saturated over the last 0.2 s of the record
    j = fault.joint
    last = rec.t >= rec.t[-1] - 0.19
    assert np.all(np.abs(rec["tau_cmd"][last, j]) > 50.0)
    np.testing.assert_allclose(np.abs(rec["tau"][last, j]), 50.0)


def test_on_fault_continue_records_saturation_and_reaches_the_horizon(tmp_path):
    rec = run_once(parse_scenario(heavy_arm(tmp_path, on_fault="continue")))
    meta = rec.meta
    assert meta.status == "complete" and meta.partial is False
    assert meta.fault is None
    assert np.isclose(rec.t[-1], 1.0) and meta.steps_done == 500
    faults = meta.faults
    assert len(faults) >= 2
    for f in faults:
        assert set(f.to_dict()) >= FAULT_KEYS and f.kind == "saturation"
        assert f.follower == "f1" and f.joint in (0, 1)
    times = [f.time for f in faults]
    assert times == sorted(times) and times[0] >= 0.2 - 1e-9
    assert round_trip(rec, tmp_path).meta.faults == faults


def raising_plant(monkeypatch, at_call: int) -> None:
    """Make the team's forward dynamics raise RuntimeError at call number ``at_call``.

    On the Python ``aba`` path, which calls ``forward_dynamics_call`` (``test_native``
    makes the native shim fail).
    """
    import toolkit.plant.native.library as library

    monkeypatch.setenv(library.ENV_NATIVE, "0")
    monkeypatch.setattr(library, "_STATE", None)  # decided anew now and after the test
    original = TeamPlant.forward_dynamics_call

    def patched(self):
        aba, model, data, scale = original(self)
        calls = [0]

        def failing(*args):
            calls[0] += 1
            if calls[0] == at_call:
                raise RuntimeError("aba: simulated Pinocchio failure")
            return aba(*args)

        return failing, model, data, scale

    monkeypatch.setattr(TeamPlant, "forward_dynamics_call", patched)


def test_pinocchio_raising_is_a_plant_fault(monkeypatch, tmp_path):
    raising_plant(monkeypatch, at_call=4 * 10 + 2)  # inside step 10 (4 calls per step)
    rec = run_once(parse_scenario(tiny()))
    fault = check_kept_up_to_fault(rec, "plant")
    assert "RuntimeError" in fault.message and "simulated Pinocchio failure" in fault.message
    assert fault.time == pytest.approx(10 * 2e-3)
    assert len(rec.t) == 11 and rec.meta.steps_done == 10  # steps 0..9 kept, and t = 0
    round_trip(rec, tmp_path)


def write_toml(path: Path, data: dict) -> Path:
    """A minimal TOML writer for the scenarios above (tables, arrays, numbers, strings)."""

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, float) and not math.isfinite(v):
            return ("-" if v < 0 else "") + ("nan" if math.isnan(v) else "inf")
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
        raise TypeError(v)

    lines = []
    plain = {k: v for k, v in data.items() if not isinstance(v, dict) and k != "followers"}
    lines += [f"{k} = {value(v)}" for k, v in plain.items()]
    for f in data.get("followers", []):
        lines.append("[[followers]]")
        lines += [f"{k} = {value(v)}" for k, v in f.items()]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {value(vv)}" for kk, vv in v.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("kind", ["non_finite", "saturation", "plant"])
def test_cli_run_exits_nonzero_and_names_the_fault(kind, tmp_path, capsys, monkeypatch):
    if kind == "non_finite":
        data = diverging_gains()
    elif kind == "saturation":
        data = heavy_arm(tmp_path)
    else:
        data = tiny()
        raising_plant(monkeypatch, at_call=7)
    path = write_toml(tmp_path / "s.toml", data)
    out = tmp_path / "out"
    rc = main(["run", str(path), "--out", str(out), "--quiet", "--no-figures", "--no-replay"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "FAULT" in err and kind in err
    if kind != "plant":
        assert "f1 joint" in err or "f2 joint" in err
    rec = Record.load(next(out.glob("*.npz")))
    assert rec.meta.fault.kind == kind
    metrics = json.loads((out / "metrics.json").read_text(), parse_constant=_no_nan)
    assert next(iter(metrics.values()))["fault"]["kind"] == kind


def _no_nan(token: str):
    raise AssertionError(f"metrics.json is not strict JSON: {token}")


def test_cli_on_fault_continue_exits_zero_and_lists_the_faults(tmp_path, capsys):
    path = write_toml(tmp_path / "s.toml", heavy_arm(tmp_path, on_fault="continue", horizon=0.5))
    rc = main(
        ["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--no-figures", "--no-replay"]
    )
    out = capsys.readouterr().out
    assert rc == 0
    assert "fault (continued)" in out and "effort limit" in out


def test_faulted_run_in_a_real_process_exits_one(tmp_path):
    path = write_toml(tmp_path / "s.toml", diverging_gains())
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "toolkit.cli",
            "run",
            str(path),
            "--out",
            str(tmp_path / "o"),
            "--quiet",
            "--no-figures",
            "--no-replay",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 1, proc.stderr
    assert "FAULT" in proc.stderr and "non_finite" in proc.stderr
    assert "Traceback" not in proc.stderr


# ------------------------------------------------------------------ interruption


def long_paper(tmp_path: Path, horizon: float = 60.0) -> Path:
    """The paper scenario, longer, at a 100 Hz record, under two laws."""
    text = (ROOT / "toolkit" / "scenarios" / "paper.toml").read_text()
    text = text.replace("horizon = 20.0", f"horizon = {horizon}")
    text = text.replace("record_every = 1 ", "record_every = 10 ")
    text = text.replace(
        'laws = ["algorithm1", "algorithm2", "sign"]', 'laws = ["algorithm1", "algorithm2"]'
    )
    assert f"horizon = {horizon}" in text and "record_every = 10" in text
    path = tmp_path / "long.toml"
    path.write_text(text)
    return path


def check_results_folder(out: Path) -> list[Record]:
    """Every file complete: records load, no temporary file, metrics and report valid."""
    leftovers = [p for p in out.rglob("*") if p.name.startswith(".") or p.suffix == ".tmp"]
    assert leftovers == [], leftovers
    records = [Record.load(p) for p in sorted(out.glob("*.npz"))]
    for rec in records:
        assert rec.meta.partial is (rec.meta.status != "complete")
        for name in SIGNALS:
            assert rec[name].shape[0] == len(rec.t), name
            assert np.isfinite(rec[name]).all(), name
    metrics = out / "metrics.json"
    if metrics.exists():
        data = json.loads(metrics.read_text(), parse_constant=_no_nan)
        assert set(data) <= {p.stem for p in out.glob("*.npz")}
        for rec in records:
            label = f"paper_{rec.meta.law}"
            if label in data:
                assert data[label]["status"] == rec.meta.status
    report = out / "report.md"
    if report.exists():
        assert report.read_text().startswith("# Run report")
    return records


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_to_a_running_elteam_run_leaves_no_torn_file(sig, tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "toolkit.cli",
            "run",
            str(long_paper(tmp_path)),
            "--out",
            str(out),
            "--quiet",
            "--no-replay",
            "--no-figures",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env=env,
    )
    try:
        deadline = time.monotonic() + 90
        while not list(out.glob("*.npz")):  # the first run is complete, the second starts
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the first run did not finish in time"
            time.sleep(0.05)
        time.sleep(0.5)
        assert proc.poll() is None, "the second run ended before the signal"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    records = check_results_folder(out)
    assert [r.meta.status for r in records] == ["complete", "interrupted"]
    first, second = records
    assert first.meta.law == "algorithm1" and np.isclose(first.t[-1], 60.0)
    assert second.meta.partial is True
    assert second.meta.interrupted_by == sig.name
    assert 0 < second.t[-1] < 60.0
    assert (out / "metrics.json").is_file() and (out / "report.md").is_file()


class _Escaped(Exception):
    """A signal reached the test's own handler: run_scenario did not hold it."""


@pytest.fixture
def safety_net():
    """Turn a SIGTERM/SIGINT that escapes run_scenario into an exception, not a dead pytest."""

    def handler(signum, frame):
        raise _Escaped(signal.Signals(signum).name)

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    yield
    for s, h in old.items():
        signal.signal(s, h)


def short_paper(paper):
    sc = shortened(paper, 2.0, record_every=10)
    return dataclasses.replace(
        sc, controller=dataclasses.replace(sc.controller, laws=("algorithm1", "algorithm2"))
    )


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_while_a_record_is_saved_finishes_the_file_then_stops(
    sig, paper, tmp_path, monkeypatch, safety_net
):
    original = Record.save

    def save_with_signal(self, path):
        os.kill(os.getpid(), sig)  # lands while the file is being written
        return original(self, path)

    monkeypatch.setattr(Record, "save", save_with_signal)
    out = tmp_path / "out"
    summary = run_scenario(short_paper(paper), RunOptions(out, figures=True, replay=False))
    assert summary.interrupted == sig.name
    assert [r.label for r in summary.runs] == ["paper_algorithm1"]  # the second run skipped
    records = check_results_folder(out)
    assert [r.meta.status for r in records] == ["complete"]
    assert not list((out / "paper_algorithm1").glob("*.png"))  # figures skipped, not torn


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_while_a_run_is_built_interrupts_that_run(
    sig, paper, tmp_path, monkeypatch, safety_net
):
    import toolkit.run

    original = toolkit.run.assemble  # each run's closed loop, assembled from the team
    calls = []

    def build_with_signal(scenario, team=None):
        calls.append(scenario.controller.law)
        if len(calls) == 2:
            os.kill(os.getpid(), sig)  # before simulate's own handlers are installed
        return original(scenario, team)

    monkeypatch.setattr(toolkit.run, "assemble", build_with_signal)
    out = tmp_path / "out"
    summary = run_scenario(short_paper(paper), RunOptions(out, figures=False, replay=False))
    assert summary.interrupted == sig.name
    records = check_results_folder(out)
    assert [r.meta.status for r in records] == ["complete", "interrupted"]
    assert records[1].meta.interrupted_by == sig.name
    assert records[1].t[-1] < 1.0  # stopped after its first block, not at the horizon


def test_cli_returns_130_when_a_signal_stopped_the_runs(
    paper, tmp_path, monkeypatch, capsys, safety_net
):
    original = Record.save

    def save_with_signal(self, path):
        os.kill(os.getpid(), signal.SIGTERM)
        return original(self, path)

    monkeypatch.setattr(Record, "save", save_with_signal)
    path = long_paper(tmp_path, horizon=0.5)
    rc = main(
        ["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--no-replay", "--no-figures"]
    )
    assert rc == 130
    assert "interrupted by SIGTERM" in capsys.readouterr().err


def test_scenario_name_cannot_lead_out_of_the_output_folder(paper, tmp_path):
    from toolkit.errors import ScenarioError

    for name in ("../escape", "/abs", ".hidden", "a\\b", "x" * 101):
        with pytest.raises(ScenarioError, match="plain file name"):
            run_scenario(dataclasses.replace(paper, name=name), RunOptions(tmp_path / "o"))
    assert not (tmp_path / "escape_algorithm1.npz").exists()
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ determinism


def test_two_second_run_is_bit_identical(paper):
    sc = shortened(paper, 2.0).with_run(law="algorithm2", compensate=True)
    a, b = run_once(sc), run_once(sc)
    assert a.meta.status == b.meta.status == "complete"
    assert set(a.signals) == set(b.signals) == set(SIGNALS) | {"t"}
    for name in a.signals:
        assert a[name].dtype == b[name].dtype, name
        assert np.array_equal(a[name], b[name]), name
    ma, mb = compute_metrics(a).to_dict(), compute_metrics(b).to_dict()
    ma.pop("wall_time"), mb.pop("wall_time")
    assert json.dumps(ma, sort_keys=True) == json.dumps(mb, sort_keys=True)
    assert a.meta.replace(wall_time=None) == b.meta.replace(wall_time=None)


def test_loaded_scenario_runs_identically_through_the_file(paper, tmp_path):
    sc = shortened(paper, 0.5).with_run(law="algorithm2", compensate=True)
    rec = run_once(sc)
    back = Record.load(rec.save(tmp_path / "r.npz"))
    again = run_once(parse_scenario(back.meta.scenario))
    for name in SIGNALS:
        assert np.array_equal(again[name], rec[name]), name
