"""``elteam new``: a commented scenario for a team of any arm that runs first try.

:func:`new_scenario` loads the robot, keeps one arm (finger, gripper, hand, wheel,
head and torso joints are locked, and of several arms the first longest chain is
kept), picks a posture the actuators hold with room to spare, a posture leader
inside the joint limits, an envelope the leader's motion fits, and
``gains.<law> = "auto"`` (:mod:`toolkit.sim.tuning`). It returns TOML text.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from toolkit.errors import ScenarioError
from toolkit.plant.adapt import RobotOverrides
from toolkit.plant.robot import Robot
from toolkit.plant.sources import resolve_robot
from toolkit.plant.team import TeamPlant
from toolkit.sim.tuning import AUTO_LAWS

LOCKED = re.compile(r"finger|gripper|hand|thumb|knuckle|palm|wheel|head|torso|caster", re.I)
"""Joints :func:`new_scenario` locks by default (matched in the joint name)."""
GRAPHS = ("ring", "chain", "star", "tree")
"""The graphs ``elteam new --graph`` writes."""
AMPLITUDE = 0.3
"""Largest leader amplitude [rad]."""
OMEGA = 0.6
"""Leader frequency [rad/s]."""
MARGIN = 0.1
"""Clearance of the leader from the joint limits [rad]."""
HOLD = 0.5
"""Largest share of a joint's effort gravity may take along the leader's path."""
SLACK = 0.005
"""Extra clearance [rad] so that rounded postures stay inside the leader's room."""
CANDIDATES = 4000
"""Postures tried for the one gravity loads least."""


def graph_edges(kind: str, names: Sequence[str]) -> list[list[str]]:
    """The edges of a ``ring``, ``chain``, ``star`` (the first follower is the hub) or
    ``tree`` (binary, breadth first) graph, the leader feeding the first follower."""
    n = len(names)
    edges = [["leader", names[0]]]
    if kind == "ring":
        edges += [[names[i], names[(i + 1) % n]] for i in range(n)] if n > 1 else []
    elif kind == "chain":
        edges += [[names[i], names[i + 1]] for i in range(n - 1)]
    elif kind == "star":
        edges += [[names[0], names[i]] for i in range(1, n)]
    elif kind == "tree":
        edges += [[names[(i - 1) // 2], names[i]] for i in range(1, n)]
    else:
        raise ScenarioError("graph", f"must be one of {list(GRAPHS)}", kind)
    return edges


def kept_joints(robot: Robot) -> tuple[list[str], list[str]]:
    """``(kept, locked)`` joint names: :data:`LOCKED` joints locked, then of the
    remaining ones the longest chain from the root (the first of equal ones)."""
    model = robot.model
    names = list(model.names)
    free = {j for j in range(1, model.njoints) if not LOCKED.search(names[j])}
    best: list[int] = []
    for leaf in sorted(free):
        chain, j = [], leaf
        while j > 0:
            if j in free:
                chain.append(j)
            j = model.parents[j]
        if len(chain) > len(best):
            best = chain
    kept = [names[j] for j in sorted(best)]
    return kept, [n for n in robot.joint_names if n not in kept]


def _gravity_ratio(plant: TeamPlant, Q: np.ndarray, effort: np.ndarray) -> np.ndarray:
    """Largest ``|g_j(q)| / effort_j`` of each configuration."""
    return np.array([np.max(np.abs(plant.gravity_vector(q)) / effort) for q in Q])


def hold_posture(robot: Robot, amplitude: float, seed: int = 0) -> tuple[np.ndarray, float]:
    """The posture whose leader box (``q ± amplitude``) gravity loads least.

    Returns:
        ``(q, ratio)``: the posture and the largest ``|g_j| / effort_j`` over its box.
    """
    lo = np.clip(np.asarray(robot.limits.lower, float), -np.pi, np.pi) + MARGIN + amplitude + SLACK
    hi = np.clip(np.asarray(robot.limits.upper, float), -np.pi, np.pi) - MARGIN - amplitude - SLACK
    mid = 0.5 * (lo + hi)
    lo, hi = np.minimum(lo, mid), np.maximum(hi, mid)
    effort = np.asarray(robot.limits.effort, float)
    plant = TeamPlant([robot])
    rng = np.random.default_rng(seed)
    start = np.clip(np.zeros(robot.nv), lo, hi)
    Q = np.vstack([mid, start, rng.uniform(lo, hi, (CANDIDATES, robot.nv))])
    ratio = _gravity_ratio(plant, Q, effort)
    corners = rng.choice([-1.0, 1.0], size=(16, robot.nv)) * amplitude
    best, best_ratio = Q[0], np.inf
    for k in np.argsort(ratio)[:20]:
        box = np.clip(Q[k] + corners, lo - amplitude, hi + amplitude)
        r = max(float(_gravity_ratio(plant, box, effort).max()), float(ratio[k]))
        if r < best_ratio:
            best, best_ratio = Q[k], r
    return best, best_ratio


def _amplitude(robot: Robot) -> float:
    """The leader amplitude: at most :data:`AMPLITUDE`, a third of the smallest
    range less the margins, and within half of every speed limit."""
    span = np.clip(robot.limits.upper, -np.pi, np.pi) - np.clip(robot.limits.lower, -np.pi, np.pi)
    room = float(np.min(span - 2 * MARGIN)) / 3.0
    speed = 0.5 * float(np.min(robot.limits.velocity)) / OMEGA
    return round(max(0.02, min(AMPLITUDE, room, speed)), 3)


def _team_postures(robot: Robot, q: np.ndarray, amplitude: float, n: int) -> list[list[float]]:
    """``n`` start postures around ``q`` (±0.1 rad steps, kept inside the leader's room)."""
    lo = np.clip(robot.limits.lower, -np.pi, np.pi) + MARGIN + amplitude + SLACK
    hi = np.clip(robot.limits.upper, -np.pi, np.pi) - MARGIN - amplitude - SLACK
    sign = np.where(np.arange(robot.nv) % 2 == 0, 1.0, -1.0)
    out = []
    for i in range(n):
        qi = np.clip(q + 0.1 * (i - (n - 1) / 2) * sign, np.minimum(lo, q), np.maximum(hi, q))
        out.append([round(float(x), 4) for x in qi])
    return out


def _source(robot: str, base_dir: str | Path) -> tuple[str, str]:
    """``(kind, value)`` of a ``--robot`` argument: a URDF file (made absolute, so that
    the scenario runs wherever it is written) or a robot name."""
    path = Path(base_dir) / robot
    if robot.endswith((".urdf", ".xacro")) or path.is_file():
        return "urdf", str(path.resolve()) if path.exists() else robot
    return "robot", robot


def _wrap(prefix: str, names: Sequence[str], width: int = 88) -> list[str]:
    lines, line = [], prefix
    for n in names:
        if len(line) + len(n) + 2 > width:
            lines.append(line.rstrip())
            line = "#   "
        line += n + ", "
    lines.append(line.rstrip(", "))
    return lines


@dataclass(frozen=True)
class _Team:
    kind: str
    value: str
    names: list[str]
    kept: list[str]
    locked: list[str]
    postures: list[list[float]]


def _head(team: _Team, graph: str, delay: float, horizon: float, step: float) -> list[str]:
    n, value = len(team.names), team.value
    return [
        f"# A team of {n} {value} on a {graph} graph, {delay:g} s delay on every edge,",
        "# written by `elteam new`. The leader moves every kept joint around the start",
        '# posture; the gains are derived from the model before the run ("auto").',
        f'name = "{team.names[0].rsplit("_", 1)[0]}_team"',
        f'description = "{n} x {value}, {graph} graph, {delay:g} s delay, auto gains"',
        "",
        "[sim]",
        f"horizon = {horizon:g}",
        f"step = {step:g}",
        "record_every = 10",
        "disturbance = 0.05",
    ]


def _followers(team: _Team) -> list[str]:
    lines = []
    for k, (name, qi) in enumerate(zip(team.names, team.postures, strict=True)):
        lines += [
            "",
            "[[followers]]",
            f'name = "{name}"',
            f"{team.kind} = {json.dumps(team.value)}",
        ]
        if team.locked:
            if k == 0:
                lines += _wrap("# locked at 0 (clipped into their limits): ", team.locked)
            lines.append(f"joints = {json.dumps(team.kept)}")
        lines.append(f"q0 = {json.dumps(qi)}")
    return lines


def _graph_and_leader(edges: list, delay: float, amplitude: float, ratio: float) -> list[str]:
    return [
        "",
        "[graph]",
        f"delay = {delay:g}",
        "edges = [" + ", ".join(json.dumps(e) for e in edges) + "]",
        "",
        "[leader.posture]",
        f"# joint k of follower i: q0_ik + {amplitude:g} sin({OMEGA:g} t). The start posture",
        f"# is the one gravity loads least: at most {ratio:.0%} of an effort along the leader.",
        f"amplitude = {amplitude:g}",
        f"omega = {OMEGA:g}",
        f"margin = {MARGIN:g}",
        "",
        "[constraint]",
        'kind = "envelope"',
        "# -ka < Z1 < kb: 0.4 rad at t = 0 closing in to 0.1 rad (Z1(0) = 0: the leader",
        "# starts at q0)",
        "ka = { offset = 0.1, amplitude = 0.3, rate = 0.5 }",
        "kb = { offset = 0.1, amplitude = 0.3, rate = 0.5 }",
    ]


def _controller(laws: Sequence[str]) -> list[str]:
    return [
        "",
        "[controller]",
        f"laws = {json.dumps(list(laws))}",
        "",
        "# Derived from the model before the run (elteam run prints them; the record's",
        '# meta.extra["auto_gains"] keeps them). Set any gain by hand to keep it:',
        "# algorithm1 = { auto = true, k1 = 15.0 }",
        "[controller.gains]",
        *(f'{law} = "auto"' for law in laws),
        "",
        "[controller.network]",
        "nodes = 6",
        'centers = "scaled"',
        "",
        "[observer]",
        "# advance packets by e^{S T}: without it follower k hops away lags by about k T",
        "compensate = true",
    ]


def new_scenario(
    robot: str,
    *,
    followers: int = 4,
    graph: str = "ring",
    delay: float = 0.2,
    laws: Sequence[str] = ("algorithm1", "algorithm2"),
    horizon: float = 10.0,
    step: float = 0.001,
    base_dir: str | Path = ".",
) -> str:
    """A commented scenario TOML for a team of ``followers`` copies of ``robot``.

    Args:
        robot: A robot name (built-in or example-robot-data) or a URDF file.
        followers: Team size.
        graph: ``ring``, ``chain``, ``star`` or ``tree``.
        delay: Delay of every edge [s].
        laws: The laws to run (their gains are ``"auto"``).
        horizon: Simulated time [s].
        step: Integration step [s].
        base_dir: Folder a relative URDF path resolves against (default: cwd).

    Returns:
        TOML text that :func:`toolkit.scenario.parse_scenario` reads.

    Raises:
        ScenarioError: for a bad option; RobotModelError for an unusable model.
    """
    if followers < 1:
        raise ScenarioError("followers", "give at least 1", followers)
    if graph not in GRAPHS:
        raise ScenarioError("graph", f"must be one of {list(GRAPHS)}", graph)
    if not (0.0 <= delay < float("inf")):
        raise ScenarioError("delay", "must be a finite number >= 0 [s]", delay)
    for law in laws:
        if law not in AUTO_LAWS:
            raise ScenarioError("law", f'"auto" gains cover {list(AUTO_LAWS)}', law)
    if not laws:
        raise ScenarioError("law", "give at least one law", list(laws))
    kind, value = _source(robot, base_dir)
    full = resolve_robot(value, kind, name="f1", base_dir=base_dir)
    kept, locked = kept_joints(full)
    arm = full
    if locked:
        arm = resolve_robot(
            value, kind, name="f1", base_dir=base_dir, overrides=RobotOverrides(joints=tuple(kept))
        )
    amplitude = _amplitude(arm)
    q, ratio = hold_posture(arm, amplitude)
    stem = re.sub(r"[^a-z0-9]+", "_", Path(value).name.lower().removesuffix(".urdf"))[:12]
    names = [f"{stem}_{i + 1}" for i in range(followers)]
    team = _Team(kind, value, names, kept, locked, _team_postures(arm, q, amplitude, followers))
    lines = _head(team, graph, delay, horizon, step)
    lines[3:3] = [f"# notice: {n}" for n in full.notices]
    lines += _followers(team)
    lines += _graph_and_leader(graph_edges(graph, names), delay, amplitude, ratio)
    lines += _controller(laws)
    return "\n".join(lines) + "\n"


__all__ = ["GRAPHS", "LOCKED", "graph_edges", "hold_posture", "kept_joints", "new_scenario"]
