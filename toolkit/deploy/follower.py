"""One follower as its own process: its observer, its law, sampled and held.

A follower process sees only what a real follower sees: its arm's measured
``(q, q')`` (the plant's ``state`` stream), the timestamped observer packets of
its in-neighbours (and the leader's, on a leader edge), and its own plan
(:class:`~toolkit.deploy.plan.FollowerPlan`). It never imports the plant: a
forbidden import contract and a test of the running process hold it to that.

:class:`FollowerCore` is the computation of one tick, with no transport, the
same as the simulator's sampled-data path (:mod:`toolkit.sim.drive_sampled`)
reads it:

* **Observer.** The innovation ``xi_i' = (S - I) xi_i`` is propagated exactly,
  ``xi_i(t) = e^{(S - I) t} xi_i(0)``; the estimate and its derivatives are read
  out from it and the packets held at the tick,
  ``eta_i^(k) = (S - I)^k xi_i + d_i sum_e adv_e P_e^(k)`` (``docs/paper.md``,
  the simulator's :class:`~toolkit.control.observer.DistributedObserver`).
* **Newest packet.** Each incoming edge holds the newest packet by send time
  among those received by the tick's release time (an older one arriving later is
  counted ``out_of_order`` and dropped), as the simulator's packet channel does.
  Before any packet arrives an edge holds the sender's initial estimate (zero
  derivatives) or the leader's state, stamped one plant step before ``t = 0``.
* **Advance.** ``compensate = "age"`` advances a packet by ``e^{S (t - t_s)}`` with
  ``t_s`` its send stamp; ``"nominal"`` by the edge's nominal delay; otherwise
  it is used as received.
* **Law.** The law's compiled kernel (built-in or plug-in, unchanged) is called
  once per tick on the measured state and the reference ``q_r^(k) = F_i eta_i^(k)``;
  its torque is saturated to the effort limit and held; its adaptive state is
  advanced by forward Euler over the control period.

:class:`FollowerAgent` runs the core on Zenoh at ``controller.rate`` with absolute
deadlines (:class:`~toolkit.deploy.clock.Pacer`), waits for the plant's state of
the tick's instant (up to 1.5 periods), publishes its torque, its observer
packets through the sender-side link emulation (:mod:`toolkit.deploy.links`) and,
every 20 ms, the telemetry of its ticks for the recorder.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from toolkit.channel.store import ARRIVAL_TOL
from toolkit.channel.streams import edge_name
from toolkit.control.constraint import ErrorEnvelope, ExpCurve, OutputBounds
from toolkit.control.laws import get_law
from toolkit.control.laws.layout import DDKA, DDKB, DKA, DKB, ENV_ROWS, KA, KB, Q_R
from toolkit.control.observer import LEVELS
from toolkit.deploy.clock import SPIN, Pacer
from toolkit.deploy.links import EdgeSender
from toolkit.deploy.plan import FollowerPlan
from toolkit.deploy.runtime import Outbox, Runtime
from toolkit.deploy.telemetry import TELEMETRY_SPAN, TickRecord, pack_tick, pack_ticks
from toolkit.deploy.timing import DEFAULT_TIMING, TIMINGS
from toolkit.deploy.wire import Kind
from toolkit.errors import DeployError
from toolkit.scenario import Scenario

LEADER = "leader"
"""The name of the leader node in edges."""
BARRIER, NON_FINITE = 1, 2
"""Fault codes of a follower's ``fault`` control message."""


@dataclass
class Held:
    """The packet one incoming edge holds.

    Attributes:
        send_time: Its send stamp [s].
        value: Follower edge: the sender's ``eta^(k)``, shape (4, m); leader edge:
            ``v(t_s)``, shape (m,).
    """

    send_time: float
    value: np.ndarray


class EdgeInbox:
    """One incoming edge's receiver: the newest packet by send time among those arrived.

    Packets are offered with their receive time in arrival order; :meth:`take_until`
    folds in those received by a tick's release time.

    Args:
        source: The sending node (a follower name or ``"leader"``).
        initial: What the edge holds before any packet arrives.
        tolerance: A packet received within this long after ``t`` [s] counts as received
            by ``t`` (the simulator's ``ARRIVAL_TOL`` of a step, in seconds).
    """

    def __init__(self, source: str, initial: Held, tolerance: float = 1e-12) -> None:
        self.source = source
        self.tolerance = float(tolerance)
        self.held = initial
        self.pending: collections.deque = collections.deque()
        self.out_of_order = 0
        self.taken: list[tuple[float, float]] = []  # (send, receive) of packets folded in

    def offer(self, send_time: float, recv_time: float, value: np.ndarray) -> None:
        """A packet received at ``recv_time`` [s] (run time), sent at ``send_time``."""
        self.pending.append((recv_time, send_time, value))

    def take_until(self, t: float) -> None:
        """Fold in every packet received by ``t`` [s]: keep the newest by send time."""
        while self.pending and self.pending[0][0] <= t + self.tolerance:
            recv, send, value = self.pending.popleft()
            self.taken.append((send, recv))
            if send > self.held.send_time:
                self.held = Held(send, value)
            else:
                self.out_of_order += 1


@dataclass
class TickResult:
    """What one tick of the core computed.

    Attributes:
        t: The tick's time [s].
        tau_cmd: The law's command [N·m]. Shape (p,).
        tau: The saturated torque to hold [N·m]. Shape (p,).
        eta: ``eta_i^(k)``, k = 0..3 (the observer packet). Shape (4, m).
        ref: ``q_r^(k)``. Shape (4, p).
        diag: The law's ``diag`` rows (``Z1, Z2, r`` and its own). Shape (n_diag, p).
        w_norm: Norm of the adaptive state after the update.
        fault: ``None``, or why the law cannot go on (barrier reached, non-finite).
        fault_code: :data:`BARRIER` or :data:`NON_FINITE` with a fault, else 0.
        joint: The joint at fault (0-based), else -1.
    """

    t: float
    tau_cmd: np.ndarray
    tau: np.ndarray
    eta: np.ndarray
    ref: np.ndarray
    diag: np.ndarray
    w_norm: float
    fault: str | None = None
    fault_code: int = 0
    joint: int = -1


@njit(cache=True)
def eig_exp(V, lam, Vinv, t, out):
    """``out = Re(V diag(e^{lam t}) V^-1)``: ``e^{S t}`` from the eigen-decomposition of
    ``S`` (simple eigenvalues, Assumption 3), as the simulator's packet channel computes
    it. Shapes (m, m), (m,), (m, m), out (m, m)."""
    m = V.shape[0]
    e = np.exp(lam * t)
    for a in range(m):
        for b in range(m):
            acc = 0j
            for c in range(m):
                acc += V[a, c] * e[c] * Vinv[c, b]
            out[a, b] = acc.real


@njit(cache=True)
def envelope_block(t, kind, curves, ref, env):
    """One follower's envelope rows at ``t`` [s] (the simulator's ``envelope_row`` for one
    follower): ``c(t) = offset + amplitude e^{-rate t}`` and two derivatives, as ``ka, kb``
    directly (``kind`` 0) or around the reference (``kind`` 1, bounds on ``q``).

    Args:
        curves: Rows ``offset, amplitude, rate`` of the low then the high curve. Shape (6, p).
        ref: ``q_r`` and derivatives. Shape (4, p).
        env: Out: rows ``ka, kb, ka', kb', ka'', kb''``. Shape (6, p).
    """
    for j in range(curves.shape[1]):
        r_lo, r_hi = curves[2, j], curves[5, j]
        e_lo = curves[1, j] * np.exp(-r_lo * t)
        e_hi = curves[4, j] * np.exp(-r_hi * t)
        lo, dlo, ddlo = curves[0, j] + e_lo, -r_lo * e_lo, r_lo * r_lo * e_lo
        hi, dhi, ddhi = curves[3, j] + e_hi, -r_hi * e_hi, r_hi * r_hi * e_hi
        if kind == 0:
            env[KA, j], env[KB, j] = lo, hi
            env[DKA, j], env[DKB, j] = dlo, dhi
            env[DDKA, j], env[DDKB, j] = ddlo, ddhi
        else:
            env[KA, j], env[KB, j] = ref[0, j] - lo, hi - ref[0, j]
            env[DKA, j], env[DKB, j] = ref[1, j] - dlo, dhi - ref[1, j]
            env[DDKA, j], env[DDKB, j] = ref[2, j] - ddlo, ddhi - ref[2, j]


class FollowerCore:
    """The computation of one follower's ticks, with no transport.

    Args:
        scenario: The scenario as deployed (:func:`~toolkit.deploy.plan.deploy_scenario`).
        plan: This follower's plan.

    Raises:
        DeployError: the plan does not fit the scenario (another law, another team).
    """

    def __init__(self, scenario: Scenario, plan: FollowerPlan) -> None:
        names = [f.name for f in scenario.followers]
        if plan.name not in names or names.index(plan.name) != plan.index:
            raise DeployError(f"plan of {plan.name!r} (#{plan.index}) is not of this team {names}")
        if plan.law != scenario.controller.law:
            raise DeployError(
                f"plan of {plan.name!r} was made for law {plan.law!r}, the run deploys "
                f"{scenario.controller.law!r}: make the plans again"
            )
        self.name, self.index, self.p = plan.name, plan.index, plan.p
        i, p = plan.index, plan.p
        leader = scenario.leader.exosystem()
        S = np.asarray(leader.S, dtype=float)
        m = S.shape[0]
        self.m = m
        self.S, self.v0 = S, np.asarray(leader.v0, dtype=float)
        lam, V = np.linalg.eig(S.astype(complex))
        self._eig = (V, lam, np.linalg.inv(V))
        A = S - np.eye(m)
        self.A_powers = np.stack([np.linalg.matrix_power(A, k) for k in range(LEVELS)])
        self.S_powers = np.stack([np.linalg.matrix_power(S, k) for k in range(LEVELS)])
        self.h = scenario.sim.step
        self.period = 1.0 / float(scenario.controller.rate)
        self.mode = scenario.observer.mode
        graph = scenario.graph()
        self.d = float(graph.d[i])
        eta0 = np.asarray(scenario.observer.eta0, dtype=float)
        self.inboxes: dict[str, EdgeInbox] = {}
        self.nominal: dict[str, np.ndarray] = {}
        t_init = -self.h  # initial packets: one step before t = 0
        for e in scenario.edges:
            if e.target != plan.name:
                continue
            if e.source == LEADER:
                value = self.transition(t_init) @ self.v0
            else:
                value = np.zeros((LEVELS, m))
                value[0] = eta0[names.index(e.source)]
            tol = ARRIVAL_TOL * self.h
            self.inboxes[e.source] = EdgeInbox(e.source, Held(t_init, value), tol)
            self.nominal[e.source] = self.transition(
                scenario.channel.of(e.source, e.target).delay.nominal
            )
        self.xi0 = eta0[i] - self.d * sum(
            (self._received(src, 0.0)[0] for src in self.inboxes), np.zeros(m)
        )
        self.F = scenario.output_map(i)
        kind, curves = plan.envelope_kind, plan.envelope
        low, high = ExpCurve(*curves[:3]), ExpCurve(*curves[3:])
        self.envelope = ErrorEnvelope(low, high) if kind == 0 else OutputBounds(low, high)
        self.envelope_kind = int(kind)
        self.curves = np.ascontiguousarray(curves, dtype=float)
        law = get_law(scenario.controller.law)
        self.law = law
        self.kernel = law.kernel
        self.gains = np.ascontiguousarray(plan.gain_matrix)
        self.consts = np.ascontiguousarray(plan.consts)
        self.state = np.zeros(plan.n_state)
        self.dstate = np.zeros(plan.n_state)
        self.scratch = np.zeros(plan.n_scratch)
        self.nominal_block = np.zeros((0, p))
        self.effort = np.asarray(plan.effort, dtype=float)
        self.n_diag = law.n_diag
        self.fault: str | None = None  # once set, every tick holds zero torque
        self._fault_at = (0, -1)

    def warm_up(self) -> None:
        """Call every compiled piece once, on copies (numba loads or compiles a kernel on
        its first call, tens of milliseconds: not in the first tick). Nothing of the core
        changes."""
        p = self.p
        ref = np.zeros((4, p))
        env = np.empty((ENV_ROWS, p))
        envelope_block(0.0, self.envelope_kind, self.curves, ref, env)
        self.transition(0.0)
        self.kernel(
            0.0, np.zeros(p), np.zeros(p), ref, env, self.gains, self.consts,
            self.state.copy(), self.nominal_block, np.zeros(p), self.dstate.copy(),
            np.zeros((self.n_diag, p)), self.scratch.copy(),
        )  # fmt: skip

    def transition(self, t: float) -> np.ndarray:
        """``e^{S t}``. Shape (m, m)."""
        V, lam, Vinv = self._eig
        out = np.empty((self.m, self.m))
        eig_exp(V, lam, Vinv, float(t), out)
        return out

    def _received(self, source: str, t: float) -> np.ndarray:
        """Edge ``source``'s held packet as used at ``t`` [s]: advanced, as levels. (4, m)."""
        held = self.inboxes[source].held
        if self.mode == "age":
            adv = self.transition(t - held.send_time)
        elif self.mode == "nominal":
            adv = self.nominal[source]
        else:
            adv = None
        if source == LEADER:
            v = held.value if adv is None else adv @ held.value
            return self.S_powers @ v
        return held.value if adv is None else held.value @ adv.T

    def estimate(self, t: float) -> np.ndarray:
        """``eta_i^(k)(t)``, k = 0..3, from the packets held now. Shape (4, m)."""
        xi = math.exp(-t) * (self.transition(t) @ self.xi0)  # e^{(S - I) t} xi(0)
        out = self.A_powers @ xi
        for src in self.inboxes:
            out = out + self.d * self._received(src, t)
        return out

    def tick(self, t: float, q: np.ndarray, qd: np.ndarray) -> TickResult:
        """One sample at ``t`` [s] on the measured ``q`` [rad], ``q'`` [rad/s] (shape (p,)).

        Fold in the packets received by ``t`` first (:meth:`EdgeInbox.take_until`).
        """
        p = self.p
        for box in self.inboxes.values():
            box.take_until(t)
        eta = self.estimate(t)
        ref = np.ascontiguousarray(eta @ self.F.T)  # (4, p): F eta^(k)
        if self.fault is not None:
            return self._faulted(t, eta, ref, self.fault, *self._fault_at)
        env = np.empty((ENV_ROWS, p))
        envelope_block(t, self.envelope_kind, self.curves, ref, env)
        diag = np.zeros((self.n_diag, p))
        tau = np.zeros(p)
        q = np.ascontiguousarray(q, dtype=float)
        qd = np.ascontiguousarray(qd, dtype=float)
        if self.law.barrier:
            z1 = q - ref[Q_R]
            out = np.flatnonzero((z1 <= -env[0]) | (z1 >= env[1]))
            if out.size:
                j = int(out[0])
                why = f"{self.name} joint {j + 1}: Z1 reached its barrier"
                return self._faulted(t, eta, ref, why, BARRIER, j)
        self.kernel(
            t, q, qd, ref, env, self.gains, self.consts, self.state,
            self.nominal_block, tau, self.dstate, diag, self.scratch,
        )  # fmt: skip
        if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(self.dstate))):
            bad = np.flatnonzero(~np.isfinite(tau))
            j = int(bad[0]) if bad.size else 0
            why = f"{self.name} joint {j + 1}: the law's output became non-finite"
            return self._faulted(t, eta, ref, why, NON_FINITE, j)
        held = np.clip(tau, -self.effort, self.effort)
        self.state += self.period * self.dstate
        w = float(np.sqrt(np.sum(self.state**2)))
        return TickResult(t, tau.copy(), held, eta, ref, diag, w)

    def _faulted(self, t: float, eta, ref, why: str, code: int, joint: int) -> TickResult:
        self.fault, self._fault_at = why, (code, joint)
        p = self.p
        z = np.zeros(p)
        w = float(np.sqrt(np.sum(self.state**2)))
        diag = np.full((self.n_diag, p), np.nan)
        return TickResult(t, z, z.copy(), eta, ref, diag, w, why, code, joint)


class StateInbox:
    """The recent plant states of this follower's arm, by stamp, and a wait for one.

    The simulated plant publishes a state as soon as it is determined, which may be
    before its instant; a tick takes the newest state stamped at or before its own
    instant (:meth:`at`), so it never uses a later one.

    Args:
        keep: States kept.
    """

    def __init__(self, keep: int = 16) -> None:
        self._cond = threading.Condition()
        self._states: collections.deque = collections.deque(maxlen=int(keep))
        self.time = -math.inf  # the newest stamp

    def offer(self, t: float, q: np.ndarray, qd: np.ndarray) -> None:
        """A state message stamped ``t`` [s] (one not newer than the newest is ignored)."""
        with self._cond:
            if t > self.time:
                self.time = t
                self._states.append((t, q, qd))
                self._cond.notify_all()

    def wait_for(self, t: float, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for a state stamped ``t`` or later; whether one came."""
        end = time.monotonic() + timeout
        with self._cond:
            while self.time < t - 1e-9:
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
            return True

    def at(self, t: float) -> tuple[float, np.ndarray | None, np.ndarray | None]:
        """``(stamp, q, q')`` of the newest state stamped at or before ``t`` [s]
        (``(-inf, None, None)`` when there is none)."""
        with self._cond:
            for stamp, q, qd in reversed(self._states):
                if stamp <= t + 1e-9:
                    return stamp, q, qd
        return -math.inf, None, None

    def latest(self) -> tuple[float, np.ndarray | None, np.ndarray | None]:
        """``(stamp, q, q')`` of the newest state."""
        with self._cond:
            return self._states[-1] if self._states else (-math.inf, None, None)


FIRST_STATE_WAIT = 1.0
"""How long a follower's first tick waits for the plant's first state [control periods],
whatever its timing's ``state`` wait: a follower never commands before its first
measurement, and a tick skipped for want of one would leave its arm unactuated over a
period the traced twin actuates (the real-time plant publishes its first state at the
run's start, as the followers' first tick is released)."""


def linger(scenario: Scenario) -> float:
    """How long past the horizon an agent goes on [s] unless the recorder stops it first:
    the packets sent before the horizon are still being delivered (the longest delay
    bound), and a deployment's trace must reach the horizon."""
    bounds = [scenario.channel.of(e.source, e.target).delay.bounds[1] for e in scenario.edges]
    return max(bounds, default=0.0) + 2.0


class FollowerAgent:
    """The follower process: :class:`FollowerCore` run on the transport, in real time.

    It ticks until the recorder's ``stop`` (which comes a little after the horizon, when
    the packets in flight have landed), or at most :func:`linger` past the horizon.

    Args:
        scenario: The scenario as deployed.
        plan: This follower's plan.
        runtime: Its connection to the run (:class:`~toolkit.deploy.runtime.Runtime`).
        raw_network: Send packets at once instead of through the scenario's link models.
        state_wait: How long [control periods] a tick waits for the plant's state of
            its instant before it uses the newest it has (counted in ``stale``). The
            lockstep plant publishes a state once every command of the period before
            is in, so a state comes late only after a late command; waiting for it
            keeps the run the simulator's (a tick on an older state computes another
            torque), at the price of that tick's deadline.
        start_timeout: Longest wait for the run's start [s].
        spin: The pacer's spin before each release [s] (:class:`~toolkit.deploy.clock.Pacer`).

    Attributes:
        ticks: Ticks run. ``stale``: ticks that used an older state than their instant.
        no_state: Ticks skipped because no state had come yet.
    """

    def __init__(
        self,
        scenario: Scenario,
        plan: FollowerPlan,
        runtime: Runtime,
        raw_network: bool = False,
        state_wait: float = TIMINGS[DEFAULT_TIMING].state,
        start_timeout: float = 120.0,
        spin: float = SPIN,
    ) -> None:
        self.sc, self.plan, self.rt = scenario, plan, runtime
        self.core = FollowerCore(scenario, plan)
        self.core.warm_up()  # before it says it is ready
        self.role = f"follower:{plan.name}"
        self.raw_network = bool(raw_network)
        self.state_wait = float(state_wait)
        self.start_timeout = float(start_timeout)
        self.spin = float(spin)
        self.state = StateInbox()
        self.incoming: collections.deque = collections.deque()  # (recv mono, source, msg)
        self.incoming_lock = threading.Lock()
        self.ticks = self.stale = self.no_state = 0
        self.edge_index = {(e.source, e.target): k for k, e in enumerate(scenario.edges)}
        keys, me = runtime.keys, plan.name
        p, m = plan.p, self.core.m

        def on_state(msg, recv):
            if msg.data.size >= 2 * p:
                self.state.offer(msg.send_time, msg.data[:p].copy(), msg.data[p : 2 * p].copy())

        runtime.subscribe(keys.state(me), on_state, Kind.STATE)
        for src in self.core.inboxes:
            if src == LEADER:
                key, kind, size = keys.leader(me), Kind.LEADER, m
            else:
                key, kind, size = keys.observer(src, me), Kind.OBSERVER, LEVELS * m
            runtime.subscribe(key, self._on_packet(src, size), kind)

    def _on_packet(self, source: str, size: int):
        def handler(msg, recv):
            if msg.data.size == size and np.all(np.isfinite(msg.data)):
                # stamped where it is queued, under the lock the tick takes its packets
                # with: a packet stamped by a tick's release is always that tick's (stamped
                # on arrival, before decoding, one could miss the tick it was received by,
                # and the traced twin, reading the stamp, would fold it a tick earlier)
                with self.incoming_lock:
                    self.incoming.append((time.monotonic(), source, msg))
            else:
                self.rt.dropped["malformed"] += 1

        return handler

    def _senders(self):
        sc, me, keys = self.sc, self.plan.name, self.rt.keys
        out = []
        for e in sc.edges:
            if e.source != me:
                continue
            ch = None if self.raw_network else sc.channel.of(e.source, e.target)
            name = edge_name(e.source, e.target)
            sender = EdgeSender(ch, name, sc.channel.seed, sc.sim.step, sc.sim.n_steps)
            out.append((sender, keys.observer(me, e.target), self.edge_index[(me, e.target)]))
        return out

    def run(self) -> int:
        """Run until the horizon or a stop; returns the exit status (0)."""
        rt, core = self.rt, self.core
        keys, me = rt.keys, self.plan.name
        senders = self._senders()
        rt.declare(keys.command(me), keys.telemetry(me), keys.link_log(me))
        rt.declare(*(key for _, key, _ in senders))
        clock = rt.wait_start(self.role, self.start_timeout)
        horizon = float(rt.horizon)
        outbox = Outbox(rt, clock, senders, keys.link_log(me))
        period = core.period
        pacer = Pacer(clock, period, spin=self.spin)
        pacer.k = max(0, math.ceil(clock.now() / period - 1e-9))  # a late (re)join starts now
        last_tick_state = -math.inf
        batch = max(1, round(TELEMETRY_SPAN / period))
        gathered: list[np.ndarray] = []

        def report(t: float) -> None:
            if gathered:
                rt.publish(keys.telemetry(me), Kind.TELEMETRY, t, pack_ticks(gathered))
                gathered.clear()

        end = horizon + linger(self.sc)
        try:
            while not rt.stopped.is_set():
                if pacer.release_of(pacer.k) > end:
                    break
                tick = pacer.next()
                t = tick.release
                received = self._take_incoming(clock)
                first = self.state.time == -math.inf  # no state yet: wait for the first
                wait = max(FIRST_STATE_WAIT, self.state_wait) if first else self.state_wait
                got = self.state.wait_for(t, wait * period)
                t_state, q, qd = self.state.at(t)
                if q is None:
                    self.no_state += 1
                    continue
                if not got or t_state < t - 1e-9 or t_state <= last_tick_state:
                    self.stale += 1
                last_tick_state = t_state
                res = core.tick(t, q, qd)
                rt.publish(keys.command(me), Kind.COMMAND, t, res.tau)
                sent = clock.now() if senders else math.nan
                for sender, key, _ in senders:
                    outbox.send(sender, t, rt.encode(key, Kind.OBSERVER, t, res.eta))
                if res.fault is not None:
                    rt.publish(
                        keys.control(f"fault/{me}"), Kind.CONTROL, t,
                        [float(res.fault_code), float(res.joint)],
                    )  # fmt: skip
                finish = pacer.finish(tick)
                self.ticks += 1
                rec = TickRecord(
                    k=tick.k, release=t, start=tick.start, finish=finish, state_time=t_state,
                    q_meas=q, qd_meas=qd, q_r=res.ref[0], dq_r=res.ref[1],
                    Z1=res.diag[0], Z2=res.diag[1], r=res.diag[2],
                    tau_cmd=res.tau_cmd, tau=res.tau, eta=res.eta[0], w_norm=res.w_norm, sent=sent,
                    extra=res.diag[3:], received=received,
                )  # fmt: skip
                gathered.append(pack_tick(rec))
                if len(gathered) >= batch or res.fault is not None:
                    report(t)
                    outbox.report_dropped(t)
        finally:
            outbox.close()
            report(clock.now())
            outbox.report_dropped(clock.now())
        rt.publish(keys.control(f"done/{self.role}"), Kind.CONTROL, clock.now(), [])
        taken = {src: len(box.taken) for src, box in core.inboxes.items()}
        print(
            f"{self.role}: {self.ticks} ticks ({pacer.missed} late, {pacer.skipped} skipped, "
            f"{self.stale} on an older state, {self.no_state} before any state); packets "
            f"received {taken}; bad messages dropped {dict(rt.dropped) or 0}",
            flush=True,
        )
        return 0

    def _take_incoming(self, clock) -> np.ndarray:
        """Hand the packets received so far to their inboxes; ``(edge, send, recv)`` rows."""
        rows = []
        me = self.plan.name
        with self.incoming_lock:
            taken = list(self.incoming)
            self.incoming.clear()
        for recv_mono, source, msg in taken:
            recv = clock.run_of(recv_mono)
            value = msg.data if source == LEADER else msg.data.reshape(LEVELS, self.core.m)
            self.core.inboxes[source].offer(msg.send_time, recv, value)
            rows.append((self.edge_index[(source, me)], msg.send_time, recv))
        return np.array(rows, dtype=float).reshape(-1, 3)


__all__ = [
    "BARRIER",
    "FIRST_STATE_WAIT",
    "LEADER",
    "NON_FINITE",
    "EdgeInbox",
    "FollowerAgent",
    "FollowerCore",
    "Held",
    "StateInbox",
    "TickResult",
    "eig_exp",
    "envelope_block",
    "linger",
]
