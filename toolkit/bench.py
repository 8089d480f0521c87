"""``elteam bench``: the closed loop's speed against its floor, a naive loop and MuJoCo.

One run measures, on the same teams and in the same process (variants
interleaved, so that a change of machine load hits every variant alike):

* ``toolkit``: :func:`toolkit.sim.loop.simulate` (Algorithm 2, observer, channel,
  record). The loop time is ``record.meta.wall_time``; the total
  (``build`` included) is reported beside it.
* ``aba floor``: 4 ``pinocchio.aba`` calls per step on the merged team model of
  :class:`~toolkit.plant.team.TeamPlant`, nothing else.
* ``native aba floor``: 4 calls per step of Pinocchio's C++ ``aba`` through the shim
  (:mod:`toolkit.plant.native`) in a compiled loop, nothing else: the floor of the
  native path. Skipped, with the reason, on the Python ``aba`` path.
* ``naive loop``: the same closed loop as a user would write it from the
  toolkit's parts: numpy RK4, one ``pinocchio.aba`` and one call of the law's
  kernel per arm per stage, and the observer through
  :class:`~toolkit.control.observer.DistributedObserver` and
  :class:`~toolkit.sim.channel.DelayLine` step by step.
* ``mujoco + law per arm`` / ``mujoco + compiled law``: MuJoCo (``mjINT_RK4``,
  ``timestep = h``, no contacts, damping or armature) with the controller sampled
  once per step (MuJoCo holds ``ctrl`` over its RK4 step): the law's kernel
  called from Python once per arm, with the observer stepped in numpy, or one
  compiled call for the team (:func:`toolkit.sim.kernels.evaluate_at`) fed by the
  toolkit's block observer.
* ``toolkit, <law>``: ``simulate()`` with another registered law (e.g. a plug-in,
  ``--plugin FILE --law NAME``), on the same team, for its cost per step.
  ``mujoco mj_step only`` is MuJoCo's own floor. Needs the ``bench`` extra
  (``pip install elteam[bench]``); without it those rows are skipped.

Every variant's final ``q`` is compared with the toolkit's at the same step, so
that no fast wrong answer counts. MuJoCo's model is checked separately against
Pinocchio's ``aba`` at random states.

The end-to-end table times ``elteam run --law algorithm1`` on the paper scenario
in a subprocess and breaks it down; the peak memory of a 256-arm × 20 s run is
read with ``getrusage(RUSAGE_CHILDREN)`` in a wrapper process.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.control.graph import LEADER, Edge
from toolkit.control.leader import posture_leader
from toolkit.control.observer import LEVELS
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
from toolkit.sim.channel import DelayLine
from toolkit.urdf_gen import TABLE2, ArmParameters

ARM_SIZES = (4, 16, 64, 256)
"""Team sizes of planar 2-link arms (Table-2 arms, replicated cyclically)."""
UR5_SIZES = (4, 64)
"""Team sizes of UR5 arms."""
QUICK_SIZES = (4, 16)
"""2-link team sizes of ``--quick``."""
DEFAULT_REPEATS = 3
LONG_HORIZON = 2.0
"""Simulated seconds per run for 2-link teams of up to 64 arms."""
SHORT_HORIZON = 1.0
"""Simulated seconds per run for 256 arms and for UR5 teams."""
NAIVE_ARM_STEPS = 2000
"""Naive loop budget: it runs ``NAIVE_ARM_STEPS / N`` steps (per-step cost is what counts)."""
NAIVE_TOL = 1e-8
"""Largest accepted final-state deviation [rad] of the naive loop from the toolkit."""
MUJOCO_TOL = 0.1
"""Largest accepted final-state deviation [rad] of MuJoCo from the toolkit.

MuJoCo's controller is sampled once per step (zero-order hold), the toolkit's at
every RK4 stage: the difference is a first-order sampling error (measured: it
halves with h, 0.047 / 0.023 / 0.011 rad at h = 1, 0.5, 0.25 ms on 16 arms after
2 s). A wrong model or wiring gives O(1) rad; the model itself is checked
separately to :data:`MODEL_TOL`."""
MODEL_TOL = 1e-8
"""Largest accepted relative difference of MuJoCo's and Pinocchio's accelerations."""
MEMORY_ARMS = 256
MEMORY_HORIZON = 20.0
MEMORY_RECORD_EVERY = 10

TOOLKIT = "toolkit"
FLOOR = "aba floor"
NATIVE_FLOOR = "native aba floor"
NAIVE = "naive loop"
MJ_PER_ARM = "mujoco + law per arm"
MJ_COMPILED = "mujoco + compiled law"
MJ_FLOOR = "mujoco mj_step only"
VARIANTS = (TOOLKIT, FLOOR, NATIVE_FLOOR, NAIVE, MJ_PER_ARM, MJ_COMPILED, MJ_FLOOR)
"""Variant names, in table order (then one ``toolkit, <law>`` row per extra law)."""

PAPER_RATES = (0.8, 0.5, 0.35, 0.25)
"""Envelope decay rate of each Table-2 follower (paper scenario)."""
UR5_POSTURES = (
    (0.0, -1.2, 1.5, -1.9, -1.57, 0.0),
    (0.4, -1.4, 1.7, -1.7, -1.57, 0.3),
    (-0.4, -1.0, 1.3, -2.1, -1.4, -0.3),
    (0.8, -1.6, 1.9, -1.5, -1.7, 0.6),
)
"""Nominal postures of the UR5 team (``examples/ur5_team.toml``), replicated cyclically."""


# ----------------------------------------------------------------------------- teams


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


# ----------------------------------------------------------------------------- MuJoCo models


def _f(x: float) -> str:
    return repr(float(x))


def _vec(v: Sequence[float]) -> str:
    return " ".join(_f(x) for x in v)


def _quat_wxyz(R: np.ndarray) -> list[float]:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    t = np.trace(R)
    if t > 0.0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    return q


def _mjcf(bodies: str, actuators: str, h: float, gravity: float) -> str:
    return (
        '<mujoco model="team">\n'
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>\n'
        f'  <option timestep="{_f(h)}" integrator="RK4" gravity="0 0 {_f(-gravity)}">\n'
        '    <flag contact="disable"/>\n'
        "  </option>\n"
        f"  <worldbody>\n{bodies}  </worldbody>\n"
        f"  <actuator>\n{actuators}  </actuator>\n"
        "</mujoco>\n"
    )


def _motors(nv: int) -> str:
    return "".join(f'    <motor name="m{c}" joint="j{c}" gear="1"/>\n' for c in range(nv))


def mjcf_from_arm_parameters(
    arms: Sequence[ArmParameters],
    placements: Sequence[np.ndarray],
    h: float,
    gravity: float = 9.8,
) -> str:
    """MJCF of a team of planar arms, written from their physical parameters.

    Independent of the URDF and of Pinocchio: link ``i`` starts at the end of link
    ``i - 1`` along +x, turns about -y, has its centre of mass at
    ``com_distances[i]`` and the inertia ``diag(m w^2 / 6, J, J)`` about it (as
    :func:`toolkit.urdf_gen.arm_urdf` describes it). No geoms (so no contacts),
    no damping, no armature; one motor (gear 1) per joint, joint ``c`` named
    ``j<c>`` in flat team order.

    Args:
        arms: Parameters of each arm.
        placements: Base placement of each arm (4, 4); only the translation and a
            rotation are used.
        h: Time step [s] (RK4).
        gravity: Gravity along -z [m/s²].

    Returns:
        The MJCF text.
    """
    out = []
    c = 0
    for a, T in zip(arms, placements, strict=True):
        T = np.asarray(T, dtype=float)
        out.append(f'    <body pos="{_vec(T[:3, 3])}" quat="{_vec(_quat_wxyz(T[:3, :3]))}">\n')
        depth = 0
        for i in range(a.n_links):
            m, J, w = a.masses[i], a.inertias[i], a.link_width
            x = 0.0 if i == 0 else a.lengths[i - 1]
            pad = "  " * (depth + 3)
            out.append(
                f'{pad}<body pos="{_f(x)} 0 0">\n'
                f'{pad}  <joint name="j{c}" type="hinge" axis="0 -1 0"/>\n'
                f'{pad}  <inertial pos="{_f(a.com_distances[i])} 0 0" mass="{_f(m)}" '
                f'diaginertia="{_vec([m * w * w / 6.0, J, J])}"/>\n'
            )
            depth += 1
            c += 1
        for d in range(depth, 0, -1):
            out.append("  " * (d + 2) + "</body>\n")
        out.append("    </body>\n")
    return _mjcf("".join(out), _motors(c), h, gravity)


_AXES = {
    "JointModelRX": (1.0, 0.0, 0.0),
    "JointModelRY": (0.0, 1.0, 0.0),
    "JointModelRZ": (0.0, 0.0, 1.0),
    "JointModelPX": (1.0, 0.0, 0.0),
    "JointModelPY": (0.0, 1.0, 0.0),
    "JointModelPZ": (0.0, 0.0, 1.0),
}


def mjcf_from_pinocchio(model, h: float) -> str:
    """MJCF of a fixed-base Pinocchio model (e.g. a merged team), body by body.

    Each joint becomes a body at its joint placement, with a hinge (or slide) on
    the joint axis and the body's inertia (mass, centre of mass, rotational
    inertia about it) as Pinocchio holds it (fixed links already merged), its
    armature as the joint's armature. Gravity is the model's.

    Args:
        model: A ``pinocchio.Model`` of 1-dof revolute or prismatic joints.
        h: Time step [s] (RK4).

    Returns:
        The MJCF text, joint ``c`` named ``j<c>`` in the model's velocity order.

    Raises:
        ValueError: for a joint type MuJoCo has no 1-dof equivalent of here.
    """
    children: dict[int, list[int]] = {}
    for j in range(1, model.njoints):
        children.setdefault(int(model.parents[j]), []).append(j)
    armature = np.asarray(model.armature, dtype=float)

    def body(j: int, depth: int) -> str:
        jm = model.joints[j]
        kind = jm.shortname()
        if kind in _AXES:
            axis = _AXES[kind]
        elif kind in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
            axis = tuple(float(x) for x in jm.axis)
        else:
            raise ValueError(f"joint {model.names[j]} of type {kind} has no MJCF equivalent here")
        jtype = "slide" if "Prismatic" in kind or kind.startswith("JointModelP") else "hinge"
        M = model.jointPlacements[j]
        Y = model.inertias[j]
        inertia = np.asarray(Y.inertia)
        c = int(jm.idx_v)
        pad = "  " * (depth + 2)
        arm = f' armature="{_f(armature[c])}"' if armature[c] else ""
        text = (
            f'{pad}<body pos="{_vec(M.translation)}" '
            f'quat="{_vec(_quat_wxyz(M.rotation))}">\n'
            f'{pad}  <joint name="j{c}" type="{jtype}" axis="{_vec(axis)}"{arm}/>\n'
            f'{pad}  <inertial pos="{_vec(Y.lever)}" mass="{_f(Y.mass)}" fullinertia="'
            f'{_vec(inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]])}"/>\n'
        )
        for k in children.get(j, []):
            text += body(k, depth + 1)
        return text + f"{pad}</body>\n"

    bodies = "".join(body(j, 0) for j in children.get(0, []))
    gravity = -float(np.asarray(model.gravity.linear)[2])
    return _mjcf(bodies, _motors(model.nv), h, gravity)


def mujoco_model(loop) -> tuple[Any, str]:
    """MuJoCo model of a closed loop's team, and how it was built.

    Table-2 arms (built-in ``follower_k`` names) are written from their
    :class:`~toolkit.urdf_gen.ArmParameters`; any other team from the merged
    Pinocchio model's inertias (:func:`mjcf_from_pinocchio`).

    Returns:
        ``(MjModel, source)`` where source is ``"ArmParameters"`` or ``"pinocchio inertias"``.
    """
    import mujoco

    sc, plant = loop.scenario, loop.plant
    builtin = {f"follower_{k + 1}": p for k, p in enumerate(TABLE2)}
    h = sc.sim.step
    if all(f.kind == "robot" and f.source in builtin for f in sc.followers):
        xml = mjcf_from_arm_parameters(
            [builtin[f.source] for f in sc.followers], plant.base_placements, h, plant.gravity
        )
        how = "ArmParameters"
    else:
        xml = mjcf_from_pinocchio(plant.model, h)
        how = "pinocchio inertias"
    m = mujoco.MjModel.from_xml_string(xml)
    for c in range(plant.nv):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"j{c}")
        if m.jnt_dofadr[jid] != c or m.jnt_qposadr[jid] != c:
            raise RuntimeError(f"MuJoCo joint order differs from the team's at joint {c}")
    if m.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4:
        raise RuntimeError("MuJoCo model is not on RK4")
    return m, how


def mujoco_model_error(loop, mj_model, samples: int = 20, seed: int = 0) -> float:
    """Worst relative difference of MuJoCo's ``qacc`` and Pinocchio's ``aba`` at random states.

    Args:
        loop: The closed loop (its merged team model is the reference).
        mj_model: The MuJoCo model.
        samples: Random states (q in ±π, q' in ±2, τ in ±20).
        seed: Random seed.

    Returns:
        ``max |qacc_mj - aba| / max(1, |aba|)`` over states and joints.
    """
    import mujoco

    aba, model, data, _ = loop.plant.forward_dynamics_call()
    d = mujoco.MjData(mj_model)
    rng = np.random.default_rng(seed)
    nv = loop.plant.nv
    worst = 0.0
    for _ in range(samples):
        q, qd, tau = (
            rng.uniform(-np.pi, np.pi, nv),
            rng.uniform(-2, 2, nv),
            rng.uniform(-20, 20, nv),
        )
        d.qpos[:], d.qvel[:], d.ctrl[:] = q, qd, tau
        mujoco.mj_forward(mj_model, d)
        ref = np.array(aba(model, data, q, qd, tau))
        worst = max(worst, float(np.max(np.abs(d.qacc - ref) / np.maximum(1.0, np.abs(ref)))))
    return worst


def mujoco_available() -> bool:
    """True when the ``bench`` extra (MuJoCo) is installed."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


# ----------------------------------------------------------------------------- variants


@dataclass
class Outcome:
    """One timed run of one variant.

    Attributes:
        wall: Timed wall time [s] (the stepping loop).
        steps: Steps taken.
        q: Final joint positions, or ``None`` (floors). Shape (nv,).
        total: Wall time including setup [s], when it differs from ``wall``.
    """

    wall: float
    steps: int
    q: np.ndarray | None
    total: float | None = None


def _steps(sc: Scenario) -> int:
    return sc.sim.n_steps


def _dynamics_path() -> str:
    from toolkit.plant.native import dynamics_path

    return dynamics_path()


def _path_reason() -> str:
    from toolkit.plant.native.library import path_reason

    return path_reason()


def run_toolkit(sc: Scenario, loop=None, with_path: bool = False):
    """The toolkit's :func:`~toolkit.sim.loop.simulate`.

    Returns:
        The outcome and the recorded ``q`` (one row per ``record_every`` steps), and
        with ``with_path`` the forward-dynamics path that ran (``record.meta.dynamics``).

    Raises:
        RuntimeError: if the run did not complete.
    """
    from toolkit.sim.loop import simulate

    t0 = time.perf_counter()
    rec = simulate(sc, loop=loop)
    total = time.perf_counter() - t0
    if not rec.complete:
        raise RuntimeError(f"{sc.name}: toolkit run ended {rec.meta.status}: {rec.meta.fault}")
    q = np.array(rec["q"])
    out = Outcome(rec.meta.wall_time, rec.meta.steps_done, q[-1].copy(), total)
    return (out, q, rec.meta.dynamics) if with_path else (out, q)


def run_native_floor(loop, n_steps: int) -> Outcome | None:
    """``n_steps`` × 4 calls of the shim's ``aba`` in a compiled loop (``None`` on the
    Python ``aba`` path)."""
    from toolkit.plant.native.kernel import aba_floor

    dyn = loop.plant.native_dynamics()
    if dyn is None:
        return None
    nv = loop.plant.nv
    q = np.concatenate([f.q0 for f in loop.scenario.followers]).astype(float)
    qd, tau, out = np.zeros(nv), np.zeros(nv), np.zeros(nv)
    aba_floor(dyn.aba, dyn.handle, q, qd, tau, out, 1)  # compiled (or loaded) before timing
    t0 = time.perf_counter()
    bad = aba_floor(dyn.aba, dyn.handle, q, qd, tau, out, n_steps)
    wall = time.perf_counter() - t0
    if bad:
        raise RuntimeError(f"native aba floor: {bad} calls failed")
    return Outcome(wall, n_steps, None)


def run_floor(loop, n_steps: int) -> Outcome:
    """``n_steps`` × 4 bare ``pinocchio.aba`` calls on the merged team model."""
    aba, model, data, _ = loop.plant.forward_dynamics_call()
    nv = loop.plant.nv
    X = np.zeros(3 * nv)
    q, qd, tau = X[:nv], X[nv : 2 * nv], X[2 * nv :]
    q[:] = np.concatenate([f.q0 for f in loop.scenario.followers])
    t0 = time.perf_counter()
    for _ in range(n_steps):
        aba(model, data, q, qd, tau)
        aba(model, data, q, qd, tau)
        aba(model, data, q, qd, tau)
        aba(model, data, q, qd, tau)
    return Outcome(time.perf_counter() - t0, n_steps, None)


class _SteppedObserver:
    """The observers stepped one step at a time, as a user would drive them.

    ``xi`` moves by ``e^{(S - I) dt}``, the leader by ``e^{S dt}``; packets come
    from a :class:`~toolkit.sim.channel.DelayLine`, and every step's estimate is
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
class _Arm:
    index: int
    joints: slice
    law: Any  # the follower's FollowerLaw
    F: np.ndarray
    envelope: Any
    effort: np.ndarray
    aba: Callable
    model: Any
    data: Any


def _arms(loop) -> list[_Arm]:
    """One single-arm plant per follower (same gravity and disturbance), and its law."""
    from toolkit.plant.team import TeamPlant

    sc, plant = loop.scenario, loop.plant
    arms = []
    for i, robot in enumerate(plant.robots):
        own = TeamPlant([robot], gravity=plant.gravity, disturbance=plant.disturbance)
        aba, model, data, _ = own.forward_dynamics_call()
        a, b = int(loop.offsets[i]), int(loop.offsets[i + 1])
        arms.append(
            _Arm(
                i,
                slice(a, b),
                loop.follower_laws[i],
                sc.output_map(i),
                loop.envelope.take(np.arange(a, b)),
                np.array(robot.limits.effort, dtype=float),
                aba,
                model,
                data,
            )
        )
    return arms


class _ArmLaw:
    """One follower's law called from Python: its kernel on freshly formed arrays."""

    def __init__(self, arm: _Arm) -> None:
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
    sc, plant = loop.scenario, loop.plant
    h = sc.sim.step
    scale = plant.forward_dynamics_call()[3]
    arms = _arms(loop)
    laws = [_ArmLaw(a) for a in arms]
    q = [np.array(sc.followers[a.index].q0, dtype=float) for a in arms]
    qd = [np.array(sc.followers[a.index].qd0, dtype=float) for a in arms]
    W = [np.zeros(a.law.n_state) for a in arms]
    observer = _SteppedObserver(loop)

    def rhs(a: _Arm, t, est, q_, qd_, W_):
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


def run_mujoco_per_arm(loop, mj_model, n_steps: int) -> Outcome:
    """MuJoCo RK4 with the law's kernel called from Python once per arm per step.

    The observer is stepped in numpy once per step; the controller is sampled at
    the step start, its torque held over MuJoCo's RK4 step and its state
    advanced by explicit Euler.
    """
    import mujoco

    sc, plant = loop.scenario, loop.plant
    h = sc.sim.step
    scale = plant.forward_dynamics_call()[3]
    effort = np.asarray(plant.effort_limit, dtype=float)
    d = mujoco.MjData(mj_model)
    d.qpos[:] = np.concatenate([f.q0 for f in sc.followers])
    d.qvel[:] = np.concatenate([f.qd0 for f in sc.followers])
    arms = _arms(loop)
    laws = [_ArmLaw(a) for a in arms]
    W = [np.zeros(a.law.n_state) for a in arms]
    observer = _SteppedObserver(loop)
    tau = np.zeros(plant.nv)
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for k in range(n_steps):
        t = k * h
        est = observer.step(k, False)[0]
        q, qd = d.qpos, d.qvel
        for a, law, Wa in zip(arms, laws, W, strict=True):
            out, dW = law(t, est, q[a.joints], qd[a.joints], Wa)
            tau[a.joints] = out
            Wa += h * dW
        d.ctrl[:] = np.clip(tau, -effort, effort) * scale
        step(mj_model, d)
    wall = time.perf_counter() - t0
    return Outcome(wall, n_steps, np.array(d.qpos))


def run_mujoco_compiled(loop, mj_model, n_steps: int) -> Outcome:
    """MuJoCo RK4 with the toolkit's compiled laws, sampled once per step.

    References and envelopes come from the toolkit's block observer
    (``_ReferenceStream``), the laws from one :func:`toolkit.sim.kernels.evaluate_at`
    call per step on the toolkit's work array.
    """
    import mujoco

    from toolkit.sim import controllers, kernels
    from toolkit.sim.loop import _ReferenceStream

    sc, plant = loop.scenario, loop.plant
    h = sc.sim.step
    scale = plant.forward_dynamics_call()[3]
    effort = np.asarray(plant.effort_limit, dtype=float)
    packed = controllers.pack(
        loop.law,
        loop.follower_laws,
        loop.offsets,
        loop.input_offsets,
        effort=effort,
        h=h,
        scale=scale,
        max_saturation=np.inf,
    )
    buf = kernels.StageBuffers(packed)
    work, ipar = buf.work, buf.iparams
    nv, w = plant.nv, packed.work
    tau = work[w.tau_cmd : w.tau_cmd + nv]
    W = work[w.xs + 2 * nv : w.xs + packed.m]
    dW = work[w.k + 2 * nv : w.k + packed.m]
    d = mujoco.MjData(mj_model)
    d.qpos[:] = np.concatenate([f.q0 for f in sc.followers])
    d.qvel[:] = np.concatenate([f.qd0 for f in sc.followers])
    q, qd, ctrl = d.qpos, d.qvel, d.ctrl
    qs, qds = buf.qs, buf.qds
    evaluate = kernels.evaluate_at
    step = mujoco.mj_step
    stream = _ReferenceStream(loop)
    done = 0
    t0 = time.perf_counter()
    while done < n_steps:
        k0, B, RE, _, _ = stream.next_block(n_steps)
        for j in range(B):
            qs[:] = q
            qds[:] = qd
            code = evaluate((k0 + j) * h, work, ipar, RE[2 * j])
            if code >= 0:
                raise RuntimeError(f"MuJoCo run: joint {code} reached its barrier")
            np.clip(tau, -effort, effort, out=ctrl)
            np.multiply(ctrl, scale, out=ctrl)
            W += h * dW
            step(mj_model, d)
        done += B
    wall = time.perf_counter() - t0
    return Outcome(wall, n_steps, np.array(d.qpos))


def run_mujoco_floor(loop, mj_model, n_steps: int) -> Outcome:
    """``n_steps`` bare ``mj_step`` calls (zero torque)."""
    import mujoco

    d = mujoco.MjData(mj_model)
    d.qpos[:] = np.concatenate([f.q0 for f in loop.scenario.followers])
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(n_steps):
        step(mj_model, d)
    return Outcome(time.perf_counter() - t0, n_steps, None)


# ----------------------------------------------------------------------------- the table


@dataclass
class Row:
    """One line of the table (medians over repeats).

    Attributes:
        team: ``"2-link"`` or ``"ur5"``.
        n: Number of arms.
        nv: Joints of the team.
        variant: One of :data:`VARIANTS`.
        steps: Steps per run.
        walls: Timed wall time of each repeat [s].
        totals: Toolkit only: ``simulate`` total per repeat [s].
        deviation: ``max |q - q_toolkit|`` at the final step [rad], or ``None``.
        tolerance: Accepted deviation [rad], or ``None``.
        note: Why a row is skipped, or a remark.
    """

    team: str
    n: int
    nv: int
    variant: str
    steps: int
    h: float
    walls: list[float] = field(default_factory=list)
    totals: list[float] = field(default_factory=list)
    deviation: float | None = None
    tolerance: float | None = None
    note: str = ""

    @property
    def wall(self) -> float:
        """Median timed wall time [s]."""
        return statistics.median(self.walls) if self.walls else math.nan

    @property
    def us_per_step(self) -> float:
        """Median µs per step."""
        return 1e6 * self.wall / self.steps if self.walls else math.nan

    @property
    def rtf(self) -> float:
        """Real-time factor: simulated seconds per wall second."""
        return self.steps * self.h / self.wall if self.walls else math.nan

    @property
    def ok(self) -> bool | None:
        """Deviation within tolerance (``None`` when not checked)."""
        if self.deviation is None or self.tolerance is None:
            return None
        return bool(self.deviation <= self.tolerance)


def _run_team(
    team: str,
    sc: Scenario,
    repeats: int,
    naive_budget: int,
    say: Callable[[str], None],
    with_mujoco: bool,
    extra_laws: Sequence[str] = (),
) -> tuple[list[Row], dict]:
    """Time every variant on one team, ``repeats`` times, interleaved.

    ``extra_laws`` adds a ``toolkit, <law>`` row per law: ``simulate()`` of the same
    team with that law.

    The team is built once: the first ``simulate`` builds it for real (its total
    includes ``build``), and later ones, and the other variants, reuse that
    :class:`~toolkit.sim.loop.ClosedLoop` (a 256-arm merged Pinocchio model's
    ``Data`` alone takes about 8 GiB and 20 s to create).
    """
    from toolkit.sim.loop import build

    every = sc.sim.record_every
    n, h, n_steps = len(sc.followers), sc.sim.step, _steps(sc)
    naive_steps = max(every, min(n_steps, naive_budget // n) // every * every)
    t0 = time.perf_counter()
    loop = build(sc)
    build_time = time.perf_counter() - t0

    rows: dict[str, Row] = {}
    info: dict[str, Any] = {"team": team, "n": n, "scenario": sc.name}
    dev: dict[str, list[float]] = {v: [] for v in VARIANTS}
    mj = None
    finals: dict[str, np.ndarray] = {}
    others: dict[str, tuple[Scenario, Any]] = {}
    for r in range(repeats):
        say(f"  {sc.name}: repeat {r + 1}/{repeats}")
        out, q_ref, path = run_toolkit(sc, loop, with_path=True)
        info["dynamics"] = path
        if r == 0:
            out = Outcome(out.wall, out.steps, out.q, out.total + build_time)
            nv = loop.plant.nv
            info["nv"] = nv
            rows = {v: Row(team, n, nv, v, n_steps, h) for v in VARIANTS}
            for law in extra_laws:
                rows[law_variant(law)] = Row(team, n, nv, law_variant(law), n_steps, h)
                others[law] = (sc.with_run(law=law), build(sc.with_run(law=law)))
                rows[law_variant(law)].note = others[law][1].law.origin
            rows[NAIVE].steps = naive_steps
            rows[NAIVE].tolerance = NAIVE_TOL
            if with_mujoco:
                mj, how = mujoco_model(loop)
                info["mujoco_model"] = how
                info["mujoco_model_error"] = mujoco_model_error(loop, mj)
                for v in (MJ_PER_ARM, MJ_COMPILED):
                    rows[v].tolerance = MUJOCO_TOL
        rows[TOOLKIT].walls.append(out.wall)
        rows[TOOLKIT].totals.append(out.total)
        rows[FLOOR].walls.append(run_floor(loop, n_steps).wall)
        native_floor = run_native_floor(loop, n_steps)
        if native_floor is not None:
            rows[NATIVE_FLOOR].walls.append(native_floor.wall)
        out = run_naive(loop, naive_steps)
        rows[NAIVE].walls.append(out.wall)
        dev[NAIVE].append(float(np.max(np.abs(out.q - q_ref[naive_steps // every]))))
        if mj is not None:
            for v, fn in ((MJ_PER_ARM, run_mujoco_per_arm), (MJ_COMPILED, run_mujoco_compiled)):
                out = fn(loop, mj, n_steps)
                rows[v].walls.append(out.wall)
                dev[v].append(float(np.max(np.abs(out.q - q_ref[-1]))))
                finals[v] = out.q
            rows[MJ_FLOOR].walls.append(run_mujoco_floor(loop, mj, n_steps).wall)
        for law, (sc_law, loop_law) in others.items():
            rows[law_variant(law)].walls.append(run_toolkit(sc_law, loop_law)[0].wall)
    for v in VARIANTS:
        if dev[v]:
            rows[v].deviation = max(dev[v])
    rows[TOOLKIT].deviation = 0.0
    rows[
        TOOLKIT
    ].note = f"{info['dynamics']} path; loop = record.meta wall_time; total: 1st run, incl. build"
    rows[FLOOR].note = "4 aba per step, nothing else"
    rows[NATIVE_FLOOR].note = (
        "4 shim aba per step in a compiled loop"
        if rows[NATIVE_FLOOR].walls
        else f"python-aba path: {_path_reason()}"
    )
    rows[NAIVE].note = f"{naive_steps} steps"
    if with_mujoco:
        info["mujoco_per_arm_vs_compiled"] = float(
            np.max(np.abs(finals[MJ_PER_ARM] - finals[MJ_COMPILED]))
        )
        rows[MJ_FLOOR].note = "MuJoCo's own floor"
    else:
        for v in (MJ_PER_ARM, MJ_COMPILED, MJ_FLOOR):
            rows[v].note = MUJOCO_HINT
    return [rows[v] for v in VARIANTS] + [rows[law_variant(law)] for law in extra_laws], info


def law_variant(law: str) -> str:
    """Name of the row timing ``simulate()`` with ``law``."""
    return f"toolkit, {law}"


def checks(result_rows: Sequence[Row], teams: Sequence[dict]) -> list[dict]:
    """The "no fast wrong answer" checks: every deviation within its tolerance.

    Returns:
        ``{"check", "value", "tolerance", "ok"}`` per row with a tolerance, and per
        team MuJoCo's model against ``aba`` and MuJoCo's two controller variants
        against each other (same sampled loop, so round-off only).
    """
    out = []
    for r in result_rows:
        if r.tolerance is not None and r.deviation is not None:
            out.append(
                {
                    "check": f"{r.team} x {r.n}: {r.variant} final q vs toolkit",
                    "value": r.deviation,
                    "tolerance": r.tolerance,
                    "ok": bool(r.ok),
                }
            )
    for t in teams:
        if "mujoco_model_error" in t:
            e = t["mujoco_model_error"]
            out.append(
                {
                    "check": f"{t['team']} x {t['n']}: MuJoCo qacc vs pinocchio aba (relative)",
                    "value": e,
                    "tolerance": MODEL_TOL,
                    "ok": bool(e <= MODEL_TOL),
                }
            )
            e = t["mujoco_per_arm_vs_compiled"]
            out.append(
                {
                    "check": f"{t['team']} x {t['n']}: MuJoCo law per arm vs compiled law final q",
                    "value": e,
                    "tolerance": NAIVE_TOL,
                    "ok": bool(e <= NAIVE_TOL),
                }
            )
    return out


def _warm_up() -> None:
    """Load the numba caches (and compile if cold) before anything is timed."""
    from toolkit.sim.loop import build

    sc = arm_team(2, 0.01)
    run_toolkit(sc)
    loop = build(sc)
    if mujoco_available():
        mj, _ = mujoco_model(loop)
        run_mujoco_compiled(loop, mj, 5)


def _ratio(a: float, b: float) -> float:
    return a / b if b and math.isfinite(a) and math.isfinite(b) else math.nan


def _find(rows: Sequence[Row], team: str, n: int, variant: str) -> Row | None:
    for r in rows:
        if r.team == team and r.n == n and r.variant == variant and r.walls:
            return r
    return None


def targets(rows: Sequence[Row]) -> list[dict]:
    """The issue's targets, each with the measured ratio (per-step times, same run).

    Returns:
        ``{"target", "measured", "limit", "met"}`` per target; ``met`` is ``None``
        when a side was not measured.
    """
    out = []

    def per_step(team: str, n: int, variant: str) -> float:
        r = _find(rows, team, n, variant)
        return r.us_per_step if r else math.nan

    def add(text: str, value: float, limit: float, at_most: bool) -> None:
        met = None if not math.isfinite(value) else (value <= limit if at_most else value >= limit)
        out.append({"target": text, "measured": value, "limit": limit, "met": met})

    # (label, team, N, numerator, denominator, limit, ratio must be at most the limit)
    sizes = sorted({(r.team, r.n) for r in rows}, key=lambda x: (x[0] != "2-link", x[1]))
    targets = [
        ("2-link x 4: toolkit / aba floor <= 1.0", "2-link", 4, TOOLKIT, FLOOR, 1.0, True),
    ]
    targets += [
        (f"{t} x {n}: toolkit / native aba floor <= 1.25", t, n, TOOLKIT, NATIVE_FLOOR, 1.25, True)
        for t, n in sizes
    ]
    targets += [
        (f"{t} x {n}: toolkit / mujoco + compiled law < 1", t, n, TOOLKIT, MJ_COMPILED, 1.0, True)
        for t, n in sizes
    ]
    targets += [
        (f"2-link x {n}: naive loop / toolkit >= 10", "2-link", n, NAIVE, TOOLKIT, 10.0, False)
        for n in (16, 64, 256)
    ]
    for text, team, n, num, den, limit, at_most in targets:
        add(text, _ratio(per_step(team, n, num), per_step(team, n, den)), limit, at_most)
    return out


def _fmt(x: float | None, spec: str) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return format(x, spec)


def format_table(rows: Sequence[Row]) -> str:
    """The benchmark table as Markdown."""
    head = (
        "| team | N | nv | variant | steps | median wall [s] | µs/step | real-time × "
        "| × floor | max \\|Δq\\| [rad] | tol | ok |"
    )
    lines = [head, "|" + "---|" * 12]
    floors = {(r.team, r.n): r.us_per_step for r in rows if r.variant == FLOOR and r.walls}
    for r in rows:
        if not r.walls:
            lines.append(
                f"| {r.team} | {r.n} | {r.nv} | {r.variant} | – | – | – | – | – | – | – | "
                f"{r.note} |"
            )
            continue
        wall = _fmt(r.wall, ".3f")
        if r.totals:
            wall += f" (total {r.totals[0]:.2f})"
        ok = {None: "", True: "yes", False: "NO"}[r.ok]
        lines.append(
            f"| {r.team} | {r.n} | {r.nv} | {r.variant} | {r.steps} | {wall} | "
            f"{_fmt(r.us_per_step, '.1f')} | {_fmt(r.rtf, '.2f')} | "
            f"{_fmt(_ratio(r.us_per_step, floors.get((r.team, r.n), math.nan)), '.2f')} | "
            f"{_fmt(r.deviation, '.1e')} | {_fmt(r.tolerance, '.0e')} | {ok} |"
        )
    return "\n".join(lines)


def format_targets(items: Sequence[dict]) -> str:
    """The targets block as text."""
    lines = []
    for t in items:
        met = {None: "not measured", True: "met", False: "NOT MET"}[t["met"]]
        lines.append(f"- {t['target']}: measured {_fmt(t['measured'], '.2f')} -> {met}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- end to end


def _elteam_command() -> list[str]:
    exe = Path(sys.executable).with_name("elteam")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "toolkit.cli"]


_E2E_CHILD = """
import json, sys, time
t0 = time.perf_counter()
import toolkit.cli, toolkit.run
t1 = time.perf_counter()
import toolkit.viz.figures, toolkit.viz.replay
t2 = time.perf_counter()
from toolkit.bench import _e2e_phases
phases = _e2e_phases(sys.argv[1])
phases = {"import toolkit + pinocchio/numba/scipy": t1 - t0,
          "import matplotlib/meshcat (figures, replay)": t2 - t1, **phases}
print(json.dumps(phases))
"""


def _e2e_phases(out_dir: str) -> dict[str, float]:
    """What ``elteam run --law algorithm1`` does on the paper scenario, phase by phase [s]."""
    from toolkit.run import _write_replay, _write_text
    from toolkit.sim.loop import simulate
    from toolkit.sim.metrics import compute_metrics, format_metrics
    from toolkit.viz.figures import write_figures

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ph: dict[str, float] = {}
    t = time.perf_counter()
    sc = load_scenario().with_run(law="algorithm1")
    ph["load scenario"] = time.perf_counter() - t
    t = time.perf_counter()
    rec = simulate(sc)
    total = time.perf_counter() - t
    ph["simulate: setup (build, numba cache load)"] = total - rec.meta.wall_time
    ph["simulate: step loop (20 000 steps)"] = rec.meta.wall_time
    folder = out / "paper_algorithm1"
    folder.mkdir(exist_ok=True)
    t = time.perf_counter()
    rec.save(out / "paper_algorithm1.npz")
    ph["record save (.npz)"] = time.perf_counter() - t
    t = time.perf_counter()
    write_figures(rec, folder)
    ph["figures (matplotlib)"] = time.perf_counter() - t
    t = time.perf_counter()
    _write_replay(rec, folder / "replay.html")
    ph["replay.html (meshcat)"] = time.perf_counter() - t
    t = time.perf_counter()
    m = compute_metrics(rec)
    format_metrics([m])
    _write_text(out / "metrics.json", json.dumps(m.to_dict(), allow_nan=True))
    ph["metrics + report"] = time.perf_counter() - t
    return ph


def _top_imports(stderr: str, count: int = 8) -> list[tuple[str, float]]:
    """Import time per top-level package from ``-X importtime`` output [s].

    Sums each module's *self* time into its root package (``scipy.linalg`` ->
    ``scipy``), so a package is charged for its own modules wherever they were
    imported from.
    """
    totals: dict[str, float] = {}
    for line in stderr.splitlines():
        if not line.startswith("import time:"):
            continue
        parts = line[len("import time:") :].split("|")
        try:
            own = float(parts[0])
        except (ValueError, IndexError):
            continue
        pkg = parts[2].strip().split(".")[0].lstrip("_") or "?"
        totals[pkg] = totals.get(pkg, 0.0) + own * 1e-6
    return sorted(totals.items(), key=lambda kv: -kv[1])[:count]


def end_to_end(say: Callable[[str], None] = print) -> dict:
    """Time ``elteam run --law algorithm1`` (paper scenario) from the shell, with a breakdown.

    Returns:
        ``{"command", "total", "phases", "phase_sum", "startup", "imports"}`` (seconds).
    """
    env = {**os.environ, "MPLBACKEND": "Agg"}
    tmp = Path(tempfile.mkdtemp(prefix="elteam-bench-"))
    try:
        cmd = [*_elteam_command(), "run", "--law", "algorithm1", "--out", str(tmp / "run")]
        say("  end to end: " + " ".join(cmd[-5:]))
        t = time.perf_counter()
        proc = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True)
        total = time.perf_counter() - t
        if proc.returncode != 0:
            raise RuntimeError(f"elteam run failed ({proc.returncode}): {proc.stderr[-2000:]}")
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], env=env, check=True)
        startup = time.perf_counter() - t
        say("  end to end: breakdown")
        proc = subprocess.run(
            [sys.executable, "-c", _E2E_CHILD, str(tmp / "phases")],
            cwd=tmp,
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        phases = {"python start-up": startup, **json.loads(proc.stdout.strip().splitlines()[-1])}
        proc = subprocess.run(
            [
                sys.executable,
                "-X",
                "importtime",
                "-c",
                "import toolkit.cli, toolkit.run, toolkit.viz.figures, toolkit.viz.replay",
            ],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        imports = _top_imports(proc.stderr)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {
        "command": "elteam run --law algorithm1 (paper scenario, figures and replay on)",
        "total": total,
        "phases": phases,
        "phase_sum": sum(phases.values()),
        "imports": imports,
    }


def format_end_to_end(e2e: dict) -> str:
    """The end-to-end breakdown as Markdown."""
    lines = [
        f"`{e2e['command']}`: **{e2e['total']:.2f} s** end to end "
        f"(the phases below, timed in a separate instrumented process, add up to "
        f"{e2e['phase_sum']:.2f} s).",
        "",
        "| phase | s | share |",
        "|---|---|---|",
    ]
    s = e2e["phase_sum"]
    for k, v in sorted(e2e["phases"].items(), key=lambda kv: -kv[1]):
        lines.append(f"| {k} | {v:.2f} | {100 * v / s:.0f} % |")
    if e2e.get("imports"):
        lines += [
            "",
            "Import time by package (`python -X importtime`, self times summed): "
            + ", ".join(f"{k} {v:.2f} s" for k, v in e2e["imports"]),
        ]
    return "\n".join(lines)


_MEMORY_WRAPPER = """
import resource, subprocess, sys
p = subprocess.run([sys.executable, "-c", sys.argv[1]], check=True, capture_output=True, text=True)
print(p.stdout.strip().splitlines()[-1])
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
"""

_MEMORY_RUN = """
import dataclasses, json, time
from toolkit.bench import arm_team, rss_mib
from toolkit.sim.loop import simulate
sc = arm_team({n}, {horizon})
sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, record_every={every}))
seen = []
def first_block(t, q):
    if not seen:
        seen.append(rss_mib())
t0 = time.perf_counter()
rec = simulate(sc, callback=first_block)
total = time.perf_counter() - t0
assert rec.complete, rec.meta.status
print(json.dumps({{"loop": rec.meta.wall_time, "total": total, "rss_loop_mib": seen[0]}}))
"""


def rss_mib() -> float:
    """Current resident set size of this process [MiB] (Linux ``/proc``; NaN elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def peak_memory(
    n: int = MEMORY_ARMS,
    horizon: float = MEMORY_HORIZON,
    every: int = MEMORY_RECORD_EVERY,
) -> dict:
    """Peak RSS of an ``n``-arm run in a subprocess (``getrusage(RUSAGE_CHILDREN)``).

    A wrapper process runs the simulation as its only child and reads
    ``RUSAGE_CHILDREN.ru_maxrss``.

    Returns:
        ``{"arms", "horizon", "record_every", "peak_mib", "rss_loop_mib",
        "record_mib", "loop_s", "total_s"}``: peak RSS, RSS when the first block
        of steps is done (team built, record buffers allocated), the size of the
        recorded arrays, and the run's loop and total times.
    """
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            _MEMORY_WRAPPER,
            _MEMORY_RUN.format(n=n, horizon=horizon, every=every),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    lines = proc.stdout.strip().splitlines()
    child = json.loads(lines[-2])
    peak = int(lines[-1]) / 1024.0  # KiB on Linux
    nv = 2 * n
    rows = round(horizon / 1e-3) // every + 1
    return {
        "arms": n,
        "horizon": horizon,
        "record_every": every,
        "peak_mib": peak,
        "rss_loop_mib": child["rss_loop_mib"],
        "record_mib": rows * (11 * nv + n) * 8 / 2**20,
        "loop_s": child["loop"],
        "total_s": child["total"],
    }


# ----------------------------------------------------------------------------- driver


NOTES = (
    "Times are medians over repeats, variants interleaved within each repeat; "
    "µs/step and the ratios use the timed loop only.",
    "toolkit: simulate() with Algorithm 2, the observer, the channel and recording "
    "(record_every as the scenario says: 1 for the 2-link teams, 10 for UR5); its total "
    "is the first run's (build included: one Pinocchio Data of the merged model).",
    "aba floor: 4 pinocchio.aba calls per step on the merged team model, nothing else.",
    "native aba floor: 4 calls per step of Pinocchio's C++ aba through the shim "
    "(toolkit.plant.native) in a compiled loop, nothing else. The toolkit row runs the "
    "native path (the whole block in one compiled call) unless its note says python-aba "
    "(ELTEAM_NATIVE=0, or no compiler).",
    "naive loop: per arm per RK4 stage one pinocchio.aba and one call of the law's kernel "
    "from Python; "
    "observer stepped with DistributedObserver + DelayLine; it runs fewer steps "
    f"({NAIVE_ARM_STEPS} / N), compared with the toolkit's q at the same step.",
    "MuJoCo: mjINT_RK4, timestep h, gravity -9.8 z, no contacts/damping/armature. "
    "ctrl is set once per step and held over MuJoCo's RK4 step, so the controller is "
    "sampled at 1 kHz (zero-order hold, weights by Euler) where the toolkit evaluates it at "
    "every RK4 stage: its q differs by the sampling error, hence the larger tolerance.",
    "mujoco + law per arm: observer stepped in numpy, the law's kernel called from Python "
    "once per arm per step. mujoco + compiled law: the toolkit's block observer and one "
    "compiled evaluate_at call per step.",
    "toolkit, <law>: simulate() with that law instead of Algorithm 2 on the same team "
    "(e.g. a plug-in: --plugin FILE --law NAME); a different law, so no deviation check.",
)


def run_bench(
    arm_sizes: Sequence[int] = ARM_SIZES,
    ur5_sizes: Sequence[int] = UR5_SIZES,
    *,
    repeats: int = DEFAULT_REPEATS,
    horizon: float | None = None,
    naive_budget: int = NAIVE_ARM_STEPS,
    e2e: bool = True,
    memory: bool = True,
    extra_laws: Sequence[str] = (),
    say: Callable[[str], None] = print,
) -> dict:
    """Run the benchmark and return its results as plain data (what ``--json`` saves).

    Args:
        arm_sizes: 2-link team sizes.
        ur5_sizes: UR5 team sizes.
        repeats: Timed runs per variant (median reported).
        horizon: Simulated time per run [s]; default 2 s for 2-link teams up to 64
            arms, 1 s for 256 arms and UR5 teams.
        naive_budget: The naive loop runs ``naive_budget / N`` steps.
        e2e: Also time ``elteam run`` end to end.
        memory: Also measure the peak memory of a 256-arm × 20 s run.
        extra_laws: Registered laws (e.g. from a plug-in) to time as well, each with
            ``simulate()`` on every team (rows ``toolkit, <law>``).
        say: Progress lines.

    Returns:
        ``{"meta", "rows", "teams", "checks", "targets", "end_to_end", "peak_memory",
        "notes"}``; ``"_rows"`` holds the :class:`Row` objects (not saved).
    """
    with_mj = mujoco_available()
    _warm_up()
    rows: list[Row] = []
    teams = []
    plan = [("2-link", n, arm_team) for n in arm_sizes] + [("ur5", n, ur5_team) for n in ur5_sizes]
    for team, n, make in plan:
        H = (
            horizon
            if horizon is not None
            else (LONG_HORIZON if team == "2-link" and n <= 64 else SHORT_HORIZON)
        )
        say(f"{team} x {n}: {H} s simulated, {repeats} repeat(s)")
        r, info = _run_team(team, make(n, H), repeats, naive_budget, say, with_mj, extra_laws)
        rows += r
        teams.append(info)
        gc.collect()
    result: dict[str, Any] = {
        "meta": _meta(repeats, with_mj),
        "rows": [_row_dict(r) for r in rows],
        "teams": teams,
        "checks": checks(rows, teams),
        "targets": targets(rows),
        "end_to_end": None,
        "peak_memory": None,
        "notes": list(NOTES),
    }
    if not with_mj:
        result["notes"].append(f"MuJoCo rows {MUJOCO_HINT}.")
    if e2e:
        result["end_to_end"] = end_to_end(say)
    if memory:
        say(f"  peak memory: {MEMORY_ARMS} arms x {MEMORY_HORIZON} s")
        result["peak_memory"] = peak_memory()
    result["_rows"] = rows
    return result


def _row_dict(r: Row) -> dict:
    return {
        "team": r.team,
        "n": r.n,
        "nv": r.nv,
        "variant": r.variant,
        "steps": r.steps,
        "h": r.h,
        "walls": r.walls,
        "wall_median": r.wall if r.walls else None,
        "totals": r.totals,
        "total_first_run": r.totals[0] if r.totals else None,
        "us_per_step": r.us_per_step if r.walls else None,
        "real_time_factor": r.rtf if r.walls else None,
        "deviation": r.deviation,
        "tolerance": r.tolerance,
        "ok": r.ok,
        "note": r.note,
    }


def _meta(repeats: int, with_mj: bool) -> dict:
    import importlib.metadata

    versions = {}
    for dist in ("elteam", "pin", "numpy", "numba", "mujoco"):
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            versions[dist] = importlib.metadata.version(dist)
    return {
        "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpus": os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "repeats": repeats,
        "mujoco": with_mj,
        "dynamics": _dynamics_path(),
        "versions": versions,
    }


def format_report(result: dict) -> str:
    """The whole printout: table, targets, end-to-end breakdown, peak memory."""
    rows = result["_rows"]
    lines = [format_table(rows), ""]
    for info in result["teams"]:
        if "mujoco_model_error" in info:
            lines.append(
                f"- {info['team']} x {info['n']}: MuJoCo model from {info['mujoco_model']}, "
                f"max relative |qacc - aba| {info['mujoco_model_error']:.1e} at 20 random "
                f"states; MuJoCo law per arm vs compiled law: max |Δq| "
                f"{info['mujoco_per_arm_vs_compiled']:.1e} rad"
            )
    bad = [c for c in result["checks"] if not c["ok"]]
    lines.append(
        f"Checks: {len(result['checks']) - len(bad)} of {len(result['checks'])} within tolerance"
        + "".join(f"\n  FAILED: {c['check']}: {c['value']:.2e} > {c['tolerance']:.0e}" for c in bad)
    )
    lines += ["", "Notes:"] + [f"- {n}" for n in result["notes"]]
    lines += ["", "Targets:", format_targets(result["targets"])]
    if result["end_to_end"]:
        lines += ["", format_end_to_end(result["end_to_end"])]
    pm = result["peak_memory"]
    if pm:
        lines += [
            "",
            f"Peak memory of a {pm['arms']}-arm × {pm['horizon']:g} s run (record_every = "
            f"{pm['record_every']}, subprocess, RUSAGE_CHILDREN): {pm['peak_mib']:.0f} MiB max "
            f"RSS; {pm['rss_loop_mib']:.0f} MiB once built and stepping; the recorded arrays: "
            f"{pm['record_mib']:.0f} MiB (held twice while the record is assembled). "
            f"Run: {pm['total_s']:.0f} s, of which loop {pm['loop_s']:.0f} s.",
        ]
    return "\n".join(lines)


def save_json(result: dict, path: str | os.PathLike) -> Path:
    """Write the results (without the in-memory rows) as JSON."""
    data = {k: v for k, v in result.items() if not k.startswith("_")}
    p = Path(path)
    p.write_text(json.dumps(data, indent=2, allow_nan=True) + "\n", encoding="utf-8")
    return p


MUJOCO_HINT = 'skipped: mujoco is not installed (in a checkout: pip install -e ".[bench]")'
"""What a MuJoCo row says when the optional ``bench`` extra is missing."""


def parse_sizes(text: str, option: str = "sizes") -> tuple[int, ...]:
    """``"4,16"`` -> ``(4, 16)``; ``""`` -> ``()``.

    Raises:
        ScenarioError: naming ``option``, for an entry that is not a whole number >= 1.
    """
    from toolkit.errors import ScenarioError

    out = []
    for x in text.split(","):
        if not x.strip():
            continue
        try:
            n = int(x)
        except ValueError:
            n = 0
        if n < 1:
            raise ScenarioError(
                option, "must be team sizes (whole numbers >= 1) separated by commas", text
            )
        out.append(n)
    return tuple(out)


__all__ = [
    "ARM_SIZES",
    "UR5_SIZES",
    "VARIANTS",
    "arm_team",
    "end_to_end",
    "format_report",
    "mjcf_from_arm_parameters",
    "mjcf_from_pinocchio",
    "peak_memory",
    "run_bench",
    "save_json",
    "targets",
    "ur5_team",
]
