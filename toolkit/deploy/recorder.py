"""The coordinator and recorder of a deployed run: start, stop, and the Record.

:class:`RecorderAgent` is the process that

1. waits for ``ctl/ready/<role>`` of the plant, the leader and every follower
   (a :class:`~toolkit.errors.DeployError` names who is missing after
   ``ready_timeout``);
2. publishes ``ctl/start`` with the epoch ``now + lead`` and the horizon, and
   re-publishes it every :data:`START_EVERY` seconds (late joiners, restarted
   followers);
3. records the plant log, the followers' telemetry, the link logs and the control
   messages (not the per-tick traffic between the agents, which the plant log and
   the telemetry report);
4. publishes ``ctl/stop`` at the horizon plus ``grace`` (:attr:`~toolkit.deploy.wire.Stop.DONE`;
   a plant lagging behind real time is waited for up to ``plant_wait`` more seconds),
   on a ``stop`` request of another process (``INTERRUPTED``), on Ctrl-C, or when the
   plant or the leader has sent nothing for ``lost_after`` seconds (``PLANT_LOST``,
   ``LEADER_LOST``; :attr:`RecorderAgent.stop_message` says which, and since when);
5. builds the :class:`~toolkit.records.record.Record`.

The record has the simulator's schema, so metrics, figures, reports and
comparisons read it unchanged. Its rows lie on the plant's state grid, one every
``record_every`` plant steps: ``t``, ``q``, ``qd`` and the applied ``tau`` from the
plant's states (its log; ``tau_tv`` accumulated over every state); the
follower signals (``q_r``, ``Z2``, ``r``, ``tau_cmd``, ``eta``, ``W_norm``, the law's own
signals, ``q_meas``, ``qd_meas``) held from each follower's last tick released at or
before the row (rows before its first tick, which may come late, take that tick's);
``Z1 = q - q_r`` (the true ``q``, the held ``q_r``, as the simulator records it);
``ka``, ``kb`` from the constraint at the row's time; ``v = e^{S t} v0`` and
``q_leader = F_i v`` from the exosystem. It adds the event tables (1-D, see
:data:`toolkit.records.record.SIGNALS`): ``packet_send``, ``packet_recv`` (``nan`` =
lost), ``packet_edge`` (an index into ``meta.extra["packet_edges"]``, the scenario's
edges in order, ``[source, target]``), ``packet_age``, and per tick
``tick_follower``, ``tick_release``, ``tick_start``, ``tick_finish``, ``tick_missed``. So
the record is also a trace for ``delay = { kind = "trace", file = ... }``. A packet's
receive time is the one its receiver reported in its tick; a packet no receiver
reported (delivered after the receiver's last tick, or to a follower that was down)
has the time the recorder itself saw it, so that the trace reaches the horizon.

``meta.extra["deploy"]`` sums the run up: the rate, the transport, deadline misses
per follower, tick jitter (start - release) and hop latency (receive time at the
recorder - the tick's finish, over the last tick of each telemetry message, which a
follower publishes as that tick finishes) as p50/p99/max [s], the plant's lag (a
state message's arrival - its plant time: the plant's lateness plus the hop), the
age of the state each tick used (its release - the state's plant time), each
follower-to-follower packet's transit (its receipt - the instant its sender handed
it to the link, the sender's tick telemetry's ``sent``), the messages dropped by
reason, the watchdog events (from the state messages' flag) and the outages:
``[follower, from, to]`` where a follower's ticks stopped for more than
:data:`OUTAGE_PERIODS` periods (``to`` is ``None`` when they never came back).

Every handler takes ``(key, payload, now)`` (:meth:`RecorderAgent.on_message`), so the
recording runs without a transport in the tests.

Length: one concept, the run as it was received, turned into one record. The
coordination (ready, start, stop), the intake of each stream and the building of
the rows, event tables and figures read and write the same state under one lock;
cut apart, each part would reach into the others' tables.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from toolkit.deploy.clock import RunClock
from toolkit.deploy.keys import Keys
from toolkit.deploy.telemetry import TickRecord, unpack_sent, unpack_ticks
from toolkit.deploy.timing import DEFAULT_TIMING
from toolkit.deploy.wire import (
    LEADER,
    PLANT,
    RECORDER,
    Decoder,
    Kind,
    Message,
    Stop,
    encode,
    start_data,
)
from toolkit.errors import DeployError
from toolkit.records.meta import Fault, FaultKind
from toolkit.records.record import Record
from toolkit.sim.assemble import ClosedLoop
from toolkit.sim.run_meta import run_meta
from toolkit.sim.stepping import Outcome

DEFAULT_RATE = 200.0
"""The followers' rate [Hz] where the scenario sets no ``controller.rate``."""
START_EVERY = 0.25
"""Seconds between re-publications of ``start``."""
OUTAGE_PERIODS = 3
"""A follower whose ticks stop for more than this many periods has an outage."""

_TICK_FIELDS = ("q_meas", "qd_meas", "q_r", "dq_r", "Z1", "Z2", "r", "tau_cmd", "tau")


@dataclass
class StateLog:
    """The plant's state messages of one follower, in arrival order: each one's plant
    time and payload ``[q (p), qd (p), tau (p), flag]``."""

    time: list[float] = field(default_factory=list)
    data: list[np.ndarray] = field(default_factory=list)

    def arrays(self, p: int) -> dict[str, np.ndarray]:
        """Sorted by plant time, duplicates dropped: ``time`` (S,), ``q``, ``qd``, ``tau``
        (S, p), ``flag`` (S,)."""
        t = np.asarray(self.time, dtype=float)
        order = np.argsort(t, kind="stable")
        keep = order[np.concatenate([[True], np.diff(t[order]) > 0])] if t.size else order
        d = np.asarray(self.data, dtype=float).reshape(-1, 3 * p + 1)[keep]
        return {
            "time": t[keep],
            "q": d[:, :p],
            "qd": d[:, p : 2 * p],
            "tau": d[:, 2 * p : 3 * p],
            "flag": d[:, 3 * p],
        }


def percentiles(x) -> dict[str, float | None]:
    """``{"p50", "p99", "max", "count"}`` of ``x`` (``None`` when empty)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"p50": None, "p99": None, "max": None, "count": 0}
    p50, p99 = np.percentile(x, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(x.max()), "count": int(x.size)}


def held_index(times: np.ndarray, t: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """For each ``t``, the index of the last of ``times`` (sorted) at or before it (-1: none)."""
    return np.searchsorted(times, t + tol, side="right") - 1


def take_held(values: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``values[idx]`` along axis 0, ``nan`` where ``idx < 0``."""
    out = np.full((idx.size, *values.shape[1:]), np.nan)
    ok = idx >= 0
    if values.shape[0]:
        out[ok] = values[idx[ok]]
    return out


class RecorderAgent:
    """The coordinator and recorder of one deployed run.

    Args:
        loop: The assembled closed loop of the deployed scenario (law, compensation chosen).
        run_id: The run (32 hex chars).
        rate: The followers' rate [Hz]; default ``controller.rate`` or :data:`DEFAULT_RATE`.
        lead: Seconds from ``start`` to the epoch (run time 0).
        ready_timeout: Seconds to wait for every ``ready``.
        lost_after: The plant or the leader silent this long [s] stops the run.
        grace: Seconds past the horizon before ``stop`` (the last packets in flight);
            default the longest edge delay + 0.25 s.
        plant_wait: After that, wait up to this long [s] for a lagging plant's states to
            reach the horizon (the agents tick on until ``stop``).
        record_every: Plant steps per record row; default ``sim.record_every``.
        transport: How :meth:`run` opens its session; default loopback.
        session: An open Zenoh session to use instead (not closed here).
        transport_name: What the metadata calls the transport.
        timing: The run's :attr:`~toolkit.deploy.plan.DeployedRun.timing`, for the
            metadata.

    Attributes:
        dropped: Messages refused, by reason (with the decoder's in :attr:`dropped_total`).
        stop_reason: Why the run stopped (a :class:`~toolkit.deploy.wire.Stop`), or ``None``.
        stop_message: The same, said in words.
        ready: The roles that announced themselves.
    """

    def __init__(
        self,
        loop: ClosedLoop,
        run_id: str,
        *,
        rate: float | None = None,
        lead: float = 0.5,
        ready_timeout: float = 30.0,
        lost_after: float = 1.0,
        grace: float | None = None,
        record_every: int | None = None,
        transport=None,
        session=None,
        transport_name: str = "zenoh",
        plant_wait: float = 5.0,
        timing: str = DEFAULT_TIMING,
    ) -> None:
        sc = loop.scenario
        self.timing = timing
        self.loop, self.scenario = loop, sc
        self.keys = Keys(run_id)
        self.decoder = Decoder(self.keys.run)
        self.rate = float(rate or sc.controller.rate or DEFAULT_RATE)
        self.lead, self.ready_timeout, self.lost_after = (
            float(lead),
            float(ready_timeout),
            float(lost_after),
        )
        delays = [
            float(e.delay) for e in sc.edges if e.delay is not None and math.isfinite(e.delay)
        ]
        self.grace = float(grace) if grace is not None else max(delays, default=0.0) + 0.25
        self.plant_wait = float(plant_wait)
        self.leader_allowance = max(
            [float(e.delay) for e in sc.edges if e.source == "leader" and e.delay is not None],
            default=0.0,
        )
        self.record_every = int(record_every or sc.sim.record_every)
        self.transport, self.session, self.transport_name = transport, session, transport_name
        self.horizon = float(sc.sim.horizon)
        self.h = float(sc.sim.step)
        self.names = [f.name for f in sc.followers]
        self.offsets = np.asarray(loop.team.offsets, dtype=int)
        self.m = int(loop.team.leader.S.shape[0])
        self.n_extra = len(loop.law.signals)
        self.packet_edges = [[str(e.source), str(e.target)] for e in sc.edges]
        self.lock = threading.Lock()
        self.dropped: Counter = Counter()
        self.ready: set[str] = set()
        self.done: set[str] = set()
        self.states = {n: StateLog() for n in self.names}
        self.plant_reached = dict.fromkeys(self.names, -math.inf)  # latest state's plant time
        self.ticks: dict[str, dict[int, TickRecord]] = {n: {} for n in self.names}
        self.lost: list[tuple[int, float]] = []  # (edge, send time) of dropped packets
        self.latency: list[float] = []
        self.plant_lag: list[float] = []  # a state's arrival - its plant time
        self.seen: dict[tuple[int, float], float] = {}  # (edge, send) -> recorder's receive time
        self.edge_of = {(s, t): k for k, (s, t) in enumerate(self.packet_edges)}
        self.faults: list[list] = []
        self.last_plant: float | None = None
        self.last_leader: float | None = None
        self.stop_reason: Stop | None = None
        self.stop_message: str | None = None
        self.stop_time: float | None = None
        self.requested: Stop | None = None
        self.interrupted_by: str | None = None
        self.fault_message: str | None = None
        self.follower_fault: Fault | None = None
        self.seq = 0
        self.epoch_ns: int | None = None

    # ----------------------------------------------------------------- roles

    def expected_roles(self) -> list[str]:
        """Every role that must be ready: ``plant``, ``leader``, ``follower:<name>``."""
        return ["plant", "leader", *(f"follower:{n}" for n in self.names)]

    def missing_roles(self) -> list[str]:
        """The expected roles not ready yet."""
        return [r for r in self.expected_roles() if r not in self.ready]

    # ----------------------------------------------------------------- handlers

    @property
    def dropped_total(self) -> Counter:
        """Every message refused, by reason (the decoder's and the recorder's own)."""
        return self.decoder.dropped + self.dropped

    def on_message(self, key: str, payload: bytes, now: float) -> None:
        """Take one message of the run, received at run time ``now`` [s]."""
        parts = self.keys.parse(key)
        if parts is None:
            self.dropped["unknown_key"] += 1
            return
        stream = parts[0]
        kind = {
            "state": Kind.STATE,
            "log": Kind.STATE,
            "tele": Kind.TELEMETRY,
            "links": Kind.LINKS,
            "ctl": Kind.CONTROL,
            "cmd": Kind.COMMAND,
            "leader": Kind.LEADER,
            "obs": Kind.OBSERVER,
        }[stream]
        msg = self.decoder.decode(payload, kind)
        if msg is None:
            return
        with self.lock:
            if msg.sender == PLANT:
                self.last_plant = now
            elif msg.sender == LEADER:
                self.last_leader = now
            if stream == "state":
                self.on_state(parts, msg, now)
            elif stream == "log":
                if parts[1:] == ("plant",):
                    self.on_plant_log(msg, now)
                else:
                    self.dropped["unknown_key"] += 1
            elif stream == "tele":
                self.on_telemetry(parts, msg, now)
            elif stream == "links":
                self.on_links(msg)
            elif stream == "ctl":
                self.on_control(parts, msg)
            elif stream in ("obs", "leader"):
                self.on_packet(parts, msg, now)

    def on_packet(self, parts: tuple[str, ...], msg: Message, now: float) -> None:
        """An observer or leader packet as it was delivered (the sender publishes it at its
        drawn delivery time): its send time and the recorder's receive time."""
        pair = ("leader", parts[1]) if parts[0] == "leader" and len(parts) == 2 else parts[1:]
        edge = self.edge_of.get(tuple(pair))
        if edge is None:
            self.dropped["unknown_edge"] += 1
        elif math.isfinite(now):
            self.seen.setdefault((edge, float(msg.send_time)), float(now))

    def on_state(self, parts: tuple[str, ...], msg: Message, now: float) -> None:
        """A plant state message of follower ``parts[1]``."""
        name = parts[1] if len(parts) == 2 else None
        if name not in self.states:
            self.dropped["unknown_follower"] += 1
            return
        p = int(self.offsets[self.names.index(name) + 1] - self.offsets[self.names.index(name)])
        if msg.data.size != 3 * p + 1:
            self.dropped["wrong_size"] += 1
            return
        self.store_state(name, float(msg.send_time), msg.data)
        if math.isfinite(now):
            self.plant_lag.append(now - msg.send_time)

    def on_plant_log(self, msg: Message, now: float) -> None:
        """The plant log: states back to back, each ``index, plant time, data``
        (:mod:`toolkit.deploy.plant`); a bad one ends the message (``wrong_size``)."""
        data, at, last = msg.data, 0, None
        while at < data.size:
            i = data[at]
            if not (0 <= i < len(self.names) and int(i) == i) or at + 2 > data.size:
                self.dropped["wrong_size"] += 1
                return
            i = int(i)
            n = 3 * int(self.offsets[i + 1] - self.offsets[i]) + 1
            if at + 2 + n > data.size or not math.isfinite(data[at + 1]):
                self.dropped["wrong_size"] += 1
                return
            last = float(data[at + 1])
            self.store_state(self.names[i], last, data[at + 2 : at + 2 + n].copy())
            at += 2 + n
        # the log goes out with its newest state: that one's lag is the plant's
        if last is not None and math.isfinite(now):
            self.plant_lag.append(now - last)

    def store_state(self, name: str, t: float, data: np.ndarray) -> None:
        """Keep follower ``name``'s state at plant time ``t`` [s] (``q, q', tau, flag``)."""
        log = self.states[name]
        log.time.append(t)
        self.plant_reached[name] = max(self.plant_reached[name], t)
        log.data.append(data)

    def on_telemetry(self, parts: tuple[str, ...], msg: Message, now: float) -> None:
        """A follower's ticks (each kept once per tick index; a repeat counts as ``duplicate``);
        ``tele/leader`` is the leader's heartbeat (its state, undelayed)."""
        name = parts[1] if len(parts) == 2 else None
        if name == "leader":  # the leader's heartbeat, v(t): seen above
            return
        if name not in self.ticks:
            self.dropped["unknown_follower"] += 1
            return
        i = self.names.index(name)
        p = int(self.offsets[i + 1] - self.offsets[i])
        try:
            ticks = unpack_ticks(msg.data, p, self.m, self.n_extra)
        except ValueError:
            self.dropped["wrong_size"] += 1
            return
        for tick in ticks:
            if tick.k in self.ticks[name]:
                self.dropped["duplicate"] += 1
                continue
            self.ticks[name][tick.k] = tick
        # a message stamped with its last tick's release went out as that tick finished:
        # its age is a hop (the flush at a follower's end is stamped later: skipped)
        if math.isfinite(now) and msg.send_time == ticks[-1].release:
            self.latency.append(now - ticks[-1].finish)

    def on_links(self, msg: Message) -> None:
        """A sender's dropped packets."""
        try:
            edge, times = unpack_sent(msg.data)
        except ValueError:
            self.dropped["wrong_size"] += 1
            return
        if edge >= len(self.packet_edges):
            self.dropped["unknown_edge"] += 1
            return
        self.lost.extend((edge, float(t)) for t in times)

    def on_control(self, parts: tuple[str, ...], msg: Message) -> None:
        """``ready/<role>``, ``done/<role>``, or a ``stop`` request of another process."""
        what = parts[1:]
        if len(what) == 2 and what[0] == "ready":
            self.ready.add(what[1])
        elif len(what) == 2 and what[0] == "done":
            self.done.add(what[1])
        elif what == ("fault", "plant") and msg.sender == PLANT and self.requested is None:
            at = float(msg.data[0]) if msg.data.size else math.nan
            self.requested = Stop.FAULT
            self.fault_message = f"the plant failed at plant time {at:.3f} s (its log says why)"
        elif len(what) == 2 and what[0] == "fault":
            self.on_follower_fault(what[1], msg)
        elif what == ("stop",) and msg.sender != RECORDER and self.requested is None:
            code = int(msg.data[0]) if msg.data.size and np.isfinite(msg.data[0]) else 1
            try:
                self.requested = Stop(code)
            except ValueError:
                self.requested = Stop.INTERRUPTED

    def on_follower_fault(self, name: str, msg: Message) -> None:
        """A follower's law stopped (data: code, joint): recorded; the first stops the run."""
        code = int(msg.data[0]) if msg.data.size and np.isfinite(msg.data[0]) else 0
        joint = int(msg.data[1]) if msg.data.size > 1 and np.isfinite(msg.data[1]) else 0
        self.faults.append([name, float(msg.send_time), float(code), float(joint)])
        if self.requested is not None:
            return
        why = {1: "Z1 reached its barrier", 2: "its law's output became non-finite"}
        self.fault_message = (
            f"{name} joint {joint + 1}: {why.get(code, 'the law stopped')} "
            f"at t = {msg.send_time:.3f} s"
        )
        kind = {1: FaultKind.BARRIER, 2: FaultKind.NON_FINITE}.get(code, FaultKind.PLANT)
        follower = name if name in self.names else None
        t = max(0.0, float(msg.send_time))
        self.follower_fault = Fault(kind, t, self.fault_message, follower, joint)
        self.requested = Stop.FAULT

    # ----------------------------------------------------------------- stopping

    def check_stop(self, now: float) -> Stop | None:
        """Whether the run stops at run time ``now`` (sets :attr:`stop_reason` and
        :attr:`stop_message` the first time)."""
        if self.stop_reason is not None:
            return self.stop_reason
        reason, message = None, None
        plant_seen = 0.0 if self.last_plant is None else self.last_plant
        leader_seen = self.leader_allowance if self.last_leader is None else self.last_leader
        if self.requested is not None:
            reason = self.requested
            message = self.fault_message or f"a stop was requested ({reason.name.lower()})"
        elif now - plant_seen > self.lost_after:
            reason = Stop.PLANT_LOST
            message = self._silent("plant", self.last_plant, now)
        elif now - leader_seen > self.lost_after and leader_seen < self.horizon:
            # (past the horizon the leader has done its part: its silence is no fault)
            reason = Stop.LEADER_LOST
            message = self._silent("leader", self.last_leader, now)
        elif now >= self.horizon + self.grace:
            reached = min(self.plant_reached.values())
            if reached >= self.horizon - 1e-9 * max(1.0, self.horizon):
                reason, message = Stop.DONE, f"the run reached its horizon {self.horizon:g} s"
            elif now >= self.horizon + self.grace + self.plant_wait:
                reason = Stop.DONE
                message = (
                    f"the run reached its horizon {self.horizon:g} s, the plant only "
                    f"{max(reached, 0.0):.3f} s: it lagged behind real time (a machine too "
                    "busy or too slow for the plant's rate)"
                )
        if reason is not None:
            self.stop_reason, self.stop_message, self.stop_time = reason, message, float(now)
        return reason

    def _silent(self, who: str, last: float | None, now: float) -> str:
        since = "never sent anything" if last is None else f"sent nothing since t = {last:.3f} s"
        return (
            f"the {who} {since} (more than {self.lost_after:g} s): the run stopped at "
            f"t = {now:.3f} s; check the {who} process"
        )

    # ----------------------------------------------------------------- the record

    def tick_arrays(self, name: str) -> dict[str, np.ndarray]:
        """Follower ``name``'s ticks by release time: ``release``, ``start``, ``finish``,
        ``state_time`` (K,), every per-joint field (K, p), ``eta`` (K, m), ``w_norm`` (K,),
        ``extra`` (K, n_extra, p)."""
        i = self.names.index(name)
        p = int(self.offsets[i + 1] - self.offsets[i])
        ticks = [self.ticks[name][k] for k in sorted(self.ticks[name])]
        out = {
            f: np.array([getattr(t, f) for t in ticks], dtype=float)
            for f in ("release", "start", "finish", "state_time", "w_norm")
        }
        out["k"] = np.array([t.k for t in ticks], dtype=np.int64)
        K = len(ticks)
        for f in _TICK_FIELDS:
            out[f] = np.array([getattr(t, f) for t in ticks], dtype=float).reshape(K, p)
        out["eta"] = np.array([t.eta for t in ticks], dtype=float).reshape(K, self.m)
        out["extra"] = np.array([t.extra for t in ticks], dtype=float).reshape(K, self.n_extra, p)
        return out

    def row_times(self) -> np.ndarray:
        """The record's rows: every ``record_every`` plant steps up to the horizon and the
        latest plant time every follower has a state for."""
        lasts = [max(log.time) if log.time else -1.0 for log in self.states.values()]
        end = min([*lasts, self.horizon]) if lasts else -1.0
        if end < 0:
            return np.zeros(0)
        every = self.record_every
        n_rows = math.floor(end / (every * self.h) + 1e-9) + 1
        return (np.arange(n_rows) * every) * self.h

    def leader_states(self, t: np.ndarray) -> np.ndarray:
        """``v(t) = e^{S t} v0``, shape (T, m): the uniform grid stepped by ``e^{S dt}``,
        re-anchored at the exact state every 500 rows."""
        leader = self.loop.team.leader
        out = np.empty((t.size, self.m))
        if t.size == 0:
            return out
        step = leader.transition(float(t[1] - t[0])) if t.size > 1 else None
        for j in range(t.size):
            out[j] = leader.state(float(t[j])) if j % 500 == 0 else step @ out[j - 1]
        return out

    def signals(self) -> dict[str, np.ndarray]:
        """The time-major signals and the event tables of the record."""
        t = self.row_times()
        T, nv, n = t.size, int(self.offsets[-1]), len(self.names)
        sig = {"t": t}
        names = ["q", "qd", "tau", "tau_tv", *_TICK_FIELDS[:2], "q_r", "dq_r", "Z2", "r", "tau_cmd"]
        names += [s.name for s in self.loop.law.signals]
        flat = {k: np.full((T, nv), np.nan) for k in names}
        eta, w = np.full((T, n, self.m), np.nan), np.full((T, n), np.nan)
        tol = 1e-9 * self.h
        for i, name in enumerate(self.names):
            cols = slice(int(self.offsets[i]), int(self.offsets[i + 1]))
            st = self.states[name].arrays(cols.stop - cols.start)
            at = held_index(st["time"], t, tol)
            for k in ("q", "qd", "tau"):
                flat[k][:, cols] = take_held(st[k], at)
            steps = np.abs(np.diff(st["tau"], axis=0))
            tv = np.vstack([np.zeros((1, steps.shape[1])), np.cumsum(steps, axis=0)])
            flat["tau_tv"][:, cols] = take_held(tv[: st["tau"].shape[0]], at)
            tk = self.tick_arrays(name)
            held = held_index(tk["release"], t, tol)
            if tk["release"].size:  # rows before its first tick take that tick's values
                held = np.maximum(held, 0)
            for k in ("q_meas", "qd_meas", "q_r", "dq_r", "Z2", "r", "tau_cmd"):
                flat[k][:, cols] = take_held(tk[k], held)
            for e, s in enumerate(self.loop.law.signals):
                flat[s.name][:, cols] = take_held(tk["extra"][:, e, :], held)
            eta[:, i] = take_held(tk["eta"], held)
            w[:, i] = take_held(tk["w_norm"], held)
        env = self.loop.team.envelope.evaluate(
            t[:, None], flat["q_r"], flat.pop("dq_r"), np.zeros((T, nv))
        )
        sig |= {k: v for k, v in flat.items()}
        sig["Z1"] = sig["q"] - sig["q_r"]
        sig["ka"], sig["kb"] = (np.broadcast_to(x, (T, nv)).copy() for x in (env.ka, env.kb))
        sig["eta"], sig["W_norm"] = eta, w
        sig["v"] = self.leader_states(t)
        F = np.vstack([self.scenario.output_map(i) for i in range(n)])
        sig["q_leader"] = sig["v"] @ F.T
        return sig | self.event_tables()

    def packet_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(edge, send, recv)`` of every packet: those the receivers reported, those only
        the recorder saw, the dropped ones (``recv`` ``nan``); sorted by edge, then send time."""
        rows = [
            t.received for ticks in self.ticks.values() for t in ticks.values() if t.received.size
        ]
        got = np.vstack(rows) if rows else np.zeros((0, 3))
        known = {(int(e), float(s)) for e, s in got[:, :2]}
        seen = [[e, s, r] for (e, s), r in self.seen.items() if (e, s) not in known]
        seen = np.array(seen, dtype=float).reshape(-1, 3)
        lost = np.array([[e, s, np.nan] for e, s in self.lost], dtype=float).reshape(-1, 3)
        table = np.vstack([got, seen, lost])
        order = np.lexsort((table[:, 1], table[:, 0]))
        table = table[order]
        return table[:, 0].astype(np.int64), table[:, 1].copy(), table[:, 2].copy()

    def packet_transits(self) -> list[float]:
        """Each follower-to-follower packet's transit [s]: its receipt, as its receiver
        reported it, minus the instant its sender handed it to the link (the sender's
        ``sent`` of the tick released at the packet's stamp). On the raw network that is
        the trip on the transport alone, without the sender's own tick before the send,
        which its age includes; with link emulation it adds the drawn delay."""
        out = []
        for ticks in self.ticks.values():
            for tick in ticks.values():
                for e, send, recv in tick.received:
                    sent = self.sent_at(int(e), float(send))
                    if math.isfinite(sent) and recv >= sent:
                        out.append(float(recv - sent))
        return out

    def sent_at(self, edge: int, stamp: float) -> float:
        """When the sender of ``edge`` handed over its packet stamped ``stamp`` [s]
        (``nan`` when unknown: a leader edge, a tick not received)."""
        if not 0 <= edge < len(self.packet_edges):
            return math.nan
        sender = self.ticks.get(self.packet_edges[edge][0], {}).get(round(stamp * self.rate))
        if sender is None or abs(sender.release - stamp) > 1e-9:
            return math.nan
        return sender.sent

    def event_tables(self) -> dict[str, np.ndarray]:
        """The 1-D packet and tick tables (clock skew clamped: ``recv >= send``)."""
        edge, send, recv = self.packet_table()
        self.negative_ages = int(np.sum(recv < send))
        recv = np.where(recv < send, send, recv)
        out = {
            "packet_send": send,
            "packet_recv": recv,
            "packet_edge": edge,
            "packet_age": recv - send,
        }
        period = 1.0 / self.rate
        parts = {k: [] for k in ("follower", "release", "start", "finish")}
        for i, name in enumerate(self.names):
            tk = self.tick_arrays(name)
            parts["follower"].append(np.full(tk["release"].size, i, dtype=np.int64))
            for k in ("release", "start", "finish"):
                parts[k].append(tk[k])
        for k, v in parts.items():
            out[f"tick_{k}"] = np.concatenate(v) if v else np.zeros(0)
        out["tick_follower"] = out["tick_follower"].astype(np.int64)
        out["tick_missed"] = (out["tick_finish"] > out["tick_release"] + period).astype(np.int64)
        return out

    def watchdog_events(self) -> list[list]:
        """``[follower, from, to]`` of each run of flagged state messages (``to`` ``None``
        when it lasted to the end)."""
        events = []
        for name in self.names:
            st = self.states[name].arrays(int(np.diff(self.offsets)[self.names.index(name)]))
            flag = st["flag"] > 0
            edges = np.diff(np.concatenate([[0], flag.astype(int), [0]]))
            for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
                end = float(st["time"][b]) if b < flag.size else None
                events.append([name, float(st["time"][a]), end])
        return events

    def outages(self, end: float) -> list[list]:
        """``[follower, from, to]`` where a follower's ticks stopped for more than
        :data:`OUTAGE_PERIODS` periods (``to`` ``None``: they never came back before ``end``,
        or before the team's last tick if that is earlier)."""
        gap = OUTAGE_PERIODS / self.rate
        lasts = [max(t.release for t in ticks.values()) for ticks in self.ticks.values() if ticks]
        end = min(end, max(lasts, default=end))  # the team's ticks end at the stop, not at ``end``
        out = []
        for name in self.names:
            release = np.sort(np.array([t.release for t in self.ticks[name].values()], dtype=float))
            if release.size == 0:
                out.append([name, 0.0, None])
                continue
            for k in np.flatnonzero(np.diff(release) > gap):
                out.append([name, float(release[k]), float(release[k + 1])])
            if end - release[-1] > gap:
                out.append([name, float(release[-1]), None])
        return out

    def summary(self, tables: dict[str, np.ndarray], end: float) -> dict:
        """``meta.extra["deploy"]``."""
        follower = tables["tick_follower"]
        missed = {
            n: int(tables["tick_missed"][follower == i].sum()) for i, n in enumerate(self.names)
        }
        ticks = {n: int((follower == i).sum()) for i, n in enumerate(self.names)}
        state_age = [t.release - t.state_time for tk in self.ticks.values() for t in tk.values()]
        return {
            "rate": self.rate,
            "transport": self.transport_name,
            "timing": self.timing,
            "ticks": ticks,
            "deadline_misses": missed,
            "tick_jitter": percentiles(tables["tick_start"] - tables["tick_release"]),
            "state_age": percentiles(state_age),
            "hop_latency": percentiles(self.latency),
            "plant_lag": percentiles(self.plant_lag),
            "packet_age": percentiles(tables["packet_age"]),
            "packet_transit": percentiles(self.packet_transits()),
            "dropped": dict(sorted(self.dropped_total.items())),
            "watchdog_events": self.watchdog_events(),
            "follower_faults": self.faults,
            "outages": self.outages(end),
            "negative_ages_clamped": self.negative_ages,
            "stop_reason": None if self.stop_reason is None else self.stop_reason.name.lower(),
            "stop_message": self.stop_message,
            "lost_after": self.lost_after,
            "record_every": self.record_every,
        }

    def build_record(self, wall: float = 0.0) -> Record:
        """The run's :class:`~toolkit.records.record.Record` from what was received."""
        with self.lock:
            sig = self.signals()
        T = sig["t"].size
        end = self.stop_time if self.stop_time is not None else (float(sig["t"][-1]) if T else 0.0)
        fault, interrupted = None, None
        if self.stop_reason == Stop.FAULT and self.follower_fault is not None:
            fault = self.follower_fault
        elif self.stop_reason in (Stop.PLANT_LOST, Stop.LEADER_LOST, Stop.FAULT):
            fault = Fault(
                FaultKind.LOST, max(0.0, float(end)), self.stop_message or "an agent was lost"
            )
        elif self.stop_reason == Stop.INTERRUPTED:
            interrupted = self.interrupted_by or "stop request"
        every = self.record_every
        outcome = Outcome(fault, max(0, (T - 1) * every), T, 0.0, (sig["q_meas"], sig["qd_meas"]))
        faults = [fault] if fault is not None else []
        note = (
            f"deployed: {len(self.names)} follower processes over {self.transport_name} "
            f"at {self.rate:g} Hz"
        )
        meta = run_meta(self.loop, outcome, faults, interrupted, wall, "deploy", note)
        tables = {k: v for k, v in sig.items() if k.startswith(("packet_", "tick_"))}
        meta |= {
            "controller_rate": self.rate,
            "sampled": True,
            "record_every": every,
            "packet_edges": self.packet_edges,
            "deploy": self.summary(tables, end),
        }
        if T and round(self.horizon / (every * self.h)) > T - 1 and meta["status"] == "complete":
            meta["status"], meta["partial"] = "interrupted", True
            meta["interrupted_by"] = "the plant's states end before the horizon"
        return Record(sig, meta)

    # ----------------------------------------------------------------- the process

    def control_payload(self, data) -> bytes:
        """An encoded control message of the recorder."""
        msg = Message(Kind.CONTROL, RECORDER, self.seq, 0.0, np.asarray(data, dtype=float))
        self.seq += 1
        return encode(self.keys.run, msg)

    def run(self, poll: float = 0.02) -> Record:
        """Coordinate and record the run; return its record (a partial one on Ctrl-C).

        Raises:
            DeployError: an agent was not ready within ``ready_timeout``.
        """
        session, own = self.session, self.session is None
        if own:
            from toolkit.deploy.session import Transport, open_session

            session = open_session(self.transport or Transport())
        clock_box: list[RunClock] = []

        backlog: list[tuple[str, bytes, float]] = []
        tele = f"{self.keys.root}/tele/"

        def on_sample(sample) -> None:
            now = clock_box[0].now() if clock_box else math.nan
            key, payload = str(sample.key_expr), sample.payload.to_bytes()
            if key.startswith(tele):  # the bulk: kept as received, read after the run
                backlog.append((key, payload, now))
                if key == tele + "leader":
                    self.last_leader = now
            else:  # control, the plant log, the links' drops: read now
                self.on_message(key, payload, now)

        # what it records; not the observer and leader packets (their receivers report
        # them in their telemetry), the commands, nor the per-tick state messages (the
        # plant log holds them), which would only add to its load
        root = self.keys.root
        streams = ("log/*", "tele/*", "links/*", "ctl/**")
        subs = [session.declare_subscriber(f"{root}/{s}", on_sample) for s in streams]
        pub_start = session.declare_publisher(self.keys.control("start"))
        pub_stop = session.declare_publisher(self.keys.control("stop"))
        wall0 = time.perf_counter()
        try:
            self.wait_ready(poll)
            self.epoch_ns = time.time_ns() + int(self.lead * 1e9)
            clock_box.append(RunClock(self.epoch_ns))
            start = self.control_payload(start_data(self.epoch_ns, self.horizon))
            wall0 = time.perf_counter()
            self.coordinate(clock_box[0], lambda: pub_start.put(start), poll)
        except KeyboardInterrupt:
            self.requested, self.interrupted_by = Stop.INTERRUPTED, "SIGINT or SIGTERM"
            if clock_box:
                self.check_stop(clock_box[0].now())
        finally:
            reason = self.stop_reason if self.stop_reason is not None else Stop.INTERRUPTED
            pub_stop.put(self.control_payload([float(reason)]))
            time.sleep(min(0.2, self.grace))
            for sub in subs:
                sub.undeclare()
            if own:
                session.close()
        wall = time.perf_counter() - wall0
        for key, payload, now in backlog:
            self.on_message(key, payload, now)
        return self.build_record(wall)

    def wait_ready(self, poll: float) -> None:
        """Wait until every expected role is ready.

        Raises:
            DeployError: naming the roles still missing after ``ready_timeout``.
        """
        deadline = time.monotonic() + self.ready_timeout
        while self.missing_roles():
            if time.monotonic() > deadline:
                raise DeployError(
                    f"not ready within {self.ready_timeout:g} s: {', '.join(self.missing_roles())}"
                )
            time.sleep(poll)

    def coordinate(self, clock: RunClock, publish_start, poll: float) -> None:
        """Publish ``start`` every :data:`START_EVERY` s until :meth:`check_stop` says stop."""
        next_start = -math.inf
        while True:
            now = clock.now()
            if time.monotonic() >= next_start:
                publish_start()
                next_start = time.monotonic() + START_EVERY
            if now > 0 and self.check_stop(now) is not None:
                return
            time.sleep(poll)


__all__ = [
    "DEFAULT_RATE",
    "OUTAGE_PERIODS",
    "START_EVERY",
    "RecorderAgent",
    "StateLog",
    "held_index",
    "percentiles",
    "take_held",
]
