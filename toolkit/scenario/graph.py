"""The ``[graph]`` section: edges with their channels (:mod:`toolkit.channel`) and the
switching schedule (:mod:`toolkit.control.switching`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from toolkit.channel import spec as channel_spec
from toolkit.channel.spec import ChannelSpec
from toolkit.control.graph import Edge
from toolkit.control.switching import Switching
from toolkit.errors import ScenarioError, ToolkitError
from toolkit.scenario.limits import MAX_EDGES
from toolkit.scenario.values import _known, _num, _str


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
