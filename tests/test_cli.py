"""The command line: exit codes, outputs, and clear errors."""

from __future__ import annotations

import filecmp
import subprocess
import sys
from pathlib import Path

import pytest

from toolkit.cli import main

ROOT = Path(__file__).resolve().parents[1]

SMALL = """
name = "small"
[sim]
horizon = 0.2
step = 0.002
[[followers]]
name = "a"
urdf = "{urdf}"
q0 = [0.5, 0.1]
[graph]
delay = 0.01
edges = [["leader", "a"]]
[leader]
S = [[0, 1], [-1, 0]]
v0 = [0, 1]
F = [[0, 0.5], [0.1, 0.0]]
[constraint]
kind = "envelope"
ka = {{ offset = {ka}, amplitude = {amp}, rate = 1.0 }}
kb = {{ offset = {kb}, amplitude = {amp}, rate = 1.0 }}
[controller]
laws = ["algorithm2"]
"""


def _scenario(tmp_path, ka=1.0, kb=1.0, amp=2.0):
    path = tmp_path / "small.toml"
    urdf = (ROOT / "urdf" / "follower_1.urdf").as_posix()
    path.write_text(SMALL.format(urdf=urdf, ka=ka, kb=kb, amp=amp))
    return path


def test_run_writes_records_figures_metrics_report(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["run", str(_scenario(tmp_path)), "--out", str(out), "--quiet", "--no-replay"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "algorithm2" in text and "metrics.json" in text
    assert (out / "small_algorithm2.npz").is_file()
    assert (out / "metrics.json").is_file() and (out / "report.md").is_file()
    assert any((out / "small_algorithm2").glob("*.png"))


def test_bad_scenario_is_a_clear_error_not_a_traceback(tmp_path, capsys):
    path = _scenario(tmp_path)
    path.write_text(path.read_text().replace('laws = ["algorithm2"]', 'laws = ["algorithm9"]'))
    rc = main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "controller.laws[0]" in err and "algorithm9" in err
    assert "Traceback" not in err


def test_faulted_run_exits_nonzero_and_names_the_fault(tmp_path, capsys):
    # a tight constant envelope that the arm, thrown at 20 rad/s, cannot hold at 50 N·m
    path = _scenario(tmp_path, ka=0.05, kb=0.05, amp=0.0)
    path.write_text(
        path.read_text().replace("q0 = [0.5, 0.1]", "q0 = [0.0, 0.0]\nqd0 = [20.0, 20.0]")
    )
    rc = main(
        ["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--no-figures", "--no-replay"]
    )
    captured = capsys.readouterr()
    assert rc == 1
    assert "FAULT" in captured.err and "barrier" in captured.err


def test_urdf_command_regenerates_committed_files(tmp_path):
    assert main(["urdf", "--out", str(tmp_path)]) == 0
    for k in range(1, 5):
        name = f"follower_{k}.urdf"
        assert filecmp.cmp(tmp_path / name, ROOT / "urdf" / name, shallow=False)


def test_validate_passes_on_followers_and_fails_on_bad_file(tmp_path, capsys):
    assert main(["validate", "--samples", "200"]) == 0
    assert "all checks passed" in capsys.readouterr().out
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/></robot>")
    assert main(["validate", str(bad)]) == 2
    assert "bad.urdf" in capsys.readouterr().err


def test_console_script_entry_point():
    out = subprocess.run(
        [sys.executable, "-m", "toolkit.cli", "--help"], capture_output=True, text=True, check=True
    )
    for cmd in ("run", "validate", "urdf", "replay"):
        assert cmd in out.stdout


@pytest.mark.parametrize("argv", [["run", "missing.toml"]])
def test_missing_scenario_file(argv, capsys):
    assert main(argv) == 2
    assert "missing.toml" in capsys.readouterr().err
