"""Memory blow-ups from small inputs: each is refused up front, or runs in bounded memory.

Inputs are generated here and small (a few kB). A case that, unfixed, would
allocate without bound runs in a child process whose address space is capped
(``RLIMIT_AS``), so a regression fails the test instead of taking the machine
down. The peak memory of every case, before and after the fixes, is measured
by ``examples/memory_blowups.py`` (see docs/reliability.md).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from toolkit.cli import main
from toolkit.errors import RecordError, RobotModelError, ScenarioError, ToolkitError
from toolkit.limits import ENV_BUDGET, format_bytes, memory_budget, parse_size
from toolkit.plant.robot import load_robot
from toolkit.records.record import Record
from toolkit.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]
CAP = int(1.5 * 2**30)
"""Address-space cap of the child processes [bytes]."""


def capped(code: str, *args: str, cwd: Path | None = None) -> tuple[int, str, str, float]:
    """Run Python ``code`` in a child capped at :data:`CAP`; ``(rc, out, err, peak RSS MiB)``."""

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (CAP, CAP))

    runner = (
        "import resource, subprocess, sys, json\n"
        "cap = int(sys.argv[1])\n"
        "def lim(): resource.setrlimit(resource.RLIMIT_AS, (cap, cap))\n"
        "p = subprocess.run(sys.argv[2:], preexec_fn=lim, capture_output=True, text=True)\n"
        "rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024\n"
        "print(json.dumps([p.returncode, p.stdout, p.stderr, rss]))\n"
    )
    del limit
    out = subprocess.run(
        [sys.executable, "-c", runner, str(CAP), sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        cwd=cwd or ROOT,
        timeout=300,
    )
    rc, stdout, stderr, rss = json.loads(out.stdout)
    return rc, stdout, stderr, rss


def chain_urdf(n: int) -> str:
    """A serial chain of n revolute joints (about 340 bytes per joint)."""
    inertia = '<inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>'
    parts = ['<robot name="chain"><link name="l0"><inertial><mass value="1"/>', inertia]
    parts.append("</inertial></link>")
    for k in range(1, n + 1):
        parts.append(
            f'<link name="l{k}"><inertial><origin xyz="0 0 0.05"/><mass value="0.1"/>{inertia}'
            f'</inertial></link><joint name="j{k}" type="revolute"><parent link="l{k - 1}"/>'
            f'<child link="l{k}"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>'
            '<limit lower="-1" upper="1" effort="10" velocity="2"/></joint>'
        )
    return "".join([*parts, "</robot>"])


def one_line_error(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert "Traceback" not in err and len(lines) == 1, err[-2000:]
    return lines[0]


# ----------------------------------------------------------------------------- budget


def test_memory_budget_defaults_to_an_eighth_of_the_machine_and_can_be_raised(monkeypatch):
    monkeypatch.delenv(ENV_BUDGET, raising=False)
    physical = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    assert 0 < memory_budget() <= physical // 8
    monkeypatch.setenv(ENV_BUDGET, "40GiB")
    assert memory_budget() == 40 * 2**30
    assert parse_size("1.5 GB") == 1_500_000_000 and parse_size("512") == 512
    for bad in ("lots", "-3GiB", "1e999", "9" * 30):
        with pytest.raises(ToolkitError, match=ENV_BUDGET):
            parse_size(bad)
    assert format_bytes(3 * 2**30) == "3 GiB"


def test_a_delay_far_beyond_the_horizon_keeps_at_most_the_horizon_of_packets():
    """1e6 s delays on a 0.2 s run: the ring is the horizon long, and nothing arrives
    (the same run as with 1 s delays). Unfixed, the ring asked for 179 GiB."""
    code = """
import json, sys
import numpy as np
from toolkit.scenario import load_scenario, parse_scenario
from toolkit.sim.loop import build, run_once
from toolkit.sim.stream import ReferenceStream

d = load_scenario().to_dict()
d["sim"] = {**d["sim"], "horizon": 0.2}
runs = []
for delay in (1e6, 1.0):
    d["graph"]["edges"] = [  # follower edges only: the leader's past is v itself
        {**e, "delay": delay if e["from"] != "leader" else 0.5} for e in d["graph"]["edges"]
    ]
    sc = parse_scenario(d)
    runs.append(run_once(sc))
ring = ReferenceStream(build(sc)).channel.buffer.nbytes
diff = max(float(np.max(np.abs(runs[0][k] - runs[1][k]))) for k in ("q", "eta"))
print(json.dumps([str(runs[0].meta.status), ring, diff]))
"""
    rc, out, err, rss = capped(code)
    assert rc == 0, err[-2000:]
    status, ring, diff = json.loads(out.strip().splitlines()[-1])
    assert status == "complete" and diff == 0.0
    assert ring < 2**20  # (200 steps + blocks) x 4 followers x 4 levels x 3 floats
    assert rss < 1024


def test_record_every_beyond_the_horizon_is_refused():
    d = load_scenario().to_dict()
    d["sim"] = {**d["sim"], "horizon": 0.2, "record_every": 10**30}
    with pytest.raises(ScenarioError) as err:
        parse_scenario(d)
    assert err.value.field == "sim.record_every"


@pytest.mark.parametrize(
    ("value", "match"),
    [("1" + "0" * 400, "too large for a float"), ("9" * 5000, "a number is too long")],
)
def test_huge_toml_numbers_are_one_line_errors(value, match, tmp_path, capsys):
    text = (ROOT / "toolkit" / "scenarios" / "paper.toml").read_text()
    path = tmp_path / "s.toml"
    path.write_text(text.replace("k1 = 10.0", f"k1 = {value}", 1))
    with pytest.raises(ScenarioError, match=match):
        load_scenario(path)
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert match in one_line_error(capsys.readouterr().err)


# ----------------------------------------------------------------------------- URDF


@pytest.mark.parametrize("n", [129, 300, 1000])
def test_urdfs_with_too_many_joints_are_refused_before_pinocchio(n, monkeypatch):
    import pinocchio

    def never(*_a, **_k):
        raise AssertionError("Pinocchio was handed the URDF")

    monkeypatch.setattr(pinocchio, "buildModelFromXML", never)
    with pytest.raises(RobotModelError, match=f"{n} movable joints, more than 128"):
        load_robot(chain_urdf(n))


def test_elteam_validate_of_a_300_joint_urdf_is_a_one_line_error(tmp_path):
    (tmp_path / "chain.urdf").write_text(chain_urdf(300))  # 101 kB
    code = "import sys; from toolkit.cli import main; sys.exit(main(sys.argv[1:]))"
    rc, _out, err, rss = capped(code, "validate", str(tmp_path / "chain.urdf"), "--samples", "5")
    assert rc == 2 and "300 movable joints" in one_line_error(err)
    assert rss < 1024


def test_a_128_joint_arm_validates_with_one_pinocchio_data(tmp_path):
    from toolkit.plant.team import TeamPlant
    from toolkit.plant.validate import validate_robot

    robot = load_robot(chain_urdf(128))
    plant = TeamPlant([robot])
    assert plant.n_chunks == 1 and plant._data is plant._chunks[0][1]  # not a second 68 MB
    assert validate_robot(robot, n_samples=2).passed


def test_a_huge_urdf_file_is_refused_before_it_is_read(tmp_path, monkeypatch):
    import toolkit.plant.urdf_checks as robot_module

    monkeypatch.setattr(robot_module, "MAX_URDF_BYTES", 10_000)
    path = tmp_path / "big.urdf"
    path.write_text(chain_urdf(40))  # 13 kB
    with pytest.raises(RobotModelError, match="larger than a URDF may be"):
        load_robot(path)
    with pytest.raises(RobotModelError, match="larger than a URDF may be"):
        load_robot(chain_urdf(40))


def test_validation_sample_counts_are_capped():
    from toolkit.plant.validate import check_property2

    with pytest.raises(RobotModelError, match="n_samples"):
        check_property2(load_robot(chain_urdf(2)), n_samples=10**12)


# ----------------------------------------------------------------------------- results files


def _record_with_member(path: Path, name: str, rows: int) -> Path:
    """The paper's 0.01 s record plus (or with ``q`` replaced by) zeros of ``rows x 8`` floats."""
    sc = load_scenario()
    sc = parse_scenario({**sc.to_dict(), "sim": {**sc.to_dict()["sim"], "horizon": 0.01}})
    from toolkit.sim.loop import run_once

    rec = run_once(sc)
    rec.save(path)
    with zipfile.ZipFile(path) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist() if i.filename != name}
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for k, v in members.items():
            zf.writestr(k, v)
        with zf.open(name, "w") as fh:
            header = {"descr": "<f8", "fortran_order": False, "shape": (rows, 8)}
            np.lib.format.write_array_header_2_0(fh, header)
            for _ in range(rows // 2**14):
                fh.write(bytes(8 * 2**14 * 8))
    return path


def test_a_member_inflating_beyond_the_budget_is_refused_before_it_is_read(tmp_path, monkeypatch):
    path = _record_with_member(tmp_path / "bomb.npz", "signal_q.npy", 2**20)  # 64 MiB of q
    assert path.stat().st_size < 200_000
    monkeypatch.setenv(ENV_BUDGET, "32MiB")
    tracemalloc.start()
    with pytest.raises(RecordError, match="memory budget"):
        Record.load(path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 8 * 2**20


def test_a_replay_reads_only_the_signals_it_shows(tmp_path, monkeypatch):
    from toolkit.viz.replay import REPLAY_SIGNALS

    path = _record_with_member(tmp_path / "bomb.npz", "signal_zz.npy", 2**20)  # unused 64 MiB
    monkeypatch.setenv(ENV_BUDGET, "32MiB")
    with pytest.raises(RecordError, match="memory budget"):
        Record.load(path)
    rec = Record.load(path, signals=REPLAY_SIGNALS)
    assert set(rec.signals) == set(REPLAY_SIGNALS)


@pytest.mark.parametrize(("span", "fps", "T"), [(3e4, 30.0, 50), (20.0, 1e5, 2001)])
def test_replay_frames_are_capped_at_the_samples_present(span, fps, T):
    """A 10 kB record spanning hours, or a huge --fps, allocates nothing per frame."""
    from toolkit.viz.replay import frame_indices

    t = np.linspace(0.0, span, T)
    tracemalloc.start()
    idx = frame_indices(t, fps)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    np.testing.assert_array_equal(idx, np.arange(T))
    assert peak < 40 * T + 100_000


def test_elteam_replay_of_a_record_spanning_3e6_seconds(tmp_path):
    """The whole command, in a capped child: unfixed, it allocated frames up to 4.4 GB."""
    code = f"""
import sys
import numpy as np
from toolkit.cli import main
from toolkit.scenario import load_scenario, parse_scenario
from toolkit.sim.loop import run_once
from toolkit.records.record import Record

d = load_scenario().to_dict()
d["sim"] = {{**d["sim"], "horizon": 0.02, "record_every": 4}}
rec = run_once(parse_scenario(d))
rec.signals["t"] = np.linspace(0.0, 3e6, rec.t.size)
rec.save({str(tmp_path / "long.npz")!r})
sys.exit(main(["replay", {str(tmp_path / "long.npz")!r}, "--html", {str(tmp_path / "r.html")!r}]))
"""
    rc, _out, err, rss = capped(code)
    assert rc == 0, err[-2000:]
    assert (tmp_path / "r.html").stat().st_size > 10_000
    assert rss < 1024
