"""Sweep spec files: read, check every field, and build a :class:`~toolkit.sweep.spec.SweepSpec`."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import ScenarioError
from toolkit.scenario import load_scenario, parse_scenario, read_toml
from toolkit.sweep.spec import (
    DEFAULT_METRICS,
    DISTRIBUTIONS,
    MAX_AXIS_VALUES,
    MAX_DEPTH,
    MAX_INT,
    MAX_RUNS,
    MAX_SPEC_BYTES,
    TIME_COLUMNS,
    GridAxis,
    RandomAxis,
    SweepSpec,
    digest,
    draw_axis,
    path_leaves,
    set_path,
)
from toolkit.sweep.worker import TAIL_METRICS

RENAMED_METRICS = {
    "max_z1_after_3s": "max_z1_transient",
    "rms_z1_after_10s": "rms_z1_steady",
    "leader_error_after_5s": "leader_error_settled",
    "leader_error_after_10s": "leader_error_steady",
    "rms_leader_error_after_10s": "rms_leader_error_steady",
    "max_tau_after_3s": "max_tau_transient",
    "torque_tv_after_5s": "torque_tv_settled",
}
"""Metric names before the windows became explicit -> their names now."""

_SPEC_KEYS = {
    "name",
    "description",
    "base",
    "seed",
    "replicates",
    "metrics",
    "set",
    "grid",
    "random",
    "topologies",
}
_NAME_RE = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,99}")


def load_sweep(path: str | os.PathLike) -> SweepSpec:
    """Read and validate a sweep spec TOML file.

    Raises:
        ScenarioError: naming the offending spec field (or the base scenario's).
    """
    path = Path(path)
    data = read_toml(path, MAX_SPEC_BYTES, "sweep spec")
    return parse_sweep(data, base_dir=str(path.resolve().parent))


def parse_sweep(data: Mapping[str, Any], base_dir: str = ".") -> SweepSpec:
    """Validate a sweep spec given as plain data (the parsed TOML).

    Args:
        data: The spec (see the module docstring).
        base_dir: Folder a relative ``base`` path resolves against.

    Raises:
        ScenarioError: naming the offending field, e.g. ``grid."graph.delay"[2]``.
    """
    for k in data:
        if k not in _SPEC_KEYS:
            raise ScenarioError(k, f"unknown sweep field; expected one of {sorted(_SPEC_KEYS)}")
    _check_plain(dict(data), "spec")  # types, finite numbers, depth
    name = _parse_name(data.get("name", "sweep"))
    scenario = _load_base(data.get("base", "paper"), base_dir)
    scenario_dir = scenario.base_dir
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ScenarioError("seed", "must be a whole number in [0, 2^63)", seed)
    reps = data.get("replicates", 1)
    if isinstance(reps, bool) or not isinstance(reps, int) or not 1 <= reps <= 1_000_000:
        raise ScenarioError("replicates", "must be a whole number in [1, 1e6]", reps)
    metrics = _parse_metrics(data.get("metrics", list(DEFAULT_METRICS)))
    topologies = _parse_topologies(_section(data, "topologies"), scenario.to_dict())

    base = scenario.to_dict()
    fixed = _parse_set(_section(data, "set"), base, topologies, scenario_dir)
    grid = _parse_grid(_section(data, "grid"), base, topologies, scenario_dir, reps)
    random = _parse_random_axes(_section(data, "random"), base, grid)
    return SweepSpec(
        name=name,
        base=base,
        base_dir=scenario_dir,
        seed=seed,
        replicates=reps,
        metrics=metrics,
        fixed=tuple(fixed),
        grid=tuple(grid),
        random=tuple(random),
        topologies=topologies,
        raw=json.loads(json.dumps(dict(data), default=str)),
    )


def _parse_name(name: Any) -> str:
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        raise ScenarioError(
            "name",
            "must be a plain file name of at most 100 letters, digits, - _ . not starting "
            "with '.' (the output folder is named after it)",
            name,
        )
    return name


def _load_base(base_ref: Any, base_dir: str) -> Any:
    """The base :class:`~toolkit.scenario.model.Scenario`: ``"paper"`` or a TOML path."""
    if not isinstance(base_ref, str) or not base_ref:
        raise ScenarioError("base", "must be 'paper' or a scenario TOML path", base_ref)
    if base_ref == "paper":
        return load_scenario()
    ref = Path(base_ref)
    return load_scenario(ref if ref.is_absolute() else Path(base_dir) / ref)


def _parse_set(
    section: Mapping[str, Any], base: dict[str, Any], topologies: Mapping, scenario_dir: str
) -> list[tuple[str, Any]]:
    """Apply ``[set]`` to ``base`` (in place); the ``(path, value)`` overrides."""
    fixed = []
    for path, value in section.items():
        where = f'set."{path}"'
        _check_plain(value, where)
        if path == "graph.topology":
            raise ScenarioError(where, "set the edges with [topologies] and a one-value grid")
        set_path(base, path, value, topologies, where)
        fixed.append((path, value))
    _validate(base, scenario_dir, "set")
    return fixed


def _parse_grid(
    section: Mapping[str, Any],
    base: dict[str, Any],
    topologies: Mapping,
    scenario_dir: str,
    reps: int,
) -> list[GridAxis]:
    """The grid axes, each value tried on the base scenario; the run count checked."""
    grid = []
    for path, values in section.items():
        where = f'grid."{path}"'
        if not isinstance(values, list) or not values:
            raise ScenarioError(where, "must be a non-empty list of values", values)
        if len(values) > MAX_AXIS_VALUES:
            raise ScenarioError(where, f"at most {MAX_AXIS_VALUES} values", len(values))
        if len({digest(v) for v in values}) != len(values):
            raise ScenarioError(where, "values must be distinct", values)
        for k, v in enumerate(values):
            _check_plain(v, f"{where}[{k}]")
            trial = copy.deepcopy(base)
            set_path(trial, path, v, topologies, f"{where}[{k}]")
            _validate(trial, scenario_dir, f"{where}[{k}]")
        grid.append(GridAxis(path, tuple(values)))
    n_runs = math.prod(len(a.values) for a in grid) * reps
    if n_runs > MAX_RUNS:
        raise ScenarioError(
            "grid",
            f"{n_runs} runs (grid points x replicates), more than {MAX_RUNS}; split the study "
            "into several sweeps, or use fewer values or replicates",
            n_runs,
        )
    return grid


def _parse_random_axes(
    section: Mapping[str, Any], base: dict[str, Any], grid: list[GridAxis]
) -> list[RandomAxis]:
    """The random axes, each drawn once from the base scenario to check it."""
    random = []
    for path, dist in section.items():
        where = f'random."{path}"'
        if path in (a.path for a in grid):
            raise ScenarioError(where, "is also a grid axis; sweep a path one way", dist)
        if path == "graph.topology":
            raise ScenarioError(where, "sweep topologies on the grid", dist)
        axis = _parse_random(path, dist, where)
        path_leaves(base, path, where)  # the path must exist
        draw_axis(copy.deepcopy(base), axis, np.random.default_rng(0), where)
        random.append(axis)
    return random


def _section(data: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise ScenarioError(key, "must be a table", value)
    return value


def _metric_names() -> tuple[str, ...]:
    from toolkit.records.metrics import Metrics

    return (*(f.name for f in dataclasses.fields(Metrics)), *TAIL_METRICS)


def _parse_metrics(value: Any) -> tuple[str, ...]:
    known = _metric_names()
    if not isinstance(value, list):
        raise ScenarioError("metrics", "must be a list of metric names", value)
    out = []
    for i, m in enumerate(value):
        if m in RENAMED_METRICS:
            raise ScenarioError(
                f"metrics[{i}]",
                f"renamed {RENAMED_METRICS[m]!r}: metric windows are set by the scenario's "
                "[metrics] table (transient, settled, steady) instead of fixed 3, 5 and 10 s",
                m,
            )
        if m not in known:
            raise ScenarioError(f"metrics[{i}]", f"unknown metric; choose from {list(known)}", m)
        if m not in out and m not in TIME_COLUMNS and m != "status":
            out.append(m)
    for m in ("rms_z1_tail", "leader_error_tail", "barrier_violations"):  # the summary's
        if m not in out:
            out.append(m)
    return tuple(out)


def _parse_topologies(t: Mapping[str, Any], base: dict[str, Any]) -> dict[str, tuple]:
    # a delay may be a model table (toolkit.channel.delay): compared by its JSON form
    delays = {json.dumps(e["delay"], sort_keys=True) for e in base["graph"]["edges"]}
    default = json.loads(delays.pop()) if len(delays) == 1 else None
    out = {}
    for name, edges in t.items():
        where = f"topologies.{name}"
        if not isinstance(edges, list) or not edges:
            raise ScenarioError(where, "must be a non-empty list of edges", edges)
        norm = []
        for i, e in enumerate(edges):
            w = f"{where}[{i}]"
            if isinstance(e, list) and len(e) in (2, 3):
                src, dst, delay = e[0], e[1], e[2] if len(e) == 3 else default
            elif isinstance(e, Mapping) and {"from", "to"} <= set(e):
                src, dst, delay = e["from"], e["to"], e.get("delay", default)
            else:
                raise ScenarioError(
                    w, 'must be ["from", "to"], ["from", "to", delay] or a table', e
                )
            if delay is None:
                raise ScenarioError(w, "the base edges have different delays; give this one", e)
            norm.append({"from": src, "to": dst, "delay": delay})
        trial = copy.deepcopy(base)
        trial["graph"]["edges"] = norm
        _validate(trial, ".", where)
        out[name] = tuple(norm)
    return out


def _parse_random(path: str, dist: Any, where: str) -> RandomAxis:
    if not isinstance(dist, Mapping) or len(dist) != 1 or next(iter(dist)) not in DISTRIBUTIONS:
        raise ScenarioError(
            where, "must be one of {normal = STD}, {uniform = [LO, HI]}, {choice = [...]}", dist
        )
    kind, p = next(iter(dist.items()))
    if kind == "normal":
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0 <= p < math.inf:
            raise ScenarioError(where + ".normal", "must be a standard deviation >= 0", p)
        params: tuple[Any, ...] = (float(p),)
    elif kind == "uniform":
        ok = isinstance(p, list) and len(p) == 2
        ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in p)
        if not ok or not (math.isfinite(p[0]) and math.isfinite(p[1]) and p[0] <= p[1]):
            raise ScenarioError(where + ".uniform", "must be [low, high] with low <= high", p)
        params = (float(p[0]), float(p[1]))
    else:
        if not isinstance(p, list) or not p:
            raise ScenarioError(where + ".choice", "must be a non-empty list of options", p)
        for k, v in enumerate(p):
            _check_plain(v, f"{where}.choice[{k}]")
        params = tuple(p)
    return RandomAxis(path, kind, params)


def _check_plain(value: Any, where: str, depth: int = 0) -> None:
    if depth > MAX_DEPTH:
        raise ScenarioError(where, f"nested more than {MAX_DEPTH} levels deep")
    if isinstance(value, bool | str):
        return
    if isinstance(value, int):
        if abs(value) > MAX_INT:
            raise ScenarioError(where, f"a whole number beyond +-2^63 ({value.bit_length()} bits)")
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ScenarioError(where, "must be finite", value)
        return
    if isinstance(value, list):
        for k, v in enumerate(value):
            _check_plain(v, f"{where}[{k}]", depth + 1)
        return
    if isinstance(value, Mapping):
        for k, v in value.items():
            _check_plain(v, f"{where}.{k}", depth + 1)
        return
    raise ScenarioError(
        where, f"must be a number, string, boolean, list or table, not {type(value).__name__}"
    )


def _validate(data: dict[str, Any], base_dir: str, where: str) -> None:
    """Parse ``data`` as a scenario; re-raise errors with ``where`` in front."""
    plain = copy.deepcopy(data)
    for i, f in enumerate(plain.get("followers", [])):
        s = f.pop("mass_scale", 1.0)
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0 < s < math.inf:
            raise ScenarioError(f"{where}: followers[{i}].mass_scale", "must be a number > 0", s)
    try:
        parse_scenario(plain, base_dir=base_dir)
    except ScenarioError as exc:
        message = str(exc).removeprefix(f"{exc.field}: ")
        raise ScenarioError(f"{where}: {exc.field}", message) from exc
