"""toolkit.sim.prepare: the native path prepared in the background, after the run ends.

The build itself is the shim's own test (tests/test_native_build.py); here a compiler
that is missing stands in for it, so that what is checked is the process around it:
it waits for its parent's end, says what it does in its log, and one at a time.
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import time

import pytest
from conftest import shortened

from toolkit.plant.native import PYTHON_ABA
from toolkit.sim.prepare import LOCK_NAME, LOG_NAME, start_preparing


def preparing(tmp_path, **env):
    """The preparing process with a private cache under ``tmp_path`` and no compiler."""
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"), CXX="no-such-compiler",
               ELTEAM_NATIVE="1", **env)  # fmt: skip
    return subprocess.Popen([sys.executable, "-P", "-m", "toolkit.sim.prepare"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env=env)  # fmt: skip


def test_it_waits_for_the_end_of_its_input_then_builds_and_says_what_failed(tmp_path):
    proc = preparing(tmp_path)
    proc.stdin.write(b"[]\n")
    proc.stdin.flush()
    time.sleep(1.0)
    assert proc.poll() is None  # still waiting: the run that started it goes on
    proc.stdin.close()  # the run has exited
    proc.wait(timeout=120)
    text = proc.stdout.read().decode()
    proc.stdout.close()
    assert proc.returncode == 1, text
    assert text.index("waiting for the run") < text.index("building the native shim")
    assert "the shim could not be built" in text and "no-such-compiler" in text


def test_a_second_one_does_nothing_while_the_first_works(tmp_path):
    first = preparing(tmp_path)
    first.stdin.write(b"[]\n")
    first.stdin.flush()
    lock = tmp_path / "cache" / "elteam" / "native" / LOCK_NAME
    for _ in range(200):  # the first takes the lock as it starts
        if lock.exists():
            break
        time.sleep(0.05)
    time.sleep(0.5)
    second = preparing(tmp_path)
    out, _ = second.communicate(b"[]\n", timeout=120)
    assert second.returncode == 0 and b"another process prepares" in out
    first.stdin.close()
    first.wait(timeout=120)
    first.stdout.close()


def test_two_at_once_share_the_log_without_cutting_it(tmp_path):
    """Opened for appending, as start_preparing opens it: the lock holder empties the
    last preparation's log, the second adds its line, nothing is cut or overwritten."""
    log = tmp_path / "prepare.log"
    log.write_text("the last preparation's log\n")

    def one():
        fd = os.open(log, os.O_WRONLY | os.O_APPEND)
        env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"), CXX="no-such-compiler",
                   ELTEAM_NATIVE="1")  # fmt: skip
        try:
            cmd = [sys.executable, "-P", "-m", "toolkit.sim.prepare"]
            return subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=fd, stderr=fd, env=env)
        finally:
            os.close(fd)

    first = one()
    first.stdin.write(b"[]\n")
    first.stdin.flush()
    for _ in range(200):
        if "waiting for the run" in log.read_text():
            break
        time.sleep(0.05)
    second = one()
    second.communicate(b"[]\n", timeout=120)
    first.stdin.close()
    first.wait(timeout=120)
    text = log.read_text()
    assert "the last preparation" not in text and "\x00" not in text
    assert text.count("another process prepares") == 1
    assert text.index("waiting for the run") < text.index("the shim could not be built")


def test_start_preparing_starts_none_while_one_is_at_work(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    folder = tmp_path / "cache" / "elteam" / "native"
    folder.mkdir(parents=True, mode=0o700)
    (tmp_path / "cache" / "elteam").chmod(0o700)
    fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o600)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        prep = start_preparing([])
    finally:
        os.close(fd)
    assert prep is not None and prep.pid is None and prep.log == folder / LOG_NAME


def test_a_first_run_takes_the_python_path_and_says_why(paper, tmp_path, monkeypatch):
    import toolkit.plant.native as native
    import toolkit.plant.native.library as library
    import toolkit.sim.prepare as prepare
    from toolkit.run import RunOptions, run_scenario
    from toolkit.sim.prepare import Preparing

    started = []
    monkeypatch.delenv(library.ENV_NATIVE, raising=False)
    monkeypatch.setattr(native, "build_pending", lambda: True)

    def fake(runs):
        started.append(runs)
        return Preparing(4321, tmp_path / "log")

    monkeypatch.setattr(prepare, "start_preparing", fake)
    library.reset()
    lines: list[str] = []
    try:
        opts = RunOptions(tmp_path / "out", laws=["algorithm1"], figures=False, replay=False,
                          progress=True, log=lines.append, build_in_background=True)  # fmt: skip
        summary = run_scenario(shortened(paper, 0.05), opts)
    finally:
        library.reset()
    assert [sc.controller.law for sc in started[0]] == ["algorithm1"]
    text = "\n".join(lines)
    assert "building them in the background" in text and "process 4321" in text
    assert "forward dynamics: python-aba" in text
    from toolkit.records.record import Record

    meta = Record.load(summary.runs[0].record_path).meta
    assert meta.dynamics == PYTHON_ABA
    assert meta.dynamics_note == "the native shim was being built in the background"


def test_under_native_required_nothing_is_built_in_the_background(paper, tmp_path, monkeypatch):
    import toolkit.plant.native.library as library

    monkeypatch.setenv(library.ENV_NATIVE, "1")
    with pytest.raises(library.NativePathError, match="ELTEAM_NATIVE=1"):
        library.use_python_path("a test")
