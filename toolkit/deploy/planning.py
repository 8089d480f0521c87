"""Making each follower's plan on the plant side, with the simulator's own assembly.

The launcher (or ``elteam deploy --role follower:NAME`` before it starts the
follower process) assembles the scenario exactly as a simulation would
(:func:`toolkit.sim.assemble.assemble`) and hands each follower the numbers its
law was sized with: joint count, effort limits, gain matrix, constants and the
envelope. It is a design step done once before the run, like tuning: the
follower process only reads the result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from toolkit.deploy.plan import FollowerPlan
from toolkit.files import atomic_file
from toolkit.scenario import Scenario
from toolkit.sim.assemble import ClosedLoop, assemble
from toolkit.sim.inputs import envelope_table


def make_plans(scenario: Scenario, loop: ClosedLoop | None = None) -> list[FollowerPlan]:
    """Every follower's plan for the scenario as deployed.

    Args:
        scenario: The scenario as deployed (:func:`~toolkit.deploy.plan.deploy_scenario`).
        loop: Its assembled closed loop, to reuse one; default assembled here.
    """
    loop = assemble(scenario) if loop is None else loop
    team = loop.team
    offsets = np.asarray(team.offsets)
    nv = int(offsets[-1])
    kind, curves = envelope_table(team.envelope, nv)
    effort = np.asarray(team.plant.effort_limit, dtype=float)
    plans = []
    for i, (spec, fl) in enumerate(zip(scenario.followers, loop.follower_laws, strict=True)):
        sl = slice(int(offsets[i]), int(offsets[i + 1]))
        plans.append(
            FollowerPlan(
                spec.name,
                i,
                int(fl.p),
                effort[sl].copy(),
                np.asarray(fl.gain_matrix, dtype=float),
                np.asarray(fl.consts, dtype=float),
                int(fl.n_state),
                int(fl.n_scratch),
                int(kind),
                np.ascontiguousarray(curves[:, sl]),
                scenario.controller.law,
            )
        )
    return plans


def write_plan(plan: FollowerPlan, folder: str | Path) -> Path:
    """Write ``plan`` as ``<folder>/<name>.plan.json`` (atomically, mode 0600)."""
    path = Path(folder) / f"{plan.name}.plan.json"
    with atomic_file(path, "w") as fh:
        fh.write(plan.to_json())
    path.chmod(0o600)
    return path


__all__ = ["make_plans", "write_plan"]
