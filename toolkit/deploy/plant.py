"""The swappable plant of a deployment: state out at a rate, torque in, a watchdog.

Three parts:

* :class:`PlantNode`: the narrow interface a plant implements, and all a real
  robot driver has to implement to replace the simulated team: its followers'
  ``names`` and joint counts (``dofs``), its ``step_time``, ``reset()``,
  ``advance(tau, dt)`` and ``state(name)`` (and optionally ``effort_limit(name)``).
* :class:`SimulatedPlant`: the team of an assembled scenario integrated exactly as
  the simulator's sampled-data path does (:meth:`toolkit.sim.drive_sampled.ZeroOrderHold.step`):
  classical RK4 at the scenario's step under the held torque, with the team's
  ``forward_dynamics_call()`` and its torque scale ``1 / (1 - f)`` (the paper's
  model disturbance ``f``).
* :class:`PlantAgent`: the real-time loop around a node. At each plant step ``k``
  (released at ``t_k = k h`` on the run clock, absolute deadlines) it takes the
  newest command of every follower (by send time; a bad, stale or older message is
  counted and dropped), applies the watchdog (a follower without a fresh command
  within ``watchdog`` seconds gets zero torque, and the event is recorded and
  flagged in its state message), clips each torque to the effort limit, publishes
  ``state/<name>`` every ``publish_every`` steps with ``send_time = t_k`` (the plant
  time of that state), and advances the node by one step.

The agent's message handling takes ``(key, payload, now)`` so it runs without a
transport in the tests; :meth:`PlantAgent.run` adds the Zenoh session, the
ready/start handshake and the pacing.

State message (``Kind.STATE``, sender ``PLANT``): ``q`` (p), ``qd`` (p), ``tau`` (p,
the torque applied from this state on, after the watchdog and the clip), watchdog
flag (1: this follower's torque is zero because its commands stopped).

The recorder does not read the state messages, which each follower needs at its
every tick: it reads the *plant log* (``log/plant``, ``Kind.STATE``), every
:data:`~toolkit.deploy.telemetry.TELEMETRY_SPAN` the states published since the
last one, back to back, each as ``follower index, plant time`` and then the state
message's data; stamped with the plant time of the newest. One message every
20 ms instead of one per follower and tick spares the router and the recorder.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from toolkit.deploy.clock import Pacer, RunClock
from toolkit.deploy.keys import Keys
from toolkit.deploy.telemetry import TELEMETRY_SPAN
from toolkit.deploy.timing import DEFAULT_TIMING, TIMINGS
from toolkit.deploy.wire import PLANT, Decoder, Kind, Message, encode, read_start
from toolkit.errors import DeployError
from toolkit.plant.hold import rk4_hold_step
from toolkit.plant.native import NATIVE, PYTHON_ABA, build_pending
from toolkit.plant.native.kernel import load_rk4_hold, rk4_hold

DEFAULT_CONTROL_RATE = 200.0
"""The followers' rate [Hz] where the scenario sets no ``controller.rate``."""


class PlantNode:
    """What a plant implements: the interface between the deployment and a robot team.

    A real robot driver subclasses this, sets the attributes and implements the four
    methods; :class:`PlantAgent` then runs it with no other change. Joint vectors are
    per follower, in the follower's joint order, in SI units (rad, rad/s, N·m).

    Attributes:
        names: The followers' names, team order (the ``cmd/<name>`` and ``state/<name>``
            keys use them).
        dofs: Each follower's joint count ``p_i``.
        step_time: The plant step ``h`` [s]: :meth:`advance` is called once per step,
            and the state published at multiples of it.
    """

    names: tuple[str, ...] = ()
    dofs: tuple[int, ...] = ()
    step_time: float = 1e-3

    def effort_limit(self, name: str) -> np.ndarray:
        """Largest torque magnitude per joint of ``name`` [N·m]; the agent clips to it.

        The default is no limit; a driver should give the actuators' limits.
        """
        return np.full(self.dofs[self.names.index(name)], np.inf)

    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        """Put the team in its initial state and return it: flat ``(q, qd)`` over the team."""
        raise NotImplementedError

    def advance(self, tau: Mapping[str, np.ndarray], dt: float) -> None:
        """Apply ``tau[name]`` (shape (p_i,)) to each follower for ``dt`` seconds.

        A name missing from ``tau`` gets zero torque. Called once per plant step with
        ``dt = step_time`` (a few steps at once after a missed deadline).
        """
        raise NotImplementedError

    def state(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, tau_applied)`` of follower ``name`` now, each shape (p_i,)."""
        raise NotImplementedError

    def index(self, name: str) -> int:
        """Team index of follower ``name``."""
        return self.names.index(name)


class SimulatedPlant(PlantNode):
    """The scenario's team in simulation, integrated like the sampled-data simulator.

    Args:
        team: An assembled team (:func:`toolkit.sim.assemble.assemble_team`) or closed
            loop (:func:`toolkit.sim.assemble.assemble`).
        native: Step on the native shim where it is built; ``False``: always on the
            Python ``aba``.

    Each step is :meth:`toolkit.sim.drive_sampled.ZeroOrderHold.step`: RK4 with the
    torque held over the step, ``aba(q, qd, tau / (1 - f))``; where the native shim is
    built already, one compiled call on its ``aba``
    (:func:`toolkit.plant.native.kernel.rk4_hold`, the same bits as the Python step).
    A plant process never builds the shim (a minute of g++ before a real-time run):
    without it, it steps on the Python ``aba``. :attr:`path` says which.
    """

    def __init__(self, team, native: bool = True) -> None:
        team = getattr(team, "team", team)
        sc = team.scenario
        self.team = team
        self.names = tuple(f.name for f in sc.followers)
        self.offsets = np.asarray(team.offsets, dtype=int)
        self.dofs = tuple(int(d) for d in np.diff(self.offsets))
        self.step_time = float(sc.sim.step)
        self.nv = int(self.offsets[-1])
        self.aba, self.model, self.data, self.scale = team.plant.forward_dynamics_call()
        # one thread: the tick is paced to the clock, and a second thread would spin
        # between ticks on a core the followers' processes need
        self.native = (
            team.plant.native_dynamics(threads=1) if native and not build_pending() else None
        )
        self.path = PYTHON_ABA if self.native is None else NATIVE
        self._scratch = tuple(np.zeros(shape) for shape in ((4, self.nv), (4, self.nv)))
        if self.native is not None:  # load the compiled step now, not in the first tick
            load_rk4_hold(self.native)
        self._effort = np.asarray(team.plant.effort_limit, dtype=float).copy()
        self.q0 = np.concatenate([f.q0 for f in sc.followers]).astype(float)
        self.qd0 = np.concatenate([f.qd0 for f in sc.followers]).astype(float)
        self.q, self.qd = self.q0.copy(), self.qd0.copy()
        self.tau = np.zeros(self.nv)
        self.steps = 0
        self.slices = {
            n: slice(int(self.offsets[i]), int(self.offsets[i + 1]))
            for i, n in enumerate(self.names)
        }

    def joints(self, name: str) -> slice:
        """Flat joint columns of follower ``name``."""
        return self.slices[name]

    def effort_limit(self, name: str) -> np.ndarray:
        """The robot model's effort limits of ``name`` [N·m]."""
        return self._effort[self.joints(name)].copy()

    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        """The scenario's ``q0``, ``qd0`` (flat), zero torque, step count 0."""
        self.q, self.qd = self.q0.copy(), self.qd0.copy()
        self.tau[:] = 0.0
        self.steps = 0
        return self.q.copy(), self.qd.copy()

    def advance(self, tau: Mapping[str, np.ndarray], dt: float) -> None:
        """``round(dt / h)`` RK4 steps under the held torque ``tau`` (as given: the
        agent clips it).

        Raises:
            ValueError: ``dt`` is not a whole number of steps, or a torque has the
                wrong size.
            FloatingPointError: the state became non-finite.
        """
        n = round(dt / self.step_time)
        if n < 1 or abs(n * self.step_time - dt) > 1e-9 * max(1.0, dt):
            raise ValueError(
                f"advance: dt = {dt} s is not a whole number of {self.step_time} s steps"
            )
        held = np.zeros(self.nv)
        for name, value in tau.items():
            sl = self.joints(name)
            v = np.asarray(value, dtype=float).reshape(-1)
            if v.size != sl.stop - sl.start:
                raise ValueError(
                    f"advance: {name} takes {sl.stop - sl.start} torques, got {v.size}"
                )
            held[sl] = v
        self.tau[:] = held
        scaled = held * self.scale
        dyn, h = self.native, self.step_time
        for _ in range(n):
            if dyn is None:
                self.q, self.qd = rk4_hold_step(
                    self.aba, self.model, self.data, self.q, self.qd, scaled, h
                )
            else:
                q_out, v_out = np.empty(self.nv), np.empty(self.nv)
                if rk4_hold(dyn.aba, dyn.handle, self.q, self.qd, scaled, h, *self._scratch,
                            q_out, v_out):  # fmt: skip
                    raise FloatingPointError(
                        f"Pinocchio's aba failed in the native shim at step {self.steps}"
                    )
                self.q, self.qd = q_out, v_out
            self.steps += 1
        if not (np.all(np.isfinite(self.q)) and np.all(np.isfinite(self.qd))):
            raise FloatingPointError(f"the plant state became non-finite at step {self.steps}")

    def state(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, tau_applied)`` of follower ``name`` (copies)."""
        sl = self.joints(name)
        return self.q[sl].copy(), self.qd[sl].copy(), self.tau[sl].copy()


@dataclass
class WatchdogEvent:
    """A follower's torque zeroed because its commands stopped.

    Attributes:
        follower: Its name.
        start: Plant time the zero torque began [s].
        end: Plant time a fresh command ended it [s], ``nan`` while it lasts.
    """

    follower: str
    start: float
    end: float = float("nan")


@dataclass
class CommandSlot:
    """The newest command of one follower."""

    tau: np.ndarray
    send_time: float = float("-inf")
    received: float = 0.0  # run time it arrived; the run's start counts as the first
    stale: bool = False
    event: WatchdogEvent | None = None


@dataclass
class PlantAgent:
    """The plant process: a :class:`PlantNode` paced at its step over the transport.

    Args:
        node: The plant.
        run_id: The run (32 hex chars).
        watchdog: Zero a follower's torque when its newest command arrived more than
            this long ago [s]; default 4 control periods at ``control_rate``.
        control_rate: The followers' rate [Hz] (for the default watchdog); ``None``:
            :data:`DEFAULT_CONTROL_RATE`, the rate of a scenario that sets none.
        publish_every: Publish the state every this many plant steps.
        horizon: Stop at this run time [s] plus ``overrun`` even without a ``stop``
            (the recorder normally stops the run); ``None``: the ``start`` message's.
        overrun: See ``horizon`` [s].
        lockstep: Step by control periods (``publish_every`` steps): at each tick publish
            the state, wait for every follower's command of that tick (at most
            ``command_wait`` of a period), then integrate the period under them. The
            simulated arm then holds each command from its sample instant, as the
            simulator's zero-order hold does, instead of one plant step later. A state is
            published as soon as it is determined (its period's commands are in), stamped
            with its instant; a follower takes at its tick the state of the tick's
            instant. A state message's torque is the one applied over the period that
            ends at it. ``False``: step every
            plant step and latch the newest command at each (a real arm's timing).
        command_wait: See ``lockstep`` [control periods]. Two: a follower's command
            that misses it leaves its arm under the previous torque for a period, which
            the simulator never does (waiting up to 0.75 of a period, 2-core runs of the
            paper team here drifted up to 0.11 rad from their twin; waiting 2, 5e-14 to
            1e-4 rad).
        first_wait: In ``lockstep``, how long the run's first tick waits for its
            commands [control periods]: every agent's first tick is its slowest (seven
            processes wake at once, each link draws its first delays), and a command
            of tick 0 that misses ``command_wait`` leaves the arms unactuated over the
            whole first period, which the simulator never does.
        transport: How :meth:`run` opens its session (:class:`toolkit.deploy.session.Transport`),
            default loopback.
        session: An open Zenoh session to use instead (not closed by the agent).
        spin: The pacer's spin before each release [s] (0: sleep only; the plant's
            state is read at the followers' own ticks, so it needs no finer release).

    Attributes:
        dropped: Commands refused, by reason: the decoder's (``malformed``,
            ``other_run``, ...) and ``unknown_follower``, ``wrong_size``,
            ``non_finite``, ``out_of_order`` (older than the newest by send time).
        events: Every watchdog event, in order.
        k: Plant steps done.
        late_steps: Steps taken after a later step's release (the pacer skipped them).
    """

    node: PlantNode
    run_id: str
    watchdog: float | None = None
    control_rate: float | None = None
    publish_every: int = 1
    horizon: float | None = None
    overrun: float = 2.0
    lockstep: bool = True
    command_wait: float = TIMINGS[DEFAULT_TIMING].command
    first_wait: float = TIMINGS[DEFAULT_TIMING].first
    transport: object | None = None
    session: object | None = None
    dropped: Counter = field(default_factory=Counter)
    events: list[WatchdogEvent] = field(default_factory=list)
    k: int = 0
    spin: float = 0.0
    late_steps: int = 0

    def __post_init__(self) -> None:
        if self.control_rate is None:
            self.control_rate = DEFAULT_CONTROL_RATE
        if self.watchdog is None:
            self.watchdog = 4.0 / float(self.control_rate)
        if int(self.publish_every) < 1:
            raise ValueError(f"publish_every must be >= 1, got {self.publish_every}")
        self.keys = Keys(self.run_id)
        self.run_bytes = self.keys.run
        self.decoder = Decoder(self.run_bytes)
        self.h = float(self.node.step_time)
        self.limits = {n: np.asarray(self.node.effort_limit(n), float) for n in self.node.names}
        self.slots = {
            n: CommandSlot(np.zeros(p))
            for n, p in zip(self.node.names, self.node.dofs, strict=True)
        }
        self.by_key = {self.keys.command(n): n for n in self.node.names}
        self.lock = threading.Lock()
        self.fresh = threading.Condition(self.lock)  # notified on every command kept
        self.late_commands = 0  # ticks integrated before every follower's command came
        self.seq: Counter = Counter()
        self.log_rows: list[np.ndarray] = []  # states not yet in a plant log message
        self.log_rounds = 0
        self.log_every = max(1, round(TELEMETRY_SPAN / (int(self.publish_every) * self.h)))
        self.epoch_ns: int | None = None
        self.stop_reason: float | None = None
        self.published = -1  # the newest step whose state went out

    # ------------------------------------------------------------- message handling

    @property
    def dropped_total(self) -> Counter:
        """Every refused command by reason (the decoder's and the agent's)."""
        return self.decoder.dropped + self.dropped

    def on_command(self, key: str, payload: bytes, now: float) -> bool:
        """Take a ``cmd/<name>`` message received at run time ``now``; ``True`` if kept."""
        name = self.by_key.get(str(key))
        msg = self.decoder.decode(payload, Kind.COMMAND)
        if msg is None:
            return False
        if name is None:
            self.dropped["unknown_follower"] += 1
            return False
        slot = self.slots[name]
        tau = np.asarray(msg.data, dtype=float)
        if tau.shape != slot.tau.shape:
            self.dropped["wrong_size"] += 1
            return False
        if not np.all(np.isfinite(tau)):
            self.dropped["non_finite"] += 1
            return False
        with self.lock:
            if msg.send_time <= slot.send_time:
                self.dropped["out_of_order"] += 1
                return False
            slot.tau, slot.send_time, slot.received = tau.copy(), float(msg.send_time), float(now)
            self.fresh.notify_all()
        return True

    def torques(self, t: float, now: float) -> tuple[dict[str, np.ndarray], dict[str, bool]]:
        """The torque of each follower for the step from plant time ``t``, and whether
        the watchdog zeroed it, at run time ``now`` (events recorded, torques clipped)."""
        out, flags = {}, {}
        with self.lock:
            for name, slot in self.slots.items():
                stale = now - slot.received > self.watchdog
                if stale and not slot.stale:
                    slot.event = WatchdogEvent(name, float(t))
                    self.events.append(slot.event)
                elif not stale and slot.stale and slot.event is not None:
                    slot.event.end = float(t)
                    slot.event = None
                slot.stale = stale
                lim = self.limits[name]
                out[name] = 0.0 * slot.tau if stale else np.minimum(np.maximum(slot.tau, -lim), lim)
                flags[name] = stale
        return out, flags

    def state_messages(
        self,
        t: float,
        tau: Mapping[str, np.ndarray],
        flags: Mapping[str, bool],
        live: bool = True,
    ) -> list[tuple[str, bytes]]:
        """``(key, payload)`` of every follower's state at plant time ``t`` (unless not
        ``live``: the state then goes to the plant log only), then, every
        :data:`~toolkit.deploy.telemetry.TELEMETRY_SPAN` of states, the plant log."""
        out = []
        for i, name in enumerate(self.node.names):
            q, qd, _ = self.node.state(name)
            data = np.concatenate([q, qd, tau[name], [1.0 if flags[name] else 0.0]])
            if live:
                key = self.keys.state(name)
                msg = Message(Kind.STATE, PLANT, self.seq[key], float(t), data)
                self.seq[key] += 1
                out.append((key, encode(self.run_bytes, msg)))
            self.log_rows.append(np.concatenate([[float(i), float(t)], data]))
        self.log_rounds += 1
        if self.log_rounds >= self.log_every:
            out.append(self.log_message(t))
        return out

    def log_message(self, t: float) -> tuple[str, bytes]:
        """``(key, payload)`` of the plant log: the states gathered since the last one,
        stamped ``t`` [s], the plant time of the newest."""
        key = self.keys.plant_log()
        data = np.concatenate(self.log_rows) if self.log_rows else np.zeros(0)
        msg = Message(Kind.STATE, PLANT, self.seq[key], float(t), data)
        self.seq[key] += 1
        self.log_rows, self.log_rounds = [], 0
        return key, encode(self.run_bytes, msg)

    def step(self, now: float, publish: Callable[[str, bytes], None], live: bool = True) -> None:
        """Plant step ``k``: latch the torques, publish the state of ``t_k = k h`` (every
        ``publish_every`` steps; to the plant log only unless ``live``), advance the node
        to ``t_{k+1}``."""
        t = self.k * self.h
        tau, flags = self.torques(t, now)
        if self.k % self.publish_every == 0 and self.k > self.published:
            for key, payload in self.state_messages(t, tau, flags, live):
                publish(key, payload)
            self.published = self.k
        self.node.advance(tau, self.h)
        self.k += 1

    def catch_up(self, k: int, now: float, publish: Callable[[str, bytes], None]) -> None:
        """Step up to and including step ``k``: the steps a missed deadline skipped first,
        each under the newest command at ``now``, then step ``k``. Every state on the
        ``publish_every`` grid goes to the plant log, late ones too, so that the record
        holds the plant's whole path; the followers are sent only the states of the last
        ``publish_every`` steps, since a follower takes the newest and a burst of stale
        ones would only queue on the wire behind it (and, sent at once, make the plant
        later still). :attr:`late_steps` counts the steps taken late."""
        self.late_steps += max(0, k - self.k)
        while self.k <= k:
            self.step(now, publish, live=k - self.k < self.publish_every)

    def on_control(self, key: str, payload: bytes) -> None:
        """Take a ``ctl/start`` (epoch, horizon) or ``ctl/stop`` (reason) message."""
        msg = self.decoder.decode(payload, Kind.CONTROL)
        if msg is None:
            return
        key = str(key)
        start = read_start(msg.data) if key == self.keys.control("start") else None
        if start is not None and self.epoch_ns is None:
            self.epoch_ns, horizon = start
            if self.horizon is None:
                self.horizon = horizon
        elif key == self.keys.control("stop"):
            self.stop_reason = float(msg.data[0]) if msg.data.size else 0.0

    # ------------------------------------------------------------- the process

    def run(self, start_timeout: float = 60.0) -> None:
        """Announce ``ready/plant``, wait for ``start``, then step in real time until
        ``stop`` (or the horizon plus ``overrun``); announce ``done/plant``. When the
        node raises, ``ctl/fault/plant`` (data: the plant time) is published first.

        Raises:
            DeployError: no ``start`` within ``start_timeout`` seconds, or a ``stop`` first.
        """
        session, own = self.session, self.session is None
        if own:
            from toolkit.deploy.session import Transport, open_session

            session = open_session(self.transport or Transport())
        subs = []
        try:
            pubs = {}

            def publish(key: str, payload: bytes) -> None:
                if key not in pubs:
                    pubs[key] = session.declare_publisher(key)
                pubs[key].put(payload)

            clock_box: list = []

            def on_cmd(sample) -> None:
                now = clock_box[0].now() if clock_box else 0.0
                self.on_command(str(sample.key_expr), sample.payload.to_bytes(), now)

            def on_ctl(sample) -> None:
                self.on_control(str(sample.key_expr), sample.payload.to_bytes())

            for name in self.node.names:
                subs.append(session.declare_subscriber(self.keys.command(name), on_cmd))
            for what in ("start", "stop"):
                subs.append(session.declare_subscriber(self.keys.control(what), on_ctl))
            declared = [self.keys.state(name) for name in self.node.names]
            for key in [*declared, self.keys.plant_log()]:  # now, not at a first put mid-run
                pubs[key] = session.declare_publisher(key)
            self._wait_start(publish, start_timeout)
            clock = RunClock(self.epoch_ns)
            clock_box.append(clock)
            self.node.reset()
            end = float(self.horizon) + self.overrun
            try:
                if self.lockstep:
                    self.run_lockstep(clock, publish, end)
                else:
                    self.run_free(clock, publish, end)
            except Exception:  # the node failed: say so, so the run stops at once
                publish(self.keys.control("fault/plant"), self._control_payload([self.k * self.h]))
                raise
            if self.log_rows:  # the states since the last plant log
                publish(*self.log_message(self.k * self.h))
            publish(self.keys.control("done/plant"), self._control_payload([]))
        finally:
            for s in subs:
                s.undeclare()
            if own:
                session.close()

    def publish_initial(self, clock: RunClock, publish: Callable[[str, bytes], None]) -> None:
        """Publish the state the run starts from, at once (both loops): it is determined
        before the first instant, so no follower's first tick waits for it."""
        tau, flags = self.torques(self.k * self.h, clock.now())
        for key, payload in self.state_messages(self.k * self.h, tau, flags):
            publish(key, payload)
        self.published = self.k

    def run_free(self, clock: RunClock, publish: Callable[[str, bytes], None], end: float):
        """The loop without ``lockstep``: a step at every plant step's release, each under
        the newest commands (:meth:`catch_up`). The initial state is published at once: it
        is known before the run's first instant, so the followers' first tick finds it
        instead of waiting for the first step's message."""
        self.publish_initial(clock, publish)
        pacer = Pacer(clock, self.h, spin=self.spin)
        while self.stop_reason is None and self.k * self.h <= end:
            tick = pacer.next()
            self.catch_up(tick.k, clock.now(), publish)

    def run_lockstep(self, clock: RunClock, publish: Callable[[str, bytes], None], end: float):
        """The ``lockstep`` loop (see the class).

        For each control tick ``t_k``: wait (from wall-clock ``t_k`` on, at most
        ``command_wait`` of a period) for every live follower's command of the tick,
        integrate the period under the commands, and publish the state of ``t_{k+1}``
        at once: it is determined now. A follower takes, at its tick, the state stamped
        with the tick's instant (:class:`toolkit.deploy.follower.StateInbox`), so it never
        sees a later one; the plant never integrates a period before it has begun.
        """
        r = int(self.publish_every)
        period = r * self.h
        self.publish_initial(clock, publish)
        while self.stop_reason is None and self.k * self.h <= end:
            t = self.k * self.h
            wait = t - clock.now()
            if wait > 0:
                time.sleep(wait)
            wait_for = max(self.command_wait, self.first_wait) if t <= 0 else self.command_wait
            left = clock.mono_of(t + wait_for * period) - time.monotonic()
            if not self.wait_commands(t, max(left, 0.0)):
                self.late_commands += 1
            tau, flags = self.torques(t, clock.now())
            self.node.advance(tau, period)
            self.k += r
            for key, payload in self.state_messages(self.k * self.h, tau, flags):
                publish(key, payload)

    def wait_commands(self, t: float, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for a command sent at ``t`` or later from every
        follower whose commands are not stale (the watchdog's); whether they all came."""
        deadline = time.monotonic() + timeout
        with self.fresh:
            while any(not s.stale and s.send_time < t - 1e-9 for s in self.slots.values()):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.fresh.wait(left)
        return True

    def _control_payload(self, data) -> bytes:
        key = "control"
        msg = Message(Kind.CONTROL, PLANT, self.seq[key], 0.0, np.asarray(data, dtype=float))
        self.seq[key] += 1
        return encode(self.run_bytes, msg)

    def _wait_start(self, publish, timeout: float) -> None:
        """Publish ``ready/plant`` every 0.25 s until ``start`` arrives."""
        deadline = time.monotonic() + timeout
        while self.epoch_ns is None:
            if self.stop_reason is not None:
                raise DeployError("the plant: the run was stopped before it started")
            if time.monotonic() > deadline:
                raise DeployError(f"the plant received no start message within {timeout:g} s")
            publish(self.keys.control("ready/plant"), self._control_payload([]))
            time.sleep(0.25)


__all__ = [
    "DEFAULT_CONTROL_RATE",
    "CommandSlot",
    "PlantAgent",
    "PlantNode",
    "SimulatedPlant",
    "WatchdogEvent",
]
