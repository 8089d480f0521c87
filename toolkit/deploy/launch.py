"""``elteam deploy``: start a team's processes on this machine, supervise them, check the result.

:func:`deploy` runs one law of a scenario as separate processes on loopback:
the hub (a Zenoh router that forwards every message and runs no Python per
message), the recorder (the run's coordinator), the plant, the leader and one
process per follower, each ``python -P -m toolkit.deploy.agent ROLE ...``
(:mod:`toolkit.deploy.agent`) and each a client of the hub. It waits for the
recorder to write the record, and with ``check`` simulates the same scenario
with the deployment's measured packet timing (:func:`~toolkit.deploy.plan.traced_twin`)
and compares the two records.

The run's private folder (mode 0700) holds the per-run credentials (a fresh
user-password token every agent presents: nobody else on the machine can join
the run), each follower's plan and each process's log. Every child dies with
the launcher (``PR_SET_PDEATHSIG``); Ctrl-C or SIGTERM stops them all and keeps
the partial record.

:func:`run_role` runs a single agent (``elteam deploy --role ...``), so one team
can span several machines.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from toolkit.deploy.flags import ROLES
from toolkit.deploy.keys import new_run_id
from toolkit.deploy.plan import DeployedRun, deploy_scenario
from toolkit.deploy.planning import make_plans, write_plan
from toolkit.deploy.session import Transport, free_port, write_auth_file
from toolkit.errors import DeployError, ScenarioError
from toolkit.files import ensure_folder
from toolkit.interpreter import python_command, safe_env
from toolkit.records import Record
from toolkit.records.compare import Comparison, compare_records

_PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class DeployOptions:
    """How :func:`deploy` runs.

    Attributes:
        out: Folder the records go into.
        raw_network: Send packets at once instead of through the scenario's link models.
        check: Simulate the traced twin and compare it with the deployment.
        plugins: Plug-in law files every process loads.
        ready_timeout: Longest wait for every process to be ready [s].
        keep_logs: Keep the run folder (logs, plans) even when the run succeeds.
        log: Where progress lines go (default: nowhere).
    """

    out: str = "deploy"
    raw_network: bool = False
    check: bool = True
    plugins: tuple[str, ...] = ()
    ready_timeout: float = 120.0
    keep_logs: bool = False
    log: Callable[[str], None] | None = field(default=None, compare=False)


@dataclass
class DeployResult:
    """What a deployment left.

    Attributes:
        record: The deployment's record file.
        run_id: The run's id.
        exit_codes: Each process's exit status, by role.
        twin: The traced twin's record file (with ``check``), else ``None``.
        comparison: Deployment against the twin (with ``check``), else ``None``.
        logs: The run folder with the processes' logs, when kept.
        summary: The record's deployment figures (``meta.extra["deploy"]``).
        status: The record's status (``complete``, ``fault`` or ``interrupted``).
        fault: The fault's message when the run faulted, else ``None``.
        check_error: Why the traced twin could not be made (e.g. an edge whose
            packets all went unrecorded in a short run on a loaded machine), else ``None``.
    """

    record: Path
    run_id: str
    exit_codes: dict[str, int | None]
    twin: Path | None = None
    comparison: Comparison | None = None
    logs: Path | None = None
    summary: dict = field(default_factory=dict)
    status: str = "complete"
    fault: str | None = None
    check_error: str | None = None


def summary_line(d: dict) -> str:
    """One line of a deployment's timing figures (ticks, late ticks, jitter, latency)."""
    ticks = sum(d.get("ticks", {}).values())
    late = sum(d.get("deadline_misses", {}).values())

    def ms(key: str, q: str) -> str:
        v = (d.get(key) or {}).get(q)
        return "-" if v is None else f"{1e3 * v:.2f}"

    return (
        f"ticks {ticks}, late {late} ({late / max(ticks, 1):.2%}); tick jitter p50/p99 "
        f"{ms('tick_jitter', 'p50')}/{ms('tick_jitter', 'p99')} ms; hop latency p50/p99/max "
        f"{ms('hop_latency', 'p50')}/{ms('hop_latency', 'p99')}/{ms('hop_latency', 'max')} ms"
    )


def _die_with_parent() -> None:  # runs in the child before exec
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


class Launch:
    """The processes of one deployment on this machine.

    Args:
        run: The scenario as deployed.
        options: How to run.
    """

    def __init__(self, run: DeployedRun, options: DeployOptions) -> None:
        self.run, self.options = run, options
        self.say = options.log or (lambda line: None)
        self.scenario = deploy_scenario(run)
        self.run_id = new_run_id()
        self.folder = Path(tempfile.mkdtemp(prefix="elteam-deploy-"))
        self.auth, _, _ = write_auth_file(self.folder)
        self.port = free_port()
        self.hub = f"tcp/127.0.0.1:{self.port}"
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}

    def command(self, role: str, extra: list[str]) -> list[str]:
        """The command line of the agent ``role``."""
        args = ["-m", "toolkit.deploy.agent", role, "--run-id", self.run_id]
        args += [*self.run.to_args(), "--auth-file", self.auth]
        args += ["--ready-timeout", repr(self.options.ready_timeout)]
        for p in self.options.plugins:
            args += ["--plugin", str(p)]
        if self.options.raw_network:
            args.append("--raw-network")
        return python_command(*args, *extra)

    def start(self, role: str, extra: list[str]) -> subprocess.Popen:
        """Start the agent ``role`` with its log in the run folder."""
        log = self.folder / (role.replace(":", "_") + ".log")
        self.logs[role] = log
        with open(log, "wb") as fh:
            proc = subprocess.Popen(
                self.command(role, extra),
                stdout=fh,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=safe_env(),
                preexec_fn=_die_with_parent,
            )
        self.procs[role] = proc
        return proc

    def log_tail(self, role: str, lines: int = 5) -> str:
        """The last lines of ``role``'s log."""
        try:
            text = self.logs[role].read_text("utf-8", "replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])

    def start_all(self, record: Path) -> None:
        """Start the hub (the run's router), then the recorder (the coordinator), the
        plant, the leader and the followers, each a client of the hub."""
        connect = ["--connect", self.hub]
        self.start("hub", ["--listen", self.hub])
        self.wait_for_hub()
        self.start("recorder", [*connect, "--out", str(record)])
        self.start("plant", connect)
        self.start("leader", connect)
        for plan in make_plans(self.scenario):
            path = write_plan(plan, self.folder)
            self.start(f"follower:{plan.name}", [*connect, "--plan", str(path)])

    def stop_recorder(self, grace: float = 60.0) -> None:
        """SIGTERM the recorder and give it ``grace`` [s] to write the partial record.

        It publishes ``stop`` first, so the other agents end on their own.
        """
        proc = self.procs.get("recorder")
        if proc is None or proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=grace)

    def wait_for_hub(self, timeout: float = 120.0) -> None:
        """Wait until the hub listens on its port (each agent would wait for it too, but
        starting them after it spares them the retries).

        Raises:
            DeployError: the hub exited first, or did not listen within ``timeout`` [s].
        """
        deadline = time.monotonic() + timeout
        hub = self.procs["hub"]
        while True:
            with (
                contextlib.suppress(OSError),
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2),
            ):
                return
            if hub.poll() is not None:
                tail = self.log_tail("hub")
                raise DeployError(
                    f"the hub exited with status {hub.returncode} before it listened on "
                    f"{self.hub}" + (f":\n{tail}" if tail else "")
                )
            if time.monotonic() > deadline:
                raise DeployError(f"the hub did not listen on {self.hub} within {timeout:g} s")
            time.sleep(0.05)

    def stop_all(self, grace: float = 5.0) -> None:
        """SIGTERM every process still running, then SIGKILL what is left after ``grace`` [s]."""
        for proc in self.procs.values():
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    proc.send_signal(signal.SIGTERM)
        end = time.monotonic() + grace
        for proc in self.procs.values():
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=max(end - time.monotonic(), 0.01))
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()

    def supervise(self, lost_wait: float = 15.0) -> None:
        """Wait for the recorder; report a process that fails before it.

        A follower that dies leaves the others running (its packets stop, as a loss).
        A failed plant or leader ends the run: the recorder notices the silence and
        stops it as a fault naming the lost agent; one that has not within
        ``lost_wait`` [s] (the agent died before the start, say) is sent SIGTERM
        (it keeps what it has).
        """
        told: set[str] = set()
        recorder = self.procs["recorder"]
        nudge = math.inf
        while recorder.poll() is None:
            for role, proc in self.procs.items():
                code = proc.poll()
                if role in ("recorder", "hub") or code is None or role in told:
                    continue
                told.add(role)
                if code != 0:
                    tail = self.log_tail(role)
                    self.say(f"{role} exited with status {code}" + (f":\n{tail}" if tail else ""))
                    if role in ("plant", "leader", "hub"):
                        self.say(f"the run cannot go on without the {role}: stopping")
                        nudge = min(nudge, time.monotonic() + lost_wait)
            if time.monotonic() > nudge:
                nudge = math.inf
                with contextlib.suppress(ProcessLookupError):
                    recorder.send_signal(signal.SIGTERM)
            time.sleep(0.05)

    def codes(self) -> dict[str, int | None]:
        """Each process's exit status."""
        return {role: p.poll() for role, p in self.procs.items()}

    def cleanup(self, keep: bool) -> Path | None:
        """Remove the run folder unless ``keep``; the folder if kept."""
        if keep:
            return self.folder
        shutil.rmtree(self.folder, ignore_errors=True)
        return None


def deploy(run: DeployedRun | None = None, options: DeployOptions | None = None) -> DeployResult:
    """Deploy one law of a scenario as separate processes on loopback and record the run.

    Args:
        run: The scenario and overrides (default: the paper scenario, its law, 200 Hz).
        options: How to run (:class:`DeployOptions`).

    Returns:
        The record (and with ``options.check`` the traced twin and the comparison).

    Raises:
        ToolkitError: for a scenario the deployment refuses (before any process starts).
        DeployError: when the recorder writes no record; names the process that failed
            and shows its log.
    """
    run = run or DeployedRun()
    options = options or DeployOptions()
    launch = Launch(run, options)
    sc = launch.scenario
    out = ensure_folder(Path(options.out))
    record_path = out / f"{sc.name}_{sc.controller.law}_deploy.npz"
    launch.say(
        f"deploying {sc.name}: law {sc.controller.law}, {len(sc.followers)} followers at "
        f"{sc.controller.rate:g} Hz, {sc.sim.horizon:g} s, run {launch.run_id[:8]}"
    )
    interrupted = False
    old = signal.signal(signal.SIGTERM, lambda *a: (_ for _ in ()).throw(KeyboardInterrupt()))
    try:
        launch.start_all(record_path)
        launch.supervise()
    except KeyboardInterrupt:
        interrupted = True
        launch.say("stopping every process (the record keeps what was recorded)")
        launch.stop_recorder()
    finally:
        launch.stop_all()
        signal.signal(signal.SIGTERM, old)
    codes = launch.codes()
    if interrupted and not record_path.is_file():
        kept = launch.cleanup(keep=True)
        launch.say(f"interrupted before the recorder wrote a record; logs in {kept}")
        raise KeyboardInterrupt
    if not record_path.is_file():
        tail = launch.log_tail("recorder", 8)
        kept = launch.cleanup(keep=True)
        raise DeployError(
            f"the deployment wrote no record (recorder status {codes.get('recorder')}); "
            f"logs in {kept}" + (f"\n{tail}" if tail else "")
        )
    failed = any(c not in (0, None) for c in codes.values())
    result = DeployResult(record_path, launch.run_id, codes)
    result.logs = launch.cleanup(keep=options.keep_logs or failed or interrupted)
    launch.say(f"record: {record_path}")
    rec = Record.load(record_path, signals=("t",))
    deployed = rec.meta.extra.get("deploy", {})
    result.summary, result.status = deployed, rec.meta.status
    result.fault = rec.meta.fault.message if rec.meta.fault is not None else None
    launch.say(summary_line(deployed))
    if rec.meta.status != "complete":
        launch.say(f"the run did not complete ({rec.meta.status}): {deployed.get('stop_message')}")
    elif options.check and not interrupted:
        try:
            result.twin, result.comparison = check_against_simulation(launch.scenario, record_path)
            launch.say(f"traced twin: {result.twin}")
        except ScenarioError as exc:  # the record is sound; its trace is too thin to replay
            result.check_error = str(exc)
            launch.say(f"no traced twin: {exc}")
    if interrupted:
        raise KeyboardInterrupt
    return result


def check_against_simulation(scenario, record_path: Path) -> tuple[Path, Comparison]:
    """Simulate ``scenario`` with the timing the deployment measured; save and compare.

    Returns:
        The twin's record file (beside the deployment's, ``..._sim.npz``) and the comparison.
    """
    from toolkit.deploy.plan import traced_twin
    from toolkit.sim.assemble import assemble
    from toolkit.sim.loop import simulate

    twin = traced_twin(scenario, record_path)
    rec = simulate(assemble(twin))
    path = record_path.with_name(record_path.name.replace("_deploy.npz", "_sim.npz"))
    rec.save(path)
    return path, compare_records(Record.load(record_path), rec)


def run_role(
    run: DeployedRun,
    role: str,
    run_id: str,
    transport_args: list[str],
    out: str | None = None,
    raw_network: bool = False,
    plugins: tuple[str, ...] = (),
) -> int:
    """Run one agent of a team that spans machines (``elteam deploy --role``).

    A follower's plan is made here (it needs the plant model) into a private temporary
    file; the agent itself runs as a child process, which never imports the plant.

    Args:
        run: The scenario as deployed (the same flags on every machine).
        role: ``hub`` (the run's router, which every other agent connects to),
            ``recorder``, ``plant``, ``leader`` or ``follower:NAME``.
        run_id: The run's id (``toolkit.deploy.keys.new_run_id`` makes one; ``elteam
            deploy --role`` prints one when none is given).
        transport_args: The transport flags, as given (``--connect``, ``--listen``, ...).
        out: The recorder's record file.
        raw_network: No link emulation.
        plugins: Plug-in law files.

    Returns:
        The agent's exit status.
    """
    if role not in ("leader", "plant", "recorder", "hub") and not role.startswith("follower:"):
        raise DeployError(f"unknown role {role!r}; give one of {', '.join(ROLES)}")
    sc = deploy_scenario(run)
    extra = list(transport_args)
    folder = Path(tempfile.mkdtemp(prefix="elteam-role-"))
    try:
        if role.startswith("follower:"):
            name = role.split(":", 1)[1]
            plans = {p.name: p for p in make_plans(sc)}
            if name not in plans:
                raise DeployError(f"{role}: no follower {name!r} in {sorted(plans)}")
            extra += ["--plan", str(write_plan(plans[name], folder))]
        if role == "recorder":
            if not out:
                raise DeployError("--role recorder: give the record's folder with --out DIR")
            path = ensure_folder(Path(out)) / f"{sc.name}_{sc.controller.law}_deploy.npz"
            extra += ["--out", str(path)]
        args = ["-m", "toolkit.deploy.agent", role, "--run-id", run_id, *run.to_args(), *extra]
        for p in plugins:
            args += ["--plugin", str(p)]
        if raw_network:
            args.append("--raw-network")
        proc = subprocess.Popen(python_command(*args), env=safe_env(), preexec_fn=_die_with_parent)
        try:
            return proc.wait()
        except KeyboardInterrupt:
            proc.send_signal(signal.SIGTERM)
            return proc.wait()
    finally:
        shutil.rmtree(folder, ignore_errors=True)


__all__ = [
    "DeployOptions",
    "DeployResult",
    "Launch",
    "Transport",
    "check_against_simulation",
    "deploy",
    "run_role",
    "summary_line",
]
