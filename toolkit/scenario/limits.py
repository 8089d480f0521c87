"""Size caps of a scenario, checked while it parses, before any robot is loaded.

The per-robot and per-team joint caps are shared with the plant side
(:mod:`toolkit.limits`); the memory estimate of a whole run is
:func:`toolkit.sim.budget.check_memory`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from toolkit.errors import ScenarioError
from toolkit.limits import MAX_ROBOT_JOINTS, MAX_TEAM_JOINTS

if TYPE_CHECKING:
    from toolkit.scenario.controller import ControllerSpec
    from toolkit.scenario.followers import FollowerSpec

MAX_STEPS = 50_000_000
"""Largest accepted number of integrator steps (horizon / step)."""
MAX_FOLLOWERS = 4096
"""Largest accepted team size."""
MAX_SCENARIO_BYTES = 16 * 2**20
"""Largest accepted scenario file [bytes] (4096 followers take well under 1 MB)."""
MAX_EDGES = 100_000
"""Largest accepted number of graph edges."""
MAX_LEADER_STATE = 129
"""Largest accepted leader state size m (a posture leader has 2 per distinct frequency + 1)."""
MAX_LIST = 1024
"""Longest per-joint list (curve entries, K2) accepted for one follower."""
MAX_WEIGHTS = 10_000_000
"""Largest accepted total number of RBF weights, nodes times joints over the team."""


def _check_sizes(followers: tuple[FollowerSpec, ...], controller: ControllerSpec) -> None:
    """Refuse a team too large to model, before any robot is loaded."""
    for i, f in enumerate(followers):
        if len(f.q0) > MAX_ROBOT_JOINTS:
            raise ScenarioError(
                f"followers[{i}].q0",
                f"{len(f.q0)} joints, more than {MAX_ROBOT_JOINTS} per follower",
                len(f.q0),
            )
    nv = sum(len(f.q0) for f in followers)
    if nv > MAX_TEAM_JOINTS:
        raise ScenarioError(
            "followers", f"{nv} joints over the team, more than {MAX_TEAM_JOINTS}", nv
        )
    weights = controller.network.nodes * nv
    if weights > MAX_WEIGHTS:
        raise ScenarioError(
            "controller.network.nodes",
            f"{controller.network.nodes} nodes for {nv} joints is {weights} RBF weights, above "
            f"the limit {MAX_WEIGHTS:.0e}; use fewer nodes",
            controller.network.nodes,
        )
