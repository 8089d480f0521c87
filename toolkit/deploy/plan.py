"""What every agent of a deployment agrees on: the scenario as deployed, and each follower's plan.

Every process of a deployment reads the same scenario file with the same
overrides (:func:`deploy_scenario`), so they agree on the graph, the leader, the
channel models and the law without exchanging them. What only the plant side can
know (a follower's joint count and effort limits, and the law data sized by its
joint limits: gain matrix, constants) is handed to a follower once, before the
run, as a :class:`FollowerPlan`: a small JSON document written by the launcher
(:mod:`toolkit.deploy.planning`). The follower process itself never loads a robot
model.

This module imports no plant code: the follower process imports it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.deploy.timing import DEFAULT_TIMING, TIMINGS, Waits
from toolkit.errors import DeployError, ScenarioError
from toolkit.files import read_regular_file
from toolkit.scenario import Scenario, load_scenario, parse_scenario

DEFAULT_RATE = 200.0
"""Control rate [Hz] of a deployment whose scenario sets no ``controller.rate``."""
PLAN_FORMAT = "elteam-plan/1"
"""The format string of a follower plan."""
MAX_PLAN_BYTES = 16 * 2**20
"""Largest plan file read [bytes]."""


@dataclass(frozen=True)
class DeployedRun:
    """The overrides every agent applies to the scenario (the same on every host).

    Attributes:
        scenario: The scenario file, or ``None`` for the paper scenario.
        law: The law to deploy; ``None``: the scenario's ``controller.law``.
        compensate: Observer compensation (``False``, ``True``, ``"age"``); ``None``:
            the scenario's.
        rate: Control rate [Hz]; ``None``: the scenario's ``controller.rate``, else
            :data:`DEFAULT_RATE`.
        horizon: Run length [s]; ``None``: the scenario's horizon.
        timing: A key of :data:`~toolkit.deploy.timing.TIMINGS`: how the agents keep
            time with each other (``"agreement"``: lockstep, the traced twin's
            trajectory; ``"real-time"``: no waits, real-time priority, the deadlines).

    Raises:
        DeployError: an unknown ``timing``.
    """

    scenario: str | None = None
    law: str | None = None
    compensate: bool | str | None = None
    rate: float | None = None
    horizon: float | None = None
    timing: str = DEFAULT_TIMING

    def __post_init__(self) -> None:
        if self.timing not in TIMINGS:
            raise DeployError(f"timing {self.timing!r}: give one of {', '.join(TIMINGS)}")

    @property
    def waits(self) -> Waits:
        """The timing :attr:`timing` names (its waits, lockstep and priority)."""
        return TIMINGS[self.timing]

    def to_args(self) -> list[str]:
        """The command-line flags of :mod:`toolkit.deploy.agent` that give these overrides."""
        out = []
        if self.scenario is not None:
            out += ["--scenario", str(self.scenario)]
        if self.law is not None:
            out += ["--law", self.law]
        if self.compensate is not None:
            out += ["--compensate", json.dumps(self.compensate)]
        if self.rate is not None:
            out += ["--rate", repr(float(self.rate))]
        if self.horizon is not None:
            out += ["--horizon", repr(float(self.horizon))]
        if self.timing != DEFAULT_TIMING:
            out += ["--timing", self.timing]
        return out


def deploy_scenario(run: DeployedRun) -> Scenario:
    """The scenario as deployed: loaded, the overrides applied, checked for deployment.

    Raises:
        ScenarioError: naming the field of a bad override.
        DeployError: for what a deployment cannot run yet (a switching graph, a
            model-based law, sensor errors, a zero-delay follower edge), saying why.
    """
    base = load_scenario(run.scenario)
    data = base.to_dict()
    ctrl = data.setdefault("controller", {})
    if run.law is not None:
        ctrl["law"] = run.law
    rate = run.rate if run.rate is not None else base.controller.rate
    ctrl["rate"] = float(rate if rate is not None else DEFAULT_RATE)
    if run.horizon is not None:
        if not (isinstance(run.horizon, (int, float)) and math.isfinite(run.horizon)):
            raise ScenarioError("sim.horizon", "give a finite horizon [s]", run.horizon)
        data.setdefault("sim", {})["horizon"] = float(run.horizon)
    if run.compensate is not None:
        data.setdefault("observer", {})["compensate"] = run.compensate
    sc = parse_scenario(data, base_dir=base.base_dir)
    _check_deployable(sc)
    return sc


def _check_deployable(sc: Scenario) -> None:
    """Refuse what a deployment does not run (yet), with the reason and the mend."""
    from toolkit.control.laws import get_law

    if sc.switching is not None:
        raise DeployError(
            "a switching graph is not deployed yet: deploy one of its edge sets "
            "(a [graph] without [[graph.schedule]])"
        )
    if get_law(sc.controller.law).needs_nominal:
        raise DeployError(
            f"law {sc.controller.law!r} is model-based: a deployed follower has no plant "
            "model; deploy a model-free law (--law algorithm1, algorithm2, sign, pd, ...)"
        )
    if sc.controller.sensor.active:
        raise DeployError(
            "controller.sensor adds simulated sensor errors; a deployment measures the "
            "plant's own state: remove [controller.sensor] to deploy"
        )
    names = [f.name for f in sc.followers]
    for e in sc.edges:
        if e.source != "leader" and sc.channel.of(e.source, e.target).delay.bounds[0] <= 0.0:
            raise DeployError(
                f"edge {e.source} -> {e.target} may have a zero delay; over a real network "
                "every packet is late: give it a delay > 0 (graph.delay or the edge's own)"
            )
    if len(set(names)) != len(names):  # the scenario checks this; keys rely on it
        raise DeployError(f"follower names must be unique, got {names}")


def traced_twin(scenario: Scenario, trace_file: str | Path) -> Scenario:
    """The simulation that replays a deployment's measured timing: ``scenario`` with every
    edge's delay, loss and send times taken from ``trace_file`` (a deployment record or a
    CSV trace, :mod:`toolkit.scenario.trace`), each edge keeping its nominal delay."""
    data = scenario.to_dict()
    graph = data["graph"]
    for key in ("delay", "loss", "send_every", "send_rate", "jitter"):
        graph.pop(key, None)
    file = str(Path(trace_file).resolve())
    for e in graph["edges"]:
        nominal = scenario.channel.of(e["from"], e["to"]).delay.nominal
        for key in ("delay", "loss", "send_every", "send_rate"):
            e.pop(key, None)
        e["delay"] = {"kind": "trace", "file": file, "nominal": float(nominal)}
    return parse_scenario(data, base_dir=scenario.base_dir)


@dataclass(frozen=True)
class FollowerPlan:
    """One follower's plant-side numbers, handed to its process before the run.

    Attributes:
        name: Follower name.
        index: Its index in the team.
        p: Its joints.
        effort: Effort limits [N·m]. Shape (p,).
        gain_matrix: The law's gains per joint (``FollowerLaw.gain_matrix``).
            Shape (n_gains, p).
        consts: The law's constants (``FollowerLaw.consts``). 2-D.
        n_state: Length of the law's adaptive state.
        n_scratch: Length of the law's scratch.
        envelope_kind: ``0`` bounds on ``Z1``, ``1`` bounds on ``q``
            (:mod:`toolkit.sim.inputs`).
        envelope: Rows ``offset, amplitude, rate`` of the low then the high curve.
            Shape (6, p).
        law: The law's name (the plan is made for it).
    """

    name: str
    index: int
    p: int
    effort: np.ndarray
    gain_matrix: np.ndarray
    consts: np.ndarray
    n_state: int
    n_scratch: int
    envelope_kind: int
    envelope: np.ndarray
    law: str

    def to_json(self) -> str:
        """The plan as a JSON document (:func:`read_plan` reads it back)."""
        d: dict[str, Any] = {"format": PLAN_FORMAT}
        for k, v in self.__dict__.items():
            d[k] = v.tolist() if isinstance(v, np.ndarray) else v
        d["consts_shape"] = list(self.consts.shape)
        return json.dumps(d)

    @classmethod
    def from_json(cls, text: str, where: str = "plan") -> FollowerPlan:
        """Read a plan; any defect is a :class:`DeployError` naming ``where``."""
        try:
            d = json.loads(text)
            if d.get("format") != PLAN_FORMAT:
                raise ValueError(f"format {d.get('format')!r}, expected {PLAN_FORMAT!r}")
            p = int(d["p"])
            shape = tuple(int(x) for x in d["consts_shape"])
            consts = np.array(d["consts"], dtype=float).reshape(shape)
            plan = cls(
                str(d["name"]),
                int(d["index"]),
                p,
                np.array(d["effort"], dtype=float).reshape(p),
                np.array(d["gain_matrix"], dtype=float).reshape(-1, p),
                np.ascontiguousarray(consts),
                int(d["n_state"]),
                int(d["n_scratch"]),
                int(d["envelope_kind"]),
                np.array(d["envelope"], dtype=float).reshape(6, p),
                str(d["law"]),
            )
        except (ValueError, KeyError, TypeError) as exc:
            raise DeployError(f"{where}: not a follower plan ({exc}); make it again") from exc
        arrays = (plan.effort, plan.gain_matrix, plan.consts, plan.envelope)
        if not all(np.all(np.isfinite(a)) for a in arrays) or min(plan.n_state, plan.n_scratch) < 0:
            raise DeployError(f"{where}: the plan holds non-finite numbers or negative sizes")
        return plan


def read_plan(path: str | Path) -> FollowerPlan:
    """Read a plan file (a regular file of at most :data:`MAX_PLAN_BYTES`)."""
    text = read_regular_file(Path(path), MAX_PLAN_BYTES).decode("utf-8")
    return FollowerPlan.from_json(text, str(path))


__all__ = [
    "DEFAULT_RATE",
    "MAX_PLAN_BYTES",
    "PLAN_FORMAT",
    "DeployedRun",
    "FollowerPlan",
    "deploy_scenario",
    "read_plan",
    "traced_twin",
]
