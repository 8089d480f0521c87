"""The ``[sim]`` (time grid and plant options) and ``[metrics]`` (metric windows) sections."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from toolkit.errors import ScenarioError
from toolkit.scenario.caps import MAX_STEPS
from toolkit.scenario.values import field_names, integer, known_keys, number

MIN_STEP = 1e-6
"""Shortest accepted integrator step [s]: a microsecond, far below any arm's dynamics.

With delays of at most :data:`toolkit.scenario.channel.MAX_DELAY` it keeps every delay
below 10^12 steps, well inside a 64-bit step count."""
MAX_STEP = 0.05
"""Longest accepted integrator step [s]: above it the RK4 closed loop is not stable."""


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


def parse_sim(t: Mapping[str, Any]) -> SimSpec:
    """``[sim]`` -> :class:`SimSpec`: a whole number of steps, at most :data:`MAX_STEPS`.

    Raises:
        ScenarioError: naming the offending field.
    """
    known_keys(t, "sim.", field_names(SimSpec))
    d = SimSpec()
    horizon = number(t.get("horizon", d.horizon), "sim.horizon", positive=True)
    step = number(t.get("step", d.step), "sim.step", positive=True)
    check_grid(horizon, step)
    dist = number(t.get("disturbance", d.disturbance), "sim.disturbance", nonneg=True)
    if dist >= 1:
        raise ScenarioError("sim.disturbance", "must be below 1 (a fraction of the dynamics)", dist)
    max_sat = t.get("max_saturation")
    if max_sat is not None:
        max_sat = number(max_sat, "sim.max_saturation", positive=True)
    on_fault = t.get("on_fault", "stop")
    if on_fault not in ("stop", "continue"):
        raise ScenarioError("sim.on_fault", "must be 'stop' or 'continue'", on_fault)
    return SimSpec(
        max_saturation=max_sat,
        on_fault=on_fault,
        horizon=horizon,
        step=step,
        record_every=(
            integer(t["record_every"], "sim.record_every", maximum=max(1, round(horizon / step)))
            if "record_every" in t
            else max(1, round(0.01 / step))
        ),
        gravity=number(t.get("gravity", d.gravity), "sim.gravity", nonneg=True),
        disturbance=dist,
    )


def check_grid(
    horizon: float, step: float, where: str = "sim.horizon", step_where: str = "sim.step"
) -> int:
    """The number of steps of ``horizon`` [s] at ``step`` [s], checked.

    The horizon must be a whole number of steps, at least one and at most
    :data:`MAX_STEPS`; the step must lie in [:data:`MIN_STEP`, :data:`MAX_STEP`].

    Args:
        horizon: End time [s], finite and > 0.
        step: Integrator step [s], finite and > 0.
        where: Name of the horizon in errors (``"sim.horizon"``, or an option).
        step_where: Name of the step in errors.

    Raises:
        ScenarioError: naming ``where`` or ``step_where``, with the accepted range.
    """
    ratio = horizon / step
    if ratio > MAX_STEPS:
        raise ScenarioError(
            where,
            f"{horizon} s at step {step} s is {ratio:.3g} steps, above the limit "
            f"{MAX_STEPS:.0e}; shorten the horizon or enlarge the step",
            horizon,
        )
    if abs(ratio - round(ratio)) > 1e-6:
        raise ScenarioError(where, f"must be a whole number of steps of {step} s", horizon)
    if step > MAX_STEP:
        raise ScenarioError(
            step_where, f"must be at most {MAX_STEP} s for a stable RK4 closed loop", step
        )
    if step < MIN_STEP:
        raise ScenarioError(
            step_where, f"must be in [{MIN_STEP:g}, {MAX_STEP}] s (at least a microsecond)", step
        )
    if round(ratio) < 1:
        raise ScenarioError(
            where,
            f"must be at least one step ({step} s); give a horizon in [{step}, "
            f"{MAX_STEPS * step:g}] s",
            horizon,
        )
    return round(ratio)


def parse_metrics(t: Mapping[str, Any], horizon: float) -> MetricsSpec:
    """``[metrics]`` -> :class:`MetricsSpec`, every window starting before ``horizon`` [s].

    Raises:
        ScenarioError: naming the offending field.
    """
    known_keys(t, "metrics.", field_names(MetricsSpec))
    values = {}
    for key in WINDOW_FRACTIONS:
        if t.get(key) is None:
            continue
        v = number(t[key], f"metrics.{key}", nonneg=True)
        if v >= horizon:
            raise ScenarioError(
                f"metrics.{key}",
                f"the window would start at or after the horizon ({horizon} s); give a start "
                "time [s] below it, or leave it out for the default",
                t[key],
            )
        values[key] = v
    return MetricsSpec(**values)


def sim_dict(sim: SimSpec) -> dict[str, Any]:
    """Plain-data form of ``[sim]``, as :func:`parse_sim` reads it back."""
    return dataclasses.asdict(sim)


def metrics_dict(metrics: MetricsSpec) -> dict[str, Any]:
    """Plain-data form of ``[metrics]``: the windows given, as :func:`parse_metrics` reads."""
    return {k: v for k, v in dataclasses.asdict(metrics).items() if v is not None}
