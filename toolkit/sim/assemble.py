"""One assembly step: a validated Scenario becomes the closed loop to run, once.

:func:`assemble_team` builds what does not depend on the law or on delay
compensation: the robots (loaded and validated), the team plant and its base
placements, the joint offsets and groups, the constraint envelope (checked
feasible), and the leader exosystem, built once and shared by everything
downstream. :func:`assemble` adds the run's part: the observer links' observer,
the control law with each follower's data and, for a model-based law, the
nominal model. The runner, the live view, the sweep worker and the bench all take
this object; the record's metadata is read from it
(:mod:`toolkit.sim.run_meta`)::

    Scenario -> assemble_team -> Team -> assemble -> ClosedLoop -> simulate -> Record
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from toolkit.control.constraint import ErrorEnvelope, ExpCurve, OutputBounds
from toolkit.control.graph import CommunicationGraph
from toolkit.control.laws import FollowerLaw, Law
from toolkit.control.laws.layout import INPUT_ROWS
from toolkit.control.leader import Exosystem
from toolkit.control.observer import LEVELS, DistributedObserver
from toolkit.errors import ScenarioError
from toolkit.plant.adapt import RobotOverrides
from toolkit.plant.nominal import NominalModel
from toolkit.plant.robot import Robot, RobotOptionError
from toolkit.plant.sources import resolve_robot
from toolkit.plant.team import TeamPlant
from toolkit.scenario import Scenario
from toolkit.sim import controllers
from toolkit.sim.checks import prerun_checks
from toolkit.sim.links import make_observer
from toolkit.sim.tuning import AutoGains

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
            overrides=RobotOverrides(**spec.robot_options()),
            validate=validate,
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


def per_joint(value, offsets: np.ndarray, where: str) -> np.ndarray:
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
    def p(self) -> int:
        """Joints per follower."""
        return int(self.joints.shape[1])


@dataclass
class Team:
    """The part of a closed loop that does not depend on the law or on compensation.

    Built once by :func:`assemble_team` and shared by every run of a scenario
    (each law, with and without delay compensation) and by the live view.

    Attributes:
        scenario: The scenario it was built from.
        robots: Each follower's validated robot model (plant side).
        plant: Team plant (plant side).
        placements: Each follower's base placement. n arrays of shape (4, 4).
        offsets: Start of each follower's joints in flat vectors. Shape (n + 1,).
        groups: Followers by joint count, with their output maps and envelopes.
        envelope: Constraint over all joints.
        input_offsets: Start of each follower's (10, p) block in an input row.
        leader: The leader exosystem, built once and shared (observers, channel,
            reference stream, feasibility check).
        graph: The communication graph.
    """

    scenario: Scenario
    robots: list[Robot]
    plant: TeamPlant
    placements: list[np.ndarray]
    offsets: np.ndarray
    groups: list[_Group]
    envelope: ErrorEnvelope | OutputBounds
    input_offsets: list[int]
    leader: Exosystem
    graph: CommunicationGraph

    def model_figures(self) -> list:
        """Each follower's model figures and sampled M(q) (:func:`toolkit.sim.tuning.
        team_figures`), computed once per team: the auto gains and the checks read them."""
        from toolkit.sim import tuning

        cache = self.__dict__.setdefault("_model_figures", [])
        if not cache:
            cache.append(tuning.team_figures(self))
        return cache[0]

    def leader_samples(self, points: int = 41) -> tuple[np.ndarray, np.ndarray]:
        """``(times, v)``: the leader's state at ``points`` even times over the horizon
        (one transition matrix, stepped), computed once per team. Shapes (T,), (T, m)."""
        cache = self.__dict__.setdefault("_leader_samples", {})
        if points not in cache:
            times = np.linspace(0.0, self.scenario.sim.horizon, points)
            step = self.leader.transition(float(times[1] - times[0])) if points > 1 else None
            v = np.empty((points, self.leader.m))
            v[0] = self.leader.v0
            for k in range(1, points):
                v[k] = step @ v[k - 1]
            cache[points] = (times, v)
        return cache[points]

    def auto_gains(self, law: str, scenario: Scenario | None = None) -> AutoGains:
        """The gains ``"auto"`` derives for ``law`` under ``scenario``'s controller
        (default the team's)."""
        from toolkit.sim import tuning

        return tuning.auto_gains(self, law, figures=self.model_figures(), scenario=scenario)

    def fits(self, scenario: Scenario) -> bool:
        """True when ``scenario`` differs from the team's at most in its controller
        (law, gains, rate) and its observer compensation, so the team can be reused."""
        own = self.scenario
        observer = dataclasses.replace(
            scenario.observer, compensate=own.observer.compensate, advance=own.observer.advance
        )
        return dataclasses.replace(scenario, controller=own.controller, observer=observer) == own

    @property
    def joint_labels(self) -> list[str]:
        """``"<follower> joint <k>"`` per flat joint."""
        return [
            f"{f.name} joint {k + 1}" for f in self.scenario.followers for k in range(len(f.q0))
        ]


@dataclass
class ClosedLoop:
    """Everything :func:`~toolkit.sim.loop.simulate` runs: a team and one run's laws.

    What is the team's (plant, offsets, groups, envelope, leader, ...) is read from
    ``loop.team``.

    Attributes:
        team: The law-independent part (:func:`assemble_team`).
        scenario: The scenario (with its law and compensation choice).
        observer: Distributed observers (control side).
        law: The run's control law.
        follower_laws: Each follower's data for the law (gains, constants, sizes).
        nominal: The nominal model, for a model-based law (plant side), else ``None``.
        auto_gains: The gains derived from the model before the run, when the law's
            gains are ``"auto"`` (:mod:`toolkit.sim.tuning`), else ``None``.
        checks: What the checks before the run found (:mod:`toolkit.sim.checks`).
    """

    team: Team
    scenario: Scenario
    observer: DistributedObserver
    law: Law
    follower_laws: list[FollowerLaw]
    nominal: NominalModel | None = None
    auto_gains: AutoGains | None = None
    checks: tuple = ()


def assemble_team(scenario: Scenario) -> Team:
    """Load, place, group and check the team of a scenario: the law-independent part.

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
    envelope = _envelope(scenario, offsets)
    groups, input_offsets = _groups(scenario, counts, offsets, envelope)
    leader = scenario.leader.exosystem()
    team = Team(
        scenario,
        robots,
        plant,
        placements,
        offsets,
        groups,
        envelope,
        input_offsets,
        leader,
        scenario.graph(),
    )
    _check_feasible(team)
    return team


def _groups(scenario: Scenario, counts: list[int], offsets: np.ndarray, envelope):
    """``(groups, input_offsets)``: followers by joint count; a group's input blocks are
    contiguous in an input row."""
    groups = []
    input_offsets = [0] * len(counts)
    start = 0
    for p, members in group_by_joint_count(counts).items():
        joints = np.stack([np.arange(offsets[i], offsets[i + 1]) for i in members])
        F = np.stack([scenario.output_map(int(i)) for i in members])
        groups.append(_Group(members, joints, F, envelope.take(joints), input_start=start))
        for k, i in enumerate(members):
            input_offsets[int(i)] = start + k * INPUT_ROWS * p
        start += len(members) * INPUT_ROWS * p
    return groups, input_offsets


def assemble(scenario: Scenario, team: Team | None = None) -> ClosedLoop:
    """Assemble and check the closed loop of a scenario without running it.

    Args:
        scenario: The experiment, with ``controller.law`` and ``observer.compensate``
            chosen (see :meth:`Scenario.with_run`).
        team: The team of ``scenario`` (:func:`assemble_team`), to reuse it across
            runs that differ only in the law or the compensation; default built here.

    Raises:
        ToolkitError: for any inconsistency (missing model, infeasible envelope, ...).
        ValueError: ``team`` was built from a scenario with another team.
    """
    if team is None:
        team = assemble_team(scenario)
    elif not team.fits(scenario):
        raise ValueError(
            "assemble: `team` was built from a scenario with another team; "
            "call assemble_team(scenario)"
        )
    observer = make_observer(scenario, team.graph, team.leader)
    auto = None
    if scenario.controller.is_auto(scenario.controller.law):
        auto = team.auto_gains(scenario.controller.law, scenario)
    law, follower_laws = controllers.follower_laws(
        scenario, team.robots, None if auto is None else auto.values
    )
    nominal = None
    if law.needs_nominal:
        nominal = controllers.nominal_model(scenario, team.robots, team.placements)
    loop = ClosedLoop(team, scenario, observer, law, follower_laws, nominal, auto)
    loop.checks = prerun_checks(loop)
    return loop


def _envelope(scenario: Scenario, offsets: np.ndarray) -> ErrorEnvelope | OutputBounds:
    """The ``[constraint]`` curves, broadcast to every joint."""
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
                per_joint(spec.offset, offsets, where + ".offset"),
                per_joint(spec.amplitude, offsets, where + ".amplitude"),
                per_joint(spec.rate, offsets, where + ".rate"),
            )
        )
    return ErrorEnvelope(*curves) if c.kind == "envelope" else OutputBounds(*curves)


def _reference_flat(team: Team, est: np.ndarray) -> np.ndarray:
    """``F_i eta_i^(k)`` for k = 0, 1, 2 as flat joint vectors. Shape (3, nv)."""
    out = np.empty((3, team.plant.nv))
    for g in team.groups:
        out[:, g.joints] = np.einsum("gpm,gkm->kgp", g.F, est[g.members, :3])
    return out


def _check_feasible(team: Team) -> None:
    """Refuse an envelope the team's initial state or the leader's path leaves."""
    sc = team.scenario
    q0 = np.concatenate([f.q0 for f in sc.followers])
    eta0 = np.array(sc.observer.eta0, dtype=float)
    q_r0 = _reference_flat(team, np.repeat(eta0[:, None, :], LEVELS, axis=1))
    names = team.joint_labels
    if isinstance(team.envelope, ErrorEnvelope):
        team.envelope.check_feasible(sc.sim.horizon, q0 - q_r0[0], names)
    else:
        leader = team.leader
        times = np.linspace(0.0, sc.sim.horizon, 201)
        v = leader.state(times)
        q_ref = np.concatenate([v @ sc.output_map(i).T for i in range(len(sc.followers))], axis=1)
        team.envelope.check_feasible(times, q_ref, q0, q_r0[0], names)


__all__ = [
    "DEFAULT_SPACING",
    "ClosedLoop",
    "Team",
    "assemble",
    "assemble_team",
    "default_placements",
    "group_by_joint_count",
    "load_follower",
]
