"""The ``[leader]`` section: the exosystem, given as ``S``, ``v0``, ``F`` or built from a
``[leader.posture]`` table, and the check of every follower's output map."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.control.leader import Exosystem, posture_leader
from toolkit.errors import ScenarioError, ToolkitError
from toolkit.scenario.caps import MAX_LEADER_STATE
from toolkit.scenario.values import field_names, flat, known_keys, matrix, nested, number, vector

if TYPE_CHECKING:
    from toolkit.scenario.followers import FollowerSpec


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


def _posture_spec(t: Any, followers: tuple[FollowerSpec, ...]) -> PostureSpec:
    """The ``[leader.posture]`` table, checked (keys, values, frequency count, nominal)."""
    if not isinstance(t, Mapping):
        raise ScenarioError("leader.posture", "must be a table", t)
    known_keys(t, "leader.posture.", field_names(PostureSpec))
    for key in ("amplitude", "omega"):
        if key not in t:
            raise ScenarioError(f"leader.posture.{key}", "missing", None)
    for i, f in enumerate(followers):
        if f.F is not None:
            raise ScenarioError(
                f"followers[{i}].F", "the output maps come from [leader.posture]; remove F", None
            )
    values = {
        key: nested(t[key], f"leader.posture.{key}")
        for key in ("amplitude", "omega", "phase")
        if key in t
    }
    margin = number(t.get("margin", PostureSpec.margin), "leader.posture.margin", nonneg=True)
    freqs = len(set(flat(values["omega"])))
    if 2 * freqs + 1 > MAX_LEADER_STATE:
        raise ScenarioError(
            "leader.posture.omega",
            f"{freqs} distinct frequencies; at most {(MAX_LEADER_STATE - 1) // 2} (the leader "
            f"state has 2 per frequency + 1, at most {MAX_LEADER_STATE})",
            freqs,
        )
    nominal = _posture_nominal(t, followers)
    return PostureSpec(
        values["amplitude"], values["omega"], values.get("phase", 0.0), margin, nominal
    )


def _posture_nominal(
    t: Mapping[str, Any], followers: tuple[FollowerSpec, ...]
) -> tuple[tuple[float, ...], ...] | None:
    if "nominal" not in t:
        return None
    raw = t["nominal"]
    if not isinstance(raw, list) or len(raw) != len(followers):
        raise ScenarioError(
            "leader.posture.nominal", f"give one list per follower ({len(followers)})", raw
        )
    return tuple(
        vector(r, f"leader.posture.nominal[{i}]", len(f.q0))
        for i, (r, f) in enumerate(zip(raw, followers, strict=True))
    )


def _parse_posture(
    t: Any, followers: tuple[FollowerSpec, ...]
) -> tuple[LeaderSpec, tuple[FollowerSpec, ...]]:
    spec = _posture_spec(t, followers)
    nominal = spec.nominal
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


def parse_leader(
    t: Mapping[str, Any], followers: tuple[FollowerSpec, ...]
) -> tuple[LeaderSpec, tuple[FollowerSpec, ...]]:
    """``[leader]`` -> :class:`LeaderSpec`, with the followers (a posture leader gives
    each its output map ``F``).

    Raises:
        ScenarioError: naming the offending field.
    """
    if "posture" in t:
        others = sorted(k for k in t if k != "posture")
        if others:
            raise ScenarioError(
                "leader.posture", f"give either [leader.posture] or S, v0, F, not both ({others})"
            )
        return _parse_posture(t["posture"], followers)
    known_keys(t, "leader.", field_names(LeaderSpec))
    for key in ("S", "v0", "F"):
        if key not in t:
            raise ScenarioError(f"leader.{key}", "missing", None)
    if isinstance(t["v0"], list) and len(t["v0"]) > MAX_LEADER_STATE:
        raise ScenarioError(
            "leader.v0", f"the leader state has at most {MAX_LEADER_STATE} entries", len(t["v0"])
        )
    v0 = vector(t["v0"], "leader.v0")
    m = len(v0)
    S = matrix(t["S"], "leader.S", (m, m))
    F = matrix(t["F"], "leader.F", (None, m))
    spec = LeaderSpec(S, v0, F)
    try:
        spec.exosystem()
    except ToolkitError as exc:
        raise ScenarioError("leader.S", str(exc)) from exc
    return spec, followers


def check_output_maps(
    followers: tuple[FollowerSpec, ...], leader: LeaderSpec, m: int
) -> tuple[FollowerSpec, ...]:
    """The followers, once every output map (own or the leader's) has shape ``(p_i, m)``.

    Raises:
        ScenarioError: at ``followers[i].F`` or ``leader.F``, with the expected shape.
    """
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


def _posture_dict(p: PostureSpec) -> dict[str, Any]:
    out = {"amplitude": p.amplitude, "omega": p.omega, "phase": p.phase, "margin": p.margin}
    if p.nominal is not None:
        out["nominal"] = [list(r) for r in p.nominal]
    return out


def leader_dict(leader: LeaderSpec) -> dict[str, Any]:
    """Plain-data form of ``[leader]``, as :func:`parse_leader` reads it back."""
    if leader.posture is not None:
        return {"posture": _posture_dict(leader.posture)}
    return {
        "S": [list(r) for r in leader.S],
        "v0": list(leader.v0),
        "F": [list(r) for r in leader.F],
    }
