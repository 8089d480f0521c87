"""Gains from the model: ``gains.<law> = "auto"``, a design step before the run.

The design reads what the plant may tell a tuner before simulating, per follower:
the mass matrix M(q) sampled over the joint ranges (λmin, λmax and each joint's
smallest diagonal inertia ``m_j``), ``g(q)`` over the leader's range, the effort
limits, the step and the envelope. It runs on the plant side while the closed
loop is assembled; the law only ever gets the numbers (the controller stays
blind to the model at run time).

The rules, per follower and joint ``j`` (``h`` the step, ``k_j`` the final
half-width of the envelope, ``X_j = 1/k_j²`` the barrier stiffness at Z1 = 0):

- velocity gain ``K_j = ω_j m_j`` with ``ω_j = max(OMEGA, 1.5 sqrt(X_j / m_j))``
  (the barrier stiffness damped), raised so that ``20 K_j + X_j`` holds the gravity
  load ``max|g_j|`` at HOLD_ERROR, capped by the effort (``20 K_j min(k_j, 0.1) <=
  effort``),
  then lowered (the joints of the worst mode) until
  ``h max_q λmax(M(q)⁻¹ diag(K)) <= BUDGET``: the documented rule
  ``(K2 + ι/δ) h / λmin(M) < 2.8`` in its per-joint form, with margin;
- Algorithm 2 and ``sign`` split ``K``: ``K2 = 2/3 K`` and ``ι/δ = 1/3 K`` with
  ``ι_j`` the gravity and disturbance it must cover;
- ``k1_j = min(20, K2_j / (3 m_j))``; ``alpha_j`` makes the network learn at
  about ``LEARN_RATE`` (``alpha_j mean φᵀφ = LEARN_RATE K2_j`` along the leader); ``mu = 0.01``;
- ``pd``: ``kd = K``, ``kp = max(K²/(4 m), g_max / 0.01)`` within the step's
  bound, ``kff = m``; ``computed_torque``: ``kp = ω²``, ``kd = 2ω``,
  ``ω = max(10, 3 × envelope rate)`` within ``0.1 / h``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.control.constraint import ErrorEnvelope
from toolkit.control.laws import LawGains, get_law
from toolkit.control.rbf import RBFNetwork
from toolkit.plant.robot import Robot
from toolkit.plant.team import TeamPlant

BUDGET = 1.5
"""Target of ``h max_q λmax(M⁻¹ K)`` (RK4's bound on the real axis is about 2.8)."""
OMEGA = 60.0
"""Nominal velocity-loop rate ``K_j / m_j`` [1/s]."""
EFFORT_ERROR = 0.1
"""Position error [rad] at which ``K2 k1`` alone may reach the effort limit (or the
envelope's final half-width, when narrower)."""
LOOP_RATIO = 3.0
"""How much faster the velocity loop ``K2/m`` is than the position loop ``k1``."""
HOLD_ERROR = 0.02
"""Error [rad] at which the proportional terms alone (``K2 k1 + X``) hold the gravity load."""
LEARN_RATE = 10.0
"""Rate at which the network's weights take up the gravity load [1/s]."""
SAMPLES = 64
"""Configurations sampled over the joint ranges, besides the leader's path."""
PATH_POINTS = 41
"""Points of the leader's path over the horizon where g(q) is read."""
UNBOUNDED = math.pi
"""Where a joint without finite limits is sampled."""
AUTO_LAWS = ("algorithm1", "algorithm2", "sign", "no_barrier", "pd", "computed_torque")
"""The laws ``"auto"`` has a design for."""


@dataclass(frozen=True)
class ModelFigures:
    """What the design reads of one follower's model (each per joint unless said).

    Attributes:
        name: Follower name.
        lambda_min: Smallest λmin(M(q)) over the samples [kg·m²].
        lambda_max: Largest λmax(M(q)) over the samples [kg·m²].
        inertia: Each joint's smallest diagonal inertia ``M_jj`` [kg·m²].
        gravity: Each joint's largest ``|g_j(q)|`` along the leader's path [N·m].
        effort: Effort limits [N·m].
        half_width: Final envelope half-width ``min(ka, kb)`` as t grows [rad].
        rate: Largest envelope decay rate [1/s].
    """

    name: str
    lambda_min: float
    lambda_max: float
    inertia: tuple[float, ...]
    gravity: tuple[float, ...]
    effort: tuple[float, ...]
    half_width: tuple[float, ...]
    rate: float

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in vars(self).items()}


@dataclass(frozen=True)
class AutoGains:
    """The gains ``"auto"`` derived for one law, per follower, and why.

    Attributes:
        law: Law name.
        step: Integration step the design assumed [s].
        values: Per follower, ``{gain: number or per-joint tuple}`` (auto fields only).
        figures: Per follower, the model figures the design read.
        stability: Per follower, the achieved ``h max_q λmax(M⁻¹ (K2 + ι/δ))``.
        hand_set: Fields set by hand (kept as set, not derived).
    """

    law: str
    step: float
    values: tuple[dict[str, Any], ...]
    figures: tuple[ModelFigures, ...]
    stability: tuple[float, ...]
    hand_set: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (the record's ``meta.extra["auto_gains"]`` entry)."""
        return {
            "law": self.law,
            "step": self.step,
            "hand_set": list(self.hand_set),
            "followers": [
                {
                    "name": f.name,
                    "gains": {k: _plain(v) for k, v in vals.items()},
                    "stability": s,
                    "figures": f.to_dict(),
                }
                for vals, f, s in zip(self.values, self.figures, self.stability, strict=True)
            ],
        }

    def summary(self) -> str:
        """The note ``elteam run`` prints: one line per group of followers that got
        the same gains (to the digits shown)."""
        groups: dict[str, list[str]] = {}
        for vals, f, s in zip(self.values, self.figures, self.stability, strict=True):
            shown = ", ".join(f"{k} = {_short(v)}" for k, v in vals.items())
            line = f"{shown}  [λmin(M) = {f.lambda_min:.3g} kg·m², h·λmax(M⁻¹K) = {s:.2f} < 2.8]"
            groups.setdefault(line, []).append(f.name)
        lines = [f"auto gains of {self.law} (step {self.step:g} s):"]
        lines += [f"  {', '.join(names)}: {line}" for line, names in groups.items()]
        return "\n".join(lines)


def _plain(v: Any) -> Any:
    return [float(x) for x in v] if isinstance(v, tuple) else float(v)


def _short(v: Any) -> str:
    if isinstance(v, tuple):
        return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"
    return f"{v:.3g}"


def sample_configurations(robot: Robot, n: int, seed: int = 0) -> np.ndarray:
    """``n`` configurations uniform in the joint limits (unbounded ones within ±π).
    Shape (n, nv)."""
    lo = np.clip(np.asarray(robot.limits.lower, float), -UNBOUNDED, UNBOUNDED)
    hi = np.clip(np.asarray(robot.limits.upper, float), -UNBOUNDED, UNBOUNDED)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, robot.nv))


def robot_key(robot: Robot) -> tuple:
    """Followers with equal keys have the same mass matrix M(q) (same description,
    kept joints, limits and armature): their samples are drawn once."""
    lim = robot.limits
    return (
        hash(robot.urdf_text),
        robot.joint_names,
        tuple(np.asarray(lim.lower, float)),
        tuple(np.asarray(lim.upper, float)),
        tuple(np.asarray(robot.model.armature, float)),
    )


def mass_samples(robot: Robot, extra: np.ndarray | None = None) -> np.ndarray:
    """M(q) at :data:`SAMPLES` configurations uniform in the joint limits (and at
    ``extra`` ones). Shape (S, nv, nv)."""
    plant = TeamPlant([robot])
    Q = sample_configurations(robot, SAMPLES)
    if extra is not None:
        Q = np.vstack([Q, extra])
    return np.stack([plant.mass_matrix(q) for q in Q])


def model_figures(
    robot: Robot,
    leader_path: np.ndarray,
    *,
    name: str,
    placement: np.ndarray | None = None,
    gravity: float = 9.81,
    half_width: np.ndarray | float = 0.1,
    rate: float = 0.0,
    masses: np.ndarray | None = None,
) -> tuple[ModelFigures, np.ndarray]:
    """The model figures of one follower and its sampled mass matrices.

    Args:
        robot: The follower's model.
        leader_path: The leader's joint path for this follower. Shape (T, nv).
        name: Follower name.
        placement: Base placement (4, 4); gravity acts in the world frame.
        gravity: Gravity [m/s²].
        half_width: Final envelope half-width per joint [rad].
        rate: Largest envelope decay rate [1/s].
        masses: :func:`mass_samples` of the robot, when already drawn.

    Returns:
        ``(figures, masses)``: masses of shape (S, nv, nv) over the samples.
    """
    plant = TeamPlant([robot], None if placement is None else [placement], gravity=gravity)
    path = np.asarray(leader_path, float)
    if masses is None:
        masses = mass_samples(robot, path[:: max(1, len(path) // 8)])
    eig = np.linalg.eigvalsh(masses)
    g = np.stack([np.abs(plant.gravity_vector(q)) for q in path])
    width = np.broadcast_to(np.asarray(half_width, float), (robot.nv,))
    figures = ModelFigures(
        name,
        float(eig[:, 0].min()),
        float(eig[:, -1].max()),
        tuple(float(x) for x in np.diagonal(masses, axis1=1, axis2=2).min(axis=0)),
        tuple(float(x) for x in g.max(axis=0)),
        tuple(float(x) for x in robot.limits.effort),
        tuple(float(x) for x in width),
        float(rate),
    )
    return figures, masses


def top_modes(masses: np.ndarray, gain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample, the largest ``λ`` of ``diag(gain) x = λ M x`` and its mode ``x``.

    Batched over the samples as ``A = K^½ M⁻¹ K^½`` (same eigenvalues). Shapes (S,),
    (S, nv); ``gain_j x_j²`` is joint j's share of the mode.
    """
    root = np.sqrt(np.asarray(gain, float))
    inv = np.linalg.inv(masses)
    A = root[None, :, None] * inv * root[None, None, :]
    w, u = np.linalg.eigh(0.5 * (A + np.swapaxes(A, 1, 2)))
    x = np.einsum("sij,sj->si", inv, root[None, :] * u[:, :, -1])
    return w[:, -1], x


def stiffness_ratio(masses: np.ndarray, gain: np.ndarray, step: float) -> float:
    """``h max_q λmax(M(q)⁻¹ diag(gain))`` over the sampled masses: the per-joint form
    of the documented rule ``(K2 + ι/δ) h / λmin(M) < 2.8``."""
    return step * float(top_modes(masses, gain)[0].max())


def velocity_gain(fig: ModelFigures, masses: np.ndarray, step: float, k1: float) -> np.ndarray:
    """The total velocity gain ``K_j`` (``K2 + ι/δ``) of each joint [N·m·s/rad]."""
    m = np.asarray(fig.inertia)
    x = 1.0 / np.square(fig.half_width)
    K = np.maximum(OMEGA, 1.5 * np.sqrt(x / m)) * m
    K = np.maximum(K, (np.asarray(fig.gravity) / HOLD_ERROR - x) / k1)
    K = np.minimum(K, np.asarray(fig.effort) / (k1 * np.minimum(fig.half_width, EFFORT_ERROR)))
    return fit_budget(masses, K, step, BUDGET)


def fit_budget(masses: np.ndarray, gain: np.ndarray, step: float, budget: float = BUDGET):
    """``gain`` lowered until ``h max_q λmax(M⁻¹ diag(gain)) <= budget``: each round
    lowers the joints of the worst mode, in proportion to their share of it, so a
    light wrist does not drag the shoulder's gain down with it."""
    K = np.asarray(gain, float).copy()
    for _ in range(60):
        w, x = top_modes(masses, K)
        k = int(np.argmax(w))
        ratio, vec = step * float(w[k]), x[k]
        if ratio <= budget * 1.001:
            break
        share = K * vec * vec
        share = share / share.max()
        K *= (budget / ratio) ** share
    return K


def network_energy(robot: Robot, z: np.ndarray, network: Any) -> float:
    """The mean of ``φ(z)ᵀφ(z)`` of the follower's RBF network over the inputs ``z``
    (shape (T, 4 nv): the leader's path ``[q_r, q_r', q_r', q_r'']``, what the network
    sees once Z1 is small)."""
    lim = robot.limits
    if getattr(network, "centers", "paper") == "scaled":
        rbf = RBFNetwork.scaled(lim.lower, lim.upper, lim.velocity, nodes=network.nodes)
    else:
        rbf = RBFNetwork.paper(robot.nv, nodes=network.nodes, width=network.width)
    phi = rbf(np.atleast_2d(np.asarray(z, float)))
    return max(float(np.mean(np.sum(phi * phi, axis=-1))), 1e-6)


def leader_inputs(team: Any, i: int) -> np.ndarray:
    """The network inputs along follower ``i``'s leader path: ``[q_r, q_r', q_r', q_r'']``
    at :data:`PATH_POINTS` times. Shape (T, 4 nv)."""
    _, v = team.leader_samples(PATH_POINTS)
    F = team.scenario.output_map(i)
    S = np.asarray(team.leader.S, float)
    q, qd, qdd = v @ F.T, v @ (F @ S).T, v @ (F @ S @ S).T
    return np.hstack([q, qd, qd, qdd])


def design(
    law: str,
    fig: ModelFigures,
    masses: np.ndarray,
    step: float,
    energy: float,
    disturbance: float = 0.05,
) -> dict[str, Any]:
    """Every gain of ``law`` for one follower (per-joint tuples), from its figures."""
    m = np.asarray(fig.inertia)
    g = np.asarray(fig.gravity)
    effort = np.asarray(fig.effort)
    if law == "computed_torque":
        w = min(max(10.0, 3.0 * fig.rate), 0.1 / step)
        return {"kp": w * w, "kd": 2.0 * w}
    K = velocity_gain(fig, masses, step, 20.0)
    if law == "pd":
        kp = np.maximum(K * K / (4.0 * m), g / 0.01)
        kp = np.minimum(kp, 0.25 * m / step**2)
        return {"kp": _tuple(kp), "kd": _tuple(K), "kff": _tuple(m)}
    robust = law in ("algorithm2", "sign")
    K2 = K * (2.0 / 3.0) if robust else K
    k1 = np.minimum(20.0, K2 / m / LOOP_RATIO)
    alpha = LEARN_RATE * K2 / energy
    out: dict[str, Any] = {"k1": _tuple(k1), "K2": _tuple(K2), "alpha": _tuple(alpha)}
    if law != "algorithm2":
        out["mu"] = 0.01
    if law != "no_barrier":
        out["beta"] = 1.0
    if robust:
        iota = np.maximum(0.02 * effort, (disturbance + 0.05) * g)
        iota = np.minimum(iota, 0.2 * effort)
        out["iota"] = _tuple(iota)
        if law == "algorithm2":
            out["delta"] = _tuple(np.maximum(iota / (K / 3.0), 1e-3))
    return out


def _tuple(x: np.ndarray) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(x, float))


def total_velocity_gain(gains: LawGains, p: int) -> np.ndarray:
    """``K2 + ι/δ`` per joint (``kd`` for ``pd``; 0 for a law with neither)."""
    row = {
        f.name: np.broadcast_to(np.asarray(getattr(gains, f.name), float), (p,))
        for f in dataclasses.fields(gains)
    }
    if "K2" in row:
        total = row["K2"].copy()
        if "iota" in row and "delta" in row:
            total = total + row["iota"] / row["delta"]
        return total
    if "kd" in row and "kff" in row:
        return row["kd"].copy()
    return np.zeros(p)


def team_figures(team: Any) -> list[tuple[ModelFigures, np.ndarray]]:
    """Each follower's model figures and sampled masses, from an assembled team."""
    sc = team.scenario
    _, v = team.leader_samples(PATH_POINTS)
    env = team.envelope
    out = []
    drawn: dict[tuple, np.ndarray] = {}
    for i, (spec, robot) in enumerate(zip(sc.followers, team.robots, strict=True)):
        lo, hi = int(team.offsets[i]), int(team.offsets[i + 1])
        path = v @ sc.output_map(i).T
        if isinstance(env, ErrorEnvelope):
            width = np.minimum(env.ka.offset[lo:hi], env.kb.offset[lo:hi])
            width = np.where(width > 0, width, env.ka.offset[lo:hi] + env.ka.amplitude[lo:hi])
            rate = float(max(env.ka.rate[lo:hi].max(), env.kb.rate[lo:hi].max()))
        else:
            width, rate = np.full(robot.nv, 0.1), 0.0
        out.append(
            model_figures(
                robot,
                path,
                name=spec.name,
                placement=team.placements[i],
                gravity=sc.sim.gravity,
                half_width=width,
                rate=rate,
                masses=drawn.get(robot_key(robot)),
            )
        )
        drawn.setdefault(robot_key(robot), out[-1][1])
    return out


def auto_gains(
    scenario_or_team: Any,
    law: str,
    hand_set: Sequence[str] | None = None,
    figures=None,
    scenario: Any = None,
) -> AutoGains:
    """The gains ``"auto"`` gives ``law`` for each follower of a scenario or team.

    Args:
        scenario_or_team: A :class:`~toolkit.scenario.Scenario` (its team is
            assembled here) or an assembled :class:`~toolkit.sim.assemble.Team`.
        law: A built-in law (:data:`AUTO_LAWS`).
        hand_set: Fields set by hand, kept (default: the scenario's, for ``law``).
        figures: :func:`team_figures` of the team, when already computed.
        scenario: The run's scenario when it differs from the team's in its
            controller (default the team's).

    Returns:
        The derived values per follower (without the hand-set fields), the model
        figures they come from and the stability figure each reaches.

    Raises:
        ControllerError: for a law with no design (a plug-in's law).
    """
    from toolkit.errors import ControllerError
    from toolkit.sim.assemble import Team, assemble_team

    team = (
        scenario_or_team if isinstance(scenario_or_team, Team) else assemble_team(scenario_or_team)
    )
    if law not in AUTO_LAWS:
        raise ControllerError(
            f'gains.{law} = "auto": no design for this law; auto covers {list(AUTO_LAWS)}'
        )
    get_law(law)
    sc = team.scenario if scenario is None else scenario
    hand = tuple(sc.controller.hand_set(law) if hand_set is None else hand_set)
    figures = team_figures(team) if figures is None else figures
    values, stability = [], []
    for i, (fig, masses) in enumerate(figures):
        robot = team.robots[i]
        energy = network_energy(robot, leader_inputs(team, i), sc.controller.network)
        derived = design(law, fig, masses, sc.sim.step, energy, sc.sim.disturbance)
        own = sc.followers[i].gain_overrides(law)
        kept = {k: v for k, v in derived.items() if k not in hand and k not in own}
        base = sc.controller.gains_for(law)
        full = dataclasses.replace(base, **kept, **own)
        values.append(kept)
        stability.append(stiffness_ratio(masses, total_velocity_gain(full, robot.nv), sc.sim.step))
    return AutoGains(
        law, sc.sim.step, tuple(values), tuple(f for f, _ in figures), tuple(stability), hand
    )


__all__ = [
    "AUTO_LAWS",
    "BUDGET",
    "AutoGains",
    "ModelFigures",
    "auto_gains",
    "design",
    "fit_budget",
    "leader_inputs",
    "mass_samples",
    "model_figures",
    "network_energy",
    "robot_key",
    "sample_configurations",
    "stiffness_ratio",
    "team_figures",
    "top_modes",
    "total_velocity_gain",
    "velocity_gain",
]
