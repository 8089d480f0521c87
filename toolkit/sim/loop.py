"""The closed loop: plant, observers, channel and control laws, stepped with RK4.

This module only composes the others. Data flows one way::

    Scenario -> TeamPlant (plant side) + observers, laws (control side) -> simulate -> Record

The plant is touched through one call, ``(q, q', tau) -> q''``. The control laws
are handed only measurements ``(q, q')``, their own observer's output, and the
packets their neighbours sent ``T`` ago through the :class:`~toolkit.sim.channel.DelayLine`.

Integration. ``(q, q', W_hat)`` is advanced by classical fixed-step RK4, with
the control law evaluated at every stage (a continuous-time controller). The
observers' innovation state is advanced exactly by ``e^{(S - I) h}``, and the
leader by ``e^{S h}``. Delayed packets at stage times come from the channel's
interpolated history.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from toolkit.control.constraint import ErrorEnvelope, ExpCurve, OutputBounds
from toolkit.control.laws import (
    BarrierReached,
    ControlLaw,
    Measurement,
    Reference,
    group_by_joint_count,
)
from toolkit.control.network import RBFNetwork
from toolkit.control.observer import LEVELS, DistributedObserver
from toolkit.errors import ScenarioError, SimulationFault
from toolkit.plant.robot import Robot, load_robot
from toolkit.plant.team import TeamPlant
from toolkit.scenario import Scenario
from toolkit.sim.channel import DelayLine
from toolkit.sim.record import Record
from toolkit.urdf_gen import TABLE2, arm_urdf_text

BUILTIN_ROBOTS = {f"follower_{k + 1}": p for k, p in enumerate(TABLE2)}
"""Built-in robot names: the four Table-2 arms, generated on demand."""

DEFAULT_SPACING = 4.5
"""Distance between neighbouring bases of the default layout [m]."""


def load_follower(scenario: Scenario, i: int) -> Robot:
    """Load follower ``i``'s robot model from the scenario.

    Raises:
        RobotModelError: for a missing or unusable model.
        ScenarioError: for an unknown robot name or a joint-count mismatch.
    """
    spec = scenario.followers[i]
    if spec.kind == "robot":
        if spec.source not in BUILTIN_ROBOTS:
            raise ScenarioError(
                f"followers[{i}].robot",
                f"unknown robot name; built-in names are {sorted(BUILTIN_ROBOTS)}",
                spec.source,
            )
        robot = load_robot(arm_urdf_text(BUILTIN_ROBOTS[spec.source]), name=spec.name)
    else:
        path = Path(spec.source)
        if not path.is_absolute():
            path = Path(scenario.base_dir) / path
        robot = load_robot(path, name=spec.name)
    if robot.nv != len(spec.q0):
        raise ScenarioError(
            f"followers[{i}].q0",
            f"{spec.name} has {robot.nv} joints {list(robot.joint_names)}, q0 has {len(spec.q0)}",
            list(spec.q0),
        )
    return robot


def default_placements(n: int, spacing: float = DEFAULT_SPACING) -> list[np.ndarray]:
    """Bases on a square grid in the horizontal plane, ``spacing`` apart. Each (4, 4)."""
    cols = int(np.ceil(np.sqrt(n)))
    out = []
    for k in range(n):
        T = np.eye(4)
        T[0, 3] = (k % cols) * spacing
        T[1, 3] = (k // cols) * spacing
        out.append(T)
    return out


def _per_joint(value, offsets: np.ndarray, where: str) -> np.ndarray:
    """Broadcast a scalar / per-follower / per-follower-per-joint value to (nv,)."""
    n = len(offsets) - 1
    nv = int(offsets[-1])
    if not isinstance(value, list):
        return np.full(nv, float(value))
    if len(value) != n:
        raise ScenarioError(where, f"give one entry per follower ({n}), got {len(value)}", value)
    out = np.empty(nv)
    for i, v in enumerate(value):
        p = offsets[i + 1] - offsets[i]
        if isinstance(v, list):
            if len(v) != p:
                raise ScenarioError(f"{where}[{i}]", f"give one entry per joint ({p})", v)
            out[offsets[i] : offsets[i + 1]] = v
        else:
            out[offsets[i] : offsets[i + 1]] = float(v)
    return out


@dataclass
class _Group:
    """Followers sharing a joint count, evaluated as one vectorised law."""

    members: np.ndarray  # follower indices, shape (g,)
    joints: np.ndarray  # flat joint indices, shape (g, p)
    F: np.ndarray  # output maps, shape (g, p, m)
    law: ControlLaw
    envelope: ErrorEnvelope | OutputBounds


@dataclass
class ClosedLoop:
    """Everything :func:`simulate` assembles from a scenario, before it runs.

    Attributes:
        scenario: The scenario (with its law and compensation choice).
        plant: Team plant (plant side).
        observer: Distributed observers (control side).
        groups: Control laws, one per joint count.
        envelope: Constraint over all joints.
        offsets: Start of each follower's joints in flat vectors. Shape (n + 1,).
    """

    scenario: Scenario
    plant: TeamPlant
    observer: DistributedObserver
    groups: list[_Group]
    envelope: ErrorEnvelope | OutputBounds
    offsets: np.ndarray

    @property
    def joint_labels(self) -> list[str]:
        """``"<follower> joint <k>"`` per flat joint."""
        return [
            f"{f.name} joint {k + 1}" for f in self.scenario.followers for k in range(len(f.q0))
        ]


def build(scenario: Scenario) -> ClosedLoop:
    """Assemble and check the closed loop of a scenario without running it.

    Raises:
        ToolkitError: for any inconsistency (missing model, infeasible envelope, ...).
    """
    n = len(scenario.followers)
    robots = [load_follower(scenario, i) for i in range(n)]
    bases = [np.array(f.base) if f.base is not None else None for f in scenario.followers]
    grid = default_placements(n)
    placements = [b if b is not None else g for b, g in zip(bases, grid, strict=True)]
    plant = TeamPlant(
        robots, placements, gravity=scenario.sim.gravity, disturbance=scenario.sim.disturbance
    )
    counts = [r.nv for r in robots]
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(int)

    graph = scenario.graph()
    leader = scenario.leader.exosystem()
    observer = DistributedObserver(graph, leader, scenario.observer.compensate)

    c = scenario.constraint
    curves = []
    for label, spec in (("low", c.low), ("high", c.high)):
        where = (
            "constraint." + ("ka" if c.kind == "envelope" else "lower")
            if label == "low"
            else ("constraint." + ("kb" if c.kind == "envelope" else "upper"))
        )
        curves.append(
            ExpCurve(
                _per_joint(spec.offset, offsets, where + ".offset"),
                _per_joint(spec.amplitude, offsets, where + ".amplitude"),
                _per_joint(spec.rate, offsets, where + ".rate"),
            )
        )
    envelope = ErrorEnvelope(*curves) if c.kind == "envelope" else OutputBounds(*curves)

    law_name = scenario.controller.law
    gains = scenario.controller.gains[law_name]
    net = scenario.controller.network
    groups = []
    for p, members in group_by_joint_count(counts).items():
        joints = np.stack([np.arange(offsets[i], offsets[i + 1]) for i in members])
        if net.centers == "paper":
            network = RBFNetwork.paper(p, nodes=net.nodes, width=net.width)
        else:
            lim = robots[int(members[0])].limits
            network = RBFNetwork.scaled(lim.lower, lim.upper, lim.velocity, nodes=net.nodes)
        F = np.stack([scenario.output_map(int(i)) for i in members])
        groups.append(
            _Group(
                members, joints, F, ControlLaw(law_name, gains, network, p), envelope.take(joints)
            )
        )
    loop = ClosedLoop(scenario, plant, observer, groups, envelope, offsets)
    _check_feasible(loop)
    return loop


def _reference_flat(loop: ClosedLoop, est: np.ndarray) -> np.ndarray:
    """``F_i eta_i^(k)`` for k = 0, 1, 2 as flat joint vectors. Shape (3, nv)."""
    out = np.empty((3, loop.plant.nv))
    for g in loop.groups:
        out[:, g.joints] = np.einsum("gpm,gkm->kgp", g.F, est[g.members, :3])
    return out


def _check_feasible(loop: ClosedLoop) -> None:
    sc = loop.scenario
    q0 = np.concatenate([f.q0 for f in sc.followers])
    eta0 = np.array(sc.observer.eta0, dtype=float)
    q_r0 = _reference_flat(loop, np.repeat(eta0[:, None, :], LEVELS, axis=1))
    names = loop.joint_labels
    if isinstance(loop.envelope, ErrorEnvelope):
        loop.envelope.check_feasible(sc.sim.horizon, q0 - q_r0[0], names)
    else:
        leader = sc.leader.exosystem()
        times = np.linspace(0.0, sc.sim.horizon, 201)
        v = leader.state(times)
        q_ref = np.concatenate([v @ sc.output_map(i).T for i in range(len(sc.followers))], axis=1)
        loop.envelope.check_feasible(times, q_ref, q0, q_r0[0], names)


class _Recorder:
    """Preallocated signal buffers, one sample every ``every`` steps."""

    PER_JOINT = (
        "q",
        "qd",
        "q_leader",
        "q_r",
        "Z1",
        "Z2",
        "r",
        "tau_cmd",
        "tau",
        "tau_tv",
        "ka",
        "kb",
    )

    def __init__(self, n_samples: int, nv: int, n: int, m: int):
        self.size = 0
        self.data = {k: np.empty((n_samples, nv)) for k in self.PER_JOINT}
        self.data["t"] = np.empty(n_samples)
        self.data["eta"] = np.empty((n_samples, n, m))
        self.data["v"] = np.empty((n_samples, m))
        self.data["W_norm"] = np.empty((n_samples, n))

    def add(self, **values: np.ndarray | float) -> None:
        k = self.size
        for name, v in values.items():
            self.data[name][k] = v
        self.size += 1

    def signals(self) -> dict[str, np.ndarray]:
        return {k: v[: self.size].copy() for k, v in self.data.items()}


def _versions() -> dict[str, str]:
    out = {}
    for dist in ("elteam", "pin", "numpy", "scipy", "yourdfpy", "meshcat"):
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            out[dist] = importlib.metadata.version(dist)
    return out


def simulate(
    scenario: Scenario,
    *,
    progress: bool = False,
    callback: Callable[[float, np.ndarray], None] | None = None,
) -> Record:
    """Run a scenario's closed loop to its horizon, or until a fault or Ctrl-C.

    Args:
        scenario: The experiment, with ``controller.law`` and ``observer.compensate``
            chosen (see :meth:`Scenario.with_run`).
        progress: Show a tqdm progress bar.
        callback: Called as ``callback(t, q)`` at every recorded sample (e.g. a live
            viewer); ``q`` has shape (nv,).

    Returns:
        The record. Its ``meta["status"]`` is ``"complete"``, ``"fault"`` (with
        ``meta["fault"]`` saying when, which follower, which joint and what) or
        ``"interrupted"`` (Ctrl-C or SIGTERM); the signals up to the stop are kept.
    """
    loop = build(scenario)
    sc = loop.scenario
    plant, obs = loop.plant, loop.observer
    h = sc.sim.step
    n_steps = sc.sim.n_steps
    every = sc.sim.record_every
    n, m, nv = obs.n, obs.m, plant.nv
    leader = sc.leader.exosystem()

    # exact propagators of the leader and of the observers' innovation state
    E_leader = [leader.transition(c * h) for c in (0.0, 0.5, 1.0)]
    E_obs = [obs.propagator(c * h) for c in (0.0, 0.5, 1.0)]

    q = np.concatenate([f.q0 for f in sc.followers]).astype(float)
    qd = np.concatenate([f.qd0 for f in sc.followers]).astype(float)
    W = [np.zeros(g.law.weights_shape(len(g.members))) for g in loop.groups]
    eta0 = np.array(sc.observer.eta0, dtype=float)
    xi = obs.initial_innovation(eta0)
    v = leader.v0.copy()
    init_packet = np.zeros((n, LEVELS, m))
    init_packet[:, 0] = eta0
    channel = DelayLine(obs.follower_edges.source, obs.follower_edges.delay, h, init_packet)
    F_team = [sc.output_map(i) for i in range(n)]

    rec = _Recorder(n_steps // every + 1, nv, n, m)
    tau_prev = None
    tau_tv = np.zeros(nv)
    fault = None
    status = "complete"

    def evaluate(t, qs, qds, Ws, est):
        """Closed-loop derivative at one stage; returns (qdd, W_dots, signals)."""
        ref = _reference_flat(loop, est)
        tau_cmd = np.empty(nv)
        W_dots, sig = [], {}
        Z1 = np.empty(nv)
        Z2 = np.empty(nv)
        r = np.empty(nv)
        ka = np.empty(nv)
        kb = np.empty(nv)
        for gi, (g, Wg) in enumerate(zip(loop.groups, Ws, strict=True)):
            j = g.joints
            env = g.envelope.evaluate(t, ref[0][j], ref[1][j], ref[2][j])
            try:
                out = g.law(
                    Measurement(qs[j], qds[j]), Reference(ref[0][j], ref[1][j], ref[2][j]), env, Wg
                )
            except BarrierReached as exc:
                exc.group = gi
                raise
            tau_cmd[j] = out.tau
            W_dots.append(out.W_dot)
            Z1[j], Z2[j], r[j], ka[j], kb[j] = out.Z1, out.Z2, out.r, env.ka, env.kb
        tau = plant.saturate(tau_cmd)
        try:
            qdd = plant.acceleration(qs, qds, tau)
        except Exception as exc:  # Pinocchio raises RuntimeError and others
            raise _PlantRaised(exc) from exc
        sig.update(q_r=ref[0], Z1=Z1, Z2=Z2, r=r, tau_cmd=tau_cmd, tau=tau, ka=ka, kb=kb)
        return qdd, W_dots, sig

    def observe(k, stage, xi_stage, v_stage):
        return obs.estimate(xi_stage, channel.read(k, stage), obs.leader_packets(v_stage))

    def record(t, q, qd, v, est, sig, Ws):
        if callback is not None:
            callback(t, q)
        q_leader = np.concatenate([F @ v for F in F_team])
        wn = np.empty(n)
        for g, Wg in zip(loop.groups, Ws, strict=True):
            wn[g.members] = np.sqrt(np.einsum("glp,glp->g", Wg, Wg))
        rec.add(
            t=t, q=q, qd=qd, q_leader=q_leader, eta=est[:, 0], v=v, W_norm=wn, tau_tv=tau_tv, **sig
        )

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=n_steps,
            unit="step",
            unit_scale=True,
            desc=f"{sc.name}:{sc.controller.law}",
            mininterval=0.5,
            leave=False,
        )
    stop = _Interrupts()
    est0 = observe(0, 0, xi, v)
    k = 0
    t = 0.0
    wall = time.perf_counter()
    with stop:
        try:
            for k in range(n_steps + 1):
                t = k * h
                channel.push(k, est0)
                try:
                    qdd1, Wd1, sig = evaluate(t, q, qd, W, est0)
                except BarrierReached as exc:
                    fault = _barrier_fault(loop, exc, t)
                    break
                tau_tv += 0.0 if tau_prev is None else np.abs(sig["tau"] - tau_prev)
                tau_prev = sig["tau"]
                if k % every == 0:
                    record(t, q, qd, v, est0, sig, W)
                if k == n_steps or stop.requested:
                    break
                v_half, v1 = E_leader[1] @ v, E_leader[2] @ v
                xi_half, xi1 = xi @ E_obs[1].T, xi @ E_obs[2].T
                est_half = observe(k, 1, xi_half, v_half)
                est1 = observe(k, 2, xi1, v1)
                try:
                    a = 0.5 * h
                    q2, qd2 = q + a * qd, qd + a * qdd1
                    W2 = [Wg + a * d for Wg, d in zip(W, Wd1, strict=True)]
                    qdd2, Wd2, _ = evaluate(t + a, q2, qd2, W2, est_half)
                    q3, qd3 = q + a * qd2, qd + a * qdd2
                    W3 = [Wg + a * d for Wg, d in zip(W, Wd2, strict=True)]
                    qdd3, Wd3, _ = evaluate(t + a, q3, qd3, W3, est_half)
                    q4, qd4 = q + h * qd3, qd + h * qdd3
                    W4 = [Wg + h * d for Wg, d in zip(W, Wd3, strict=True)]
                    qdd4, Wd4, _ = evaluate(t + h, q4, qd4, W4, est1)
                except BarrierReached as exc:
                    fault = _barrier_fault(loop, exc, t + h)
                    break
                s = h / 6.0
                q = q + s * (qd + 2 * qd2 + 2 * qd3 + qd4)
                qd = qd + s * (qdd1 + 2 * qdd2 + 2 * qdd3 + qdd4)
                W = [
                    Wg + s * (d1 + 2 * d2 + 2 * d3 + d4)
                    for Wg, d1, d2, d3, d4 in zip(W, Wd1, Wd2, Wd3, Wd4, strict=True)
                ]
                if not (np.isfinite(q).all() and np.isfinite(qd).all()):
                    bad = int(np.flatnonzero(~(np.isfinite(q) & np.isfinite(qd)))[0])
                    fault = _joint_fault(
                        loop,
                        "non_finite",
                        t + h,
                        bad,
                        "the state became non-finite (diverging gains?)",
                    )
                    break
                xi, v, est0 = xi1, v1, est1
                if bar is not None and k % 200 == 0:
                    bar.update(200)
        except KeyboardInterrupt:
            stop.requested = "SIGINT"
        except _PlantRaised as exc:
            fault = {
                "kind": "plant",
                "time": t,
                "follower": None,
                "joint": None,
                "message": f"the plant raised {type(exc.error).__name__}: {exc.error}",
            }
        finally:
            if bar is not None:
                bar.close()
    wall = time.perf_counter() - wall
    if fault is not None:
        status = "fault"
    elif stop.requested:
        status = "interrupted"
    meta = {
        "followers": [f.name for f in sc.followers],
        "joint_offsets": [int(x) for x in loop.offsets],
        "joint_names": list(plant.joint_names),
        "law": sc.controller.law,
        "compensate": sc.observer.compensate,
        "status": status,
        "fault": fault,
        "interrupted_by": stop.requested or None,
        "steps_done": k,
        "wall_time": wall,
        "effort_limit": [float(x) for x in plant.effort_limit],
        "base_placements": [np.asarray(b).tolist() for b in plant.base_placements],
        "edges": [[e.source, e.target, e.delay] for e in sc.edges],
        "urdf": [r.urdf_text for r in plant.robots],
        "robots": [
            {
                "name": r.name,
                "source": r.source,
                "urdf_dir": str(Path(r.source).resolve().parent)
                if Path(r.source).is_file()
                else None,
                "package_dirs": [],
            }
            for r in plant.robots
        ],
        "scenario": sc.to_dict(),
        "versions": _versions(),
    }
    return Record(rec.signals(), meta)


def _barrier_fault(loop: ClosedLoop, exc: BarrierReached, t: float) -> dict:
    c = exc.crossing  # indices within the group that raised
    g = loop.groups[exc.group]
    follower = int(g.members[c.follower])
    name = loop.scenario.followers[follower].name
    return {
        "kind": "barrier",
        "time": t,
        "follower": name,
        "joint": c.joint,
        "message": (
            f"Z1 of {name} joint {c.joint + 1} reached its barrier: Z1 = {c.z1:.4g} rad, "
            f"envelope ({c.lower:.4g}, {c.upper:.4g})"
        ),
    }


def _joint_fault(loop: ClosedLoop, kind: str, t: float, flat_joint: int, what: str) -> dict:
    i = int(np.searchsorted(loop.offsets, flat_joint, side="right") - 1)
    name = loop.scenario.followers[i].name
    joint = flat_joint - int(loop.offsets[i])
    return {
        "kind": kind,
        "time": t,
        "follower": name,
        "joint": joint,
        "message": f"{name} joint {joint + 1}: {what}",
    }


class _PlantRaised(Exception):
    """Wraps an exception raised by the plant during a stage."""

    def __init__(self, error: BaseException) -> None:
        self.error = error
        super().__init__(str(error))


class _Interrupts:
    """Turns SIGINT and SIGTERM into a stop request, so the record stays valid."""

    def __init__(self) -> None:
        self.requested: str | None = None
        self._old: dict[int, object] = {}

    def _handler(self, signum, frame):
        self.requested = signal.Signals(signum).name

    def __enter__(self):
        import threading

        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc):
        for s, old in self._old.items():
            signal.signal(s, old)
        return False


def raise_on_fault(record: Record) -> None:
    """Raise :class:`SimulationFault` if the record ended on a fault."""
    f = record.meta.get("fault")
    if f:
        raise SimulationFault(f["kind"], f["time"], f["message"], f.get("follower"), f.get("joint"))


__all__ = [
    "ClosedLoop",
    "build",
    "default_placements",
    "load_follower",
    "raise_on_fault",
    "simulate",
]
