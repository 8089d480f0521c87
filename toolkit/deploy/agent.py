"""The entry point of every deployed process: ``python -P -m toolkit.deploy.agent ROLE ...``.

``ROLE`` is ``follower:NAME``, ``leader``, ``plant``, ``recorder`` or ``hub``. Every
process reads the same scenario with the same overrides
(:class:`~toolkit.deploy.plan.DeployedRun`, flags ``--scenario``, ``--law``,
``--compensate``, ``--rate``, ``--horizon``) and joins the run ``--run-id`` over
Zenoh (``--listen``, ``--connect``, ``--zenoh-config``, ``--auth-file``,
``--listen-any``, ``--tls-ca``, ``--tls-cert``, ``--tls-key``). A follower
also needs its plan (``--plan FILE``, :mod:`toolkit.deploy.planning`); the recorder
writes the record to ``--out FILE``.

A follower process imports only what a follower may: the plant, the simulator
and Pinocchio are imported only in the ``plant`` and ``recorder`` branches.

Exit status: 0 done, 2 a refused input or a failed run (one line on stderr),
130 stopped by SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from toolkit.deploy.clock import SPIN, realtime_priority
from toolkit.deploy.flags import ROLES, run_flags, transport_flags
from toolkit.deploy.session import TlsFiles, Transport
from toolkit.deploy.timing import REALTIME_ROLES, TIMINGS, Waits
from toolkit.errors import DeployError, ToolkitError

if TYPE_CHECKING:  # the scenario, the laws and numba: not for the hub, which starts first
    from toolkit.deploy.plan import DeployedRun


def transport_of(args: argparse.Namespace, role: str = "") -> Transport:
    """The :class:`Transport` the flags describe for ``role`` (its mode: ``--mode``, else
    :func:`default_mode`)."""
    tls = None
    given = [args.tls_ca, args.tls_cert, args.tls_key]
    if any(given):
        if not all(given):
            raise DeployError("mutual TLS needs --tls-ca, --tls-cert and --tls-key together")
        tls = TlsFiles(args.tls_ca, args.tls_cert, args.tls_key)
    return Transport(
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        config_file=args.zenoh_config,
        auth_file=args.auth_file,
        tls=tls,
        allow_remote=args.listen_any,
        mode=args.mode or default_mode(role, args),
    )


def default_mode(role: str, args: argparse.Namespace) -> str:
    """The hub is the run's router; an agent that only connects (no ``--listen``) is its
    client, so every message goes through the router and none depends on two agents
    finding each other; an agent that listens is a peer."""
    if role == "hub":
        return "router"
    return "client" if args.connect and not args.listen else "peer"


def run_of(args: argparse.Namespace) -> DeployedRun:
    """The :class:`~toolkit.deploy.plan.DeployedRun` the flags describe."""
    from toolkit.deploy.plan import DeployedRun

    comp = None
    if args.compensate is not None:
        try:
            comp = json.loads(args.compensate)
        except json.JSONDecodeError as exc:
            raise DeployError(
                f'--compensate {args.compensate!r}: give false, true or "age" (JSON)'
            ) from exc
    return DeployedRun(args.scenario, args.law, comp, args.rate, args.horizon, args.timing)


def make_parser() -> argparse.ArgumentParser:
    """The agent's command line."""
    p = argparse.ArgumentParser(prog="python -m toolkit.deploy.agent", description=__doc__)
    p.add_argument("role", help="follower:NAME, leader, plant, recorder or hub")
    p.add_argument("--run-id", required=True, help="the run's id (32 hex characters)")
    p.add_argument("--plan", metavar="FILE", help="a follower's plan")
    p.add_argument("--out", metavar="FILE", help="the recorder's record (.npz)")
    p.add_argument("--raw-network", action="store_true", help="no link emulation")
    p.add_argument("--plugin", action="append", default=[], metavar="FILE",
                   help="a plug-in law file (repeatable)")  # fmt: skip
    p.add_argument("--ready-timeout", type=float, default=120.0,
                   help="longest wait for the other agents [s]")  # fmt: skip
    run_flags(p)
    transport_flags(p)
    return p


PLANT_SIDE = ("pinocchio", "yourdfpy", "example_robot_data", "toolkit.plant", "toolkit.sim")
"""Modules a follower process must never import."""


def plant_modules() -> list[str]:
    """The plant-side modules (:data:`PLANT_SIDE`) this process has imported."""
    return sorted(
        m for m in sys.modules if any(m == p or m.startswith(p + ".") for p in PLANT_SIDE)
    )


def run_hub(transport: Transport) -> int:
    """The run's router: a Zenoh session in router mode that forwards every message
    between the agents connected to it, and runs no Python code per message (so a busy
    agent never holds up the others' traffic). Runs until SIGTERM or SIGINT."""
    from toolkit.deploy.session import open_session

    session = open_session(transport)
    try:
        signal.pause()
    except KeyboardInterrupt:  # its one way to end: the launcher stops it last
        pass
    finally:
        session.close()
    return 0


def pacing_spin(waits: Waits) -> float:
    """How long an agent's pacer spins before each release [s]: not at all under a
    real-time timing (a real-time thread that spins holds a processor the others of the
    loop need; its sleep already ends on time), else :data:`~toolkit.deploy.clock.SPIN`."""
    return 0.0 if waits.realtime else SPIN


def steps_per_tick(scenario) -> int:
    """Plant steps per control period: the plant publishes its state, and the record has a
    row, at every control tick (the instants the followers sample)."""
    return max(1, round(1.0 / (float(scenario.controller.rate) * scenario.sim.step)))


STOPPING: list[int] = []
"""The signal that stopped this process, once one did."""


def _terminate(signum, frame) -> None:
    """SIGINT or SIGTERM: stop (``KeyboardInterrupt``). The recorder takes only the
    first one: a Ctrl-C in a terminal reaches every process of the group and the
    launcher's own SIGTERM follows, which must not cut short the writing of the
    partial record (the launcher still SIGKILLs a process that takes too long)."""
    if STOPPING and ROLE[0] == "recorder":
        return
    STOPPING.append(signum)
    raise KeyboardInterrupt


ROLE: list[str] = [""]
"""This process's role (set by :func:`main`)."""


def _run_follower(args: argparse.Namespace, sc, transport: Transport, waits: Waits) -> int:
    """The ``follower:NAME`` role: its plan, its agent, then the plant boundary checked."""
    from toolkit.deploy.follower import FollowerAgent
    from toolkit.deploy.plan import read_plan
    from toolkit.deploy.runtime import Runtime

    role = args.role
    if not args.plan:
        raise DeployError(f"{role}: give its plan with --plan FILE (elteam deploy --role makes it)")
    plan = read_plan(args.plan)
    if plan.name != role.split(":", 1)[1]:
        raise DeployError(f"{role}: the plan {args.plan} is {plan.name!r}'s")
    rt = Runtime(args.run_id, transport, plan.index)
    try:
        agent = FollowerAgent(sc, plan, rt, args.raw_network, start_timeout=args.ready_timeout,
                              state_wait=waits.state, spin=pacing_spin(waits))  # fmt: skip
        code = agent.run()
    finally:
        rt.close()
    leaked = plant_modules()
    if leaked:  # the boundary, checked in the running process itself
        raise DeployError(f"{role} imported plant-side modules: {', '.join(leaked)}")
    return code


def _run_recorder(args: argparse.Namespace, sc, transport: Transport, timing: str) -> int:
    """The ``recorder`` role: gather the run, then save the record (a partial one after
    a signal)."""
    from toolkit.deploy.recorder import RecorderAgent
    from toolkit.sim.assemble import assemble

    if not args.out:
        raise DeployError("recorder: give the record's path with --out FILE")
    agent = RecorderAgent(
        assemble(sc),
        args.run_id,
        ready_timeout=args.ready_timeout,
        record_every=steps_per_tick(sc),
        transport=transport,
        timing=timing,
    )
    try:
        record = agent.run()
    except KeyboardInterrupt:  # a signal in run()'s own clean-up: keep what it has
        from toolkit.deploy.wire import Stop

        if agent.stop_reason is None:
            agent.stop_reason, agent.interrupted_by = Stop.INTERRUPTED, "SIGINT or SIGTERM"
        record = agent.build_record()
    record.save(args.out)
    return 130 if STOPPING else 0


def run_agent(args: argparse.Namespace, as_program: bool = False) -> int:
    """Run the agent the parsed flags describe; its exit status.

    ``as_program``: this process is the agent's own program, so it may change the whole
    process (under a real-time timing, its scheduling: :func:`realtime_priority` with
    its role's priority, :data:`~toolkit.deploy.timing.REALTIME_ROLES`, before any
    session opens, so that the transport's threads share it)."""
    from toolkit.deploy.keys import Keys

    Keys(args.run_id)  # checks the id
    role = args.role
    transport = transport_of(args, role)
    waits = TIMINGS[args.timing]
    base = role.split(":", 1)[0]
    if as_program and waits.realtime and base in REALTIME_ROLES:
        print(f"{role}: runs at {realtime_priority(REALTIME_ROLES[base])}", flush=True)
    if role == "hub":  # forwards bytes: no scenario, no law (it starts first, and at once)
        return run_hub(transport)
    from toolkit.control.laws import load_plugin
    from toolkit.deploy.plan import deploy_scenario
    from toolkit.deploy.runtime import Runtime
    from toolkit.deploy.wire import LEADER

    for path in args.plugin:
        load_plugin(path)
    run = run_of(args)
    sc = deploy_scenario(run)
    if role.startswith("follower:"):
        return _run_follower(args, sc, transport, waits)
    if role == "leader":
        from toolkit.deploy.leader import LeaderAgent

        rt = Runtime(args.run_id, transport, LEADER)
        try:
            leader = LeaderAgent(sc, rt, args.raw_network, args.ready_timeout, pacing_spin(waits))
            return leader.run()
        finally:
            rt.close()
    if role == "plant":
        from toolkit.deploy.plant import PlantAgent, SimulatedPlant
        from toolkit.sim.assemble import assemble_team

        node = SimulatedPlant(assemble_team(sc))
        agent = PlantAgent(
            node,
            args.run_id,
            control_rate=sc.controller.rate,
            publish_every=steps_per_tick(sc),
            transport=transport,
            command_wait=waits.command,
            first_wait=waits.first,
            lockstep=waits.lockstep,
        )
        agent.run(start_timeout=args.ready_timeout)
        return 0
    if role == "recorder":
        return _run_recorder(args, sc, transport, run.timing)
    raise DeployError(f"unknown role {role!r}; give one of {', '.join(ROLES)}")


def main(argv: Sequence[str] | None = None, as_program: bool = False) -> int:
    """Parse the flags and run the agent (``as_program``: see :func:`run_agent`)."""
    args = make_parser().parse_args(argv)
    ROLE[0] = args.role
    old = signal.signal(signal.SIGTERM, _terminate), signal.signal(signal.SIGINT, _terminate)
    try:
        return run_agent(args, as_program)
    except KeyboardInterrupt:
        return 130
    except ToolkitError as exc:
        print(f"elteam {args.role}: {exc}", file=sys.stderr)
        return 2
    finally:  # called in-process (tests, an embedding program): its handlers back
        signal.signal(signal.SIGTERM, old[0])
        signal.signal(signal.SIGINT, old[1])


if __name__ == "__main__":
    from toolkit.deploy.clock import fine_timer_slack

    fine_timer_slack()  # a program of its own: its sleeps may be sharp
    sys.exit(main(as_program=True))


__all__ = [
    "PLANT_SIDE",
    "ROLE",
    "STOPPING",
    "default_mode",
    "main",
    "make_parser",
    "pacing_spin",
    "plant_modules",
    "run_agent",
    "run_hub",
    "run_of",
    "steps_per_tick",
    "transport_of",
]
