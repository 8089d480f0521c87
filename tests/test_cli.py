"""The command line: exit codes, outputs, and clear errors."""

from __future__ import annotations

import filecmp
import os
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


@pytest.mark.fallback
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


@pytest.mark.parametrize(("given", "expected"), [(None, "1"), ("3", "3")])
def test_the_command_gives_openblas_one_thread_unless_told(given, expected, tmp_path):
    # run in a child: the variable only counts before numpy loads OpenBLAS
    code = (
        "import os, sys; from toolkit.cli import main; "
        "assert 'numpy' not in sys.modules; main(['laws']); "
        "import numpy; print(os.environ['OPENBLAS_NUM_THREADS'])"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    out = subprocess.run(
        [sys.executable, "-P", "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[-1] == expected


@pytest.mark.parametrize("argv", [["run", "missing.toml"]])
def test_missing_scenario_file(argv, capsys):
    assert main(argv) == 2
    assert "missing.toml" in capsys.readouterr().err


# --------------------------------------------------------------------------- no traceback, ever


def _cli(argv, capsys):
    """Run ``elteam argv`` in-process: (exit code, stdout, stderr)."""
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def _one_line_error(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert "error" in lines[0]
    return lines[0]


def _tiny_record(tmp_path):
    import numpy as np

    from toolkit.records.record import Record

    rec = Record(
        {"t": np.zeros(1), "q": np.zeros((1, 2))},
        {"followers": ["a"], "joint_offsets": [0, 2], "law": "algorithm1", "status": "complete"},
    )
    return rec.save(tmp_path / "r.npz")


SWEEP = """
name = "s"
base = "paper"
replicates = 1
[set]
"sim.horizon" = 0.2
[grid]
"controller.law" = ["algorithm2"]
"""


def _bad_cases(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    spec = tmp_path / "spec.toml"
    spec.write_text(SWEEP)
    return {
        "run --out names a file": (["run", "--out", str(a_file), "--quiet"], 2, "is a file"),
        "run --out cannot be created": (
            ["run", "--out", str(a_file / "sub"), "--quiet"],
            2,
            "cannot create",
        ),
        "replay --html names a folder": (
            ["replay", str(_tiny_record(tmp_path)), "--html", str(tmp_path)],
            2,
            "is a folder",
        ),
        "bench --sizes 4,x": (["bench", "--sizes", "4,x"], 2, "--sizes"),
        "validate --samples -5": (["validate", "--samples", "-5"], 2, "at least 1"),
        "validate missing URDF": (["validate", "no/such/arm.urdf"], 2, "file not found"),
        "validate unknown robot": (["validate", "ur6"], 2, "did you mean"),
        "run unknown option value": (["run", "--format", "gif"], 2, "invalid choice"),
        "sweep --scheduler malformed": (
            ["sweep", str(spec), "--out", str(tmp_path / "sw"), "--scheduler", "::nonsense::"],
            2,
            "--scheduler",
        ),
        "replay missing file": (["replay", str(tmp_path / "none.npz")], 2, "no such"),
        # extreme option values (issue 25): each refused in one line naming the option
        "replay --fps 1e308": (
            ["replay", str(_tiny_record(tmp_path)), "--fps", "1e308"],
            2,
            "--fps: must be a frame rate in [1, 240]",
        ),
        "replay --fps 1e-300": (
            ["replay", str(_tiny_record(tmp_path)), "--fps", "1e-300"],
            2,
            "--fps",
        ),
        "validate --seed -1": (["validate", "--seed", "-1"], 2, "--seed: must be a whole number"),
        "validate --seed 2**63": (["validate", "--seed", str(2**63)], 2, "[0, 2**63 - 1]"),
        "bench --quick --horizon 1e12": (["bench", "--quick", "--horizon", "1e12"], 2, "--horizon"),
        "bench --horizon 1e308": (["bench", "--horizon", "1e308"], 2, "--horizon"),
        "bench --horizon 1e-300": (["bench", "--horizon", "1e-300"], 2, "at least one step"),
        "bench --horizon 0.0015": (["bench", "--horizon", "0.0015"], 2, "whole number of steps"),
    }


@pytest.mark.parametrize(
    "case",
    [
        "run --out names a file",
        "run --out cannot be created",
        "replay --html names a folder",
        "bench --sizes 4,x",
        "validate --samples -5",
        "validate missing URDF",
        "validate unknown robot",
        "run unknown option value",
        "sweep --scheduler malformed",
        "replay missing file",
        "replay --fps 1e308",
        "replay --fps 1e-300",
        "validate --seed -1",
        "validate --seed 2**63",
        "bench --quick --horizon 1e12",
        "bench --horizon 1e308",
        "bench --horizon 1e-300",
        "bench --horizon 0.0015",
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(case, tmp_path, capsys):
    argv, code, needle = _bad_cases(tmp_path)[case]
    rc, _, err = _cli(argv, capsys)
    assert rc == code, err
    line = _one_line_error(err)
    assert needle in line
    if case == "validate missing URDF":
        assert "unknown robot name" not in line


def test_a_bench_horizon_beyond_the_memory_budget_is_one_line(capsys, monkeypatch):
    """Within the step cap but not the memory budget: refused before anything runs."""
    monkeypatch.setenv("ELTEAM_MEMORY_BUDGET", "1GiB")
    rc, _, err = _cli(["bench", "--quick", "--horizon", "40000"], capsys)
    assert rc == 2, err
    line = _one_line_error(err)
    assert "--horizon" in line and "memory budget" in line


def test_unreachable_scheduler_is_one_line(tmp_path, capsys, monkeypatch):
    import socket

    from toolkit.sweep import engines as sweep

    monkeypatch.setattr(sweep, "CONNECT_TIMEOUT", 1.0)
    with socket.socket() as s:  # a loopback port that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    spec = tmp_path / "spec.toml"
    spec.write_text(SWEEP)
    argv = [
        "sweep",
        str(spec),
        "--out",
        str(tmp_path / "o"),
        "--scheduler",
        f"tcp://127.0.0.1:{port}",
    ]
    rc, _, err = _cli(argv, capsys)
    assert rc == 2
    assert "cannot connect" in _one_line_error(err)


def test_full_disk_is_one_line_and_exit_1(tmp_path, capsys, monkeypatch):
    import errno
    import os

    from toolkit import files

    def no_space(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(files.os, "fsync", no_space)
    out = tmp_path / "o"
    argv = [
        "run",
        str(_scenario(tmp_path)),
        "--out",
        str(out),
        "--quiet",
        "--no-figures",
        "--no-replay",
    ]
    rc, _, err = _cli(argv, capsys)
    assert rc == 1
    assert "no space left" in _one_line_error(err)
    assert not [p for p in out.rglob("*") if p.is_file()]  # nothing torn left behind


def test_unexpected_exception_is_one_line(capsys, monkeypatch):
    from toolkit import bench

    def boom(*a, **k):
        raise RuntimeError("bug\nsecond line")

    monkeypatch.setattr(bench, "run_bench", boom)
    rc, _, err = _cli(["bench", "--quick", "--json", "x.json"], capsys)
    assert rc == 1
    assert "internal error: RuntimeError: bug second line" in _one_line_error(err)


def test_version_and_help(capsys):
    from toolkit import __version__

    rc, out, _ = _cli(["--version"], capsys)
    assert rc == 0 and out.strip() == f"elteam {__version__}"
    rc, out, _ = _cli(["--help"], capsys)
    assert rc == 0
    for code in ("0", "1", "2", "130"):
        assert f"  {code} " in out
    assert "interrupted" in out and "bad input" in out


@pytest.mark.parametrize(
    ("command", "defaults"),
    [
        ("run", ["(default: results)", "(default: scenario)", "(default: png)"]),
        ("validate", ["(default: 1000)", "(default: 0)"]),
        ("urdf", ["(default: urdf)"]),
        ("replay", ["(default: 30.0)"]),
        ("sweep", ["(default: sweeps/<spec name>/)", "(default: one per CPU"]),
        ("bench", ["(default: bench.json)", "(default: 3; --quick: 1)"]),
    ],
)
def test_every_help_shows_its_defaults_and_exit_codes(command, defaults, capsys):
    rc, out, _ = _cli([command, "--help"], capsys)
    assert rc == 0
    text = " ".join(out.split())
    for d in defaults:
        assert d in text, (command, d)
    assert "exit codes:" in out


def test_console_script_shows_no_traceback(tmp_path):
    a_file = tmp_path / "f"
    a_file.write_text("x")
    out = subprocess.run(
        [sys.executable, "-m", "toolkit.cli", "run", "--out", str(a_file), "--quiet"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert out.stderr.count("\n") == 1


def test_first_run_says_it_compiles_and_every_phase_has_a_line(tmp_path, capsys, monkeypatch):
    from toolkit.sim import kernels

    monkeypatch.setattr(kernels, "compiled_cache_ready", lambda *native: False)
    rc = main(["run", str(_scenario(tmp_path)), "--out", str(tmp_path / "o"), "--no-replay"])
    out = capsys.readouterr().out
    assert rc == 0
    assert out.count("compiling the numba kernels") == 1
    assert out.count("forward dynamics: ") == 1  # which path runs, native or python-aba
    assert "(native) ->" in out or "(python-aba) ->" in out
    assert "saved small_algorithm2.npz in" in out and "6 png figures in" in out
    # --quiet keeps the run line and the table, not the phases
    rc = main(["run", str(_scenario(tmp_path)), "--out", str(tmp_path / "q"), "--quiet"])
    out = capsys.readouterr().out
    assert "small_algorithm2: complete" in out and "saved" not in out and "compiling" not in out


def test_compiled_cache_is_ready_after_a_run(tmp_path):
    from toolkit.scenario import load_scenario
    from toolkit.sim.kernels import compiled_cache_ready
    from toolkit.sim.loop import run_once

    run_once(load_scenario(_scenario(tmp_path)).with_run(law="algorithm2"))  # compiles or loads
    assert compiled_cache_ready() is True


def test_bench_install_hint_is_for_a_checkout():
    from toolkit.bench import MUJOCO_HINT

    assert 'pip install -e ".[bench]"' in MUJOCO_HINT


@pytest.mark.fallback
def test_run_compares_laws_and_accepts_a_plugin(tmp_path, capsys):
    out = tmp_path / "out"
    args = ["run", str(_scenario(tmp_path)), "--out", str(out), "--quiet", "--no-replay"]
    args += ["--laws", "algorithm2,pd,computed_torque,no_barrier"]
    args += ["--plugin", str(ROOT / "examples" / "my_law.py"), "--law", "sliding_mode"]
    assert main(args) == 0
    text = capsys.readouterr().out
    for law in ("algorithm2", "pd", "computed_torque", "no_barrier", "sliding_mode"):
        assert (out / f"small_{law}.npz").is_file(), law
        assert law in text
    assert (out / "compare.png").stat().st_size > 1000
    report = (out / "report.md").read_text()
    assert "(compare.png)" in report
    metrics = report.split("## Metrics", 1)[1].split("\n## ", 1)[0]
    assert sum(line.startswith("| sliding") for line in metrics.splitlines()) == 1


def test_an_unknown_law_lists_the_registered_ones(tmp_path, capsys):
    rc = main(["run", str(_scenario(tmp_path)), "--law", "pid", "--no-figures", "--no-replay"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "controller.law" in err and "pid" in err and "computed_torque" in err


def test_validate_a_scenario_checks_each_follower_as_the_scenario_builds_it(tmp_path, capsys):
    """Continuous joints converted, limit overrides, joints kept and armature applied."""
    scen = Path(__file__).parents[1] / "examples" / "ur5_team.toml"
    text = scen.read_text(encoding="utf-8")
    head, _, tail = text.partition("[graph]")
    head = head.split("[[followers]]")[0] + (
        '[[followers]]\nname = "dp"\nrobot = "double_pendulum_continuous"\nq0 = [0.0, 0.0]\n'
        "effort = 5.0\nvelocity = 8.0\narmature = 0.01\n\n"
        '[[followers]]\nname = "u1"\nrobot = "ur5"\nq0 = [0.0, 0.0]\n'
        'joints = ["shoulder_pan_joint", "shoulder_lift_joint"]\n\n'
    )
    tail = tail.replace(
        'edges = [["leader", "u1"], ["u1", "u2"], ["u2", "u3"], ["u3", "u4"], ["u4", "u1"]]',
        'edges = [["leader", "dp"], ["dp", "u1"]]',
    )
    path = tmp_path / "scen.toml"
    path.write_text(head + "[graph]" + tail, encoding="utf-8")
    rc = main(["validate", "--samples", "20", str(path)])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert f"== {path}: dp" in out.out and f"== {path}: u1" in out.out
    assert "malformed XML" not in out.err and out.err == ""


def test_validate_a_urdf_file_converts_continuous_joints_as_a_run_does(tmp_path, capsys):
    import example_robot_data

    src = Path(example_robot_data.getModelPath("double_pendulum_description/urdf"))
    urdf = src / "double_pendulum_description" / "urdf" / "double_pendulum_continuous.urdf"
    text = (
        urdf.read_text(encoding="utf-8")
        .replace('effort="0"', 'effort="5"')
        .replace('velocity="0"', 'velocity="8"')
    )
    path = tmp_path / "dpc.urdf"
    path.write_text(text, encoding="utf-8")
    assert main(["validate", "--samples", "20", str(path)]) == 0, capsys.readouterr().err


def test_validate_a_xacro_file_says_to_run_xacro(tmp_path, capsys):
    path = tmp_path / "arm.urdf.xacro"
    path.write_text(
        '<robot name="a" xmlns:xacro="http://www.ros.org/wiki/xacro"><link name="b"/></robot>'
    )
    assert main(["validate", str(path)]) == 2
    assert "run xacro first: `xacro FILE > out.urdf`" in capsys.readouterr().err


# ----------------------------------------------------------------------- elteam new


def test_new_writes_a_scenario_that_runs_first_try(tmp_path, capsys):
    import json

    assert main(["new", "--robot", "ur5", "--horizon", "2", "--law", "algorithm1"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("# A team of 4 ur5 on a ring graph, 0.2 s delay")
    assert 'algorithm1 = "auto"' in text and "algorithm2" not in text
    path = tmp_path / "team.toml"
    path.write_text(text)
    out = tmp_path / "out"
    argv = ["run", str(path), "--out", str(out), "--quiet", "--no-figures", "--no-replay"]
    assert main(argv) == 0
    assert "auto gains of algorithm1" in capsys.readouterr().err
    (metrics,) = json.loads((out / "metrics.json").read_text()).values()
    assert metrics["status"] == "complete" and metrics["barrier_violations"] == 0


def test_new_options_reach_the_scenario(capsys):
    argv = ["new", "--robot", "so101", "--followers", "3", "--graph", "chain", "--delay", "0.1"]
    assert main([*argv, "--law", "pd", "--law", "algorithm2", "--law", "pd"]) == 0
    text = capsys.readouterr().out
    assert 'edges = [["leader", "so101_1"], ["so101_1", "so101_2"], ["so101_2", "so101_3"]]' in text
    assert 'laws = ["pd", "algorithm2"]' in text and "delay = 0.1" in text
    assert "# locked at 0 (clipped into their limits): gripper" in text


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["--robot", "ur5", "--law", "my_law"], '"auto" gains cover'),
        (["--robot", "no_such_robot"], "no_such_robot"),
        (["--robot", "ur5", "--delay", "-1"], "must be a finite number >= 0"),
        (["--robot", "ur5", "--graph", "mesh"], "invalid choice"),
    ],
)
def test_new_errors_are_one_line(argv, says, capsys):
    try:
        rc = main(["new", *argv])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err
    assert says in err and err.count("\n") == 1


def test_run_warns_before_the_run_and_the_fault_names_the_cause(tmp_path, capsys):
    import tomllib

    from toolkit.sim.generate import new_scenario

    text = new_scenario("so101", horizon=1.0, laws=("algorithm1",))
    gains = tomllib.loads((ROOT / "examples" / "ur5_team.toml").read_text())["controller"]
    k2 = gains["gains"]["algorithm1"]["K2"][:5]
    text = text.replace('algorithm1 = "auto"', f"algorithm1 = {{ K2 = {k2}, k1 = 20.0 }}")
    path = tmp_path / "hot.toml"
    path.write_text(text)
    argv = ["run", str(path), "--out", str(tmp_path / "o"), "--no-figures", "--no-replay"]
    rc = main(argv)
    captured = capsys.readouterr()
    assert "elteam: warning: so101_1 joint" in captured.err and "past RK4's bound" in captured.err
    assert rc == 1 and "likely cause: the step is too large for the gains" in captured.out


def test_the_console_run_ends_with_its_code_after_atexit_and_flushed_output(tmp_path):
    """``elteam run`` (argv from the command line) skips the interpreter's teardown, not
    the exit handlers, the output or the exit code."""
    code = (
        "import atexit, sys; del sys.path[0]; "
        "atexit.register(lambda: print('exit handler ran')); "
        "from toolkit.cli import main; sys.exit(main())"
    )
    out = tmp_path / "out"
    args = ["run", str(_scenario(tmp_path)), "--out", str(out), "--no-figures", "--no-replay"]
    done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "report:" in done.stdout and done.stdout.rstrip().endswith("exit handler ran")
    assert (out / "report.md").is_file()
    bad = subprocess.run([sys.executable, "-c", code, "run", str(tmp_path / "none.toml")],
                         capture_output=True, text=True, cwd=ROOT, timeout=600)  # fmt: skip
    assert bad.returncode == 2 and "elteam: error:" in bad.stderr
