"""The :class:`Scenario`: one validated experiment, built from its sections, and its
plain-data form (:meth:`Scenario.to_dict`, which :func:`~toolkit.scenario.load.parse_scenario`
reads back)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolkit.channel.spec import ChannelSpec
from toolkit.control.graph import CommunicationGraph, Edge
from toolkit.control.switching import Switching
from toolkit.scenario.constraint import ConstraintSpec, constraint_dict
from toolkit.scenario.controller import ControllerSpec, controller_dict, law_named
from toolkit.scenario.followers import FollowerSpec, follower_dict
from toolkit.scenario.leader import LeaderSpec, leader_dict
from toolkit.scenario.observer import ObserverSpec, observer_dict, parse_compensation
from toolkit.scenario.sim import MetricsSpec, SimSpec, metrics_dict, sim_dict


@dataclass(frozen=True)
class Scenario:
    """A validated experiment. Build with :func:`~toolkit.scenario.load.load_scenario` or
    :func:`~toolkit.scenario.load.parse_scenario`.

    Attributes:
        name: Short name, used for output files.
        followers: The team.
        edges: Graph edges with delays.
        leader: Exosystem and default output map.
        constraint: Output constraints.
        controller: Laws and gains.
        observer: Observer options.
        sim: Time grid and plant options.
        base_dir: Folder relative URDF paths are resolved against.
        metrics: Metric windows (``[metrics]``).
    """

    name: str
    followers: tuple[FollowerSpec, ...]
    edges: tuple[Edge, ...]
    leader: LeaderSpec
    constraint: ConstraintSpec
    controller: ControllerSpec
    observer: ObserverSpec
    sim: SimSpec
    base_dir: str = field(default=".", compare=False)
    metrics: MetricsSpec = MetricsSpec()  # noqa: RUF009 (frozen)
    channel: ChannelSpec = field(default_factory=ChannelSpec)
    switching: Switching | None = None

    @property
    def packet_mode(self) -> bool:
        """Whether the run takes timestamped packets (:mod:`toolkit.channel.packets`):
        any non-ideal edge, or age-based compensation."""
        return not self.channel.ideal or self.observer.mode == "age"

    def graph(self) -> CommunicationGraph:
        """The validated communication graph."""
        return CommunicationGraph([f.name for f in self.followers], self.edges)

    def output_map(self, i: int) -> np.ndarray:
        """``F_i`` of follower ``i``. Shape (p_i, m)."""
        F = self.followers[i].F
        return np.array(self.leader.F if F is None else F, dtype=float)

    def with_run(self, law: str | None = None, compensate: bool | str | None = None) -> Scenario:
        """A copy with another law or observer compensation (``False``, ``True`` or ``"age"``)."""
        ctrl, obs = self.controller, self.observer
        if law is not None:
            law_named(law, "controller.law")
            ctrl = dataclasses.replace(ctrl, law=law)
        if compensate is not None:
            on, advance = parse_compensation(compensate, "compensate")
            obs = dataclasses.replace(obs, compensate=on, advance=advance)
        return dataclasses.replace(self, controller=ctrl, observer=obs)

    def _edge_dicts(self, edges) -> list[dict[str, Any]]:
        return [
            {"from": e.source, "to": e.target, **self.channel.of(e.source, e.target).to_dict()}
            for e in edges
        ]

    def _schedule_dict(self) -> dict[str, Any]:
        sw = self.switching
        if sw is None:
            return {}
        out: dict[str, Any] = {
            "schedule": [
                {"at": at, "edges": self._edge_dicts(es)}
                for at, es in zip(sw.times, sw.edge_sets, strict=True)
            ]
        }
        if sw.period is not None:
            out["schedule_period"] = sw.period
        return out

    def to_dict(self) -> dict[str, Any]:
        """Normalised plain-data form; :func:`~toolkit.scenario.load.parse_scenario` reads
        it back."""
        return {
            "name": self.name,
            "followers": [follower_dict(f, self.leader.posture is None) for f in self.followers],
            "graph": {
                "edges": self._edge_dicts(self.edges),
                "seed": self.channel.seed,
                **self._schedule_dict(),
            },
            "leader": leader_dict(self.leader),
            "constraint": constraint_dict(self.constraint),
            "controller": controller_dict(self.controller),
            "observer": observer_dict(self.observer),
            "sim": sim_dict(self.sim),
            "metrics": metrics_dict(self.metrics),
        }
