"""What a sweep varies and how each run's scenario is derived.

A :class:`SweepSpec` (built by :func:`toolkit.sweep.parse.parse_sweep`) holds the base
scenario in its ``to_dict`` form and the axes; it expands into :class:`RunPlan` runs,
replicate-major, each with a stable id (:func:`digest`). A run's scenario is the
base with each grid value set (:func:`set_path`) and each random axis drawn
(:func:`draw_axis`) at the dotted paths of the spec (:func:`path_leaves`). The
table's columns follow from the axes and metrics.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
import itertools
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolkit.errors import ScenarioError
from toolkit.sweep.table import format_cell, shape_of, table_columns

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

EDGE_PATHS = ("graph.delay", "graph.loss", "graph.send_every", "graph.send_rate")
"""Sweep paths that set one channel field on every edge (see :mod:`toolkit.scenario.channel`)."""

DISTRIBUTIONS = ("normal", "uniform", "choice")
"""Distributions of a random axis (``[random]``)."""
_FIXED_COLUMNS = ("status", "fault_kind", "fault_time", "fault_message")
TIME_COLUMNS = ("wall_time", "worker_time")
"""Timing columns of ``runs.csv`` [s]: the loop's wall time and the whole run in the worker."""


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
        return digest(self.base)[:16]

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
            *TIME_COLUMNS,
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
            probe = draw_axis(copy.deepcopy(self.base), a, np.random.default_rng(0))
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
        leaves = path_leaves(self.base, path, path)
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
            set_path(data, "graph.topology", chosen["graph.topology"], self.topologies)
        for a in self.grid:
            if a.path != "graph.topology":
                set_path(data, a.path, chosen[a.path], self.topologies)
            values.append((a.path, chosen[a.path]))
        for a in self.random:
            rng = np.random.default_rng(
                np.random.SeedSequence(self.seed, spawn_key=(r, axis_key(a)))
            )
            values.append((a.path, draw_axis(data, a, rng)))
        run_id = digest(
            {"base": self.fingerprint, "seed": self.seed, "replicate": r, "values": values}
        )[:16]
        return RunPlan(run_id, index, r, tuple(values), data)


# ----------------------------------------------------------------------------- paths


def _select(node: Any, token: str, where: str) -> list[Any]:
    if isinstance(node, list):
        if token == "*":
            return list(range(len(node)))
        if token.isdigit():
            if int(token) >= len(node):
                raise ScenarioError(where, f"index {token} out of range ({len(node)} entries)")
            return [int(token)]
        hits = [i for i, x in enumerate(node) if isinstance(x, Mapping) and x.get("name") == token]
        if not hits:
            raise ScenarioError(where, f"no entry named {token!r}; give an index, '*' or a name")
        return hits
    if isinstance(node, dict):
        if token == "*":
            return list(node)
        if token not in node:
            raise ScenarioError(where, f"no such scenario field {token!r}; fields: {sorted(node)}")
        return [token]
    raise ScenarioError(where, f"cannot go into {token!r}: the value there is not a table or list")


def path_leaves(data: dict[str, Any], path: str, where: str) -> list[tuple[Any, Any]]:
    """Where a dotted path points in a scenario's ``to_dict`` form.

    Args:
        data: The scenario as plain data (``Scenario.to_dict()``).
        path: A dotted path (see :mod:`toolkit.sweep`): table keys, list indices,
            ``*``, follower names; one of :data:`EDGE_PATHS`; or
            ``followers.<sel>.mass_scale``.
        where: The spec field, for messages.

    Returns:
        ``(container, key)`` pairs: ``container[key]`` is each designated value
        (``mass_scale`` may be missing: it defaults to 1).

    Raises:
        ScenarioError: The path names nothing in ``data``.
    """
    if path in EDGE_PATHS:  # one channel field of every edge
        return [(e, path.removeprefix("graph.")) for e in data["graph"]["edges"]]
    tokens = path.split(".")
    if not all(tokens):
        raise ScenarioError(where, "not a dotted path like 'sim.disturbance'", path)
    if tokens[-1] == "mass_scale":
        if len(tokens) != 3 or tokens[0] != "followers":
            raise ScenarioError(where, "mass_scale is a follower field: followers.<sel>.mass_scale")
        return [
            (f, "mass_scale")
            for f in (data["followers"][i] for i in _select(data["followers"], tokens[1], where))
        ]
    nodes = [data]
    for pos, tok in enumerate(tokens[:-1]):
        nxt = tokens[pos + 1]
        children = []
        for n in nodes:
            kids = [n[k] for k in _select(n, tok, where)]
            if tok == "*" and isinstance(n, dict):  # keys whose value has the next field
                kids = [c for c in kids if _has(c, nxt)]
            children += kids
        if not children:
            raise ScenarioError(where, f"no scenario field matches {'.'.join(tokens[: pos + 2])}")
        nodes = children
    return [(n, k) for n in nodes for k in _select(n, tokens[-1], where)]


def _has(node: Any, token: str) -> bool:
    return isinstance(node, list) or (isinstance(node, dict) and (token == "*" or token in node))


def set_path(
    data: dict[str, Any],
    path: str,
    value: Any,
    topologies: Mapping[str, tuple],
    where: str | None = None,
) -> None:
    """Set ``path`` to ``value`` in ``data`` (in place; every match gets a copy).

    Args:
        data: The scenario as plain data.
        path: A dotted path (:func:`path_leaves`), or ``graph.topology``.
        value: The value to set; for ``graph.topology``, a name in ``topologies``.
        topologies: Named edge lists, in ``to_dict`` form.
        where: The spec field, for messages (default ``path``).

    Raises:
        ScenarioError: The path names nothing, or the topology is unknown.
    """
    where = where or path
    if path == "graph.topology":
        if value not in topologies:
            raise ScenarioError(where, f"unknown topology; [topologies] has {sorted(topologies)}")
        data["graph"]["edges"] = copy.deepcopy(list(topologies[value]))
        return
    for container, key in path_leaves(data, path, where):
        container[key] = copy.deepcopy(value)


def axis_key(axis: RandomAxis) -> int:
    """The axis's part of its draws' ``spawn_key``: 4 bytes of the SHA-256 of its path."""
    return int.from_bytes(hashlib.sha256(axis.path.encode()).digest()[:4], "little")


def draw_axis(
    data: dict[str, Any], axis: RandomAxis, rng: np.random.Generator, where: str = ""
) -> Any:
    """Draw a random axis into ``data`` (in place), each matched value independently.

    Args:
        data: The scenario as plain data.
        axis: The axis: ``normal`` adds noise to the base value, ``uniform``
            replaces it by a draw of the same shape, ``choice`` by an option.
        rng: The replicate's generator for this axis.
        where: The spec field, for messages (default ``random."<path>"``).

    Returns:
        The drawn value, or the list of them when the path matches several.

    Raises:
        ScenarioError: A normal or uniform draw of a non-numeric field.
    """
    where = where or f'random."{axis.path}"'
    drawn = []
    for container, key in path_leaves(data, axis.path, where):
        base = container.get(key, 1.0 if key == "mass_scale" else None)
        if axis.dist == "choice":
            new = copy.deepcopy(axis.params[int(rng.integers(len(axis.params)))])
        else:
            try:
                arr = np.asarray(base, dtype=float)
            except (TypeError, ValueError) as exc:
                raise ScenarioError(
                    where, "a normal or uniform draw needs a numeric field", base
                ) from exc
            if axis.dist == "normal":
                arr = arr + rng.normal(0.0, axis.params[0], arr.shape)
            else:
                arr = rng.uniform(axis.params[0], axis.params[1], arr.shape)
            new = arr.tolist()
        container[key] = new
        drawn.append(new)
    return drawn[0] if len(drawn) == 1 else drawn


def digest(obj: Any) -> str:
    """SHA-256 (hex) of plain data's canonical JSON form (sorted keys): ids and fingerprints."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def describe(spec: SweepSpec) -> str:
    """A few lines saying what the sweep runs (for ``--dry-run``)."""
    lines = [
        f"{spec.name}: {spec.n_runs} runs = "
        + " x ".join([*(str(len(a.values)) for a in spec.grid), f"{spec.replicates} replicates"]),
        f"base fingerprint {spec.fingerprint}, seed {spec.seed}, horizon "
        f"{spec.base['sim']['horizon']} s",
    ]
    lines += [f"  set    {p} = {format_cell(v)}" for p, v in spec.fixed]
    lines += [
        f"  grid   {a.path}: {', '.join(format_cell(v) for v in a.values)}" for a in spec.grid
    ]
    lines += [f"  random {a.path}: {a.dist} {list(a.params)}" for a in spec.random]
    lines.append(f"  metrics: {', '.join(spec.metrics)}")
    return "\n".join(lines)
