"""The virtual leader as its own process: the exosystem's state, sent on every leader edge.

At each tick of the control rate (absolute deadlines) the leader computes
``v(t) = e^{S t} v0`` and hands it to each of its edges' link emulation
(:mod:`toolkit.deploy.links`), which holds or drops it as the scenario's channel
says; every :data:`~toolkit.deploy.telemetry.TELEMETRY_SPAN` of ticks it also
publishes ``v(t)`` at once on ``tele/leader``, which the recorder reads as the
leader's heartbeat.
"""

from __future__ import annotations

import math

import numpy as np

from toolkit.channel.streams import edge_name
from toolkit.deploy.clock import SPIN, Pacer
from toolkit.deploy.follower import eig_exp, linger
from toolkit.deploy.links import EdgeSender
from toolkit.deploy.runtime import Outbox, Runtime
from toolkit.deploy.telemetry import TELEMETRY_SPAN
from toolkit.deploy.wire import Kind
from toolkit.scenario import Scenario

LEADER = "leader"
"""The leader's name in edges and in the ``ready`` and ``done`` control keys."""


class LeaderAgent:
    """The leader process.

    Args:
        scenario: The scenario as deployed.
        runtime: Its connection to the run.
        raw_network: Send at once instead of through the scenario's link models.
        start_timeout: Longest wait for the run's start [s].
        spin: The pacer's spin before each release [s] (:class:`~toolkit.deploy.clock.Pacer`).
    """

    def __init__(
        self,
        scenario: Scenario,
        runtime: Runtime,
        raw_network: bool = False,
        start_timeout: float = 120.0,
        spin: float = SPIN,
    ) -> None:
        self.sc, self.rt = scenario, runtime
        self.exo = scenario.leader.exosystem()
        self.raw_network = bool(raw_network)
        self.start_timeout = float(start_timeout)
        self.spin = float(spin)
        self.period = 1.0 / float(scenario.controller.rate)
        self.ticks = 0
        S = np.asarray(self.exo.S, dtype=float)
        lam, V = np.linalg.eig(S.astype(complex))
        self._eig = (V, lam, np.linalg.inv(V))
        self._E = np.empty(S.shape)
        self._v0 = np.asarray(self.exo.v0, dtype=float)
        self.state(0.0)  # the compiled exponential, loaded before the first tick

    def state(self, t: float) -> np.ndarray:
        """``v(t) = e^{S t} v0`` (through the eigen-decomposition of ``S``, compiled: a
        matrix exponential per tick would cost the leader most of its time). Shape (m,)."""
        V, lam, Vinv = self._eig
        eig_exp(V, lam, Vinv, float(t), self._E)
        return self._E @ self._v0

    def run(self) -> int:
        """Run until the horizon or a stop; returns the exit status (0)."""
        sc, rt = self.sc, self.rt
        keys = rt.keys
        links = []
        for k, e in enumerate(sc.edges):
            if e.source != LEADER:
                continue
            ch = None if self.raw_network else sc.channel.of(e.source, e.target)
            sender = EdgeSender(
                ch, edge_name(e.source, e.target), sc.channel.seed, sc.sim.step, sc.sim.n_steps
            )
            links.append((sender, keys.leader(e.target), k))
        rt.declare(keys.telemetry(LEADER), keys.link_log(LEADER), *(key for _, key, _ in links))
        clock = rt.wait_start(LEADER, self.start_timeout)
        horizon = float(rt.horizon)
        outbox = Outbox(rt, clock, links, keys.link_log(LEADER))
        pacer = Pacer(clock, self.period, spin=self.spin)
        beat = max(1, round(TELEMETRY_SPAN / self.period))
        pacer.k = max(0, math.ceil(clock.now() / self.period - 1e-9))
        try:
            end = horizon + linger(sc)  # the recorder's stop normally comes first
            while not rt.stopped.is_set() and pacer.release_of(pacer.k) <= end:
                tick = pacer.next()
                t = tick.release
                v = self.state(t)
                for sender, key, _ in links:
                    outbox.send(sender, t, rt.encode(key, Kind.LEADER, t, v))
                if tick.k % beat == 0:  # the recorder's heartbeat of the leader
                    rt.publish(keys.telemetry(LEADER), Kind.TELEMETRY, t, v)
                pacer.finish(tick)
                self.ticks += 1
                outbox.report_dropped(t)
        finally:
            outbox.close()
        rt.publish(keys.control(f"done/{LEADER}"), Kind.CONTROL, clock.now(), [])
        return 0


__all__ = ["LEADER", "LeaderAgent"]
