"""The observers' side of the loop, computed ahead in blocks of steps.

The observers depend on the leader and on each other's packets only, never on the
plant: :class:`ReferenceStream` advances them block after block and hands the
stepping drivers (:mod:`toolkit.sim.drive_python`, :mod:`toolkit.sim.drive_native`,
:mod:`toolkit.sim.drive_sampled`) the input rows the compiled laws read.
"""

from __future__ import annotations

import numpy as np

from toolkit.control.laws.layout import INPUT_ROWS
from toolkit.scenario.budget import block_steps
from toolkit.sim.assemble import ClosedLoop
from toolkit.sim.inputs import envelope_table, input_rows
from toolkit.sim.links import ObserverLink, make_observer, min_delay, packet_history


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


class ReferenceStream:
    """The observers' side of the loop, computed ahead in blocks of steps.

    The observers depend on the leader and on each other's packets only, never on
    the plant, so a block of ``B`` steps (``B h`` no longer than the shortest
    follower-edge delay) can be computed at once: every packet it reads was sent
    before the block starts. For each block this yields, at every half step, the
    reference ``q_r = F_i eta_i`` with two derivatives and the envelope with two
    derivatives, packed as rows of the array the compiled laws read.

    Args:
        loop: The assembled closed loop.
        max_block: Most steps per block.
    """

    def __init__(self, loop: ClosedLoop, max_block: int = 500) -> None:
        sc = loop.scenario
        obs = loop.observer
        self.loop = loop
        self.obs = obs
        h = sc.sim.step
        self.h = h
        leader = loop.team.leader  # the team's one exosystem
        # one observer per edge set: the graph's, or each of a switching schedule's
        observers = [obs]
        switches = iter([(0, 0)])
        if sc.switching is not None:
            observers = [make_observer(sc, g, leader) for g in sc.switching.graphs()]
            switches = sc.switching.iter_switch_steps(h, sc.sim.n_steps)  # lazily: no list
        # a block holds (2B+1) n 4 m floats of estimates: capped near 32 MB
        shortest = min(min_delay(sc, o) for o in observers)
        self.block = block_steps(obs.n, obs.m, shortest, h, max_block)
        self.E_obs = _powers(obs.propagator(0.5 * h), 2 * self.block + 1)  # (2B+1, m, m)
        self.E_leader = _powers(leader.transition(0.5 * h), 2 * self.block + 1)
        n, m = obs.n, obs.m
        eta0 = np.array(sc.observer.eta0, dtype=float)
        self.v = leader.v0.copy()
        # one history of estimates and one store of draws per edge, whichever links use it
        history = packet_history(sc, observers, self.block) if sc.packet_mode else None
        self.links = [ObserverLink(sc, o, self.block, history) for o in observers]
        sinks = {id(each.sink): each.sink for each in self.links}
        self.sinks = list(sinks.values())
        self.active = next(switches)[1]
        self._switches = switches
        self.next_switch = next(switches, None)  # (first step, graph index) of the next one
        link = self.links[self.active]
        self.obs = link.obs
        self.xi = link.innovation(0, eta0, self.v)
        # F per flat joint and the follower each joint belongs to
        nv = int(loop.team.offsets[-1])
        self.F_flat = np.zeros((nv, m))
        self.owner = np.zeros(nv, dtype=int)
        for i in range(n):
            sl = slice(loop.team.offsets[i], loop.team.offsets[i + 1])
            self.F_flat[sl] = sc.output_map(i)
            self.owner[sl] = i
        self.nv = nv
        self.offsets = np.asarray(loop.team.offsets, dtype=np.int64)
        self.input_offsets = np.asarray(loop.team.input_offsets, dtype=np.int64)
        self.envelope = envelope_table(loop.team.envelope, nv)
        self.k0 = 0
        first = link.estimate_at(0, self.xi, self.v)
        for each in self.sinks:
            each.push_many(0, first[None])
        self.eta = first[:, 0]

    @property
    def channel(self):
        """The active link's interpolating DelayLine (``None`` with timestamped packets)."""
        return self.links[self.active].channel

    def switch_if_due(self) -> bool:
        """At a switching instant (the next block starts at it): the next observer takes
        over, its estimates continuous (from :attr:`eta`, those at step :attr:`k0`).

        Returns:
            True when the active link changed.
        """
        if self.next_switch is None or self.next_switch[0] > self.k0:
            return False
        _, g = self.next_switch
        self.next_switch = next(self._switches, None)
        self.active = g
        link = self.links[g]
        self.obs = link.obs
        self.xi = link.innovation(self.k0, self.eta, self.v)
        return True

    def block_length(self, n_steps: int) -> int:
        """Steps in the next block: :attr:`block`, fewer at the end of the horizon or
        before the next switch."""
        B = min(self.block, n_steps - self.k0)
        if self.next_switch is not None:
            B = min(B, self.next_switch[0] - self.k0)
        return B

    def next_block(self, n_steps: int):
        """Compute the next ``B`` steps (fewer at the end of the horizon or a switch).

        Returns:
            ``(k0, B, RE, eta, v)``: first step, steps in the block, input rows at the
            ``2 B + 1`` half steps (shape (2B+1, 10 nv): each follower's (10, p) block
            of ``q_r`` and three derivatives, then the envelope), estimates ``eta`` and leader
            states ``v`` at the ``B + 1`` step times (shapes (B+1, n, m), (B+1, m)).
        """
        self.switch_if_due()
        B = self.block_length(n_steps)
        S = 2 * B + 1
        m = self.obs.m
        k0 = self.k0
        u = k0 + 0.5 * np.arange(S)
        link = self.links[self.active]
        est = link.estimate_block(self.xi, self.E_obs[:S], self.v, self.E_leader[:S], u)
        for each in self.sinks:
            each.push_many(k0, est[0::2])
        v = (self.E_leader[:S].reshape(S * m, m) @ self.v).reshape(S, m)
        RE = np.empty((S, INPUT_ROWS * self.nv))  # each follower's (10, p) input block
        kind, curves = self.envelope
        input_rows(est, u * self.h, self.F_flat, kind, curves, self.offsets, self.input_offsets, RE)
        self.xi, self.v = self.xi @ self.E_obs[S - 1].T, v[-1]
        self.eta = est[-1, :, 0]
        self.k0 = k0 + B
        return k0, B, RE, est[0::2, :, 0], v[0::2]


__all__ = ["ReferenceStream"]
