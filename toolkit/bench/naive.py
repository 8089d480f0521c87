"""The naive loop: the closed loop as a user would write it from the toolkit's parts.

Numpy RK4, one ``pinocchio.aba`` and one call of the law's kernel per arm per
stage, and the observer through
:class:`~toolkit.control.observer.DistributedObserver` and
:class:`~toolkit.sim.delay_line.DelayLine` step by step. The per-arm pieces
(:class:`Arm`, :class:`ArmLaw`, :class:`SteppedObserver`) also drive the MuJoCo
peer's per-arm variant (:mod:`toolkit.bench.mujoco_peer`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.bench.rows import Outcome
from toolkit.control.observer import LEVELS
from toolkit.sim.delay_line import DelayLine

NAIVE_ARM_STEPS = 2000
"""Naive loop budget: it runs ``NAIVE_ARM_STEPS / N`` steps (per-step cost is what counts)."""


class SteppedObserver:
    """The observers stepped one step at a time, as a user would drive them.

    ``xi`` moves by ``e^{(S - I) dt}``, the leader by ``e^{S dt}``; packets come
    from a :class:`~toolkit.sim.delay_line.DelayLine`, and every step's estimate is
    pushed into it.
    """

    def __init__(self, loop) -> None:
        sc, obs = loop.scenario, loop.observer
        h = sc.sim.step
        self.obs = obs
        leader = sc.leader.exosystem()
        self.E_half, self.E_full = obs.propagator(0.5 * h).T, obs.propagator(h).T
        self.L_half, self.L_full = leader.transition(0.5 * h), leader.transition(h)
        eta0 = np.array(sc.observer.eta0, dtype=float)
        self.xi = obs.initial_innovation(eta0)
        self.v = leader.v0.copy()
        init = np.zeros((obs.n, LEVELS, obs.m))
        init[:, 0] = eta0
        self.line = DelayLine(obs.follower_edges.source, obs.follower_edges.delay, h, init)
        self.now = self._estimate(0, 0, self.xi, self.v)

    def _estimate(self, k: int, stage: int, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self.obs.estimate(xi, self.line.read(k, stage), self.obs.leader_packets(v))

    def step(self, k: int, stages: bool) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """Estimates at ``t_k``, ``t_k + h/2`` (if ``stages``) and ``t_{k+1}``; advances."""
        self.line.push(k, self.now)
        now = self.now
        half = None
        if stages:
            half = self._estimate(k, 1, self.xi @ self.E_half, self.L_half @ self.v)
        self.xi = self.xi @ self.E_full
        self.v = self.L_full @ self.v
        self.now = self._estimate(k, 2, self.xi, self.v)
        return now, half, self.now


@dataclass
class Arm:
    """One follower on its own: its joints in the team, its law and a single-arm plant.

    Attributes:
        index: Follower index in the team.
        joints: Its joints in the team's flat order.
        law: Its :class:`~toolkit.control.laws.base.FollowerLaw`.
        F: Its output map (p, m).
        envelope: Its joints' constraint envelope.
        effort: Effort limits [N·m], shape (p,).
        aba: Forward dynamics of its own one-arm model, with ``model`` and ``data``.
        model: That Pinocchio model.
        data: Its Pinocchio data.
    """

    index: int
    joints: slice
    law: Any  # the follower's FollowerLaw
    F: np.ndarray
    envelope: Any
    effort: np.ndarray
    aba: Callable
    model: Any
    data: Any


def arms_of(loop) -> list[Arm]:
    """One single-arm plant per follower (same gravity and disturbance), and its law."""
    from toolkit.plant.team import TeamPlant

    sc, plant = loop.scenario, loop.team.plant
    arms = []
    for i, robot in enumerate(plant.robots):
        own = TeamPlant([robot], gravity=plant.gravity, disturbance=plant.disturbance)
        aba, model, data, _ = own.forward_dynamics_call()
        a, b = int(loop.team.offsets[i]), int(loop.team.offsets[i + 1])
        arms.append(
            Arm(
                i,
                slice(a, b),
                loop.follower_laws[i],
                sc.output_map(i),
                loop.team.envelope.take(np.arange(a, b)),
                np.array(robot.limits.effort, dtype=float),
                aba,
                model,
                data,
            )
        )
    return arms


class ArmLaw:
    """One follower's law called from Python: its kernel on freshly formed arrays."""

    def __init__(self, arm: Arm) -> None:
        fl = arm.law
        self.arm, self.kernel, self.fl = arm, fl.law.kernel, fl
        p = fl.p
        self.nominal = np.zeros((0, p))
        self.tau, self.dstate = np.zeros(p), np.zeros(fl.n_state)
        self.diag, self.work = np.zeros((fl.law.n_diag, p)), np.zeros(fl.n_scratch)

    def __call__(self, t, est, q, qd, state):
        """Torque before saturation and state derivative (a new array) at one instant."""
        a, p = self.arm, self.fl.p
        ref = np.ascontiguousarray((a.F @ est[a.index].T).T)  # (4, p): q_r and 3 derivatives
        env = a.envelope.evaluate(t, ref[0], ref[1], ref[2])
        env = np.ascontiguousarray(np.broadcast_arrays(*env, np.zeros(p))[:6])
        self.kernel(
            t,
            np.ascontiguousarray(q),
            np.ascontiguousarray(qd),
            ref,
            env,
            self.fl.gain_matrix,
            self.fl.consts,
            state,
            self.nominal,
            self.tau,
            self.dstate,
            self.diag,
            self.work,
        )
        return self.tau.copy(), self.dstate.copy()


def run_naive(loop, n_steps: int) -> Outcome:
    """The closed loop written naively: numpy RK4, one ``aba`` and one law call per arm per stage.

    Same mathematics as :func:`~toolkit.sim.loop.simulate` (the law at every RK4
    stage, the observer read at stage times), so the final state agrees to round-off.
    """
    sc, plant = loop.scenario, loop.team.plant
    h = sc.sim.step
    scale = plant.forward_dynamics_call()[3]
    arms = arms_of(loop)
    laws = [ArmLaw(a) for a in arms]
    q = [np.array(sc.followers[a.index].q0, dtype=float) for a in arms]
    qd = [np.array(sc.followers[a.index].qd0, dtype=float) for a in arms]
    W = [np.zeros(a.law.n_state) for a in arms]
    observer = SteppedObserver(loop)

    def rhs(a: Arm, t, est, q_, qd_, W_):
        tau, dW = laws[a.index](t, est, q_, qd_, W_)
        tau = np.clip(tau, -a.effort, a.effort) * scale
        return np.array(a.aba(a.model, a.data, q_, qd_, tau)), dW

    t0 = time.perf_counter()
    for k in range(n_steps):
        t = k * h
        e0, e_half, e1 = observer.step(k, True)
        for a in arms:
            i = a.index
            x, v, w = q[i], qd[i], W[i]
            a1, w1 = rhs(a, t, e0, x, v, w)
            x2, v2, W2 = x + 0.5 * h * v, v + 0.5 * h * a1, w + 0.5 * h * w1
            a2, w2 = rhs(a, t + 0.5 * h, e_half, x2, v2, W2)
            x3, v3, W3 = x + 0.5 * h * v2, v + 0.5 * h * a2, w + 0.5 * h * w2
            a3, w3 = rhs(a, t + 0.5 * h, e_half, x3, v3, W3)
            x4, v4, W4 = x + h * v3, v + h * a3, w + h * w3
            a4, w4 = rhs(a, t + h, e1, x4, v4, W4)
            q[i] = x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
            qd[i] = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            W[i] = w + h / 6.0 * (w1 + 2.0 * w2 + 2.0 * w3 + w4)
    wall = time.perf_counter() - t0
    return Outcome(wall, n_steps, np.concatenate(q))
