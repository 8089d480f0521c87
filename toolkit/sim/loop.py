"""The closed loop: plant, observers, channel and control laws, stepped with RK4.

This module only composes the others. Data flows one way::

    Scenario -> TeamPlant (plant side) + observers, laws (control side) -> simulate -> Record

The plant is touched through one call, ``(q, q', tau) -> q''``. The control laws
are handed only measurements ``(q, q')``, their own observer's output, and the
packets their neighbours sent ``T`` ago through the :class:`~toolkit.sim.channel.DelayLine`.

Integration. ``(q, q', state)`` (``state``: the laws' adaptive state) is advanced
by classical fixed-step RK4, with the control law evaluated at every stage (a
continuous-time controller). The observers' innovation state is advanced exactly
by ``e^{(S - I) h}``, and the leader by ``e^{S h}``. Delayed packets at stage
times come from the channel's interpolated history.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from toolkit.control.constraint import ErrorEnvelope, ExpCurve, OutputBounds
from toolkit.control.laws import FollowerLaw, Law
from toolkit.control.laws.layout import (
    INPUT_ROWS,
    PER_JOINT_SIGNALS,
    START,
    decode_fault,
    record_width,
)
from toolkit.control.observer import LEVELS, DistributedObserver
from toolkit.errors import ScenarioError
from toolkit.interrupts import Interrupts as _Interrupts
from toolkit.plant.nominal import NominalModel
from toolkit.plant.robot import Robot, RobotOptionError
from toolkit.plant.sources import resolve_robot
from toolkit.plant.team import TeamPlant
from toolkit.scenario import Scenario
from toolkit.sim import controllers, kernels
from toolkit.sim.budget import block_steps
from toolkit.sim.inputs import envelope_table, input_rows
from toolkit.sim.links import ObserverLink, make_observer, min_delay
from toolkit.sim.meta import Fault, FaultKind, Status
from toolkit.sim.record import Record
from toolkit.sim.sampled import SampledDriver, run_sampled
from toolkit.sim.sensors import Sensors, parse_rate

DEFAULT_SPACING = 4.5
"""Distance between neighbouring bases of the default layout [m]."""


def load_follower(scenario: Scenario, i: int, validate: bool = True) -> Robot:
    """Load follower ``i``'s robot model from the scenario.

    The follower's ``robot`` (built-in or example-robot-data name), ``urdf``
    (path relative to the scenario file) or ``urdf_text``, with its ``joints``,
    ``lock``, ``package_dirs`` and limit overrides, goes through
    :func:`toolkit.plant.sources.resolve_robot` (which also checks Properties 1
    and 2 on a few samples).

    Raises:
        RobotModelError: for a missing or unusable model.
        ScenarioError: for a bad robot option (unknown robot name, ``joints`` or
            ``lock`` entry not in the model, bad override; the field is named) or
            a joint-count mismatch.
    """
    spec = scenario.followers[i]
    try:
        robot = resolve_robot(
            spec.source,
            spec.kind,
            name=spec.name,
            base_dir=scenario.base_dir,
            validate=validate,
            **spec.robot_options(),
        )
    except RobotOptionError as exc:
        option = spec.kind if exc.option in ("robot", "kind") else exc.option
        raise ScenarioError(f"followers[{i}].{option}", str(exc), exc.value) from exc
    if robot.nv != len(spec.q0):
        raise ScenarioError(
            f"followers[{i}].q0",
            f"{spec.name} has {robot.nv} joints {list(robot.joint_names)}, q0 has {len(spec.q0)}",
            list(spec.q0),
        )
    return robot


def _check_posture(scenario: Scenario, robots: list[Robot]) -> None:
    """Refuse a ``[leader.posture]`` leader that leaves a follower's joint limits."""
    from toolkit.control.leader import LeaderError, posture_leader

    posture = scenario.leader.posture
    if posture is None:
        return
    followers = scenario.followers
    try:
        posture_leader(
            [f.q0 for f in followers] if posture.nominal is None else posture.nominal,
            posture.amplitude,
            posture.omega,
            [r.limits.lower for r in robots],
            [r.limits.upper for r in robots],
            posture.margin,
            phase=posture.phase,
            velocity=[r.limits.velocity for r in robots],
            names=[f.name for f in followers],
            joint_names=[r.joint_names for r in robots],
        )
    except LeaderError as exc:
        raise ScenarioError("leader.posture", str(exc)) from exc


def default_placements(
    n: int,
    spacing: float | None = None,
    *,
    reaches: list[float] | None = None,
    margin: float = 0.5,
) -> list[np.ndarray]:
    """Bases on a square grid in the horizontal plane, ``spacing`` apart.

    Args:
        n: Number of followers.
        spacing: Distance between neighbouring bases [m]. Default
            ``2 max(reaches) + margin`` when ``reaches`` is given (no two arms can
            touch, see :attr:`toolkit.plant.robot.Robot.reach`), else
            :data:`DEFAULT_SPACING`.
        reaches: Reach of each robot [m].
        margin: Clearance between two fully stretched neighbours [m].

    Returns:
        n homogeneous transforms, each shape (4, 4).
    """
    if spacing is None:
        spacing = 2.0 * max(reaches) + margin if reaches else DEFAULT_SPACING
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


def group_by_joint_count(joint_counts: Sequence[int]) -> dict[int, np.ndarray]:
    """Followers grouped by their number of joints.

    Args:
        joint_counts: ``p_i`` per follower. Length n.

    Returns:
        ``{p: follower indices}``, in first-seen order.
    """
    groups: dict[int, list[int]] = {}
    for i, p in enumerate(joint_counts):
        groups.setdefault(int(p), []).append(i)
    return {p: np.array(ix, dtype=int) for p, ix in groups.items()}


@dataclass
class _Group:
    """Followers sharing a joint count: their references are computed together."""

    members: np.ndarray  # follower indices, shape (g,)
    joints: np.ndarray  # flat joint indices, shape (g, p)
    F: np.ndarray  # output maps, shape (g, p, m)
    envelope: ErrorEnvelope | OutputBounds
    input_start: int = 0  # where the group's input blocks start in an input row

    @property
    def F_T(self) -> np.ndarray:
        """``F`` transposed, shape (g, m, p)."""
        return self.F.transpose(0, 2, 1)

    @property
    def p(self) -> int:
        """Joints per follower."""
        return int(self.joints.shape[1])


@dataclass
class ClosedLoop:
    """Everything :func:`simulate` assembles from a scenario, before it runs.

    Attributes:
        scenario: The scenario (with its law and compensation choice).
        plant: Team plant (plant side).
        observer: Distributed observers (control side).
        groups: Followers by joint count, with their output maps and envelopes.
        envelope: Constraint over all joints.
        offsets: Start of each follower's joints in flat vectors. Shape (n + 1,).
        law: The run's control law.
        follower_laws: Each follower's data for the law (gains, constants, sizes).
        input_offsets: Start of each follower's (10, p) block in an input row.
        nominal: The nominal model, for a model-based law (plant side), else ``None``.
    """

    scenario: Scenario
    plant: TeamPlant
    observer: DistributedObserver
    groups: list[_Group]
    envelope: ErrorEnvelope | OutputBounds
    offsets: np.ndarray
    law: Law
    follower_laws: list[FollowerLaw]
    input_offsets: list[int]
    nominal: NominalModel | None = None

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
    _check_posture(scenario, robots)
    bases = [np.array(f.base) if f.base is not None else None for f in scenario.followers]
    grid = default_placements(n, reaches=[r.reach for r in robots])
    placements = [b if b is not None else g for b, g in zip(bases, grid, strict=True)]
    plant = TeamPlant(
        robots, placements, gravity=scenario.sim.gravity, disturbance=scenario.sim.disturbance
    )
    counts = [r.nv for r in robots]
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(int)

    graph = scenario.graph()
    observer = make_observer(scenario, graph)
    envelope = _envelope(scenario, offsets)

    groups = []
    input_offsets = [0] * n
    start = 0
    for p, members in group_by_joint_count(counts).items():
        joints = np.stack([np.arange(offsets[i], offsets[i + 1]) for i in members])
        F = np.stack([scenario.output_map(int(i)) for i in members])
        groups.append(_Group(members, joints, F, envelope.take(joints), input_start=start))
        for k, i in enumerate(members):  # a group's input blocks are contiguous
            input_offsets[int(i)] = start + k * INPUT_ROWS * p
        start += len(members) * INPUT_ROWS * p
    law, follower_laws = controllers.follower_laws(scenario, robots)
    nominal = None
    if law.needs_nominal:
        nominal = controllers.nominal_model(scenario, robots, placements)
    loop = ClosedLoop(
        scenario,
        plant,
        observer,
        groups,
        envelope,
        offsets,
        law,
        follower_laws,
        input_offsets,
        nominal,
    )
    _check_feasible(loop)
    return loop


def _envelope(scenario: Scenario, offsets: np.ndarray) -> ErrorEnvelope | OutputBounds:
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
    return ErrorEnvelope(*curves) if c.kind == "envelope" else OutputBounds(*curves)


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


STREAM_BYTES = 256 * 2**20
"""Record buffers larger than this are streamed to an unlinked file on disk."""


def _record_buffer(shape: tuple[int, int]) -> np.ndarray:
    """A zeroed float buffer; memory-mapped to an anonymous temporary file when large."""
    if shape[0] * shape[1] * 8 <= STREAM_BYTES:
        return np.zeros(shape)
    fh = tempfile.TemporaryFile(prefix="elteam-record-")  # noqa: SIM115 - lives with the map
    fh.truncate(shape[0] * shape[1] * 8)
    return np.memmap(fh, dtype=np.float64, mode="r+", shape=shape)


def _powers(E: np.ndarray, count: int) -> np.ndarray:
    """``E^0 .. E^(count-1)`` by repeated products; round-off grows ~linearly.

    Returns:
        Shape (count, m, m).
    """
    out = np.empty((count, *E.shape))
    out[0] = np.eye(E.shape[0])
    for s in range(1, count):
        out[s] = out[s - 1] @ E
    return out


class _ReferenceStream:
    """The observers' side of the loop, computed ahead in blocks of steps.

    The observers depend on the leader and on each other's packets only, never on
    the plant, so a block of ``B`` steps (``B h`` no longer than the shortest
    follower-edge delay) can be computed at once: every packet it reads was sent
    before the block starts. For each block this yields, at every half step, the
    reference ``q_r = F_i eta_i`` with two derivatives and the envelope with two
    derivatives, packed as rows of the array the compiled laws read.
    """

    def __init__(self, loop: ClosedLoop, max_block: int = 500) -> None:
        sc = loop.scenario
        obs = loop.observer
        self.loop = loop
        self.obs = obs
        h = sc.sim.step
        self.h = h
        leader = sc.leader.exosystem()
        # one observer per edge set: the graph's, or each of a switching schedule's
        observers = [obs]
        self.switches: list[tuple[int, int]] = [(0, 0)]
        if sc.switching is not None:
            observers = [make_observer(sc, g) for g in sc.switching.graphs()]
            self.switches = sc.switching.switch_steps(h, sc.sim.n_steps)
        # a block holds (2B+1) n 4 m floats of estimates: capped near 32 MB
        shortest = min(min_delay(sc, o) for o in observers)
        self.block = block_steps(obs.n, obs.m, shortest, h, max_block)
        self.E_obs = _powers(obs.propagator(0.5 * h), 2 * self.block + 1)  # (2B+1, m, m)
        self.E_leader = _powers(leader.transition(0.5 * h), 2 * self.block + 1)
        n, m = obs.n, obs.m
        eta0 = np.array(sc.observer.eta0, dtype=float)
        self.v = leader.v0.copy()
        self.links = [ObserverLink(sc, o, self.block) for o in observers]
        self.active = self.switches[0][1]
        self.switches = self.switches[1:]
        link = self.links[self.active]
        self.obs = link.obs
        self.xi = link.innovation(0, eta0, self.v)
        # F per flat joint and the follower each joint belongs to
        nv = int(loop.offsets[-1])
        self.F_flat = np.zeros((nv, m))
        self.owner = np.zeros(nv, dtype=int)
        for i in range(n):
            sl = slice(loop.offsets[i], loop.offsets[i + 1])
            self.F_flat[sl] = sc.output_map(i)
            self.owner[sl] = i
        self.nv = nv
        self.offsets = np.asarray(loop.offsets, dtype=np.int64)
        self.input_offsets = np.asarray(loop.input_offsets, dtype=np.int64)
        self.envelope = envelope_table(loop.envelope, nv)
        self.k0 = 0
        first = link.estimate_at(0, self.xi, self.v)
        for each in self.links:
            each.push_many(0, first[None])
        self.eta = first[:, 0]

    @property
    def channel(self):
        """The active link's interpolating DelayLine (``None`` with timestamped packets)."""
        return self.links[self.active].channel

    def _switch(self) -> None:
        """At a switching instant: the next observer takes over, its estimates continuous."""
        _, g = self.switches.pop(0)
        self.active = g
        link = self.links[g]
        self.obs = link.obs
        self.xi = link.innovation(self.k0, self.eta, self.v)

    def next_block(self, n_steps: int):
        """Compute the next ``B`` steps (fewer at the end of the horizon or a switch).

        Returns:
            ``(k0, B, RE, eta, v)``: first step, steps in the block, input rows at the
            ``2 B + 1`` half steps (shape (2B+1, 10 nv): each follower's (10, p) block
            of ``q_r`` and three derivatives, then the envelope), estimates ``eta`` and leader
            states ``v`` at the ``B + 1`` step times (shapes (B+1, n, m), (B+1, m)).
        """
        if self.switches and self.switches[0][0] <= self.k0:
            self._switch()
        B = min(self.block, n_steps - self.k0)
        if self.switches:
            B = min(B, self.switches[0][0] - self.k0)
        S = 2 * B + 1
        m = self.obs.m
        k0 = self.k0
        u = k0 + 0.5 * np.arange(S)
        link = self.links[self.active]
        est = link.estimate_block(self.xi, self.E_obs[:S], self.v, self.E_leader[:S], u)
        for each in self.links:
            each.push_many(k0, est[0::2])
        v = (self.E_leader[:S].reshape(S * m, m) @ self.v).reshape(S, m)
        RE = np.empty((S, INPUT_ROWS * self.nv))  # each follower's (10, p) input block
        kind, curves = self.envelope
        input_rows(est, u * self.h, self.F_flat, kind, curves, self.offsets, self.input_offsets, RE)
        self.xi, self.v = self.xi @ self.E_obs[S - 1].T, v[-1]
        self.eta = est[-1, :, 0]
        self.k0 = k0 + B
        return k0, B, RE, est[0::2, :, 0], v[0::2]


def _versions() -> dict[str, str]:
    out = {}
    for dist in ("elteam", "pin", "numpy", "scipy", "numba", "yourdfpy", "meshcat"):
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            out[dist] = importlib.metadata.version(dist)
    return out


def simulate(
    scenario: Scenario,
    *,
    progress: bool = False,
    callback: Callable[[float, np.ndarray], None] | None = None,
    loop: ClosedLoop | None = None,
) -> Record:
    """Run a scenario's closed loop to its horizon, or until a fault or Ctrl-C.

    Args:
        scenario: The experiment, with ``controller.law`` and ``observer.compensate``
            chosen (see :meth:`Scenario.with_run`).
        progress: Show a tqdm progress bar.
        callback: Called as ``callback(t, q)`` with recorded samples about 30 times
            per simulated second (every sample if the record is sparser), e.g. for
            a live viewer; ``q`` has shape (nv,).
        loop: The assembled closed loop of ``scenario``, from :func:`build`, to reuse
            a plant across runs (e.g. repeated benchmark runs of a large team).

    Returns:
        The record. Its ``meta.status`` is ``complete``, ``fault`` (with
        ``meta.fault`` saying when, which follower, which joint and what) or
        ``interrupted`` (Ctrl-C or SIGTERM); the signals up to the stop are kept.
    """
    stop = _Interrupts()
    with stop:  # a signal from here on yields a partial record, never a lost one
        return _simulate(scenario, progress, callback, loop, stop)


def _simulate(scenario, progress, callback, loop, stop) -> Record:
    if loop is None:
        loop = build(scenario)
    elif loop.scenario != scenario:
        raise ValueError("simulate: `loop` was built from another scenario; call build(scenario)")
    sc = loop.scenario
    plant = loop.plant
    h = sc.sim.step
    n_steps = sc.sim.n_steps
    every = sc.sim.record_every
    n, m, nv = loop.observer.n, loop.observer.m, plant.nv
    aba, model, data, scale = plant.forward_dynamics_call()
    max_sat = sc.sim.max_saturation if sc.sim.max_saturation is not None else np.inf
    law = loop.law
    packed = controllers.pack(
        law,
        loop.follower_laws,
        loop.offsets,
        loop.input_offsets,
        effort=plant.effort_limit,
        h=h,
        scale=scale,
        max_saturation=max_sat,
    )
    buf = kernels.StageBuffers(packed)
    work, ipar = buf.work, buf.iparams
    buf.q[:] = np.concatenate([f.q0 for f in sc.followers])
    buf.qd[:] = np.concatenate([f.qd0 for f in sc.followers])
    Xq, Xqd, tau_aba = buf.q, buf.qd, buf.tau_aba
    Xsq, Xsqd = buf.qs, buf.qds
    n_rows = n_steps // every + 1
    n_extra = len(law.signals)
    rec = _record_buffer((n_rows, record_width(nv, n, n_extra)))
    streamed = isinstance(rec, np.memmap)
    faults: list[Fault] = []
    continue_saturation = sc.sim.on_fault == "continue"
    rec_eta = _record_buffer((n_rows, n * m)).reshape(n_rows, n, m)
    rec_v = _record_buffer((n_rows, m))
    stage, stage_mid = kernels.stage, kernels.stage_mid
    if loop.nominal is not None:
        stage, stage_mid = _nominal_stages(loop.nominal, buf)
    COMBINE, STAGE2, STAGE3, STAGE4 = (
        kernels.COMBINE,
        kernels.STAGE2,
        kernels.STAGE3,
        kernels.STAGE4,
    )

    stream = _ReferenceStream(loop)
    cb_every = max(1, round(1.0 / (30.0 * every * h))) if callback is not None else 0
    fault = None
    status = Status.COMPLETE
    rows_done = 0
    k_done = 0  # steps completed
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=n_steps,
            unit="step",
            unit_scale=True,
            mininterval=0.5,
            leave=False,
            desc=f"{sc.name}:{sc.controller.law}" + (":comp" if sc.observer.compensate else ""),
        )
    path, native = _choose_path(loop, packed, stream, buf, every)
    wall = time.perf_counter()
    meas = None
    try:
        if sc.controller.sampled:  # sampled-data control, zero-order hold
            wall = time.perf_counter()
            fault, k_done, rows_done, meas = _run_sampled(
                loop, buf, stream, rec, rec_eta, rec_v, faults, stop, callback, cb_every
            )
        elif native is not None:
            fault, k_done, rows_done, wall = _run_native(
                loop, native, n_steps, rec, rec_eta, rec_v, faults, bar, stop, callback, cb_every
            )
        else:
            k0, B, RE, eta_b, v_b = stream.next_block(n_steps)
            code = stage(START, work, ipar, tau_aba, RE, 0, rec, 0)
            if code != -1:
                fault = _stage_fault(loop, code, 0.0)
            else:
                rows_done = 1
            wall = time.perf_counter()  # the loop proper: compiled code is loaded by now
            while fault is None and not stop.requested:
                # record the observer side of this block's step times
                ks = np.arange(k0, k0 + B + 1)
                sel = ks % every == 0
                rows = ks[sel] // every
                rec_eta[rows] = eta_b[sel]
                rec_v[rows] = v_b[sel]
                if B == 0:
                    break
                for j in range(B):
                    s = 2 * j
                    k = k0 + j
                    try:
                        qdd = aba(model, data, Xq, Xqd, tau_aba)
                        c2 = stage_mid(STAGE2, work, ipar, qdd, RE, s + 1)
                        if c2 != -1:
                            fault = _stage_fault(loop, c2, (k + 0.5) * h)
                            break
                        qdd = aba(model, data, Xsq, Xsqd, tau_aba)
                        c3 = stage_mid(STAGE3, work, ipar, qdd, RE, s + 1)
                        if c3 != -1:
                            fault = _stage_fault(loop, c3, (k + 0.5) * h)
                            break
                        qdd = aba(model, data, Xsq, Xsqd, tau_aba)
                        c4 = stage_mid(STAGE4, work, ipar, qdd, RE, s + 2)
                        if c4 != -1:
                            fault = _stage_fault(loop, c4, (k + 1) * h)
                            break
                        qdd = aba(model, data, Xsq, Xsqd, tau_aba)
                    except Exception as exc:
                        fault = Fault(
                            FaultKind.PLANT, k * h, f"the plant raised {type(exc).__name__}: {exc}"
                        )
                        break
                    row = (k + 1) // every if (k + 1) % every == 0 else -1
                    c1 = stage(COMBINE, work, ipar, qdd, RE, s + 2, rec, row)
                    if c1 != -1:
                        entry = _stage_fault(loop, c1, (k + 1) * h)
                        if entry.kind == FaultKind.SATURATION and continue_saturation:
                            faults.append(entry)
                        else:
                            fault = entry
                            break
                    k_done = k + 1
                    if row >= 0:
                        rows_done = row + 1
                        if cb_every and row % cb_every == 0:
                            callback(row * every * h, rec[row, :nv].copy())
                    if stop.requested:
                        break
                if bar is not None:
                    bar.update(k_done - bar.n)
                if fault is not None or stop.requested or k_done >= n_steps:
                    break
                k0, B, RE, eta_b, v_b = stream.next_block(n_steps)
    except KeyboardInterrupt:
        stop.requested = stop.requested or "SIGINT"
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall
    if fault is not None:
        status = Status.FAULT
    elif stop.requested:
        status = Status.INTERRUPTED
    if fault is not None:
        faults.append(fault)
    signals = {"t": np.arange(rows_done) * (every * h)}
    take = (lambda a: a) if streamed else np.copy  # a streamed buffer is not copied to memory
    for k, name in enumerate((*PER_JOINT_SIGNALS, *(sig.name for sig in law.signals))):
        signals[name] = take(rec[:rows_done, k * nv : (k + 1) * nv])
    signals["W_norm"] = take(rec[:rows_done, (len(PER_JOINT_SIGNALS) + n_extra) * nv :])
    if meas is not None:  # what the sampled laws measured (held between samples)
        signals["q_meas"], signals["qd_meas"] = (take(x[:rows_done]) for x in meas)
    signals["eta"] = take(rec_eta[:rows_done])
    signals["v"] = take(rec_v[:rows_done])
    signals["q_leader"] = signals["v"] @ stream.F_flat.T
    meta = {
        **team_meta(loop),
        "law": sc.controller.law,
        "law_origin": law.origin,
        "law_signals": [sig._asdict() for sig in law.signals],
        "model_based": law.needs_nominal,
        "nominal": loop.nominal.described if loop.nominal is not None else None,
        "barrier": law.barrier,
        "compensate": sc.observer.compensate,
        "advance": sc.observer.mode,
        "controller_rate": sc.controller.rate,
        "switching": None if sc.switching is None else sc.switching.assumption(),
        "sampled": sc.controller.sampled,
        "channel": sc.channel.describe() | {"packets": sc.packet_mode},
        "status": status,
        "partial": status != Status.COMPLETE,
        "fault": fault,
        "faults": faults,
        "interrupted_by": stop.requested or None,
        "steps_done": k_done,
        "wall_time": wall,
        "dynamics": path,
        "step": h,
        "record_every": every,
        "scenario": sc.to_dict(),
        "versions": _versions(),
    }
    return Record(signals, meta)


def _run_sampled(loop, buf, stream, rec, rec_eta, rec_v, faults, stop, callback, cb_every):
    """The sampled-data loop (:mod:`toolkit.sim.sampled`); ``(fault, steps, rows, meas)``."""
    sc, plant = loop.scenario, loop.plant
    h, n_steps, every = sc.sim.step, sc.sim.n_steps, sc.sim.record_every
    r = parse_rate(sc.controller.rate, h) if sc.controller.rate is not None else 1
    sensors = Sensors(
        sc.controller.sensor,
        [f.name for f in sc.followers],
        loop.offsets,
        n_steps // r + 1,
        _per_joint,
    )
    fill = None
    if loop.nominal is not None:
        loop.nominal.bind(buf.nominal)
        fill = loop.nominal.fill
    aba, model, data, _ = plant.forward_dynamics_call()
    driver = SampledDriver(buf, aba, model, data, r, sensors, fill)
    n_rows = rec.shape[0]
    meas = (_record_buffer((n_rows, plant.nv)), _record_buffer((n_rows, plant.nv)))
    nv = plant.nv

    def on_row(row: int) -> None:
        if cb_every and row % cb_every == 0:
            callback(row * every * h, rec[row, :nv].copy())

    fault, k_done, rows_done = run_sampled(
        driver,
        stream,
        n_steps,
        every,
        rec,
        rec_eta,
        rec_v,
        meas,
        lambda code, t: _stage_fault(loop, code, t),
        faults,
        sc.sim.on_fault == "continue",
        stop,
        on_row,
    )
    return fault, k_done, rows_done, meas


def team_meta(loop: ClosedLoop) -> dict:
    """What a viewer needs to draw the team: names, URDFs, placements, graph.

    Keys: ``followers``, ``joint_offsets``, ``joint_names``, ``effort_limit``,
    ``base_placements``, ``edges``, ``urdf`` (texts), ``robots`` (name, source,
    ``urdf_dir`` and ``package_dirs`` for mesh lookup).
    """
    plant, sc = loop.plant, loop.scenario
    robots = []
    for r in plant.robots:
        urdf_dir = getattr(r, "urdf_dir", None)
        if urdf_dir is None and Path(r.source).is_file():
            urdf_dir = str(Path(r.source).resolve().parent)
        robots.append(
            {
                "name": r.name,
                "source": r.source,
                "urdf_dir": urdf_dir,
                "package_dirs": [str(p) for p in getattr(r, "package_dirs", ())],
            }
        )
    return {
        "followers": [f.name for f in sc.followers],
        "joint_offsets": [int(x) for x in loop.offsets],
        "joint_names": list(plant.joint_names),
        "effort_limit": [float(x) for x in plant.effort_limit],
        "base_placements": [np.asarray(b).tolist() for b in plant.base_placements],
        "edges": [[e.source, e.target, e.delay] for e in sc.edges],
        "urdf": [r.urdf_text for r in plant.robots],
        "robots": robots,
    }


_FAULT_KINDS = {
    "barrier": FaultKind.BARRIER,
    "non_finite": FaultKind.NON_FINITE,
    "saturation": FaultKind.SATURATION,
}


def _stage_fault(loop: ClosedLoop, code: int, t: float) -> Fault:
    """Fault entry for a compiled-stage return code (see ``layout.decode_fault``)."""
    kind, joint = decode_fault(code, int(loop.offsets[-1]))
    if kind == "barrier":
        return _joint_fault(loop, FaultKind.BARRIER, t, joint, "Z1 reached its barrier")
    if kind == "non_finite":
        what = "the state became non-finite (diverging gains?)"
        return _joint_fault(loop, FaultKind.NON_FINITE, t, joint, what)
    limit = loop.scenario.sim.max_saturation
    what = f"the torque command stayed beyond the effort limit for more than {limit} s"
    return _joint_fault(loop, _FAULT_KINDS[kind], t, joint, what)


def _nominal_stages(nominal: NominalModel, buf: kernels.StageBuffers) -> tuple[Callable, Callable]:
    """``(stage, stage_mid)`` of a model-based law: the nominal terms are evaluated at the
    stage state between :func:`kernels.advance` and :func:`kernels.finish`."""
    advance, finish, ok = kernels.advance, kernels.finish, kernels.OK
    qs, qds, work = buf.qs, buf.qds, buf.work
    nominal.bind(buf.nominal)
    fill = nominal.fill

    def stage(which, work_, ipar, qdd, RE, s, rec, row):
        code = advance(which, work_, ipar, qdd)
        if code != ok:
            return code
        fill(qs, qds, work)
        return finish(which, work_, ipar, RE, s, rec, row)

    def stage_mid(which, work_, ipar, qdd, RE, s):
        return stage(which, work_, ipar, qdd, RE, s, RE, -1)

    return stage, stage_mid


_NOTICES: set[str] = set()


def _choose_path(loop: ClosedLoop, packed, stream, buf, every):
    """``(path, native)``: the forward-dynamics path of this run, and the native block
    (``None`` on the Python ``aba`` path). A model-based law runs on the Python path."""
    from toolkit.plant.native import NATIVE, PYTHON_ABA, dynamics_path

    if dynamics_path() != NATIVE:
        return PYTHON_ABA, None
    sc = loop.scenario
    if sc.controller.sampled or len(stream.links) > 1 or stream.channel is None:
        # sampled-data control, switching topologies and timestamped packets are the
        # Python path's (the native block reads one interpolating delay line)
        return PYTHON_ABA, None
    if loop.nominal is not None:
        name = loop.scenario.controller.law
        if name not in _NOTICES:
            _NOTICES.add(name)
            print(
                f"elteam: {name} is model-based; its nominal model is evaluated from Python, "
                "so it runs on the Python aba path",
                file=sys.stderr,
                flush=True,
            )
        return PYTHON_ABA, None
    from toolkit.sim.native_block import NativeLoop

    dynamics = loop.plant.native_dynamics()
    kind, curves = stream.envelope
    return NATIVE, NativeLoop(stream, buf.work, buf.iparams, dynamics, kind, curves, every)


def _run_native(loop, native, n_steps, rec, rec_eta, rec_v, faults, bar, stop, callback, cb_every):
    """The run on the native path, block after block.

    Returns:
        ``(fault, k_done, rows_done, wall_start)``.
    """
    from toolkit.sim.native_block import PLANT

    sc = loop.scenario
    h, every, nv = sc.sim.step, sc.sim.record_every, loop.plant.nv
    continue_saturation = sc.sim.on_fault == "continue"
    fault, k_done, rows_done = None, 0, 0
    stage_time = {kernels.STAGE2: 0.5, kernels.STAGE3: 0.5, kernels.STAGE4: 1.0}
    wall = time.perf_counter()
    try:
        k0, B = native.observe(n_steps, rec_eta, rec_v)
        code, _, which = native.start(rec)
        if code != kernels.OK:
            return _stage_fault(loop, code, 0.0), 0, 0, wall
        if which == PLANT:
            what = "the plant (Pinocchio's aba in the native shim) failed"
            return Fault(FaultKind.PLANT, 0.0, what), 0, 1, wall
        rows_done = 1
        wall = time.perf_counter()  # the loop proper: compiled code is loaded by now
        # with a callback, the block runs in pieces of one callback period: the callback
        # sees its samples in time, and a stop it causes is honoured at once
        piece = cb_every * every if cb_every else None
        while not stop.requested and B > 0:
            j0 = 0
            while fault is None and j0 < B and not stop.requested:
                j1 = B if piece is None else min(B, (k0 + j0) // piece * piece + piece - k0)
                code, j, which = native.run(j0, j1, rec)
                k_done = k0 + j  # steps complete before the one that stopped
                j0 = j1
                if which == PLANT:
                    what = "the plant (Pinocchio's aba in the native shim) failed"
                    fault = Fault(FaultKind.PLANT, k_done * h, what)
                elif code != kernels.OK and which == kernels.COMBINE:
                    entry = _stage_fault(loop, code, (k_done + 1) * h)
                    if entry.kind == FaultKind.SATURATION and continue_saturation:
                        faults.append(entry)  # the step is complete: go on after it
                        j0 = j + 1
                        k_done += 1
                    else:
                        fault = entry
                elif code != kernels.OK:
                    fault = _stage_fault(loop, code, (k_done + stage_time[which]) * h)
                rows_new = k_done // every + 1
                if cb_every:
                    for row in range(rows_done, rows_new):
                        if row % cb_every == 0:
                            callback(row * every * h, rec[row, :nv].copy())
                rows_done = rows_new
            if bar is not None:
                bar.update(k_done - bar.n)
            if fault is not None or k_done >= n_steps or stop.requested:
                break
            native.finish_block()
            k0, B = native.observe(n_steps, rec_eta, rec_v)
    except KeyboardInterrupt:
        stop.requested = stop.requested or "SIGINT"
    return fault, k_done, rows_done, wall


def _joint_fault(loop: ClosedLoop, kind: FaultKind, t: float, flat_joint: int, what: str) -> Fault:
    i = int(np.searchsorted(loop.offsets, flat_joint, side="right") - 1)
    name = loop.scenario.followers[i].name
    joint = flat_joint - int(loop.offsets[i])
    return Fault(kind, float(t), f"{name} joint {joint + 1}: {what}", name, joint)


__all__ = [
    "ClosedLoop",
    "build",
    "default_placements",
    "load_follower",
    "simulate",
]
