"""toolkit.deploy.launch: the paper team as separate processes on loopback.

Short deployments (each a few seconds of run time):

* the paper team under Algorithm 1 with age compensation, checked against its
  traced twin (the simulation of the packet timing the deployment measured);
* a follower killed with SIGKILL mid-run and restarted, while garbage is published
  on the run's keys: the others keep running, the recorder marks the outage, every
  bad message is counted and dropped;
* the plant (or the leader) killed mid-run: the run stops with a clear message
  naming it, the record is kept;
* ``elteam deploy`` sent SIGTERM or SIGINT mid-run (alone, or with its whole process
  group as Ctrl-C does): it exits with 130, leaves the partial record and no agent
  process behind; its leader killed mid-run: it exits with 1 and the record's fault
  names the leader;
* examples/deploy_paper.py runs and prints its timing and comparison.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
import types
from pathlib import Path

import numpy as np
import pytest

from toolkit.deploy.clock import RunClock
from toolkit.deploy.launch import DeployOptions, Launch, deploy
from toolkit.deploy.plan import DeployedRun
from toolkit.deploy.planning import make_plans, write_plan
from toolkit.deploy.session import Transport, open_session
from toolkit.deploy.wire import Decoder, Kind, Message, encode, read_start
from toolkit.errors import DeployError
from toolkit.interpreter import python_command, safe_env
from toolkit.records import Record

pytest.importorskip("zenoh")

# A deployment's processes never take the native block (the plant steps in Python), so
# the suite's second pass (ELTEAM_NATIVE=0) would only run the same deployments again.
pytestmark = pytest.mark.skipif(
    os.environ.get("ELTEAM_NATIVE") == "0",
    reason="deployments do not depend on the dynamics path; the native pass runs them",
)

AGREEMENT = 0.1
"""The bound this short run must keep: max |q_deploy - q_sim| over the run [rad]. The
target, 1e-2 rad, is met by the full 20 s run on a quiet machine (1.25e-3 rad,
docs/deploy.md); this 3 s run starts while its processes still settle, and a late
first tick's command in the transient has given up to 0.055 rad in CI, and once
0.133 rad with 2.7 % of the ticks late (the test then runs once more). A wrong law,
observer or packet timing gives differences of order 1 rad."""
LATE_LIMIT = 0.15
"""Above this share of late ticks the machine was too loaded to judge agreement. A late
tick costs the lockstep plant nothing while its command comes within 3/4 of a period;
the 3 s run here starts with most of its late ticks (6 % in CI, 4 % over 20 s)."""


def late_share(rec: Record) -> float:
    """Share of ticks that finished after their deadline or were skipped."""
    d = rec.meta.extra["deploy"]
    ticks = sum(d["ticks"].values())
    expected = len(d["ticks"]) * (rec.meta.extra["deploy"]["rate"] * rec.t[-1] + 1)
    late = sum(d["deadline_misses"].values()) + max(expected - ticks, 0)
    return late / max(expected, 1)


def test_paper_team_agrees_with_its_traced_twin(tmp_path):
    """Agreement depends on every command meeting the plant's wait, which a loaded
    machine cannot promise: a run that had late ticks and missed the bound is run once
    more (each attempt is checked in full; the failure names both)."""
    tried = []
    for attempt in range(2):
        res = deploy(
            DeployedRun(compensate="age", horizon=3.0),
            DeployOptions(out=str(tmp_path / f"try{attempt}"), check=True),
        )
        rec = Record.load(res.record)
        assert rec.meta.status == "complete", rec.meta.extra["deploy"]["stop_message"]
        assert set(res.exit_codes.values()) == {0}
        # every edge carried packets, and the packet ages are the 0.5 s delay plus the wire
        edges = rec.meta.extra["packet_edges"]
        assert sorted(set(rec["packet_edge"].tolist())) == list(range(len(edges)))
        age = rec["packet_age"]
        # (each process maps run time onto its monotonic clock to within a microsecond or
        # so; a hop on the wire takes tens of microseconds at the least)
        assert np.all(age >= 0.5 - 1e-9), f"packets younger than the delay: {np.sort(age)[:5]} s"
        assert np.median(age) < 0.5 + 0.02
        assert res.twin is not None and res.twin.is_file()
        late = late_share(rec)
        worst = max(res.comparison.max_q)
        tried.append(f"max |q_deploy - q_sim| = {worst:.3g} rad, {late:.1%} ticks late")
        if late > LATE_LIMIT:
            pytest.skip(f"machine too loaded to judge agreement: {late:.1%} of ticks late")
        if worst <= AGREEMENT or late == 0:
            break
    assert worst <= AGREEMENT, "; ".join(tried)


def test_real_time_timing_keeps_its_deadlines_from_the_first_tick(tmp_path):
    """The real-time timing: a free-running plant, no waits, SCHED_FIFO by role (or a
    logged refusal). Nothing timed is asserted, only what must hold on any machine."""
    res = deploy(
        DeployedRun(compensate="age", horizon=2.0, timing="real-time"),
        DeployOptions(out=str(tmp_path), check=False, keep_logs=True),
    )
    rec = Record.load(res.record)
    assert rec.meta.status == "complete", rec.meta.extra["deploy"]["stop_message"]
    assert set(res.exit_codes.values()) == {0}
    assert rec.meta.extra["deploy"]["timing"] == "real-time"
    follower, release = rec["tick_follower"], rec["tick_release"]
    for i in range(4):  # the first tick waited for the first state: none was skipped
        assert release[follower == i].min() == 0.0
    for role, prio in (("follower_f1", 10), ("hub", 10), ("plant", 5), ("recorder", 1)):
        log = (res.logs / f"{role}.log").read_text()
        said = re.search(r"runs at (SCHED_FIFO \d+|normal \(.*)", log)
        assert said is not None, log
        assert said[1] == f"SCHED_FIFO {prio}" or said[1].startswith("normal (")
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the launcher itself is unchanged
    # the record has every row of the run's grid, from the plant's log
    assert np.allclose(np.diff(rec.t), 1.0 / 200.0) and rec.t[-1] == pytest.approx(2.0)


class Watcher:
    """A session of the test's own on the run: it learns the run's clock from ``start``
    and can publish what a stranger on the run's keys would."""

    def __init__(self, launch: Launch) -> None:
        self.launch = launch
        self.run_id = launch.run_id
        self.session = open_session(Transport(connect=(launch.hub,), auth_file=launch.auth))
        self.clock = None
        self.decoder = Decoder(self.run_id)

        def on_start(sample):
            msg = self.decoder.decode(sample.payload.to_bytes(), Kind.CONTROL)
            got = read_start(msg.data) if msg is not None else None
            if got is not None and self.clock is None:
                self.clock = RunClock(got[0])

        self.sub = self.session.declare_subscriber(f"elteam/{self.run_id}/ctl/start", on_start)

    def now(self) -> float:
        """The run time [s] (``-inf`` before the start)."""
        return -np.inf if self.clock is None else self.clock.now()

    def garbage(self) -> int:
        """Publish one round of bad messages on f3's observer and command keys."""
        run_id, other = self.run_id, "0" * 32
        obs = f"elteam/{run_id}/obs/f1/f3"
        cmd = f"elteam/{run_id}/cmd/f3"
        tele = f"elteam/{run_id}/tele/f3"  # the recorder's own inputs count in the record
        good = encode(run_id, Message(Kind.OBSERVER, 0, 0, 0.1, np.zeros(12)))
        bad = (
            (obs, b"\x00\x01garbage"),  # malformed
            (obs, encode(other, Message(Kind.OBSERVER, 0, 1, 0.1, np.zeros(12)))),  # other run
            (obs, good[:-8]),  # truncated
            (cmd, encode(run_id, Message(Kind.COMMAND, 2, 0, 0.2, np.full(2, np.nan)))),
            (obs, good[:4] + bytes([9]) + good[5:]),  # unknown version
            (tele, b"\xff" * 40),  # malformed
            (tele, encode(other, Message(Kind.TELEMETRY, 2, 0, 0.1, np.zeros(4)))),  # other run
        )
        for key, payload in bad:
            self.session.put(key, payload)
        return len(bad)

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def run_until_recorder_exits(launch: Launch, act, limit: float = 180.0) -> None:
    """Call ``act()`` every 50 ms until the recorder exits (or ``limit`` [s] passes)."""
    deadline = time.monotonic() + limit
    while launch.procs["recorder"].poll() is None and time.monotonic() < deadline:
        act()
        time.sleep(0.05)


def test_killed_follower_rejoins_and_bad_messages_are_dropped(tmp_path):
    # a restarted process takes a few seconds to import and join: a long enough run
    launch = Launch(DeployedRun(compensate="age", horizon=8.0), DeployOptions(out=str(tmp_path)))
    record = tmp_path / "run.npz"
    state = {"killed": None, "restarted": None, "junk": 0}
    try:
        launch.start_all(record)
        watch = Watcher(launch)

        def act():
            t = watch.now()
            if t > 0.5:
                state["junk"] += watch.garbage()
            if state["killed"] is None and t > 1.0:
                os.kill(launch.procs["follower:f3"].pid, signal.SIGKILL)
                state["killed"] = t
            elif state["killed"] is not None and state["restarted"] is None and t > 1.5:
                plan = {p.name: p for p in make_plans(launch.scenario)}["f3"]
                path = write_plan(plan, launch.folder)
                launch.start("follower:f3", ["--connect", launch.hub, "--plan", str(path)])
                state["restarted"] = t

        run_until_recorder_exits(launch, act)
        watch.close()
    finally:
        launch.stop_all()
        launch.cleanup(keep=False)
    assert state["killed"] is not None and state["restarted"] is not None
    rec = Record.load(record)
    d = rec.meta.extra["deploy"]
    outages = [o for o in d["outages"] if o[0] == "f3" and o[2] is not None and o[2] - o[1] > 0.3]
    f3_back = rec["tick_release"][(rec["tick_follower"] == 2) & (rec["tick_release"] > 1.6)]
    assert outages, (state, f3_back[:3], rec.meta.status, d.get("stop_message"))  # f3 came back
    t_out, t_back = outages[0][1], outages[0][2]
    assert t_out <= state["killed"] + 0.1 and t_back >= state["restarted"] - 0.1
    # the others kept ticking through the outage; f3 ticked again after its restart
    tf, tr = rec["tick_follower"], rec["tick_release"]
    for i in (0, 1, 3):
        assert np.any((tf == i) & (tr > t_out) & (tr < t_back))
    assert np.any((tf == 2) & (tr > t_back))
    # f3's packets to f4 stop during the outage: f4 holds the last one it got (a loss)
    edges = [tuple(e) for e in rec.meta.extra["packet_edges"]]
    sends = rec["packet_send"][rec["packet_edge"] == edges.index(("f3", "f4"))]
    assert not np.any((sends > t_out + 0.05) & (sends < t_back - 0.05))
    # bad messages were counted and dropped, and nobody crashed
    assert state["junk"] > 0
    assert sum(d["dropped"].values()) > 0
    assert rec.meta.status == "complete"


@pytest.mark.parametrize("role", ["plant", "leader"])
def test_a_dead_plant_or_leader_stops_the_run_with_a_message_naming_it(tmp_path, role):
    launch = Launch(DeployedRun(horizon=6.0), DeployOptions(out=str(tmp_path)))
    record = tmp_path / "run.npz"
    killed = []
    try:
        launch.start_all(record)
        watch = Watcher(launch)

        def act():
            if not killed and watch.now() > 1.0:
                launch.procs[role].kill()
                killed.append(watch.now())

        run_until_recorder_exits(launch, act)
        watch.close()
    finally:
        launch.stop_all()
        launch.cleanup(keep=False)
    assert killed
    rec = Record.load(record)
    assert rec.meta.status == "fault"
    assert role in rec.meta.fault.message, rec.meta.fault.message
    assert rec.t[-1] < 6.0


def start_cli_deploy(out, horizon: float = 20.0, group: bool = False):
    """``elteam deploy --horizon H --out OUT`` as a child; its lines so far and the run's
    8-character id prefix (from its ``deploying ...`` line)."""
    cmd = python_command(
        "-m", "toolkit.cli", "deploy", "--horizon", f"{horizon:g}", "--out", str(out)
    )
    scratch = Path(out) / "tmp"  # the run folder a stopped or failed run keeps
    scratch.mkdir()
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=safe_env() | {"TMPDIR": str(scratch)},
        text=True,
        start_new_session=group,
    )
    lines: list[str] = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("deploying"):
            break
    found = re.search(r"run ([0-9a-f]{8})\b", "".join(lines))
    if not found:
        proc.kill()
        raise AssertionError("".join(lines) + proc.communicate()[0])
    return proc, lines, found.group(1)


def wait_run_time(proc, lines, prefix: str, t: float, limit: float = 240.0) -> None:
    """Wait until the run of ``proc`` reaches run time ``t`` [s]."""
    watch, _ = watch_run_of(prefix)
    try:
        deadline = time.monotonic() + limit
        while watch.now() < t and time.monotonic() < deadline:
            assert proc.poll() is None, "".join(lines)
            time.sleep(0.05)
        assert watch.now() >= t, "the run did not start"
    finally:
        watch.close()


def test_cli_names_a_dead_leader_and_records_the_fault(tmp_path):
    proc, lines, prefix = start_cli_deploy(tmp_path)
    try:
        wait_run_time(proc, lines, prefix, 1.0)
        (leader,) = [pid for pid, argv in agent_processes(prefix) if "leader" in argv]
        os.kill(leader, signal.SIGKILL)
        rest, _ = proc.communicate(timeout=180.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    out = "".join(lines) + rest
    assert proc.returncode == 1, out
    assert "leader" in out
    assert agent_processes(prefix) == [], out
    (path,) = tmp_path.glob("*_deploy.npz")
    rec = Record.load(path)
    assert rec.meta.status == "fault", (rec.meta.status, out)
    assert "leader" in rec.meta.fault.message
    assert rec.t[-1] < 20.0


def test_the_deploy_example_prints_its_timing_and_comparison(tmp_path):
    """examples/deploy_paper.py: the Python API from the scenario to the comparison."""
    example = Path(__file__).resolve().parents[1] / "examples" / "deploy_paper.py"
    cmd = python_command(str(example), "--horizon", "3", "--out", str(tmp_path))
    done = subprocess.run(
        cmd, capture_output=True, text=True, env=safe_env(), timeout=600, check=False
    )
    out = done.stdout + done.stderr
    assert done.returncode == 0, out
    assert "ticks " in out and "hop latency" in out
    assert list(tmp_path.glob("*_deploy.npz")), out
    if "no comparison: " in out:
        pytest.skip(f"machine too loaded for a traced twin: {out.split('no comparison: ')[1]}")
    assert "samples compared" in out
    assert list(tmp_path.glob("*_sim.npz"))


def test_a_refused_scenario_starts_no_process(tmp_path):
    with pytest.raises(DeployError, match="model-based"):
        deploy(DeployedRun(law="computed_torque"), DeployOptions(out=str(tmp_path)))


def agent_processes(run_prefix: str) -> list[tuple[int, list[str]]]:
    """The live agent processes of the run whose id starts with ``run_prefix``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().decode("utf-8", "replace").split("\0")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state == "Z" or "toolkit.deploy.agent" not in argv or "--run-id" not in argv:
            continue
        if argv[argv.index("--run-id") + 1].startswith(run_prefix):
            found.append((int(entry.name), argv))
    return found


def watch_run_of(run_prefix: str, limit: float = 240.0) -> tuple[Watcher, str]:
    """A :class:`Watcher` on a run started by another process (its hub and credentials
    read from its agents' command lines) and the run's full id."""
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        for _, argv in agent_processes(run_prefix):
            if "--connect" in argv and "--auth-file" in argv:
                probe = types.SimpleNamespace(
                    run_id=argv[argv.index("--run-id") + 1],
                    hub=argv[argv.index("--connect") + 1],
                    auth=argv[argv.index("--auth-file") + 1],
                )
                return Watcher(probe), probe.run_id
        time.sleep(0.1)
    raise AssertionError(f"no agent of run {run_prefix} appeared within {limit:g} s")


@pytest.mark.parametrize(
    "signum, group",
    [(signal.SIGTERM, False), (signal.SIGINT, False), (signal.SIGINT, True)],
    ids=["sigterm", "sigint", "ctrl-c"],
)
def test_a_signal_stops_the_launcher_and_keeps_the_partial_record(tmp_path, signum, group):
    """``group``: the signal goes to the whole process group, as Ctrl-C in a terminal
    sends it (every agent gets it too, then the launcher's own SIGTERM)."""
    proc, lines, prefix = start_cli_deploy(tmp_path, group=group)
    try:
        wait_run_time(proc, lines, prefix, 1.0)
        if group:
            os.killpg(proc.pid, signum)
        else:
            proc.send_signal(signum)
        rest, _ = proc.communicate(timeout=120.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    out = "".join(lines) + rest
    assert proc.returncode == 130, out
    assert agent_processes(prefix) == [], out
    records = list(tmp_path.glob("*_deploy.npz"))
    assert len(records) == 1, out
    rec = Record.load(records[0])
    assert rec.meta.status == "interrupted", out
    assert rec.t[-1] < 20.0
