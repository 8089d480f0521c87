"""Rows of the benchmark table, the "no fast wrong answer" checks and the targets.

A :class:`Row` holds one variant's timings on one team; :func:`checks` compares
every variant's final state with the toolkit's, :func:`targets` the measured
per-step ratios with the issue's limits.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

TOOLKIT = "toolkit"

TOOLKIT_ONCE = "toolkit, once per step"

FLOOR = "aba floor"

NATIVE_FLOOR = "native aba floor"

NAIVE = "naive loop"

MJ_PER_ARM = "mujoco + law per arm"

MJ_COMPILED = "mujoco + compiled law, once per step"

MJ_STAGES = "mujoco rk4 + compiled law, every stage"

MJ_FLOOR = "mujoco mj_step only"

VARIANTS = (
    TOOLKIT,
    TOOLKIT_ONCE,
    FLOOR,
    NATIVE_FLOOR,
    NAIVE,
    MJ_PER_ARM,
    MJ_COMPILED,
    MJ_STAGES,
    MJ_FLOOR,
)
"""Variant names, in table order (then one ``toolkit, <law>`` row per extra law).

Two pairs do equal work: ``toolkit`` (the law at every RK4 stage) against
``mujoco rk4 + compiled law, every stage``, and ``toolkit, once per step`` (the
toolkit with ``controller.rate = 1 / step``: the law sampled once per step, its
torque held over the step) against ``mujoco + compiled law, once per step``."""


NAIVE_TOL = 1e-8
"""Largest accepted final-state deviation [rad] of the naive loop from the toolkit."""

MUJOCO_TOL = 0.1
"""Largest accepted final-state deviation [rad] of MuJoCo from the toolkit.

MuJoCo's controller is sampled once per step (zero-order hold), the toolkit's at
every RK4 stage: the difference is a first-order sampling error (measured: it
halves with h, 0.047 / 0.023 / 0.011 rad at h = 1, 0.5, 0.25 ms on 16 arms after
2 s). A wrong model or wiring gives O(1) rad; the model itself is checked
separately to :data:`MODEL_TOL`."""

STAGES_TOL = 1e-8
"""Largest accepted final-state deviation [rad] from the toolkit of MuJoCo inside the
toolkit's RK4 (the same scheme and stages: only the two models' round-off differs;
measured 1.5e-15 rad on 4 arms after 0.5 s)."""

ONCE_TOL = 1e-6
"""Largest accepted final-state deviation [rad] of ``mujoco + compiled law, once per
step`` from ``toolkit, once per step`` (both hold the law's torque over an RK4 step)."""

MODEL_TOL = 1e-8
"""Largest accepted relative difference of MuJoCo's and Pinocchio's accelerations."""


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


def law_variant(law: str) -> str:
    """Name of the row timing ``simulate()`` with ``law``."""
    return f"toolkit, {law}"


def checks(result_rows: Sequence[Row], teams: Sequence[dict]) -> list[dict]:
    """The "no fast wrong answer" checks: every deviation within its tolerance.

    Returns:
        ``{"check", "value", "tolerance", "ok"}`` per row with a tolerance, and per
        team MuJoCo's model against ``aba``, MuJoCo's law per arm against its compiled
        law (same sampled loop, so round-off only), and ``mujoco + compiled law, once
        per step`` against ``toolkit, once per step`` (the same held-torque RK4).
    """
    out = []

    def add(check: str, value: float, tolerance: float) -> None:
        out.append(
            {"check": check, "value": value, "tolerance": tolerance, "ok": bool(value <= tolerance)}
        )

    for r in result_rows:
        if r.tolerance is not None and r.deviation is not None:
            add(f"{r.team} x {r.n}: {r.variant} final q vs toolkit", r.deviation, r.tolerance)
    for t in teams:
        team = f"{t['team']} x {t['n']}"
        if "mujoco_model_error" in t:
            add(f"{team}: MuJoCo qacc vs pinocchio aba (relative)", t["mujoco_model_error"],
                MODEL_TOL)  # fmt: skip
            add(f"{team}: MuJoCo law per arm vs compiled law final q",
                t["mujoco_per_arm_vs_compiled"], NAIVE_TOL)  # fmt: skip
        if "mujoco_once_vs_toolkit_once" in t:
            add(f"{team}: {MJ_COMPILED} vs {TOOLKIT_ONCE} final q",
                t["mujoco_once_vs_toolkit_once"], ONCE_TOL)  # fmt: skip
    return out


def ratio(a: float, b: float) -> float:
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
    for num, den in ((TOOLKIT, MJ_STAGES), (TOOLKIT_ONCE, MJ_COMPILED)):  # equal work
        targets += [(f"{t} x {n}: {num} / {den} < 1", t, n, num, den, 1.0, True) for t, n in sizes]
    targets += [
        (f"2-link x {n}: naive loop / toolkit >= 10", "2-link", n, NAIVE, TOOLKIT, 10.0, False)
        for n in (16, 64, 256)
    ]
    for text, team, n, num, den, limit, at_most in targets:
        add(text, ratio(per_step(team, n, num), per_step(team, n, den)), limit, at_most)
    return out


def row_dict(r: Row) -> dict:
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
