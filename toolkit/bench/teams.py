"""The benchmark's teams: the paper scenario grown to N planar arms, and UR5 rings.

Also the team sizes and simulated horizons ``elteam bench`` runs by default.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from toolkit.control.graph import LEADER, Edge
from toolkit.control.leader import posture_leader
from toolkit.scenario import (
    ConstraintSpec,
    CurveSpec,
    FollowerSpec,
    LeaderSpec,
    ObserverSpec,
    PostureSpec,
    Scenario,
    load_scenario,
)

ARM_SIZES = (4, 16, 64, 256)
"""Team sizes of planar 2-link arms (Table-2 arms, replicated cyclically)."""
UR5_SIZES = (4, 64)
"""Team sizes of UR5 arms."""
QUICK_SIZES = (4, 16)
"""2-link team sizes of ``--quick``."""
LONG_HORIZON = 2.0
"""Simulated seconds per run for 2-link teams of up to 64 arms."""
SHORT_HORIZON = 1.0
"""Simulated seconds per run for 256 arms and for UR5 teams."""

PAPER_RATES = (0.8, 0.5, 0.35, 0.25)
"""Envelope decay rate of each Table-2 follower (paper scenario)."""
UR5_POSTURES = (
    (0.0, -1.2, 1.5, -1.9, -1.57, 0.0),
    (0.4, -1.4, 1.7, -1.7, -1.57, 0.3),
    (-0.4, -1.0, 1.3, -2.1, -1.4, -0.3),
    (0.8, -1.6, 1.9, -1.5, -1.7, 0.6),
)
"""Nominal postures of the UR5 team (``examples/ur5_team.toml``), replicated cyclically."""


def arm_team(n: int, horizon: float = LONG_HORIZON, law: str = "algorithm2") -> Scenario:
    """The paper scenario grown to ``n`` planar 2-link arms.

    Follower ``i`` is Table-2 arm ``i mod 4`` with the paper's initial state and
    envelope rate for that arm. The leader feeds the first half of the team;
    follower ``half + k`` listens to follower ``k mod half`` and the second half
    forms a ring. T = 0.5 s on every edge, the paper's gains. For ``n = 4`` this is
    exactly the paper's topology.

    Args:
        n: Number of followers, >= 1.
        horizon: Simulated time [s].
        law: Control law.

    Returns:
        The scenario.
    """
    paper = load_scenario()
    followers = []
    for i in range(n):
        base = paper.followers[i % 4]
        followers.append(
            FollowerSpec(
                name=f"f{i + 1}",
                source=base.source,
                q0=base.q0,
                qd0=base.qd0,
                kind=base.kind,
            )
        )
    delay = paper.edges[0].delay
    half = max(1, n // 2)
    names = [f.name for f in followers]
    edges = [Edge(LEADER, names[i], delay) for i in range(half)]
    rest = list(range(half, n))
    for k, i in enumerate(rest):
        edges.append(Edge(names[k % half], names[i], delay))
    if len(rest) >= 2:
        for k, i in enumerate(rest):
            edges.append(Edge(names[i], names[rest[(k + 1) % len(rest)]], delay))
    rates = [PAPER_RATES[i % 4] for i in range(n)]
    c = paper.constraint
    constraint = ConstraintSpec(
        c.kind,
        CurveSpec(c.low.offset, c.low.amplitude, rates),
        CurveSpec(c.high.offset, c.high.amplitude, rates),
    )
    m = len(paper.leader.v0)
    sc = dataclasses.replace(
        paper,
        name=f"arm2x{n}",
        followers=tuple(followers),
        edges=tuple(edges),
        constraint=constraint,
        observer=ObserverSpec(False, ((0.0,) * m,) * n),
        sim=dataclasses.replace(paper.sim, horizon=float(horizon)),
    )
    return sc.with_run(law=law, compensate=False)


def ur5_urdf_path() -> str:
    """Path of example-robot-data's UR5 URDF."""
    import example_robot_data

    return str(example_robot_data.load("ur5").urdf)


def ur5_team(n: int, horizon: float = SHORT_HORIZON, law: str = "algorithm2") -> Scenario:
    """``n`` UR5 arms on a ring, 0.2 s delays, a posture leader.

    Leader -> u1 -> u2 -> ... -> un -> u1. Every joint follows
    ``nominal + 0.3 sin(0.6 t + phase)`` with the phases of
    ``examples/ur5_team.toml``; Z1 envelopes 0.5 + 1.0 e^{-0.5 t} rad; delay
    compensation on; the example's gains.

    Args:
        n: Number of followers, >= 1.
        horizon: Simulated time [s].
        law: Control law.

    Returns:
        The scenario.
    """
    base = load_scenario()
    path = ur5_urdf_path()
    q0s = [UR5_POSTURES[i % len(UR5_POSTURES)] for i in range(n)]
    phase = [[0.0, math.pi] * 3] * n
    amplitude, omega, margin = 0.3, 0.6, 0.1
    exo, F_list = posture_leader(q0s, amplitude, omega, phase=phase)
    F_t = [tuple(tuple(float(x) for x in row) for row in F) for F in F_list]
    followers = tuple(
        FollowerSpec(
            name=f"u{i + 1}", source=path, q0=q0s[i], qd0=(0.0,) * 6, F=F_t[i], kind="urdf"
        )
        for i in range(n)
    )
    delay = 0.2
    names = [f.name for f in followers]
    edges = [Edge(LEADER, names[0], delay)]
    edges += [Edge(names[i - 1], names[i], delay) for i in range(1, n)]
    if n >= 2:
        edges.append(Edge(names[-1], names[0], delay))
    leader = LeaderSpec(
        tuple(tuple(float(x) for x in row) for row in exo.S),
        tuple(float(x) for x in exo.v0),
        F_t[0],
        PostureSpec(amplitude, omega, phase, margin, None),
    )
    K2 = (30.0, 30.0, 15.0, 5.0, 5.0, 2.0)
    gains = dict(base.controller.gains)
    gains["algorithm1"] = dataclasses.replace(
        gains["algorithm1"], k1=5.0, K2=K2, alpha=20.0, mu=0.1, beta=1.0
    )
    gains["algorithm2"] = dataclasses.replace(
        gains["algorithm2"], k1=5.0, K2=K2, alpha=20.0, beta=1.0, iota=2.0, delta=0.5
    )
    controller = dataclasses.replace(
        base.controller,
        law=law,
        laws=(law,),
        gains=gains,
        network=dataclasses.replace(base.controller.network, nodes=6, centers="scaled"),
    )
    curve = CurveSpec(0.5, 1.0, 0.5)
    sc = Scenario(
        name=f"ur5x{n}",
        followers=followers,
        edges=tuple(edges),
        leader=leader,
        constraint=ConstraintSpec("envelope", curve, curve),
        controller=controller,
        observer=ObserverSpec(True, (tuple(float(x) for x in exo.v0),) * n),
        sim=dataclasses.replace(base.sim, horizon=float(horizon), record_every=10),
        base_dir=str(Path(path).parent),
    )
    return sc
