"""The paper's Section-4 claims, checked against measured metrics.

Each claim of the paper's simulation section becomes one row of a table (claim,
measured, met), computed from the same :class:`~toolkit.records.metrics.Metrics` that
``elteam run`` prints, so the table in a report can never drift from the numbers.
Where the paper gives no number ("the followers track the leader"), the bound
this toolkit uses is written in the claim's text.

A claim whose runs are missing (e.g. no sign-law run) or whose window is ``n/a``
is reported with ``met = "n/a"``. The paper's bounds are also drawn on the
figures (:data:`PAPER_THRESHOLDS`, a :class:`Threshold` each): they are stated
here, with the claims, and :mod:`toolkit.viz.figures` only draws them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from toolkit.records.metrics import Metrics, fmt


@dataclass(frozen=True)
class Threshold:
    """A claim's bound drawn on a figure: ``|signal| < value`` for ``t >= start``.

    Attributes:
        signal: ``"Z1"`` or ``"Z2"``.
        value: The bound [rad] or [rad/s].
        start: Time from which it holds [s].
        label: Legend text.
        joint: Joint index (0-based) it applies to, or ``None`` for every joint.
    """

    signal: str
    value: float
    start: float
    label: str
    joint: int | None = None


Z1_BOUND = 0.1
"""The paper: ``|Z1|`` below 0.1 rad after 3 s (Algorithm 1) [rad]."""

Z2_BOUND = 0.05
"""The paper: "Z_i2 do not exceed 0.05 after 3 s" (Algorithm 1)."""

TORQUE_BOUND = 10.0
"""The paper: Algorithm 1's torques stay within 10 N·m [N·m]."""

TRACKING_BOUND = 0.1
"""Our bound for "the followers track the leader after about 5 s" (the paper gives none) [rad]."""

CHATTER_RATIO = 10.0
"""Our bound for "the sign law chatters": its torque total variation at least this
many times Algorithm 2's."""

PAPER_THRESHOLDS = (
    Threshold("Z1", Z1_BOUND, 3.0, "paper: |Z1| < 0.1 rad for t ≥ 3 s"),
    Threshold("Z1", Z2_BOUND, 3.0, "paper: Z_i2 < 0.05 for t ≥ 3 s\n(read as joint 2 of Z1)", 1),
    Threshold("Z2", Z2_BOUND, 3.0, "paper: Z_i2 < 0.05 for t ≥ 3 s\n(read as Z2 = q' - r)"),
)
"""The paper's bounds, drawn on the ``z1`` and ``z2`` figures of the paper scenario."""


@dataclass(frozen=True)
class Claim:
    """One row of the claims table.

    Attributes:
        claim: What the paper says (and the bound we read it as).
        measured: The measured value(s), with units and windows.
        met: ``"yes"``, ``"no"``, ``"partly"`` or ``"n/a"``.
    """

    claim: str
    measured: str
    met: str


def is_paper(scenario: Mapping[str, Any] | Any) -> bool:
    """True when ``scenario`` (a Scenario or its ``to_dict``) is the embedded paper
    scenario, whatever law and compensation it runs."""
    from toolkit.scenario import load_scenario

    data = scenario if isinstance(scenario, Mapping) else scenario.to_dict()

    def strip(d: Mapping[str, Any]) -> dict[str, Any]:
        d = {k: v for k, v in d.items() if k != "metrics"}
        d["controller"] = {k: v for k, v in d["controller"].items() if k not in ("law", "laws")}
        d["observer"] = {k: v for k, v in d["observer"].items() if k != "compensate"}
        return d

    try:
        return strip(dict(data)) == strip(load_scenario().to_dict())
    except (KeyError, TypeError, AttributeError):
        return False


def _yes(ok: bool | None) -> str:
    return "n/a" if ok is None else ("yes" if ok else "no")


def _finite(*xs: float) -> bool:
    return all(isinstance(x, (int, float)) and math.isfinite(x) for x in xs)


def _worst(values: Sequence[float]) -> float:
    vals = [v for v in values if math.isfinite(v)]
    return max(vals) if len(vals) == len(values) and vals else float("nan")


def _t(m: Metrics, window: str) -> str:
    return f"t ≥ {fmt(getattr(m, f'{window}_start'), 4)} s"


def paper_claims(metrics: Sequence[Metrics]) -> list[Claim]:
    """The claims table of the paper's Section 4, from the runs in ``metrics``.

    Uses the uncompensated run of each law (the paper's observer); the delay
    compensated Algorithm 1 run, when present, is reported beside it for the
    tracking claim.

    Args:
        metrics: Metrics of the runs of one scenario (any laws, compensation on/off).

    Returns:
        One :class:`Claim` per claim, in the paper's order.
    """
    runs = {(m.law, m.compensate): m for m in metrics}
    a1, a2, sg = (runs.get((law, False)) for law in ("algorithm1", "algorithm2", "sign"))
    a1c = runs.get(("algorithm1", True))
    out: list[Claim] = []
    none = "no uncompensated run of this law"

    if a1 is None:
        out.append(Claim("Alg. 1: |Z1| < 0.1 rad after 3 s", none, "n/a"))
        out.append(Claim("Alg. 1: Z_i2 < 0.05 after 3 s", none, "n/a"))
        out.append(Claim("Alg. 1: torques within 10 N·m", none, "n/a"))
        out.append(Claim("Alg. 1: followers track the leader after about 5 s", none, "n/a"))
    else:
        z1 = _worst(a1.max_z1_transient)
        out.append(
            Claim(
                "Alg. 1: |Z1| < 0.1 rad after 3 s",
                f"max |Z1|, {_t(a1, 'transient')}: {fmt(a1.max_z1_transient)} rad (j1 / j2 ...)",
                _yes(z1 < Z1_BOUND if _finite(z1) else None),
            )
        )
        j2 = a1.max_z1_transient[1] if len(a1.max_z1_transient) > 1 else float("nan")
        z2 = _worst(a1.max_z2_transient)
        ok_a = j2 < Z2_BOUND if _finite(j2) else None
        ok_b = z2 < Z2_BOUND if _finite(z2) else None
        both = {ok_a, ok_b}
        met = "n/a" if None in both else ("yes" if both == {True} else "no")
        if both == {True, False}:
            met = "partly"
        out.append(
            Claim(
                "Alg. 1: Z_i2 < 0.05 after 3 s (read as joint 2 of Z1, or as Z2 = q' - r)",
                f"joint 2 of Z1: {fmt(j2)} rad ({_yes(ok_a)}); max |Z2|, {_t(a1, 'transient')}: "
                f"{fmt(a1.max_z2_transient)} rad/s ({_yes(ok_b)})",
                met,
            )
        )
        tau = _worst(a1.max_tau_transient)
        out.append(
            Claim(
                "Alg. 1: torques within 10 N·m",
                f"max |τ|, {_t(a1, 'transient')}: {fmt(a1.max_tau_transient)} N·m",
                _yes(tau <= TORQUE_BOUND if _finite(tau) else None),
            )
        )
        err = _worst(a1.leader_error_settled)
        text = f"max |q - q_leader|, {_t(a1, 'settled')}: {fmt(a1.leader_error_settled)} rad"
        if a1c is not None:
            text += f"; with delay compensation: {fmt(a1c.leader_error_settled)} rad"
        out.append(
            Claim(
                f"Alg. 1: followers track the leader after about 5 s "
                f"(read as max |q - q_leader| < {TRACKING_BOUND:g} rad)",
                text,
                _yes(err < TRACKING_BOUND if _finite(err) else None),
            )
        )
    out.append(_constraints(metrics))
    out.append(_chatter(sg, a2))
    out.append(_accuracy(a1, a2))
    out.append(_continuous(a1, a2))
    return out


def _constraints(metrics: Sequence[Metrics]) -> Claim:
    if not metrics:
        return Claim("Constraints never violated (every law)", "no run", "n/a")
    viol = sum(m.barrier_violations for m in metrics)
    margin = min(m.min_barrier_margin for m in metrics)
    return Claim(
        "Constraints never violated (every law)",
        f"{viol} barrier violations in {len(metrics)} runs; smallest margin {fmt(margin)} rad",
        _yes(viol == 0),
    )


def _chatter(sg: Metrics | None, a2: Metrics | None) -> Claim:
    claim = f"Sign variant chatters (read as TV(τ) ≥ {CHATTER_RATIO:g}× Alg. 2's)"
    if sg is None or a2 is None:
        return Claim(claim, "needs the sign and Algorithm 2 runs", "n/a")
    ok = None
    ratio = float("nan")
    if _finite(sg.torque_tv_settled, a2.torque_tv_settled) and a2.torque_tv_settled > 0:
        ratio = sg.torque_tv_settled / a2.torque_tv_settled
        ok = ratio >= CHATTER_RATIO
    return Claim(
        claim,
        f"torque total variation, {_t(sg, 'settled')}: {fmt(sg.torque_tv_settled)} vs "
        f"{fmt(a2.torque_tv_settled)} N·m per follower ({fmt(ratio)}×)",
        _yes(ok),
    )


def _accuracy(a1: Metrics | None, a2: Metrics | None) -> Claim:
    claim = "Alg. 2 more accurate than Alg. 1 (RMS of Z1 in the steady state)"
    if a1 is None or a2 is None:
        return Claim(claim, "needs the Algorithm 1 and 2 runs", "n/a")
    r1, r2 = a1.rms_z1_steady, a2.rms_z1_steady
    ok = r2 < r1 if _finite(r1, r2) else None
    ratio = r1 / r2 if ok is not None and r2 else math.nan
    return Claim(
        claim,
        f"RMS Z1, {_t(a2, 'steady')}: {fmt(a2.rms_z1_steady)} vs {fmt(a1.rms_z1_steady)} rad "
        f"({fmt(ratio)}× smaller)",
        _yes(ok),
    )


def _continuous(a1: Metrics | None, a2: Metrics | None) -> Claim:
    claim = "Alg. 2 torques continuous (read as TV(τ) at most 2× Alg. 1's)"
    if a1 is None or a2 is None:
        return Claim(claim, "needs the Algorithm 1 and 2 runs", "n/a")
    tv1, tv2 = a1.torque_tv_settled, a2.torque_tv_settled
    ok = tv2 <= 2 * tv1 if _finite(tv1, tv2) else None
    return Claim(
        claim,
        f"torque total variation, {_t(a2, 'settled')}: {fmt(tv2)} vs {fmt(tv1)} N·m per "
        f"follower; max |τ|, {_t(a2, 'transient')}: {fmt(a2.max_tau_transient)} N·m",
        _yes(ok),
    )
