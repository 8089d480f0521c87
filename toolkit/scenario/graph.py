"""The ``[graph]`` section: edges with their channels (read by :mod:`toolkit.scenario.channel`
into :mod:`toolkit.channel` models) and the switching schedule
(:mod:`toolkit.control.switching`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from toolkit.channel.spec import ChannelSpec, EdgeChannel
from toolkit.control.graph import Edge
from toolkit.control.switching import Switching
from toolkit.errors import ScenarioError, ToolkitError
from toolkit.scenario.caps import MAX_EDGES
from toolkit.scenario.channel import EDGE_KEYS, parse_edge_channel, parse_seed
from toolkit.scenario.trace import TraceReader
from toolkit.scenario.values import known_keys, number, string


def parse_edges(
    t: Mapping[str, Any],
    step: float,
    n: int | None = None,
    base_dir: str = ".",
    horizon: float | None = None,
) -> tuple[tuple[Edge, ...], ChannelSpec, tuple[tuple[float, tuple[Edge, ...]], ...], float | None]:
    """``[graph]``: edges (each with its nominal delay), every edge's channel
    (:mod:`toolkit.scenario.channel`), and the switching schedule's entries and period
    (:mod:`toolkit.control.switching`).

    Args:
        t: The table.
        step: Integrator step [s].
        n: Followers (caps the edge count at ``n (n + 1)``), or ``None``.
        base_dir: Folder a trace delay's file resolves against.
        horizon: The run's horizon [s] a trace must reach, or ``None``.

    Raises:
        ScenarioError: naming the offending field.
    """
    known_keys(t, "graph.", {"edges", "seed", "schedule", "schedule_period"} | EDGE_KEYS)
    common = {k: t[k] for k in EDGE_KEYS if k in t}
    trace = TraceReader(base_dir, step, horizon)
    default = parse_edge_channel(common, "graph", step, EdgeChannel(), edge=False, trace=trace)
    seed = parse_seed(t, "graph.seed")
    most = MAX_EDGES if n is None else min(MAX_EDGES, n * (n + 1))
    channels: dict[tuple[str, str], EdgeChannel] = {}
    edges = _parse_edge_list(t.get("edges"), "graph.edges", (step, trace), default, most, channels)
    entries, period = _parse_schedule(t, (step, trace), default, most, channels)
    trace.check_missing()
    return edges, ChannelSpec(seed, tuple(channels.items())), entries, period


def _parse_edge_list(
    raw: Any,
    where_list: str,
    grid: tuple[float, TraceReader],
    default: EdgeChannel,
    most: int,
    channels: dict[tuple[str, str], EdgeChannel],
) -> tuple[Edge, ...]:
    """A list of edges; each edge's channel goes into ``channels`` (one channel per edge).
    ``grid``: the integrator step [s] and the scenario's trace reader."""
    step, trace = grid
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
            known_keys(e, where + ".", {"from", "to"} | EDGE_KEYS)
            src, dst = e.get("from"), e.get("to")
            own = {k: e[k] for k in EDGE_KEYS if k in e}
        else:
            raise ScenarioError(
                where, 'must be ["from", "to"], ["from", "to", delay] or a table', e
            )
        src, dst = string(src, where + ".from"), string(dst, where + ".to")
        ch = parse_edge_channel(own, where, step, default, trace=trace, key=(src, dst))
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
    grid: tuple[float, TraceReader],
    default: EdgeChannel,
    most: int,
    channels: dict[tuple[str, str], EdgeChannel],
) -> tuple[tuple[tuple[float, tuple[Edge, ...]], ...], float | None]:
    """``[[graph.schedule]]`` entries ``(at [s], edges)`` and ``graph.schedule_period`` [s].
    ``grid``: the integrator step [s] and the scenario's trace reader."""
    step = grid[0]
    raw = t.get("schedule", [])
    if not isinstance(raw, list) or not all(isinstance(e, Mapping) for e in raw):
        raise ScenarioError("graph.schedule", "give [[graph.schedule]] tables of at and edges", raw)
    period = None
    if "schedule_period" in t:
        if not raw:
            raise ScenarioError(
                "graph.schedule_period", "a period needs [[graph.schedule]] entries"
            )
        period = number(t["schedule_period"], "graph.schedule_period", positive=True)
        if period < step:
            raise ScenarioError("graph.schedule_period", f"shorter than the step {step} s", period)
    entries: list[tuple[float, tuple[Edge, ...]]] = []
    for k, e in enumerate(raw):
        where = f"graph.schedule[{k}]"
        known_keys(e, where + ".", {"at", "edges"})
        if "at" not in e:
            raise ScenarioError(where + ".at", "missing: the time [s] this edge set starts")
        at = number(e["at"], where + ".at", nonneg=True)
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
            (at, _parse_edge_list(e.get("edges"), where + ".edges", grid, default, most, channels))
        )
    return tuple(entries), period


def build_switching(names, base, entries, period) -> Switching | None:
    """The switching topology of a schedule, checked: every edge set valid, and every
    follower reachable from the leader jointly (over the schedule, or over each period).

    Args:
        names: Follower names.
        base: The ``graph.edges`` set (before the first entry).
        entries: ``(at [s], edges)`` of ``[[graph.schedule]]`` (see :func:`parse_edges`).
        period: ``graph.schedule_period`` [s], or ``None``.

    Returns:
        The :class:`~toolkit.control.switching.Switching`, or ``None`` without a schedule.

    Raises:
        ScenarioError: at ``graph.schedule``.
    """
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
