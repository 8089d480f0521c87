"""The runner behind ``elteam bench``: every variant on every team, interleaved, as plain data.

:func:`run_bench` warms the compiled kernels up, then times each team
(:func:`run_team`): the team is built once, and each repeat runs every variant
on it in turn, so that a change of machine load hits every variant alike. What it
runs is a :class:`BenchOptions`.
"""

from __future__ import annotations

import contextlib
import gc
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolkit.bench.e2e import end_to_end
from toolkit.bench.floor import run_floor, run_native_floor, run_toolkit
from toolkit.bench.memory import MEMORY_ARMS, MEMORY_HORIZON, peak_memory
from toolkit.bench.mujoco_peer import (
    MUJOCO_HINT,
    mujoco_available,
    mujoco_model,
    mujoco_model_error,
    run_mujoco_compiled,
    run_mujoco_floor,
    run_mujoco_per_arm,
    run_mujoco_stages,
)
from toolkit.bench.naive import NAIVE_ARM_STEPS, run_naive
from toolkit.bench.report import NOTES
from toolkit.bench.rows import (
    FLOOR,
    MJ_COMPILED,
    MJ_FLOOR,
    MJ_PER_ARM,
    MJ_STAGES,
    MUJOCO_TOL,
    NAIVE,
    NAIVE_TOL,
    NATIVE_FLOOR,
    STAGES_TOL,
    TOOLKIT,
    TOOLKIT_ONCE,
    VARIANTS,
    Outcome,
    Row,
    checks,
    law_variant,
    row_dict,
    targets,
)
from toolkit.bench.teams import (
    ARM_SIZES,
    LONG_HORIZON,
    SHORT_HORIZON,
    UR5_SIZES,
    arm_team,
    ur5_team,
)
from toolkit.errors import ScenarioError
from toolkit.scenario import Scenario, check_memory
from toolkit.scenario.sim import check_grid
from toolkit.scenario.values import number

DEFAULT_REPEATS = 3
"""Timed runs per variant of a full ``elteam bench`` (the median is reported)."""
BENCH_STEP = 1e-3
"""Integrator step of every benchmark team [s] (the paper scenario's)."""
HORIZON_OPTION = "horizon (--horizon)"
"""How an error names :attr:`BenchOptions.horizon` (the option of ``elteam bench``)."""


@dataclass(frozen=True)
class BenchOptions:
    """What :func:`run_bench` runs (defaults: the full ``elteam bench``).

    Attributes:
        arm_sizes: 2-link team sizes.
        ur5_sizes: UR5 team sizes.
        repeats: Timed runs per variant (median reported).
        horizon: Simulated time per run [s]; ``None``: 2 s for 2-link teams up to
            64 arms, 1 s for 256 arms and UR5 teams.
        naive_budget: The naive loop runs ``naive_budget / N`` steps.
        e2e: Also time ``elteam run`` end to end.
        memory: Also measure the peak memory of a 256-arm × 20 s run.
        extra_laws: Registered laws (e.g. from a plug-in) to time as well, each with
            ``simulate()`` on every team (rows ``toolkit, <law>``).
    """

    arm_sizes: tuple[int, ...] = ARM_SIZES
    ur5_sizes: tuple[int, ...] = UR5_SIZES
    repeats: int = DEFAULT_REPEATS
    horizon: float | None = None
    naive_budget: int = NAIVE_ARM_STEPS
    e2e: bool = True
    memory: bool = True
    extra_laws: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        """Refuse a horizon that no scenario would take (see :func:`check_grid`).

        Raises:
            ScenarioError: naming :data:`HORIZON_OPTION`, for a horizon that is not a
                finite number, not a whole number of :data:`BENCH_STEP` steps, or
                more than :data:`~toolkit.scenario.caps.MAX_STEPS` of them.
        """
        for name in ("arm_sizes", "ur5_sizes", "extra_laws"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if self.horizon is not None:
            h = number(self.horizon, HORIZON_OPTION, positive=True)
            check_grid(h, BENCH_STEP, HORIZON_OPTION)
            object.__setattr__(self, "horizon", h)

    def horizon_of(self, team: str, n: int) -> float:
        """Simulated time of a run of team kind ``team`` with ``n`` arms [s]."""
        if self.horizon is not None:
            return self.horizon
        return LONG_HORIZON if team == "2-link" and n <= 64 else SHORT_HORIZON


def _steps(sc: Scenario) -> int:
    return sc.sim.n_steps


def _dynamics_path() -> str:
    from toolkit.plant.native import dynamics_path

    return dynamics_path()


def _path_reason() -> str:
    from toolkit.plant.native.library import path_reason

    return path_reason()


@dataclass
class _Team:
    """One team being timed: its closed loop, its rows and what the repeats found.

    Attributes:
        team: ``"2-link"`` or ``"ur5"``.
        sc: The team's scenario.
        loop: Its :class:`~toolkit.sim.loop.ClosedLoop`, built once.
        build_time: Wall time of that build [s] (added to the first run's total).
        naive_steps: Steps of the naive loop.
        info: The team's entry of ``result["teams"]``.
        rows: One row per variant (made on the first repeat).
        dev: Final-state deviations [rad] per checked variant, one per repeat.
        finals: Final ``q`` of the MuJoCo variants (last repeat).
        others: ``law -> (scenario, closed loop)`` of each extra law.
        once: ``(scenario, closed loop)`` of the team with the law once per step
            (``controller.rate = 1 / step``).
        mj: The MuJoCo model, or ``None``.
    """

    team: str
    sc: Scenario
    loop: Any
    build_time: float
    naive_steps: int
    info: dict[str, Any]
    rows: dict[str, Row] = field(default_factory=dict)
    dev: dict[str, list[float]] = field(default_factory=lambda: {v: [] for v in VARIANTS})
    finals: dict[str, np.ndarray] = field(default_factory=dict)
    others: dict[str, tuple[Scenario, Any]] = field(default_factory=dict)
    once: tuple[Scenario, Any] | None = None
    mj: Any = None


def run_team(
    team: str,
    sc: Scenario,
    repeats: int,
    naive_budget: int,
    say: Callable[[str], None],
    with_mujoco: bool,
    extra_laws: Sequence[str] = (),
) -> tuple[list[Row], dict]:
    """Time every variant on one team, ``repeats`` times, interleaved.

    Args:
        team: ``"2-link"`` or ``"ur5"``.
        sc: The team's scenario.
        repeats: Timed runs per variant.
        naive_budget: The naive loop runs ``naive_budget / N`` steps.
        say: Progress lines.
        with_mujoco: Also time the MuJoCo variants.
        extra_laws: Other registered laws to time.

    Returns:
        The rows (:data:`~toolkit.bench.rows.VARIANTS` order, then the extra laws)
        and the team's entry of ``result["teams"]``.

    ``extra_laws`` adds a ``toolkit, <law>`` row per law: ``simulate()`` of the same
    team with that law.

    The team is built once: the first ``simulate`` builds it for real (its total
    includes ``build``), and later ones, and the other variants, reuse that
    :class:`~toolkit.sim.loop.ClosedLoop` (a 256-arm merged Pinocchio model's
    ``Data`` alone takes about 8 GiB and 20 s to create).
    """
    from toolkit.sim.assemble import assemble as build

    every = sc.sim.record_every
    n, n_steps = len(sc.followers), _steps(sc)
    naive_steps = max(every, min(n_steps, naive_budget // n) // every * every)
    t0 = time.perf_counter()
    loop = build(sc)
    build_time = time.perf_counter() - t0
    info: dict[str, Any] = {"team": team, "n": n, "scenario": sc.name}
    run = _Team(team, sc, loop, build_time, naive_steps, info)
    for r in range(repeats):
        say(f"  {sc.name}: repeat {r + 1}/{repeats}")
        _repeat(run, r == 0, with_mujoco, extra_laws)
    _finish(run, with_mujoco)
    rows = run.rows
    return [rows[v] for v in VARIANTS] + [rows[law_variant(law)] for law in extra_laws], run.info


def once_per_step(sc: Scenario) -> Scenario:
    """``sc`` with its law sampled once per integrator step and held over it
    (``controller.rate = 1 / step``): the work of MuJoCo's ``mj_step`` with the law held."""
    import dataclasses

    return dataclasses.replace(
        sc, controller=dataclasses.replace(sc.controller, rate=1.0 / sc.sim.step)
    )


def _first_rows(run: _Team, with_mujoco: bool, extra_laws: Sequence[str]) -> None:
    """After the first toolkit run: the rows, the extra laws' loops and the MuJoCo model."""
    from toolkit.sim.assemble import assemble as build

    sc, loop, info = run.sc, run.loop, run.info
    n, h, n_steps = len(sc.followers), sc.sim.step, _steps(sc)
    nv = loop.team.plant.nv
    info["nv"] = nv
    rows = {v: Row(run.team, n, nv, v, n_steps, h) for v in VARIANTS}
    for law in extra_laws:
        rows[law_variant(law)] = Row(run.team, n, nv, law_variant(law), n_steps, h)
        other = sc.with_run(law=law)
        run.others[law] = (other, build(other, team=loop.team))  # same team, another law
        rows[law_variant(law)].note = run.others[law][1].law.origin
    once = once_per_step(sc)
    run.once = (once, build(once, team=loop.team))
    rows[TOOLKIT_ONCE].tolerance = MUJOCO_TOL
    rows[NAIVE].steps = run.naive_steps
    rows[NAIVE].tolerance = NAIVE_TOL
    if with_mujoco:
        run.mj, how = mujoco_model(loop)
        info["mujoco_model"] = how
        info["mujoco_model_error"] = mujoco_model_error(loop, run.mj)
        for v in (MJ_PER_ARM, MJ_COMPILED):
            rows[v].tolerance = MUJOCO_TOL
        rows[MJ_STAGES].tolerance = STAGES_TOL
    run.rows = rows


def _repeat(run: _Team, first: bool, with_mujoco: bool, extra_laws: Sequence[str]) -> None:
    """One repeat: every variant once, in table order."""
    sc, loop = run.sc, run.loop
    every, n_steps = sc.sim.record_every, _steps(sc)
    out, q_ref, path = run_toolkit(sc, loop, with_path=True)
    run.info["dynamics"] = path
    if first:
        out = Outcome(out.wall, out.steps, out.q, out.total + run.build_time)
        _first_rows(run, with_mujoco, extra_laws)
    rows = run.rows
    rows[TOOLKIT].walls.append(out.wall)
    rows[TOOLKIT].totals.append(out.total)
    out, _, run.info["dynamics_once"] = run_toolkit(*run.once, with_path=True)
    rows[TOOLKIT_ONCE].walls.append(out.wall)
    run.dev[TOOLKIT_ONCE].append(float(np.max(np.abs(out.q - q_ref[-1]))))
    run.finals[TOOLKIT_ONCE] = out.q
    rows[FLOOR].walls.append(run_floor(loop, n_steps).wall)
    native_floor = run_native_floor(loop, n_steps)
    if native_floor is not None:
        rows[NATIVE_FLOOR].walls.append(native_floor.wall)
    out = run_naive(loop, run.naive_steps)
    rows[NAIVE].walls.append(out.wall)
    run.dev[NAIVE].append(float(np.max(np.abs(out.q - q_ref[run.naive_steps // every]))))
    if run.mj is not None:
        variants = (
            (MJ_PER_ARM, run_mujoco_per_arm),
            (MJ_COMPILED, run_mujoco_compiled),
            (MJ_STAGES, run_mujoco_stages),
        )
        for v, fn in variants:
            out = fn(loop, run.mj, n_steps)
            rows[v].walls.append(out.wall)
            run.dev[v].append(float(np.max(np.abs(out.q - q_ref[-1]))))
            run.finals[v] = out.q
        rows[MJ_FLOOR].walls.append(run_mujoco_floor(loop, run.mj, n_steps).wall)
    for law, (sc_law, loop_law) in run.others.items():
        rows[law_variant(law)].walls.append(run_toolkit(sc_law, loop_law)[0].wall)


def _finish(run: _Team, with_mujoco: bool) -> None:
    """The worst deviation of each checked row, and every row's note."""
    rows, info = run.rows, run.info
    for v in VARIANTS:
        if run.dev[v]:
            rows[v].deviation = max(run.dev[v])
    rows[TOOLKIT].deviation = 0.0
    native = run.loop.team.plant.native_dynamics() if rows[NATIVE_FLOOR].walls else None
    info["threads"] = native.threads if native is not None else 1
    on = ", aba on 2 threads" if info["threads"] == 2 else ""
    rows[
        TOOLKIT
    ].note = (
        f"{info['dynamics']} path{on}; loop = record.meta wall_time; total: 1st run, incl. build"
    )
    rows[
        TOOLKIT_ONCE
    ].note = (
        f"{info['dynamics_once']} path{on}; controller.rate = 1/step, the law held over each step"
    )
    rows[FLOOR].note = "4 aba per step, nothing else"
    rows[NATIVE_FLOOR].note = (
        f"4 shim aba per step in a compiled loop{on}"
        if rows[NATIVE_FLOOR].walls
        else f"python-aba path: {_path_reason()}"
    )
    rows[NAIVE].note = f"{run.naive_steps} steps"
    if with_mujoco:
        info["mujoco_per_arm_vs_compiled"] = float(
            np.max(np.abs(run.finals[MJ_PER_ARM] - run.finals[MJ_COMPILED]))
        )
        info["mujoco_once_vs_toolkit_once"] = float(
            np.max(np.abs(run.finals[MJ_COMPILED] - run.finals[TOOLKIT_ONCE]))
        )
        rows[MJ_STAGES].note = "mj_forward at the 4 stages of the toolkit's RK4"
        rows[MJ_FLOOR].note = "MuJoCo's own floor"
    else:
        for v in (MJ_PER_ARM, MJ_COMPILED, MJ_STAGES, MJ_FLOOR):
            rows[v].note = MUJOCO_HINT


def _warm_up() -> None:
    """Load the numba caches (and compile if cold) before anything is timed."""
    from toolkit.sim.assemble import assemble as build

    sc = arm_team(2, 0.01)
    run_toolkit(sc)
    loop = build(sc)
    if mujoco_available():
        mj, _ = mujoco_model(loop)
        run_mujoco_compiled(loop, mj, 5)


def run_bench(options: BenchOptions | None = None, *, say: Callable[[str], None] = print) -> dict:
    """Run the benchmark and return its results as plain data (what ``--json`` saves).

    Args:
        options: Teams, repeats, horizon and extras (default: the full benchmark).
        say: Progress lines.

    Returns:
        ``{"meta", "rows", "teams", "checks", "targets", "end_to_end", "peak_memory",
        "notes"}``; ``"_rows"`` holds the :class:`Row` objects (not saved).
    """
    o = options or BenchOptions()
    rows: list[Row] = []
    teams = []
    plan = [("2-link", n, arm_team) for n in o.arm_sizes]
    plan += [("ur5", n, ur5_team) for n in o.ur5_sizes]
    scenarios = [make(n, o.horizon_of(team, n)) for team, n, make in plan]
    if o.horizon is not None:  # the memory budget of a scenario, before anything runs
        for (team, n, _), sc in zip(plan, scenarios, strict=True):
            try:
                check_memory(sc)
            except ScenarioError as exc:
                raise ScenarioError(
                    HORIZON_OPTION, f"{o.horizon} s of {team} x {n}: {exc}", o.horizon
                ) from exc
    with_mj = mujoco_available()
    _warm_up()
    for (team, n, _), sc in zip(plan, scenarios, strict=True):
        H = sc.sim.horizon
        say(f"{team} x {n}: {H} s simulated, {o.repeats} repeat(s)")
        r, info = run_team(team, sc, o.repeats, o.naive_budget, say, with_mj, o.extra_laws)
        rows += r
        teams.append(info)
        gc.collect()
    result: dict[str, Any] = {
        "meta": _meta(o.repeats, with_mj),
        "rows": [row_dict(r) for r in rows],
        "teams": teams,
        "checks": checks(rows, teams),
        "targets": targets(rows),
        "end_to_end": None,
        "peak_memory": None,
        "notes": list(NOTES),
    }
    if not with_mj:
        result["notes"].append(f"MuJoCo rows {MUJOCO_HINT}.")
    if o.e2e:
        result["end_to_end"] = end_to_end(say)
    if o.memory:
        say(f"  peak memory: {MEMORY_ARMS} arms x {MEMORY_HORIZON} s")
        result["peak_memory"] = peak_memory()
    result["_rows"] = rows
    return result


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


def parse_sizes(text: str, option: str = "sizes") -> tuple[int, ...]:
    """``"4,16"`` -> ``(4, 16)``; ``""`` -> ``()``.

    Raises:
        ScenarioError: naming ``option``, for an entry that is not a whole number >= 1.
    """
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
