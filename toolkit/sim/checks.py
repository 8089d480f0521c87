"""Checks before the run: what would make a run fault, said before it starts.

Each finding names the follower, the joint and the number, with the mend:

- ``step``: the step/gain rule, ``h max_q λmax(M(q)⁻¹ diag(K2 + ι/δ)) < 2.8``
  (the per-joint form of ``(K2 + ι/δ)·step/λmin(M) < 2.8``, docs/robots.md);
- ``gravity``: the gravity load against the effort limit, at q0 and along the
  leader's path (a posture the actuators cannot hold saturates the torque);
- ``envelope``: a leader whose motion the actuators cannot follow (the torque
  ``rnea(q_r, q_r', q_r'')`` along its path beyond the effort: Z1 leaves the
  envelope), and an envelope so narrow that its barrier stiffness ``1/k²`` is
  beyond the step on a light joint (``h sqrt(λmax(M⁻¹/k²)) < 2``).

A finding past its limit is a warning (``elteam run`` prints it on stderr); one
close to it is kept too. All of them go into the record's metadata
(``meta.extra["checks"]``), and a fault's message names the likely cause when a
finding on its follower was close (:func:`likely_cause`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from toolkit.control.constraint import ErrorEnvelope
from toolkit.plant.team import TeamPlant
from toolkit.sim import tuning

STEP_LIMIT = 2.8
"""RK4's bound on ``h λ`` along the negative real axis (about 2.785)."""
STEP_NEAR = 2.0
"""A step figure from here on is close to the bound."""
HOLD_LIMIT = 0.8
"""Share of a joint's effort gravity may take before the torque has no room left."""
HOLD_NEAR = 0.6
"""A share from here on is close."""
LEADER_LIMIT = 1.0
"""Share of the effort the leader's motion may need (rnea along its path)."""
LEADER_NEAR = 0.8
"""A share from here on is close."""
BARRIER_LIMIT = 2.0
"""Bound on ``h sqrt(λmax(M⁻¹ X))``, the barrier's stiffness at the final envelope."""
BARRIER_NEAR = 1.4
"""A figure from here on is close."""


@dataclass(frozen=True)
class Finding:
    """One check's result on one follower.

    Attributes:
        kind: ``"step"``, ``"gravity"`` or ``"envelope"``.
        follower: Follower name.
        joint: Joint name.
        joint_index: Joint index within the follower (0-based).
        value: The figure checked.
        limit: Its limit.
        warn: Past the limit (a warning), else only close to it.
        message: Who, what, the number and the mend.
        cause: What a fault's message says of it.
    """

    kind: str
    follower: str
    joint: str
    joint_index: int
    value: float
    limit: float
    warn: bool
    message: str
    cause: str

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (the record's ``meta.extra["checks"]`` entries)."""
        return asdict(self)


def _worst_joint(masses: np.ndarray, gain: np.ndarray, memo=None, key=None) -> tuple[float, int]:
    """``(max_q λmax(M⁻¹ diag(gain)), joint with the largest share of that mode)``;
    ``memo[key]`` when known (followers of one model and one gain share it)."""
    if memo is not None:
        full = (key, tuple(np.asarray(gain, float)))
        if full not in memo:
            memo[full] = _worst_joint(masses, gain)
        return memo[full]
    w, x = tuning.top_modes(masses, gain)
    k = int(np.argmax(w))
    return float(w[k]), int(np.argmax(np.asarray(gain, float) * x[k] ** 2))


def _past(value: float, limit: float) -> str:
    return "past" if value >= limit else "close to"


def step_findings(loop: Any, figures) -> list[Finding]:
    """The step/gain rule of each follower under the run's law and gains."""
    out = []
    memo: dict = {}
    h, law = loop.scenario.sim.step, loop.law.name
    for i, fl in enumerate(loop.follower_laws):
        fig, masses = figures[i]
        robot = loop.team.robots[i]
        names = {f.name for f in dataclasses.fields(fl.gains)}
        if "K2" not in names and "kff" not in names:
            if "kd" not in names:
                continue
            kd = np.broadcast_to(np.asarray(getattr(fl.gains, "kd", 0.0), float), (robot.nv,))
            value, j = h * float(kd.max()), int(np.argmax(kd))
            what = f"h·kd = {value:.2f}"
        else:
            K = tuning.total_velocity_gain(fl.gains, robot.nv)
            if not np.any(K > 0):
                continue
            worst, j = _worst_joint(masses, K, memo, tuning.robot_key(robot))
            value = h * worst
            what = f"h·λmax(M⁻¹(K2 + ι/δ)) = {value:.2f} (λmin(M) = {fig.lambda_min:.3g} kg·m²)"
        if value < STEP_NEAR:
            continue
        scale = STEP_NEAR / value
        name = robot.joint_names[j]
        out.append(
            Finding(
                "step",
                fig.name,
                name,
                j,
                value,
                STEP_LIMIT,
                value >= STEP_LIMIT,
                f"{fig.name} joint {name!r}: {what}, {_past(value, STEP_LIMIT)} RK4's bound "
                f"{STEP_LIMIT}; lower its gains about {scale:.2g}×, or the step to "
                f'{h * scale:.2g} s, or set gains.{law} = "auto"',
                f"the step is too large for the gains ({what} against {STEP_LIMIT})",
            )
        )
    return out


def gravity_findings(team: Any, figures) -> list[Finding]:
    """Gravity against effort at q0 and along the leader's path, per follower and joint."""
    out = []
    sc = team.scenario
    for i, (fig, _) in enumerate(figures):
        robot = team.robots[i]
        plant = TeamPlant([robot], [team.placements[i]], gravity=sc.sim.gravity)
        effort = np.asarray(fig.effort)
        at_q0 = np.abs(plant.gravity_vector(np.asarray(sc.followers[i].q0, float))) / effort
        along = np.asarray(fig.gravity) / effort
        for j in range(robot.nv):
            value = float(max(at_q0[j], along[j]))
            if value < HOLD_NEAR:
                continue
            where = "at q0" if at_q0[j] >= along[j] else "along the leader's path"
            name = robot.joint_names[j]
            torque = value * effort[j]
            out.append(
                Finding(
                    "gravity",
                    fig.name,
                    name,
                    j,
                    value,
                    HOLD_LIMIT,
                    value >= HOLD_LIMIT,
                    f"{fig.name} joint {name!r}: gravity needs {torque:.3g} N·m {where}, "
                    f"{value:.0%} of its effort limit {effort[j]:g} N·m: the torque will saturate; "
                    "move q0 and the leader's nominal posture where gravity loads it less "
                    "(`elteam new` picks such a posture), or lock the joint",
                    f"saturated torque (gravity needs {value:.0%} of the effort of joint "
                    f"{name!r} {where})",
                )
            )
    return out


def leader_findings(team: Any) -> list[Finding]:
    """The torque the leader's motion needs (inverse dynamics along its path) vs effort."""
    out = []
    sc = team.scenario
    times, v = team.leader_samples(tuning.PATH_POINTS)
    S = np.asarray(team.leader.S, float)
    for i, robot in enumerate(team.robots):
        F = sc.output_map(i)
        plant = TeamPlant(
            [robot], [team.placements[i]], gravity=sc.sim.gravity, disturbance=sc.sim.disturbance
        )
        q, qd, qdd = v @ F.T, v @ (F @ S).T, v @ (F @ S @ S).T
        tau = np.stack([np.abs(plant.inverse_dynamics(*x)) for x in zip(q, qd, qdd, strict=True)])
        effort = np.asarray(robot.limits.effort, float)
        share = tau.max(axis=0) / effort
        for j in np.flatnonzero(share >= LEADER_NEAR):
            name, value = robot.joint_names[j], float(share[j])
            k = int(np.argmax(tau[:, j]))
            out.append(
                Finding(
                    "envelope",
                    sc.followers[i].name,
                    name,
                    int(j),
                    value,
                    LEADER_LIMIT,
                    value >= LEADER_LIMIT,
                    f"{sc.followers[i].name} joint {name!r}: following the leader needs "
                    f"{tau[k, j]:.3g} N·m at t = {times[k]:.3g} s, {value:.0%} of its effort "
                    f"{effort[j]:g} N·m: Z1 cannot stay in its envelope; slow the leader "
                    "(omega) or lower its amplitude, or move its posture",
                    f"saturated torque (the leader's motion needs {value:.0%} of the effort "
                    f"of joint {name!r})",
                )
            )
    return out


def barrier_findings(loop: Any, figures) -> list[Finding]:
    """The barrier's stiffness at the final envelope against the step (barrier laws)."""
    if not loop.law.barrier or not isinstance(loop.team.envelope, ErrorEnvelope):
        return []
    out = []
    memo: dict = {}
    h = loop.scenario.sim.step
    for i, (fig, masses) in enumerate(figures):
        x = 1.0 / np.square(fig.half_width)
        worst, j = _worst_joint(masses, x, memo, tuning.robot_key(loop.team.robots[i]))
        value = h * float(np.sqrt(worst))
        if value < BARRIER_NEAR:
            continue
        name = loop.team.robots[i].joint_names[j]
        wider = fig.half_width[j] * value / BARRIER_NEAR
        out.append(
            Finding(
                "envelope",
                fig.name,
                name,
                j,
                value,
                BARRIER_LIMIT,
                value >= BARRIER_LIMIT,
                f"{fig.name} joint {name!r}: the envelope's final half-width "
                f"{fig.half_width[j]:g} rad gives the barrier a stiffness 1/k² that the step "
                f"resolves with h·ω = {value:.2f} (bound {BARRIER_LIMIT}); widen the envelope's "
                f"offset to {wider:.2g} rad or lower the step",
                f"the step is too large for the envelope's barrier (h·ω = {value:.2f})",
            )
        )
    return out


def prerun_checks(loop: Any) -> tuple[Finding, ...]:
    """Every check of an assembled closed loop (warnings first)."""
    team = loop.team
    figures = team.model_figures()
    found = (
        step_findings(loop, figures)
        + gravity_findings(team, figures)
        + leader_findings(team)
        + barrier_findings(loop, figures)
    )
    return tuple(sorted(found, key=lambda f: not f.warn))


def likely_cause(findings, follower: str, joint: int | None = None) -> str:
    """What a fault of ``follower`` (at ``joint``) most likely comes from, or ``""``.

    A finding on the same joint comes first, then any finding on the follower.
    """
    mine = [f for f in findings if f.follower == follower]
    mine.sort(key=lambda f: (f.joint_index != joint, not f.warn, -f.value / f.limit))
    return mine[0].cause if mine else ""


__all__ = [
    "BARRIER_LIMIT",
    "HOLD_LIMIT",
    "LEADER_LIMIT",
    "STEP_LIMIT",
    "Finding",
    "barrier_findings",
    "gravity_findings",
    "leader_findings",
    "likely_cause",
    "prerun_checks",
    "step_findings",
]
