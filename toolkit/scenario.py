"""Scenario files: TOML -> frozen, validated dataclasses.

A scenario describes one experiment: the followers and their initial states,
the communication graph with per-edge delays, the leader exosystem, the output
constraints, the controller laws and gains, the observer options, and the time
grid. :func:`load_scenario` with no argument returns the embedded paper
scenario (``toolkit/scenarios/paper.toml``).

Numbers may be written as TOML numbers or as short arithmetic strings over
``pi`` (``"pi/5"``, ``"-2*pi/3"``), which are evaluated safely.
"""

from __future__ import annotations

import ast
import dataclasses
import math
import operator
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.channel import spec as channel_spec
from toolkit.channel.spec import ChannelSpec
from toolkit.control.graph import LEADER, CommunicationGraph, Edge
from toolkit.control.laws import Law, LawGains, available_laws, get_law
from toolkit.control.leader import Exosystem, posture_leader
from toolkit.control.switching import Switching
from toolkit.errors import ControllerError, GainError, ScenarioError, ToolkitError
from toolkit.limits import MAX_ROBOT_JOINTS, MAX_TEAM_JOINTS
from toolkit.sim.budget import check_memory
from toolkit.sim.sensors import SensorSpec, parse_rate, parse_sensor

MAX_STEPS = 50_000_000
"""Largest accepted number of integrator steps (horizon / step)."""
MAX_FOLLOWERS = 4096
"""Largest accepted team size."""
MAX_SCENARIO_BYTES = 16 * 2**20
"""Largest accepted scenario file [bytes] (4096 followers take well under 1 MB)."""
MAX_EDGES = 100_000
"""Largest accepted number of graph edges."""
MAX_LEADER_STATE = 129
"""Largest accepted leader state size m (a posture leader has 2 per distinct frequency + 1)."""
MAX_LIST = 1024
"""Longest per-joint list (curve entries, K2) accepted for one follower."""
MAX_WEIGHTS = 10_000_000
"""Largest accepted total number of RBF weights, nodes times joints over the team."""
CONSTRAINT_KEYS = {"envelope": ("ka", "kb"), "bounds": ("lower", "upper")}
"""TOML keys of the two curves of each constraint kind."""


@dataclass(frozen=True)
class FollowerSpec:
    """One follower.

    Attributes:
        name: Unique name, used in the graph.
        source: Where the model comes from: a URDF path (absolute, or relative to
            the scenario file), a robot name (built-in ``"follower_1"`` ..
            ``"follower_4"``, the Table-2 arms, then example-robot-data names such
            as ``"ur5"``, ``"panda"``), or URDF XML text.
        q0: Initial joint positions [rad]. Shape (p,).
        qd0: Initial joint velocities [rad/s]. Shape (p,).
        F: Output map ``q_leader,i = F_i v`` for this follower, or ``None`` for the
            leader's default ``F``. Shape (p, m).
        base: Base placement in the world, 4×4 homogeneous transform, or ``None``
            for the default grid.
        kind: ``"urdf"`` when ``source`` is a file path, ``"robot"`` for a name,
            ``"urdf_text"`` for URDF XML.
        joints: Movable joints to keep (the others are locked), or ``None`` for all.
        lock: ``(joint, value)`` pairs: joints locked at a value [rad] or [m].
        package_dirs: Package roots for ``package://`` meshes (relative to the
            scenario file; recorded for the replay).
        effort: Effort limit override [N·m]: one number, or one per kept joint.
        velocity: Velocity limit override [rad/s], idem.
        lower: Lower position limit override [rad], idem.
        upper: Upper position limit override [rad], idem.
        armature: Reflected rotor inertia added to each kept joint [kg·m²], idem.
        gains: Per law, this follower's own gain fields, e.g. a ``K2`` list of its
            own length: ``((law, ((field, value), ...)), ...)``.
        nominal: This follower's own ``[controller.nominal]`` fields:
            ``((field, value), ...)``.
    """

    name: str
    source: str
    q0: tuple[float, ...]
    qd0: tuple[float, ...]
    F: tuple[tuple[float, ...], ...] | None = None
    base: tuple[tuple[float, ...], ...] | None = None
    kind: str = "robot"
    joints: tuple[str, ...] | None = None
    lock: tuple[tuple[str, float], ...] = ()
    package_dirs: tuple[str, ...] = ()
    effort: float | tuple[float, ...] | None = None
    velocity: float | tuple[float, ...] | None = None
    lower: float | tuple[float, ...] | None = None
    upper: float | tuple[float, ...] | None = None
    armature: float | tuple[float, ...] | None = None
    gains: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()
    nominal: tuple[tuple[str, Any], ...] = ()

    def gain_overrides(self, law: str) -> dict[str, Any]:
        """This follower's own gains for ``law`` (on top of ``controller.gains``)."""
        return dict(dict(self.gains).get(law, ()))

    def robot_options(self) -> dict[str, Any]:
        """Keyword arguments of :func:`toolkit.plant.sources.resolve_robot` for this follower."""
        return {
            "joints": self.joints,
            "lock": dict(self.lock),
            "package_dirs": self.package_dirs,
            "effort": self.effort,
            "velocity": self.velocity,
            "lower": self.lower,
            "upper": self.upper,
            "armature": self.armature,
        }


FOLLOWER_KINDS = ("urdf", "robot", "urdf_text")
"""TOML keys that give a follower's model: a file, a name, or URDF text."""
LIMIT_OVERRIDES = ("effort", "velocity", "lower", "upper", "armature")
"""Per-follower limit (and armature) override fields."""


@dataclass(frozen=True)
class PostureSpec:
    """A leader moving every joint around a nominal posture (``[leader.posture]``).

    Joint k of follower i follows ``nominal_ik + amplitude_ik sin(omega_ik t + phase_ik)``
    (see :func:`toolkit.control.leader.posture_leader`). Values are as written
    (a number, one per follower, or one list per follower).

    Attributes:
        amplitude: [rad].
        omega: [rad/s], > 0.
        phase: [rad].
        margin: Clearance from the joint limits [rad], checked when the robots load.
        nominal: Nominal posture per follower [rad], or ``None`` for each q0.
    """

    amplitude: Any
    omega: Any
    phase: Any = 0.0
    margin: float = 0.1
    nominal: tuple[tuple[float, ...], ...] | None = None


@dataclass(frozen=True)
class LeaderSpec:
    """The exosystem ``v' = S v``, ``v(0) = v0`` and the default output map ``F``.

    Attributes:
        S: Shape (m, m).
        v0: Shape (m,).
        F: Shape (p, m).
        posture: The ``[leader.posture]`` table it was built from, or ``None``
            (then every follower has its own ``F`` and ``F`` is the first one's).
    """

    S: tuple[tuple[float, ...], ...]
    v0: tuple[float, ...]
    F: tuple[tuple[float, ...], ...]
    posture: PostureSpec | None = None

    def exosystem(self) -> Exosystem:
        """The validated exosystem (Assumption 3)."""
        return Exosystem(np.array(self.S), np.array(self.v0))


@dataclass(frozen=True)
class CurveSpec:
    """``offset + amplitude exp(-rate t)``; each entry is per follower (or scalar).

    Values may be scalars, one per follower, or one list per follower (per joint).
    """

    offset: Any
    amplitude: Any
    rate: Any


@dataclass(frozen=True)
class ConstraintSpec:
    """Output constraints.

    Attributes:
        kind: ``"envelope"`` (curves bound ``Z1``: ``-ka < Z1 < kb``) or ``"bounds"``
            (curves bound ``q``: ``lower < q < upper``, eq. 3).
        low: ``ka`` curve for an envelope, ``lower`` curve for bounds [rad].
        high: ``kb`` curve for an envelope, ``upper`` curve for bounds [rad].
    """

    kind: str
    low: CurveSpec
    high: CurveSpec


@dataclass(frozen=True)
class NetworkSpec:
    """RBF network options.

    Attributes:
        nodes: Number of nodes ``l``.
        width: Gaussian width ``sigma``, for ``centers = "paper"``.
        centers: ``"paper"`` (the paper's box) or ``"scaled"`` (from joint ranges).
    """

    nodes: int = 6
    width: float = 2.0
    centers: str = "paper"


@dataclass(frozen=True)
class NominalSpec:
    """The nominal model a model-based law gets (``[controller.nominal]``).

    It is built on the plant side, as a model of its own (never the plant's), from
    this description; by default each follower's own robot description.

    Attributes:
        robot: A robot name (built-in or example-robot-data) for the nominal model,
            or ``None`` for the follower's own description.
        urdf: A URDF file (relative to the scenario file) instead, or ``None``.
        printed: Use the paper's printed eq. (61) (Table-2 arms only; it has errata,
            see the README's "Notes on the paper").
        mass_scale: Factor on every link mass.
        inertia_scale: Factor on every link's rotational inertia about its centre of
            mass; ``None`` for ``mass_scale`` (a uniform change of density).
    """

    robot: str | None = None
    urdf: str | None = None
    printed: bool = False
    mass_scale: float = 1.0
    inertia_scale: float | None = None

    def describe(self) -> dict[str, Any]:
        """Plain-data form (the ``[controller.nominal]`` table)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


NOMINAL_KEYS = ("robot", "urdf", "printed", "mass_scale", "inertia_scale")
"""Fields of ``[controller.nominal]``."""


@dataclass(frozen=True)
class ControllerSpec:
    """Control laws and gains.

    Attributes:
        law: The law a single run uses (a registered name).
        laws: The laws ``elteam run`` runs in turn.
        gains: Gains per law name, for the laws the scenario gives gains for;
            the others take their defaults (:meth:`gains_for`).
        network: RBF network options.
        nominal: The nominal model of model-based laws.
        rate: Sampled-data control [Hz]: each follower samples and computes its
            torque at this rate and holds it (zero-order hold); ``None``: the law
            is evaluated at every RK4 stage (continuous time).
        sensor: Measurement errors the law sees (:mod:`toolkit.sim.sensors`).
    """

    law: str
    laws: tuple[str, ...]
    gains: Mapping[str, LawGains]
    network: NetworkSpec = NetworkSpec()
    nominal: NominalSpec = NominalSpec()
    rate: float | None = None
    sensor: SensorSpec = field(default_factory=SensorSpec)

    @property
    def sampled(self) -> bool:
        """Sampled-data control (a rate, or sensor errors, which sample every step)."""
        return self.rate is not None or self.sensor.active

    def gains_for(self, law: str) -> LawGains:
        """The scenario's gains of ``law``, or its defaults."""
        if law in self.gains:
            return self.gains[law]
        return get_law(law).gains()


@dataclass(frozen=True)
class ObserverSpec:
    """Observer options.

    Attributes:
        compensate: Advance each received packet before use (not in the paper).
        eta0: Initial estimates ``eta_i(0)``. Shape (n, m).
        advance: With ``compensate``, by what: ``"nominal"`` (``e^{S T}``, the
            edge's nominal delay ``T``) or ``"age"`` (``e^{S (t - t_s)}``, the
            packet's true age from its timestamp; see :mod:`toolkit.channel.packets`).
            Written ``compensate = "age"`` in a scenario.
    """

    compensate: bool = False
    eta0: tuple[tuple[float, ...], ...] = ()
    advance: str = "nominal"

    @property
    def mode(self) -> str:
        """``"none"``, ``"nominal"`` or ``"age"``: how packets are advanced."""
        return self.advance if self.compensate else "none"

    @property
    def compensate_value(self) -> bool | str:
        """``compensate`` as a scenario writes it: ``false``, ``true`` or ``"age"``."""
        return "age" if self.mode == "age" else self.compensate


@dataclass(frozen=True)
class SimSpec:
    """Time grid and plant options.

    Attributes:
        horizon: End time [s].
        step: Fixed RK4 step [s].
        record_every: Record one sample every this many steps (default: 100 Hz).
        gravity: Gravity magnitude [m/s²], along -z.
        disturbance: Fraction ``f`` of the paper's disturbance ``w = f (M q'' + C q' + g)``.
        max_saturation: A joint whose command stays beyond its effort limit longer
            than this is a fault [s]; ``None`` for no limit.
        on_fault: ``"stop"`` ends the run at its first fault. ``"continue"`` records
            saturation faults and runs on; faults after which the state is no longer
            valid (barrier reached, non-finite state, plant error) always stop.
    """

    horizon: float = 20.0
    step: float = 1e-3
    record_every: int = 10
    gravity: float = 9.8
    disturbance: float = 0.0
    max_saturation: float | None = None
    on_fault: str = "stop"

    @property
    def n_steps(self) -> int:
        """Number of integrator steps."""
        return round(self.horizon / self.step)


@dataclass(frozen=True)
class MetricsSpec:
    """Start times of the metric windows (``[metrics]`` table); ``None`` = the default.

    The defaults are fractions of the horizon (:data:`WINDOW_FRACTIONS`): for the
    paper's 20 s they give the paper's own 3 s, 5 s and 10 s.

    Attributes:
        transient: End of the transient [s]: ``max |Z1|``, ``max |Z2|`` and
            ``max |tau|`` are taken over ``t >= transient`` (default 15 % of the horizon).
        settled: Start of "tracking": the leader error and the torque total
            variation over ``t >= settled`` [s] (default 25 % of the horizon).
        steady: Start of the steady state [s]: RMS of Z1, the steady leader and
            observer errors (default the last half of the horizon).
    """

    transient: float | None = None
    settled: float | None = None
    steady: float | None = None

    def resolve(self, horizon: float) -> dict[str, float]:
        """Window starts [s] for a run of ``horizon`` [s], defaults filled in."""
        return {
            k: (getattr(self, k) if getattr(self, k) is not None else f * horizon)
            for k, f in WINDOW_FRACTIONS.items()
        }


WINDOW_FRACTIONS = {"transient": 0.15, "settled": 0.25, "steady": 0.5}
"""Default start of each metric window, as a fraction of the horizon."""


@dataclass(frozen=True)
class Scenario:
    """A validated experiment. Build with :func:`load_scenario` or :func:`parse_scenario`.

    Attributes:
        name: Short name, used for output files.
        followers: The team.
        edges: Graph edges with delays.
        leader: Exosystem and default output map.
        constraint: Output constraints.
        controller: Laws and gains.
        observer: Observer options.
        sim: Time grid and plant options.
        base_dir: Folder relative URDF paths are resolved against.
        metrics: Metric windows (``[metrics]``).
    """

    name: str
    followers: tuple[FollowerSpec, ...]
    edges: tuple[Edge, ...]
    leader: LeaderSpec
    constraint: ConstraintSpec
    controller: ControllerSpec
    observer: ObserverSpec
    sim: SimSpec
    base_dir: str = field(default=".", compare=False)
    metrics: MetricsSpec = MetricsSpec()
    channel: ChannelSpec = field(default_factory=ChannelSpec)
    switching: Switching | None = None

    @property
    def packet_mode(self) -> bool:
        """Whether the run takes timestamped packets (:mod:`toolkit.channel.packets`):
        any non-ideal edge, or age-based compensation."""
        return not self.channel.ideal or self.observer.mode == "age"

    def graph(self) -> CommunicationGraph:
        """The validated communication graph."""
        return CommunicationGraph([f.name for f in self.followers], self.edges)

    def output_map(self, i: int) -> np.ndarray:
        """``F_i`` of follower ``i``. Shape (p_i, m)."""
        F = self.followers[i].F
        return np.array(self.leader.F if F is None else F, dtype=float)

    def with_run(self, law: str | None = None, compensate: bool | str | None = None) -> Scenario:
        """A copy with another law or observer compensation (``False``, ``True`` or ``"age"``)."""
        ctrl, obs = self.controller, self.observer
        if law is not None:
            _law_named(law, "controller.law")
            ctrl = dataclasses.replace(ctrl, law=law)
        if compensate is not None:
            on, advance = _compensation(compensate, "compensate")
            obs = dataclasses.replace(obs, compensate=on, advance=advance)
        return dataclasses.replace(self, controller=ctrl, observer=obs)

    def _edge_dicts(self, edges) -> list[dict[str, Any]]:
        return [
            {"from": e.source, "to": e.target, **self.channel.of(e.source, e.target).to_dict()}
            for e in edges
        ]

    def _schedule_dict(self) -> dict[str, Any]:
        sw = self.switching
        if sw is None:
            return {}
        out: dict[str, Any] = {
            "schedule": [
                {"at": at, "edges": self._edge_dicts(es)}
                for at, es in zip(sw.times, sw.edge_sets, strict=True)
            ]
        }
        if sw.period is not None:
            out["schedule_period"] = sw.period
        return out

    def to_dict(self) -> dict[str, Any]:
        """Normalised plain-data form; :func:`parse_scenario` reads it back."""
        return {
            "name": self.name,
            "followers": [_follower_dict(f, self.leader.posture is None) for f in self.followers],
            "graph": {
                "edges": [
                    {
                        "from": e.source,
                        "to": e.target,
                        **self.channel.of(e.source, e.target).to_dict(),
                    }
                    for e in self.edges
                ],
                "seed": self.channel.seed,
                **self._schedule_dict(),
            },
            "leader": (
                {"posture": _posture_dict(self.leader.posture)}
                if self.leader.posture is not None
                else {
                    "S": [list(r) for r in self.leader.S],
                    "v0": list(self.leader.v0),
                    "F": [list(r) for r in self.leader.F],
                }
            ),
            "constraint": {
                "kind": self.constraint.kind,
                **dict(
                    zip(
                        CONSTRAINT_KEYS[self.constraint.kind],
                        (
                            dataclasses.asdict(self.constraint.low),
                            dataclasses.asdict(self.constraint.high),
                        ),
                        strict=True,
                    )
                ),
            },
            "controller": {
                "law": self.controller.law,
                "laws": list(self.controller.laws),
                "gains": {k: g.to_dict() for k, g in self.controller.gains.items()},
                "network": dataclasses.asdict(self.controller.network),
                "nominal": self.controller.nominal.describe(),
                **({"rate": self.controller.rate} if self.controller.rate is not None else {}),
                **(
                    {"sensor": self.controller.sensor.to_dict()}
                    if self.controller.sensor.active
                    else {}
                ),
            },
            "observer": {
                "compensate": self.observer.compensate_value,
                "eta0": [list(r) for r in self.observer.eta0],
            },
            "sim": dataclasses.asdict(self.sim),
            "metrics": {k: v for k, v in dataclasses.asdict(self.metrics).items() if v is not None},
        }


def _plain(x: Any) -> Any:
    if isinstance(x, tuple):
        return [_plain(v) for v in x]
    return x


def _follower_dict(f: FollowerSpec, with_F: bool) -> dict[str, Any]:
    out: dict[str, Any] = {"name": f.name, f.kind: f.source, "q0": list(f.q0), "qd0": list(f.qd0)}
    if f.F is not None and with_F:
        out["F"] = [list(r) for r in f.F]
    if f.base is not None:
        out["base"] = [list(r) for r in f.base]
    if f.joints is not None:
        out["joints"] = list(f.joints)
    if f.lock:
        out["lock"] = dict(f.lock)
    if f.package_dirs:
        out["package_dirs"] = list(f.package_dirs)
    for key in LIMIT_OVERRIDES:
        value = getattr(f, key)
        if value is not None:
            out[key] = _plain(value)
    if f.gains:
        out["gains"] = {law: {k: _plain(v) for k, v in kv} for law, kv in f.gains}
    if f.nominal:
        out["nominal"] = dict(f.nominal)
    return out


def _posture_dict(p: PostureSpec) -> dict[str, Any]:
    out = {"amplitude": p.amplitude, "omega": p.omega, "phase": p.phase, "margin": p.margin}
    if p.nominal is not None:
        out["nominal"] = [list(r) for r in p.nominal]
    return out


# ----------------------------------------------------------------------------- loading


def load_scenario(
    path: str | Path | None = None, trusted_dirs: Sequence[str | os.PathLike[str]] = ()
) -> Scenario:
    """Read and validate a scenario TOML file; ``None`` gives the paper scenario.

    Args:
        path: The TOML file.
        trusted_dirs: Folders outside the scenario's own folder that its
            ``package_dirs`` may name (e.g. from ``--package-dir``).

    Raises:
        ScenarioError: naming the offending field.
    """
    if path is None:
        text = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")
        return parse_scenario(tomllib.loads(text), base_dir=".")
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(str(path), "no such scenario file")
    size = path.stat().st_size
    if size > MAX_SCENARIO_BYTES:
        raise ScenarioError(
            str(path), f"{size} bytes, larger than a scenario file may be ({MAX_SCENARIO_BYTES})"
        )
    return parse_scenario(
        read_toml(path), base_dir=str(path.resolve().parent), trusted_dirs=trusted_dirs
    )


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file; any failure is one :class:`ScenarioError` naming the file.

    Besides syntax errors this covers what Python's parser raises on hostile
    input: a whole number of more than 4300 digits (``ValueError``) and nesting
    too deep for the recursive parser (``RecursionError``).
    """
    try:
        return tomllib.loads(path.read_text("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(str(path), f"not valid TOML: {exc}") from exc
    except RecursionError as exc:
        raise ScenarioError(str(path), "not valid TOML: nested too deeply") from exc
    except ValueError as exc:  # int("9" * 5000): beyond Python's integer string limit
        raise ScenarioError(str(path), f"not valid TOML: a number is too long ({exc})") from exc


def parse_scenario(
    data: Mapping[str, Any],
    base_dir: str = ".",
    trusted_dirs: Sequence[str | os.PathLike[str]] = (),
) -> Scenario:
    """Validate a scenario given as plain data (the parsed TOML).

    Args:
        data: The scenario.
        base_dir: Folder relative paths resolve against (the scenario file's).
        trusted_dirs: Folders outside ``base_dir`` that ``package_dirs`` may name.
            A replay embeds mesh files from the package roots into a page that
            may be shared, so a scenario (possibly a stranger's) may name only
            folders inside its own folder, or these.

    Raises:
        ScenarioError: naming the offending field; also for errors of the
            graph, leader, constraint and gains, re-raised with their field.
    """
    _known(
        data,
        "",
        {
            "name",
            "description",
            "followers",
            "graph",
            "leader",
            "constraint",
            "controller",
            "observer",
            "sim",
            "metrics",
            "package_dirs",
        },
    )
    name = _str(data.get("name", "scenario"), "name")
    sim = _parse_sim(_table(data, "sim", required=False))
    followers = _parse_followers(data.get("followers"), data.get("package_dirs", []))
    _check_package_dirs(data, followers, base_dir, trusted_dirs)
    edges, channel, entries, period = _parse_edges(_table(data, "graph"), sim.step, len(followers))
    leader, followers = _parse_leader(_table(data, "leader"), followers)
    m = len(leader.v0)
    followers = _check_output_maps(followers, leader, m)
    try:
        CommunicationGraph([f.name for f in followers], edges)
    except ToolkitError as exc:
        raise ScenarioError("graph", str(exc)) from exc
    switching = _switching([f.name for f in followers], edges, entries, period)
    constraint = _parse_constraint(_table(data, "constraint"))
    controller = _parse_controller(_table(data, "controller"))
    if controller.rate is not None:
        parse_rate(controller.rate, sim.step)  # at most 1/step, a whole number of steps
    observer = _parse_observer(
        _table(data, "observer", required=False),
        len(followers),
        m,
        leader.v0 if leader.posture is not None else 0.0,
    )
    _check_sizes(followers, controller)
    metrics = _parse_metrics(_table(data, "metrics", required=False), sim.horizon)
    scenario = Scenario(
        name,
        followers,
        edges,
        leader,
        constraint,
        controller,
        observer,
        sim,
        base_dir,
        metrics,
        channel,
        switching,
    )
    check_memory(scenario)  # record, delay lines, observer blocks, plant data
    return scenario


def _check_package_dirs(
    data: Mapping[str, Any],
    followers: tuple[FollowerSpec, ...],
    base_dir: str,
    trusted_dirs: Sequence[str | os.PathLike[str]],
) -> None:
    """Refuse a package root outside the scenario's folder and the trusted folders."""
    base = Path(base_dir).resolve()
    trusted = [base, *(Path(d).expanduser().resolve() for d in trusted_dirs)]
    common = set(data.get("package_dirs") or ())
    for i, f in enumerate(followers):
        for d in f.package_dirs:
            p = Path(d).expanduser()
            root = (p if p.is_absolute() else base / p).resolve()  # symlinks followed
            if any(root == t or root.is_relative_to(t) for t in trusted):
                continue
            where = "package_dirs" if d in common else f"followers[{i}].package_dirs"
            raise ScenarioError(
                where,
                f"{d!r} resolves to {root}, outside the scenario's folder {base}; a scenario "
                "may name only folders inside its own (a replay embeds their mesh files in a "
                "page you may share); if you trust it, name it on the command line "
                "(elteam run --package-dir ...)",
                d,
            )


def _known(table: Mapping[str, Any], prefix: str, keys: set[str]) -> None:
    for k in table:
        if k not in keys:
            where = f"{prefix}{k}"
            raise ScenarioError(where, f"unknown field; expected one of {sorted(keys)}", table[k])


def _table(data: Mapping[str, Any], key: str, required: bool = True) -> Mapping[str, Any]:
    if key not in data:
        if required:
            raise ScenarioError(key, "missing section", None)
        return {}
    value = data[key]
    if not isinstance(value, Mapping):
        raise ScenarioError(key, f"must be a table, got {type(value).__name__}", value)
    return value


_BINOPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}


def _eval_expr(node: ast.AST) -> float:
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return float(node.value)
    if isinstance(node, ast.Name) and node.id == "pi":
        return math.pi
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = _eval_expr(node.operand)
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        left, right = _eval_expr(node.left), _eval_expr(node.right)
        if isinstance(node.op, ast.Pow) and abs(right) > 64:
            raise ValueError("exponent too large")
        return _BINOPS[type(node.op)](left, right)
    raise ValueError("only numbers, pi, + - * / ** are allowed")


def _num(value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool):
        raise ScenarioError(where, "must be a number, got a boolean", value)
    if isinstance(value, int) and abs(value) > 2**1023:
        raise ScenarioError(
            where, f"a whole number of {value.bit_length()} bits, too large for a float"
        )
    if isinstance(value, (int, float)):
        x = float(value)
    elif isinstance(value, str) and len(value) <= 100:
        try:
            x = _eval_expr(ast.parse(value, mode="eval").body)
        except (SyntaxError, ValueError, ZeroDivisionError, OverflowError) as exc:
            raise ScenarioError(where, f"cannot read {value!r} as a number ({exc})", value) from exc
    else:
        raise ScenarioError(where, f"must be a number, got {type(value).__name__}", value)
    if not math.isfinite(x):
        raise ScenarioError(where, "must be finite (no nan or inf)", value)
    if positive and x <= 0:
        raise ScenarioError(where, "must be > 0", value)
    if nonneg and x < 0:
        raise ScenarioError(where, "must be >= 0", value)
    return x


def _vec(value: Any, where: str, length: int | None = None) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise ScenarioError(where, "must be a list of numbers", value)
    if length is not None and len(value) != length:
        raise ScenarioError(where, f"must have {length} entries, got {len(value)}", value)
    return tuple(_num(v, f"{where}[{i}]") for i, v in enumerate(value))


def _mat(
    value: Any, where: str, shape: tuple[int | None, int | None]
) -> tuple[tuple[float, ...], ...]:
    if not isinstance(value, list) or not value:
        raise ScenarioError(where, "must be a non-empty list of rows", value)
    rows, cols = shape
    if rows is not None and len(value) != rows:
        raise ScenarioError(where, f"must have {rows} rows, got {len(value)}", value)
    width = cols if cols is not None else (len(value[0]) if isinstance(value[0], list) else None)
    return tuple(_vec(r, f"{where}[{i}]", width) for i, r in enumerate(value))


def _str(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value:
        raise ScenarioError(where, "must be a non-empty string", value)
    return value


def _int(value: Any, where: str, minimum: int = 1, maximum: int = 2**62) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= maximum:
        raise ScenarioError(where, f"must be a whole number in [{minimum}, {maximum}]", value)
    return value


def _parse_sim(t: Mapping[str, Any]) -> SimSpec:
    _known(
        t,
        "sim.",
        {"horizon", "step", "record_every", "gravity", "disturbance", "max_saturation", "on_fault"},
    )
    d = SimSpec()
    horizon = _num(t.get("horizon", d.horizon), "sim.horizon", positive=True)
    step = _num(t.get("step", d.step), "sim.step", positive=True)
    if horizon / step > MAX_STEPS:
        raise ScenarioError(
            "sim.horizon",
            f"{horizon} s at step {step} s is {horizon / step:.3g} steps, above the limit "
            f"{MAX_STEPS:.0e}; shorten the horizon or enlarge the step",
            horizon,
        )
    if abs(horizon / step - round(horizon / step)) > 1e-6:
        raise ScenarioError("sim.horizon", f"must be a whole number of steps of {step} s", horizon)
    if step > 0.05:
        raise ScenarioError("sim.step", "must be at most 0.05 s for a stable RK4 closed loop", step)
    dist = _num(t.get("disturbance", d.disturbance), "sim.disturbance", nonneg=True)
    if dist >= 1:
        raise ScenarioError("sim.disturbance", "must be below 1 (a fraction of the dynamics)", dist)
    max_sat = t.get("max_saturation")
    if max_sat is not None:
        max_sat = _num(max_sat, "sim.max_saturation", positive=True)
    on_fault = t.get("on_fault", "stop")
    if on_fault not in ("stop", "continue"):
        raise ScenarioError("sim.on_fault", "must be 'stop' or 'continue'", on_fault)
    return SimSpec(
        max_saturation=max_sat,
        on_fault=on_fault,
        horizon=horizon,
        step=step,
        record_every=(
            _int(t["record_every"], "sim.record_every", maximum=max(1, round(horizon / step)))
            if "record_every" in t
            else max(1, round(0.01 / step))
        ),
        gravity=_num(t.get("gravity", d.gravity), "sim.gravity", nonneg=True),
        disturbance=dist,
    )


def _parse_metrics(t: Mapping[str, Any], horizon: float) -> MetricsSpec:
    _known(t, "metrics.", set(WINDOW_FRACTIONS))
    values = {}
    for key in WINDOW_FRACTIONS:
        if t.get(key) is None:
            continue
        v = _num(t[key], f"metrics.{key}", nonneg=True)
        if v >= horizon:
            raise ScenarioError(
                f"metrics.{key}",
                f"the window would start at or after the horizon ({horizon} s); give a start "
                "time [s] below it, or leave it out for the default",
                t[key],
            )
        values[key] = v
    return MetricsSpec(**values)


def _strings(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list):
        raise ScenarioError(where, "must be a list of strings", value)
    return tuple(_str(v, f"{where}[{i}]") for i, v in enumerate(value))


def _limit_override(value: Any, where: str, key: str) -> float | tuple[float, ...]:
    kw = {"positive": key in ("effort", "velocity"), "nonneg": key == "armature"}
    if isinstance(value, list):
        if not value:
            raise ScenarioError(where, "give a number or a non-empty list of numbers", value)
        return tuple(_num(v, f"{where}[{i}]", **kw) for i, v in enumerate(value))
    return _num(value, where, **kw)


def _parse_followers(value: Any, package_dirs: Any = ()) -> tuple[FollowerSpec, ...]:
    common = _strings(list(package_dirs), "package_dirs") if package_dirs else ()
    if not isinstance(value, list) or not value:
        raise ScenarioError("followers", "give at least one [[followers]] table", value)
    if len(value) > MAX_FOLLOWERS:
        raise ScenarioError(
            "followers", f"at most {MAX_FOLLOWERS} followers are supported", len(value)
        )
    out, seen = [], set()
    for i, f in enumerate(value):
        where = f"followers[{i}]"
        if not isinstance(f, Mapping):
            raise ScenarioError(where, "must be a table", f)
        _known(
            f,
            where + ".",
            {
                "name",
                *FOLLOWER_KINDS,
                "q0",
                "qd0",
                "F",
                "base",
                "joints",
                "lock",
                "package_dirs",
                "gains",
                "nominal",
            }
            | set(LIMIT_OVERRIDES),
        )
        name = _str(f.get("name", f"f{i + 1}"), where + ".name")
        if name in seen:
            raise ScenarioError(where + ".name", "follower names must be unique", name)
        if name == LEADER:
            raise ScenarioError(
                where + ".name", f"{LEADER!r} is reserved for the virtual leader", name
            )
        seen.add(name)
        kinds = [k for k in FOLLOWER_KINDS if k in f]
        if len(kinds) != 1:
            raise ScenarioError(
                where,
                "give exactly one of 'urdf' (a file), 'robot' (a name) or 'urdf_text' (URDF XML)",
                f,
            )
        kind = kinds[0]
        source = _str(f[kind], f"{where}.{kind}")
        if kind == "urdf_text" and not source.lstrip().startswith("<"):
            raise ScenarioError(f"{where}.urdf_text", "must be URDF XML (<robot ...>)", source)
        joints = _strings(f["joints"], where + ".joints") if "joints" in f else None
        if joints is not None and not joints:
            raise ScenarioError(where + ".joints", "keep at least one joint", [])
        if joints is not None and len(set(joints)) != len(joints):
            raise ScenarioError(where + ".joints", "joint names must be unique", list(joints))
        raw_lock = f.get("lock", {})
        if not isinstance(raw_lock, Mapping):
            raise ScenarioError(where + ".lock", "must be a table {joint = value}", raw_lock)
        lock = tuple((str(k), _num(v, f"{where}.lock.{k}")) for k, v in raw_lock.items())
        if joints is not None:
            for k, _ in lock:
                if k in joints:
                    raise ScenarioError(
                        f"{where}.lock.{k}", "a joint cannot be both kept (joints) and locked", k
                    )
        own_dirs = (
            _strings(f["package_dirs"], where + ".package_dirs") if "package_dirs" in f else ()
        )
        overrides = {
            key: _limit_override(f[key], f"{where}.{key}", key)
            for key in LIMIT_OVERRIDES
            if key in f
        }
        if "q0" not in f:
            raise ScenarioError(where + ".q0", "missing initial joint positions", None)
        q0 = _vec(f["q0"], where + ".q0", None if joints is None else len(joints))
        if not q0:
            raise ScenarioError(where + ".q0", "give one initial position per joint", [])
        qd0 = _vec(f.get("qd0", [0.0] * len(q0)), where + ".qd0", len(q0))
        F = _mat(f["F"], where + ".F", (len(q0), None)) if "F" in f else None
        base = _mat(f["base"], where + ".base", (4, 4)) if "base" in f else None
        raw_gains = f.get("gains", {})
        if not isinstance(raw_gains, Mapping):
            raise ScenarioError(
                where + ".gains", "must be a table of tables, one per law", raw_gains
            )
        own_gains = []
        for law_name, table in raw_gains.items():
            law = _law_named(law_name, f"{where}.gains.{law_name}")
            kw = _gain_overrides(table, f"{where}.gains.{law_name}", law)
            for key, value in kw.items():
                if isinstance(value, tuple) and len(value) != len(q0):
                    raise ScenarioError(
                        f"{where}.gains.{law_name}.{key}",
                        f"give one {key} per joint of {name!r} ({len(q0)}), or one number",
                        list(value),
                    )
            own_gains.append((law_name, tuple(kw.items())))
        own_nominal = tuple(_parse_nominal_fields(f.get("nominal", {}), f"{where}.nominal").items())
        out.append(
            FollowerSpec(
                name,
                source,
                q0,
                qd0,
                F,
                base,
                kind,
                joints=joints,
                lock=lock,
                package_dirs=own_dirs + tuple(d for d in common if d not in own_dirs),
                gains=tuple(own_gains),
                nominal=own_nominal,
                **overrides,
            )
        )
    return tuple(out)


def _parse_edges(
    t: Mapping[str, Any], step: float, n: int | None = None
) -> tuple[tuple[Edge, ...], ChannelSpec, tuple[tuple[float, tuple[Edge, ...]], ...], float | None]:
    """Edges (each with its nominal delay), every edge's channel (:mod:`toolkit.channel`),
    and the switching schedule's entries and period (:mod:`toolkit.control.switching`)."""
    _known(t, "graph.", {"edges", "seed", "schedule", "schedule_period"} | channel_spec.EDGE_KEYS)
    common = {k: t[k] for k in channel_spec.EDGE_KEYS if k in t}
    default = channel_spec.parse_edge_channel(
        common, "graph", step, channel_spec.EdgeChannel(), edge=False
    )
    seed = channel_spec.parse_seed(t, "graph.seed")
    most = MAX_EDGES if n is None else min(MAX_EDGES, n * (n + 1))
    channels: dict[tuple[str, str], channel_spec.EdgeChannel] = {}
    edges = _parse_edge_list(t.get("edges"), "graph.edges", step, default, most, channels)
    entries, period = _parse_schedule(t, step, default, most, channels)
    return edges, channel_spec.ChannelSpec(seed, tuple(channels.items())), entries, period


def _parse_edge_list(
    raw: Any,
    where_list: str,
    step: float,
    default: channel_spec.EdgeChannel,
    most: int,
    channels: dict[tuple[str, str], channel_spec.EdgeChannel],
) -> tuple[Edge, ...]:
    """A list of edges; each edge's channel goes into ``channels`` (one channel per edge)."""
    if not isinstance(raw, list) or not raw:
        raise ScenarioError(where_list, "give a non-empty list of edges", raw)
    if len(raw) > most:  # n followers have at most n (n + 1) distinct edges
        raise ScenarioError(
            where_list, f"{len(raw)} edges, more than the {most} distinct ones allowed", len(raw)
        )
    edges = []
    for i, e in enumerate(raw):
        where = f"{where_list}[{i}]"
        if isinstance(e, list) and len(e) in (2, 3):
            src, dst = e[0], e[1]
            own = {"delay": e[2]} if len(e) == 3 else {}
        elif isinstance(e, Mapping):
            _known(e, where + ".", {"from", "to"} | channel_spec.EDGE_KEYS)
            src, dst = e.get("from"), e.get("to")
            own = {k: e[k] for k in channel_spec.EDGE_KEYS if k in e}
        else:
            raise ScenarioError(
                where, 'must be ["from", "to"], ["from", "to", delay] or a table', e
            )
        src, dst = _str(src, where + ".from"), _str(dst, where + ".to")
        ch = channel_spec.parse_edge_channel(own, where, step, default)
        try:
            edges.append(Edge(src, dst, ch.delay.nominal))
        except ToolkitError as exc:
            raise ScenarioError(where, str(exc), e) from exc
        if channels.setdefault((src, dst), ch) != ch:
            raise ScenarioError(
                where, f"edge {src}->{dst} has another channel elsewhere; give it one channel", e
            )
    return tuple(edges)


def _parse_schedule(
    t: Mapping[str, Any],
    step: float,
    default: channel_spec.EdgeChannel,
    most: int,
    channels: dict[tuple[str, str], channel_spec.EdgeChannel],
) -> tuple[tuple[tuple[float, tuple[Edge, ...]], ...], float | None]:
    """``[[graph.schedule]]`` entries ``(at [s], edges)`` and ``graph.schedule_period`` [s]."""
    raw = t.get("schedule", [])
    if not isinstance(raw, list) or not all(isinstance(e, Mapping) for e in raw):
        raise ScenarioError("graph.schedule", "give [[graph.schedule]] tables of at and edges", raw)
    period = None
    if "schedule_period" in t:
        if not raw:
            raise ScenarioError(
                "graph.schedule_period", "a period needs [[graph.schedule]] entries"
            )
        period = _num(t["schedule_period"], "graph.schedule_period", positive=True)
        if period < step:
            raise ScenarioError("graph.schedule_period", f"shorter than the step {step} s", period)
    entries: list[tuple[float, tuple[Edge, ...]]] = []
    for k, e in enumerate(raw):
        where = f"graph.schedule[{k}]"
        _known(e, where + ".", {"at", "edges"})
        if "at" not in e:
            raise ScenarioError(where + ".at", "missing: the time [s] this edge set starts")
        at = _num(e["at"], where + ".at", nonneg=True)
        if entries and at <= entries[-1][0]:
            raise ScenarioError(
                where + ".at",
                f"schedule times must be sorted and distinct (overlapping or unsorted: "
                f"{at} after {entries[-1][0]})",
                at,
            )
        if period is not None and at >= period:
            raise ScenarioError(
                where + ".at", f"overlaps the next period: give times in [0, {period})", at
            )
        entries.append(
            (at, _parse_edge_list(e.get("edges"), where + ".edges", step, default, most, channels))
        )
    return tuple(entries), period


def _parse_posture(
    t: Any, followers: tuple[FollowerSpec, ...]
) -> tuple[LeaderSpec, tuple[FollowerSpec, ...]]:
    if not isinstance(t, Mapping):
        raise ScenarioError("leader.posture", "must be a table", t)
    _known(t, "leader.posture.", {"amplitude", "omega", "phase", "margin", "nominal"})
    for key in ("amplitude", "omega"):
        if key not in t:
            raise ScenarioError(f"leader.posture.{key}", "missing", None)
    for i, f in enumerate(followers):
        if f.F is not None:
            raise ScenarioError(
                f"followers[{i}].F", "the output maps come from [leader.posture]; remove F", None
            )
    values = {
        key: _nested(t[key], f"leader.posture.{key}")
        for key in ("amplitude", "omega", "phase")
        if key in t
    }
    margin = _num(t.get("margin", PostureSpec.margin), "leader.posture.margin", nonneg=True)
    freqs = len(set(_flat(values["omega"])))
    if 2 * freqs + 1 > MAX_LEADER_STATE:
        raise ScenarioError(
            "leader.posture.omega",
            f"{freqs} distinct frequencies; at most {(MAX_LEADER_STATE - 1) // 2} (the leader "
            f"state has 2 per frequency + 1, at most {MAX_LEADER_STATE})",
            freqs,
        )
    nominal = None
    if "nominal" in t:
        raw = t["nominal"]
        if not isinstance(raw, list) or len(raw) != len(followers):
            raise ScenarioError(
                "leader.posture.nominal", f"give one list per follower ({len(followers)})", raw
            )
        nominal = tuple(
            _vec(r, f"leader.posture.nominal[{i}]", len(f.q0))
            for i, (r, f) in enumerate(zip(raw, followers, strict=True))
        )
    spec = PostureSpec(
        values["amplitude"], values["omega"], values.get("phase", 0.0), margin, nominal
    )
    try:
        exo, F_list = posture_leader(
            [f.q0 for f in followers] if nominal is None else nominal,
            spec.amplitude,
            spec.omega,
            phase=spec.phase,
            names=[f.name for f in followers],
        )
    except ToolkitError as exc:
        raise ScenarioError("leader.posture", str(exc)) from exc
    as_tuple = [tuple(tuple(float(x) for x in row) for row in F) for F in F_list]
    followers = tuple(dataclasses.replace(f, F=F) for f, F in zip(followers, as_tuple, strict=True))
    leader = LeaderSpec(
        tuple(tuple(float(x) for x in row) for row in exo.S),
        tuple(float(x) for x in exo.v0),
        as_tuple[0],
        spec,
    )
    return leader, followers


def _parse_leader(
    t: Mapping[str, Any], followers: tuple[FollowerSpec, ...]
) -> tuple[LeaderSpec, tuple[FollowerSpec, ...]]:
    if "posture" in t:
        others = sorted(k for k in t if k != "posture")
        if others:
            raise ScenarioError(
                "leader.posture", f"give either [leader.posture] or S, v0, F, not both ({others})"
            )
        return _parse_posture(t["posture"], followers)
    _known(t, "leader.", {"S", "v0", "F", "posture"})
    for key in ("S", "v0", "F"):
        if key not in t:
            raise ScenarioError(f"leader.{key}", "missing", None)
    if isinstance(t["v0"], list) and len(t["v0"]) > MAX_LEADER_STATE:
        raise ScenarioError(
            "leader.v0", f"the leader state has at most {MAX_LEADER_STATE} entries", len(t["v0"])
        )
    v0 = _vec(t["v0"], "leader.v0")
    m = len(v0)
    S = _mat(t["S"], "leader.S", (m, m))
    F = _mat(t["F"], "leader.F", (None, m))
    spec = LeaderSpec(S, v0, F)
    try:
        spec.exosystem()
    except ToolkitError as exc:
        raise ScenarioError("leader.S", str(exc)) from exc
    return spec, followers


def _check_output_maps(
    followers: tuple[FollowerSpec, ...], leader: LeaderSpec, m: int
) -> tuple[FollowerSpec, ...]:
    for i, f in enumerate(followers):
        F = leader.F if f.F is None else f.F
        where = f"followers[{i}].F" if f.F is not None else "leader.F"
        if len(F) != len(f.q0) or any(len(r) != m for r in F):
            raise ScenarioError(
                where,
                f"F must have shape ({len(f.q0)}, {m}) for follower {f.name!r} "
                f"({len(f.q0)} joints, leader state of size {m}), got "
                f"({len(F)}, {len(F[0]) if F else 0}); give this follower its own F",
                [list(r) for r in F],
            )
    return followers


def _parse_curve(t: Any, where: str) -> CurveSpec:
    if not isinstance(t, Mapping):
        raise ScenarioError(where, "must be a table with offset, amplitude, rate", t)
    _known(t, where + ".", {"offset", "amplitude", "rate"})
    vals = []
    for key in ("offset", "amplitude", "rate"):
        vals.append(_nested(t.get(key, 0.0), f"{where}.{key}", nonneg=key == "rate"))
    return CurveSpec(*vals)


def _flat(value: Any) -> list[float]:
    return [x for v in value for x in _flat(v)] if isinstance(value, list) else [value]


def _nested(value: Any, where: str, nonneg: bool = False, depth: int = 0) -> Any:
    if isinstance(value, list):
        if depth >= 2:
            raise ScenarioError(
                where, "give a number: a scalar, one per follower, or one list per follower", value
            )
        most = MAX_FOLLOWERS if depth == 0 else MAX_LIST
        if len(value) > most:
            raise ScenarioError(where, f"at most {most} entries", len(value))
        return [_nested(v, f"{where}[{i}]", nonneg, depth + 1) for i, v in enumerate(value)]
    return _num(value, where, nonneg=nonneg)


def _parse_constraint(t: Mapping[str, Any]) -> ConstraintSpec:
    kind = t.get("kind", "envelope")
    if isinstance(kind, str) and kind in CONSTRAINT_KEYS:
        keys = CONSTRAINT_KEYS[kind]
        _known(t, "constraint.", {"kind", *keys})
    else:
        raise ScenarioError(
            "constraint.kind", "must be 'envelope' (on Z1) or 'bounds' (on q)", kind
        )
    for k in keys:
        if k not in t:
            raise ScenarioError(f"constraint.{k}", "missing curve table", None)
    return ConstraintSpec(
        kind,
        _parse_curve(t[keys[0]], f"constraint.{keys[0]}"),
        _parse_curve(t[keys[1]], f"constraint.{keys[1]}"),
    )


def _law_named(name: Any, where: str) -> Law:
    """The registered law ``name``, or a ScenarioError at ``where`` listing the registered ones."""
    if isinstance(name, str):
        try:
            return get_law(name)
        except ControllerError:
            pass
    raise ScenarioError(
        where,
        f"unknown law; registered: {list(available_laws())} (a plug-in's law needs "
        "--plugin FILE, toolkit.load_plugin or an installed elteam.laws entry point)",
        name,
    )


def _parse_controller(t: Mapping[str, Any]) -> ControllerSpec:
    _known(t, "controller.", {"law", "laws", "gains", "network", "nominal", "rate", "sensor"})
    if "law" in t:
        _law_named(t["law"], "controller.law")
    laws = t.get("laws", [t.get("law", "algorithm1")])
    if not isinstance(laws, list) or not laws:
        raise ScenarioError("controller.laws", "must be a non-empty list of law names", laws)
    for i, law in enumerate(laws):
        _law_named(law, f"controller.laws[{i}]")
        if law in laws[:i]:
            raise ScenarioError(f"controller.laws[{i}]", "each law may be listed once", law)
    law = t.get("law", laws[0])
    raw_gains = t.get("gains", {})
    if not isinstance(raw_gains, Mapping):
        raise ScenarioError("controller.gains", "must be a table of tables, one per law", raw_gains)
    gains: dict[str, LawGains] = {}
    for name, table in raw_gains.items():
        where = f"controller.gains.{name}"
        spec = _law_named(name, where)
        gains[name] = spec.make_gains(**_gain_overrides(table, where, spec))
    n = t.get("network", {})
    if not isinstance(n, Mapping):
        raise ScenarioError("controller.network", "must be a table", n)
    _known(n, "controller.network.", {"nodes", "width", "centers"})
    centers = n.get("centers", "paper")
    if centers not in ("paper", "scaled"):
        raise ScenarioError("controller.network.centers", "must be 'paper' or 'scaled'", centers)
    network = NetworkSpec(
        nodes=_int(n.get("nodes", 6), "controller.network.nodes"),
        width=_num(n.get("width", 2.0), "controller.network.width", positive=True),
        centers=centers,
    )
    if network.nodes > 10_000:
        raise ScenarioError("controller.network.nodes", "at most 10000 nodes", network.nodes)
    nominal = NominalSpec(**_parse_nominal_fields(t.get("nominal", {}), "controller.nominal"))
    rate = _num(t["rate"], "controller.rate", positive=True) if "rate" in t else None
    sensor = parse_sensor(t["sensor"]) if "sensor" in t else SensorSpec()
    return ControllerSpec(law, tuple(laws), gains, network, nominal, rate, sensor)


def _parse_nominal_fields(t: Any, where: str) -> dict[str, Any]:
    """Validated fields of a ``[controller.nominal]`` table (or a follower's ``nominal``)."""
    if not isinstance(t, Mapping):
        raise ScenarioError(where, "must be a table", t)
    _known(t, where + ".", set(NOMINAL_KEYS))
    out: dict[str, Any] = {}
    for key in ("robot", "urdf"):
        if key in t:
            out[key] = _str(t[key], f"{where}.{key}")
    if "printed" in t:
        if not isinstance(t["printed"], bool):
            raise ScenarioError(f"{where}.printed", "must be true or false", t["printed"])
        out["printed"] = t["printed"]
    sources = [k for k in ("robot", "urdf") if k in out] + (
        ["printed"] if out.get("printed") else []
    )
    if len(sources) > 1:
        raise ScenarioError(where, f"give at most one of robot, urdf, printed, got {sources}")
    for key in ("mass_scale", "inertia_scale"):
        if key in t:
            out[key] = _num(t[key], f"{where}.{key}", positive=True)
    return out


def _gain_overrides(g: Any, where: str, law: Law) -> dict[str, Any]:
    """Validated gain fields of one law's table (any gain may be a list, one per joint)."""
    if not isinstance(g, Mapping):
        raise ScenarioError(where, "must be a table", g)
    _known(g, where + ".", {f.name for f in dataclasses.fields(law.gains)})
    kw: dict[str, Any] = {}
    for key, value in g.items():
        if isinstance(value, list):
            if not value or len(value) > MAX_LIST:
                raise ScenarioError(f"{where}.{key}", f"give 1 to {MAX_LIST} entries", len(value))
            items = [(f"{where}.{key}[{i}]", v) for i, v in enumerate(value)]
        else:
            items = [(f"{where}.{key}", value)]
        parsed = []
        for field_name, v in items:
            x = _num(v, field_name)
            try:
                law.make_gains(**{key: x})
            except GainError as exc:
                raise ScenarioError(field_name, str(exc), v) from exc
            parsed.append(x)
        kw[key] = tuple(parsed) if isinstance(value, list) else parsed[0]
    return kw


def _parse_observer(t: Mapping[str, Any], n: int, m: int, default: Any = 0.0) -> ObserverSpec:
    """``default``: eta0 when not given (the leader's v0 for a posture leader)."""
    _known(t, "observer.", {"compensate", "eta0"})
    comp, advance = _compensation(t.get("compensate", False), "observer.compensate")
    raw = t.get("eta0", default if np.isscalar(default) else list(default))
    if isinstance(raw, list):
        if raw and isinstance(raw[0], list):
            eta0 = _mat(raw, "observer.eta0", (n, m))
        else:
            row = _vec(raw, "observer.eta0", m)
            eta0 = (row,) * n
    else:
        eta0 = ((_num(raw, "observer.eta0"),) * m,) * n
    return ObserverSpec(comp, eta0, advance)


def _switching(names, base, entries, period) -> Switching | None:
    """The switching topology of a schedule, checked: every edge set valid, and every
    follower reachable from the leader jointly (over the schedule, or over each period)."""
    if not entries:
        return None
    sw = Switching(
        tuple(names), base, tuple(a for a, _ in entries), tuple(e for _, e in entries), period
    )
    try:
        sw.graphs()
    except ToolkitError as exc:
        raise ScenarioError("graph.schedule", str(exc)) from exc
    held = sw.assumption()
    if not held["jointly"]:
        over = "one period" if period is not None else "the whole schedule"
        raise ScenarioError(
            "graph.schedule",
            f"Assumption 1 fails even jointly over {over}: no path from the leader reaches "
            f"{held['jointly_unreachable']}",
        )
    return sw


def _compensation(value: Any, where: str) -> tuple[bool, str]:
    """``compensate`` -> ``(on, advance)``: ``false``, ``true`` (= ``"nominal"``) or ``"age"``."""
    if isinstance(value, bool):
        return value, "nominal"
    if value in ("nominal", "age"):
        return True, value
    if value == "none":
        return False, "nominal"
    raise ScenarioError(
        where, 'must be false, true (advance by e^{S T}) or "age" (by e^{S age})', value
    )


def _check_sizes(followers: tuple[FollowerSpec, ...], controller: ControllerSpec) -> None:
    """Refuse a team too large to model, before any robot is loaded."""
    for i, f in enumerate(followers):
        if len(f.q0) > MAX_ROBOT_JOINTS:
            raise ScenarioError(
                f"followers[{i}].q0",
                f"{len(f.q0)} joints, more than {MAX_ROBOT_JOINTS} per follower",
                len(f.q0),
            )
    nv = sum(len(f.q0) for f in followers)
    if nv > MAX_TEAM_JOINTS:
        raise ScenarioError(
            "followers", f"{nv} joints over the team, more than {MAX_TEAM_JOINTS}", nv
        )
    weights = controller.network.nodes * nv
    if weights > MAX_WEIGHTS:
        raise ScenarioError(
            "controller.network.nodes",
            f"{controller.network.nodes} nodes for {nv} joints is {weights} RBF weights, above "
            f"the limit {MAX_WEIGHTS:.0e}; use fewer nodes",
            controller.network.nodes,
        )
