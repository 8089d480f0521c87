"""The sweep as data: its axes, its runs and the table's columns.

A :class:`SweepSpec` is built by :func:`toolkit.sweep.parse.parse_sweep`; it expands
into :class:`RunPlan` runs, replicate-major, each with a stable id.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import itertools
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolkit.sweep.paths import _apply, _digest, _draw, _key, _leaves
from toolkit.sweep.table import _cell, shape_of, table_columns

DEFAULT_METRICS = (
    "rms_z1_tail",
    "leader_error_tail",
    "rms_leader_error_tail",
    "rms_z1_steady",
    "max_z1_transient",
    "max_tau_transient",
    "torque_tv_settled",
    "barrier_violations",
    "min_barrier_margin",
    "duration",
)
"""Metrics kept when the spec does not say."""

SPECIAL_PATHS = ("graph.delay", "graph.topology")
"""Paths that are not plain fields of ``Scenario.to_dict()``."""

MAX_RUNS = 100_000
"""Most runs one sweep may have (its table and summary stay a few hundred MB at most)."""
MAX_AXIS_VALUES = 10_000
"""Most values one grid axis may have."""
MAX_SPEC_BYTES = 1 * 2**20
"""Largest accepted sweep spec file [bytes]."""
MAX_DEPTH = 16
"""Deepest nesting of lists and tables accepted in a sweep spec."""
MAX_INT = 2**63
"""Largest whole number (in magnitude) accepted in a sweep spec."""

_DISTRIBUTIONS = ("normal", "uniform", "choice")
_FIXED_COLUMNS = ("status", "fault_kind", "fault_time", "fault_message")
_TIME_COLUMNS = ("wall_time", "worker_time")


@dataclass(frozen=True)
class GridAxis:
    """One grid axis.

    Attributes:
        path: Dotted scenario path, as written in the spec.
        values: The values, in spec order.
    """

    path: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class RandomAxis:
    """One random axis, drawn per replicate.

    Attributes:
        path: Dotted scenario path, as written in the spec.
        dist: ``"normal"`` (additive noise), ``"uniform"`` or ``"choice"``.
        params: ``(std,)``, ``(low, high)`` or the options.
    """

    path: str
    dist: str
    params: tuple[Any, ...]


@dataclass(frozen=True)
class RunPlan:
    """One expanded run.

    Attributes:
        run_id: Stable id: hash of base fingerprint, seed, replicate and values.
        index: Position in the expansion order (replicate-major).
        replicate: Replicate index ``r`` (child seed ``SeedSequence(seed, spawn_key=(r,))``).
        values: ``(column, value)`` per axis: the grid value, or the drawn value(s).
        data: The scenario in ``to_dict`` form, possibly with ``mass_scale`` keys
            on followers.
    """

    run_id: str
    index: int
    replicate: int
    values: tuple[tuple[str, Any], ...]
    data: dict[str, Any] = field(repr=False, compare=False)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep. Build with :func:`load_sweep` or :func:`parse_sweep`.

    Attributes:
        name: Short name (default output folder ``sweeps/<name>``).
        base: The base scenario in ``to_dict`` form, ``[set]`` applied.
        base_dir: Folder the base scenario's relative URDF paths resolve against.
        seed: Root seed of every run's ``SeedSequence``.
        replicates: Random draws per grid point.
        metrics: Names of the metrics kept in the table.
        fixed: ``[set]`` overrides, ``(path, value)``.
        grid: Grid axes, in spec order.
        random: Random axes, in spec order.
        topologies: Named edge lists, in ``to_dict`` form.
        raw: The spec as plain data (written to the manifest).
    """

    name: str
    base: dict[str, Any] = field(repr=False)
    base_dir: str
    seed: int
    replicates: int
    metrics: tuple[str, ...]
    fixed: tuple[tuple[str, Any], ...]
    grid: tuple[GridAxis, ...]
    random: tuple[RandomAxis, ...]
    topologies: Mapping[str, tuple[dict[str, Any], ...]] = field(repr=False)
    raw: Mapping[str, Any] = field(repr=False, compare=False, default_factory=dict)

    @property
    def fingerprint(self) -> str:
        """Hash of the base scenario (after ``[set]``): 16 hex digits."""
        return _digest(self.base)[:16]

    @property
    def n_runs(self) -> int:
        """The number of runs, the product of the grid sizes times the replicates."""
        return math.prod(len(a.values) for a in self.grid) * self.replicates

    @property
    def columns(self) -> tuple[str, ...]:
        """Columns of ``runs.csv``."""
        axes = [a.path for a in self.grid] + [a.path for a in self.random]
        return (
            "run_id",
            "replicate",
            "seed",
            *axes,
            *_FIXED_COLUMNS,
            *self.metrics,
            *_TIME_COLUMNS,
        )

    @functools.cached_property
    def layout(self) -> dict[str, tuple[int, ...]]:
        """Shape of each list-valued column of ``runs.csv`` (one real column per element).

        Per-joint metrics have one entry per joint index (the most joints of any
        follower); a grid axis takes the common shape of its values; a random axis
        the shape of a draw from the base scenario. Ragged values get no layout
        (they are written as JSON).
        """
        from toolkit.records.metrics import Metrics

        joints = max(len(f.get("q0", ())) for f in self.base["followers"])
        per_joint = {f.name for f in dataclasses.fields(Metrics) if "list" in str(f.type)}
        out = {m: (joints,) for m in self.metrics if m in per_joint and joints > 1}
        for a in self.grid:
            shape = shape_of(list(a.values))
            if shape:
                out[a.path] = shape
        for a in self.random:
            probe = _draw(copy.deepcopy(self.base), a, np.random.default_rng(0))
            shape = shape_of([probe])
            if shape:
                out[a.path] = shape
        return out

    @property
    def table_header(self) -> list[str]:
        """The header of ``runs.csv``: :attr:`columns` with list columns expanded."""
        return table_columns(self.columns, self.layout)

    def base_value(self, path: str) -> Any:
        """The base scenario's value at ``path`` (first match), e.g. ``"controller.law"``."""
        if path == "graph.delay":
            return self.base["graph"]["edges"][0]["delay"]
        leaves = _leaves(self.base, path, path)
        return leaves[0][0].get(leaves[0][1], 1.0)

    def runs(self) -> Iterator[RunPlan]:
        """Every run, replicate-major (replicate 0 covers the whole grid first)."""
        sizes = [range(len(a.values)) for a in self.grid]
        index = 0
        for r in range(self.replicates):
            for combo in itertools.product(*sizes):
                yield self._plan(index, r, combo)
                index += 1

    def _plan(self, index: int, r: int, combo: Sequence[int]) -> RunPlan:
        data = copy.deepcopy(self.base)
        values: list[tuple[str, Any]] = []
        chosen = {a.path: a.values[k] for a, k in zip(self.grid, combo, strict=True)}
        if "graph.topology" in chosen:  # first: a swept delay applies to its edges
            _apply(data, "graph.topology", chosen["graph.topology"], self.topologies)
        for a in self.grid:
            if a.path != "graph.topology":
                _apply(data, a.path, chosen[a.path], self.topologies)
            values.append((a.path, chosen[a.path]))
        for a in self.random:
            rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(r, _key(a))))
            values.append((a.path, _draw(data, a, rng)))
        run_id = _digest(
            {"base": self.fingerprint, "seed": self.seed, "replicate": r, "values": values}
        )[:16]
        return RunPlan(run_id, index, r, tuple(values), data)


def describe(spec: SweepSpec) -> str:
    """A few lines saying what the sweep runs (for ``--dry-run``)."""
    lines = [
        f"{spec.name}: {spec.n_runs} runs = "
        + " x ".join([*(str(len(a.values)) for a in spec.grid), f"{spec.replicates} replicates"]),
        f"base fingerprint {spec.fingerprint}, seed {spec.seed}, horizon "
        f"{spec.base['sim']['horizon']} s",
    ]
    lines += [f"  set    {p} = {_cell(v)}" for p, v in spec.fixed]
    lines += [f"  grid   {a.path}: {', '.join(_cell(v) for v in a.values)}" for a in spec.grid]
    lines += [f"  random {a.path}: {a.dist} {list(a.params)}" for a in spec.random]
    lines.append(f"  metrics: {', '.join(spec.metrics)}")
    return "\n".join(lines)
