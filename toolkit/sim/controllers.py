"""Each follower's law, from the scenario, packed for the compiled stage.

The scenario names the law by its registered name; its gains come from
``[controller.gains.<law>]`` and the follower's own overrides, its constants
(e.g. the RBF network) from the follower's joint limits. A model-based law also
gets a nominal model, built on the plant side from ``[controller.nominal]``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from toolkit.control.laws import FollowerContext, FollowerLaw, Law, get_law
from toolkit.control.laws.layout import FollowerSlots, PackedLayout, pack_layout
from toolkit.control.laws.native import law_address, team_address
from toolkit.control.laws.team import team_evaluator
from toolkit.errors import GainError, ScenarioError
from toolkit.plant.adapt import RobotOverrides
from toolkit.plant.nominal import NominalFollower, NominalModel
from toolkit.plant.robot import Robot
from toolkit.scenario import Scenario


def follower_laws(
    scenario: Scenario, robots: Sequence[Robot], auto: Sequence[dict] | None = None
) -> tuple[Law, list[FollowerLaw]]:
    """The scenario's law and each follower's data for it.

    ``auto``: per follower, gains derived from the model (``gains.<law> = "auto"``,
    :func:`toolkit.sim.tuning.auto_gains`); the hand-set ones are not among them.

    Raises:
        ScenarioError: for a gain that does not fit a follower, naming the field.
    """
    name = scenario.controller.law
    law = get_law(name)
    base = scenario.controller.gains_for(name)
    out = []
    for i, (spec, robot) in enumerate(zip(scenario.followers, robots, strict=True)):
        own = spec.gain_overrides(name)
        try:
            derived = dict(auto[i]) if auto is not None else {}
            gains = dataclasses.replace(base, **derived, **own) if own or derived else base
            lim = robot.limits
            ctx = FollowerContext(
                i,
                spec.name,
                robot.nv,
                np.asarray(lim.lower, float),
                np.asarray(lim.upper, float),
                np.asarray(lim.velocity, float),
                np.asarray(lim.effort, float),
                scenario.controller.network,
            )
            out.append(law.for_follower(gains, ctx))
        except GainError as exc:
            where = f"followers[{i}].gains" if exc.field in own else "controller.gains"
            raise ScenarioError(
                f"{where}.{name}.{exc.field}",
                f"{exc}; {spec.name!r} has {robot.nv} joints: give one number, or each "
                f"follower its own in [followers.gains.{name}]",
                exc.value,
            ) from exc
    return law, out


def nominal_model(
    scenario: Scenario, robots: Sequence[Robot], placements: Sequence[np.ndarray]
) -> NominalModel:
    """The nominal model of every follower (``[controller.nominal]`` and its own ``nominal``)."""
    described = []
    for i, (spec, robot) in enumerate(zip(scenario.followers, robots, strict=True)):
        own = dict(spec.nominal)
        nominal = dataclasses.replace(scenario.controller.nominal, **own)
        where = f"followers[{i}].nominal" if own else "controller.nominal"
        overrides = RobotOverrides(**spec.robot_options())
        described.append(
            NominalFollower(spec.name, robot.nv, spec.source, spec.kind, overrides, nominal, where)
        )
    return NominalModel(described, placements, scenario.sim.gravity, scenario.base_dir)


def pack(
    law: Law,
    laws: Sequence[FollowerLaw],
    offsets: np.ndarray,
    input_offsets: Sequence[int],
    *,
    effort: np.ndarray,
    h: float,
    scale: float,
    max_saturation: float,
    team: bool = True,
) -> PackedLayout:
    """The team's law data laid out for the stage (see ``layout.pack_layout``).

    ``team``: use the law's team evaluator when it has one (else the kernel is called
    once per follower).
    """
    evaluator = team_evaluator(law.kernel) if team else None
    slots = [
        FollowerSlots(int(offsets[i]), f.p, f.gain_matrix, f.consts, f.n_state, f.n_scratch)
        for i, f in enumerate(laws)
    ]
    return pack_layout(
        slots,
        input_offsets,
        law_address=law_address(law.kernel),
        team_address=team_address(evaluator) if evaluator is not None else 0,
        barrier=law.barrier,
        n_diag=law.n_diag,
        nominal=law.needs_nominal,
        effort=effort,
        h=h,
        scale=scale,
        max_saturation=max_saturation,
    )
