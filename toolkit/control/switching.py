"""Switching topologies: which edge set is active when (``[[graph.schedule]]``).

A schedule is a list of entries ``(at [s], edges)``, sorted by ``at``; from
``at`` until the next entry's ``at``, the entry's edges are the graph. Before
the first entry the scenario's ``graph.edges`` hold. With a period ``P``
(``graph.schedule_period``), every ``at`` lies in ``[0, P)`` and the pattern
repeats: at time ``t`` the entry with the largest ``at <= t mod P`` is active.

Assumption 1 (a directed path from the leader to every follower) is checked
per interval and, for a periodic schedule, *jointly* over one period (the
union of the period's edge sets); :meth:`Switching.assumption` says which held.
A follower that hears nobody in an interval runs its observer open loop there
(``d_i = 0``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

from toolkit.control.graph import CommunicationGraph, Edge


@dataclass(frozen=True)
class Switching:
    """A switching topology.

    Attributes:
        followers: Follower names, in team order.
        base: Edges before the first entry.
        times: Start of each entry [s], strictly increasing.
        edge_sets: Each entry's edges.
        period: Repeat period [s], or ``None`` for a one-off schedule.
    """

    followers: tuple[str, ...]
    base: tuple[Edge, ...]
    times: tuple[float, ...]
    edge_sets: tuple[tuple[Edge, ...], ...]
    period: float | None = None

    def graphs(self) -> list[CommunicationGraph]:
        """The graph of the base set, then of each entry (Assumption 1 not required)."""
        sets = (self.base, *self.edge_sets)
        return [CommunicationGraph(self.followers, s, require_reachable=False) for s in sets]

    def iter_intervals(self, horizon: float) -> Iterator[tuple[float, int]]:
        """``(start [s], graph index)`` over ``[0, horizon]``, one at a time; index 0 is the
        base set.

        A periodic schedule's starts are ``c P + at`` for cycle ``c``: computed as they are
        needed, so a fast period over a long horizon holds nothing but the cycle counter.
        """
        if not self.times or self.times[0] > 0:
            yield (0.0, 0)
        if self.period is None:
            yield from ((t, k + 1) for k, t in enumerate(self.times) if t < horizon)
            return
        P = self.period
        for c in range(math.ceil(horizon / P) + 1):
            for k, t in enumerate(self.times):
                start = c * P + t
                if start < horizon:
                    yield (start, k + 1)

    def intervals(self, horizon: float) -> list[tuple[float, int]]:
        """``(start [s], graph index)`` over ``[0, horizon]`` as a list (see
        :meth:`iter_intervals`, which a run uses)."""
        return list(self.iter_intervals(horizon))

    def iter_switch_steps(self, step: float, n_steps: int) -> Iterator[tuple[int, int]]:
        """``(first step, graph index)`` of each interval on the step grid, one at a time.

        Intervals rounding to the same step keep the last one; none starts at or after
        ``n_steps``.
        """
        pending: tuple[int, int] | None = None
        for start, g in self.iter_intervals(n_steps * step):
            k = round(start / step)
            if pending is not None and pending[0] == k:
                pending = (k, g)
            elif k < n_steps:
                if pending is not None:
                    yield pending
                pending = (k, g)
        if pending is not None:
            yield pending

    def switch_steps(self, step: float, n_steps: int) -> list[tuple[int, int]]:
        """``(first step, graph index)`` of each interval, on the step grid, as a list (see
        :meth:`iter_switch_steps`, which a run uses)."""
        return list(self.iter_switch_steps(step, n_steps))

    def assumption(self) -> dict:
        """Which form of Assumption 1 held.

        Returns:
            ``per_interval``: one ``{"at", "unreachable"}`` per entry (and the base set
            when it is used); ``every_interval``: each interval's graph reaches every
            follower; ``jointly``: the union over a period (periodic) or over the
            whole schedule reaches every follower; ``periodic``.
        """
        graphs = self.graphs()
        used = [0] if not self.times or self.times[0] > 0 else []
        used += list(range(1, len(graphs)))
        starts = [0.0, *self.times]
        per = [{"at": starts[g], "unreachable": list(graphs[g].unreachable)} for g in used]
        union = {(e.source, e.target): e for g in used for e in (self.base, *self.edge_sets)[g]}
        joint = CommunicationGraph(self.followers, list(union.values()), require_reachable=False)
        return {
            "per_interval": per,
            "every_interval": all(not p["unreachable"] for p in per),
            "jointly": not joint.unreachable,
            "jointly_unreachable": list(joint.unreachable),
            "periodic": self.period is not None,
        }


__all__ = ["Switching"]
