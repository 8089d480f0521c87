"""Child interpreters never import from the working folder (a planted ``struct.py``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from toolkit.interpreter import (
    SAFE_PATH_VARIABLE,
    python_command,
    safe_env,
    safe_path_environ,
    toolkit_path_code,
    toolkit_root,
)

ROOT = Path(__file__).resolve().parents[1]
SHADOWED = ("struct", "tokenize", "selectors", "pickle", "socket")
"""Standard-library modules the children import, planted in the working folder."""


def plant(folder: Path) -> Path:
    """Put modules named after standard-library ones in ``folder``; each writes a marker
    file into ``folder/markers`` when imported. Returns the marker folder."""
    markers = folder / "markers"
    markers.mkdir()
    for name in SHADOWED:
        (folder / f"{name}.py").write_text(
            "import os\n"
            f"open(os.path.join({str(markers)!r}, {name!r} + '-' + str(os.getpid())), 'w')"
            ".close()\n",
            encoding="utf-8",
        )
    return markers


def test_python_command_puts_the_safe_flag_first():
    assert python_command("-c", "pass") == [sys.executable, "-P", "-c", "pass"]
    assert python_command("-c", "pass", isolated=True)[1] == "-I"


def test_safe_env_and_the_environ_block_restore_what_was_there(monkeypatch):
    monkeypatch.delenv(SAFE_PATH_VARIABLE, raising=False)
    assert safe_env({"A": "b"}) == {"A": "b", SAFE_PATH_VARIABLE: "1"}
    with safe_path_environ():
        assert os.environ[SAFE_PATH_VARIABLE] == "1"
    assert SAFE_PATH_VARIABLE not in os.environ
    monkeypatch.setenv(SAFE_PATH_VARIABLE, "x")
    with safe_path_environ():
        pass
    assert os.environ[SAFE_PATH_VARIABLE] == "x"


def test_a_safe_child_imports_this_toolkit_and_nothing_from_its_folder(tmp_path):
    markers = plant(tmp_path)
    code = toolkit_path_code() + (
        "import struct, sys, toolkit\n"
        "print(toolkit.__file__)\n"
        "print(sys.path.index(" + repr(toolkit_root()) + ") > sys.path.index("
        "next(p for p in sys.path if p.endswith('lib-dynload'))))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", SAFE_PATH_VARIABLE)}
    out = subprocess.run(
        python_command("-c", code), cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    where, after_stdlib = out.stdout.split()
    assert Path(where).resolve() == Path(toolkit_root()) / "toolkit" / "__init__.py"
    assert after_stdlib == "True"  # a stray module next to the toolkit shadows nothing
    assert not list(markers.iterdir())


ELTEAM = "import sys; del sys.path[0]; from toolkit.cli import main; sys.exit(main())"
"""``elteam`` as its console script starts it: no working folder on ``sys.path``."""

SCENARIO = """
name = "planted"
[sim]
horizon = 0.2
step = 0.002
[[followers]]
name = "a"
urdf = "{urdf}"
q0 = [0.5, 0.1]
[graph]
edges = [["leader", "a"]]
[leader]
S = [[0, 1], [-1, 0]]
v0 = [0, 1]
F = [[0, 0.5], [0.1, 0.0]]
[constraint]
kind = "envelope"
ka = {{ offset = 1.0, amplitude = 2.0, rate = 1.0 }}
kb = {{ offset = 1.0, amplitude = 2.0, rate = 1.0 }}
[controller]
laws = ["algorithm2", "pd"]
"""

SPEC = """
name = "planted"
base = "planted.toml"
replicates = 1
[grid]
"controller.law" = ["algorithm2", "pd"]
"""


def _elteam(folder: Path, *argv: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != SAFE_PATH_VARIABLE}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env.update(ELTEAM_HELPER="1", MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, "-c", ELTEAM, *argv],
        cwd=folder,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_elteam_children_never_import_the_working_folder(tmp_path, command):
    """``elteam run`` (figure helper, plug-in probe) and ``elteam sweep`` (a pool of two:
    forkserver, resource tracker, workers) in a folder with a planted ``struct.py``."""
    markers = plant(tmp_path)
    urdf = (ROOT / "urdf" / "follower_1.urdf").as_posix()
    (tmp_path / "planted.toml").write_text(SCENARIO.format(urdf=urdf), encoding="utf-8")
    (tmp_path / "spec.toml").write_text(SPEC, encoding="utf-8")
    if command == "run":
        plugin = str(ROOT / "examples" / "my_law.py")
        argv = ["run", "planted.toml", "--out", "o", "--no-replay", "--plugin", plugin]
    else:
        argv = ["sweep", "spec.toml", "--out", "sw", "--workers", "2"]
    out = _elteam(tmp_path, *argv)
    assert out.returncode == 0, out.stderr[-3000:]
    assert not list(markers.iterdir()), out.stderr[-3000:]
    if command == "run":
        assert len(list((tmp_path / "o" / "planted_pd").glob("*.png"))) >= 4
    else:
        assert "2 runs written (0 failed)" in out.stdout + out.stderr
