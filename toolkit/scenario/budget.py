"""What a scenario's run may take: the size caps and the memory estimate, checked at load.

Both are checked while :func:`~toolkit.scenario.load.parse_scenario` reads a scenario,
before any robot is loaded or any buffer allocated:

* the **size caps** (:data:`MAX_STEPS`, :data:`MAX_FOLLOWERS`, ...): the file, the
  time grid, the team, the graph and the network, each checked where it is parsed,
  and the joints and RBF weights of the whole team by :func:`check_sizes`. The
  per-robot and per-team joint caps are shared with the plant side
  (:mod:`toolkit.limits`);
* the **memory estimate** (:func:`estimate_memory`), which adds up the large
  buffers of :func:`toolkit.sim.loop.simulate`:

  * the **record**: every recorded signal over the horizon, counted twice (the
    buffers and the signals copied out of them; the metrics' temporaries fit in
    the second copy);
  * the **delay lines**: a ring of packets ``(n, 4, m)`` per step over the longest
    follower-edge delay (at most the horizon: older packets are the initial history);
  * the **observer blocks**: the estimates, packets and references of one block of
    ``B`` steps (see :func:`block_steps`), and the observer's ``n x n`` matrices;
  * the **plant**: Pinocchio's ``Data`` of each chunk of at most 64 joints
    (:data:`toolkit.limits.CHUNK_NV`), 32 c³ bytes for its second-order
    derivative tensors plus about 48 kB per joint.

  :func:`check_memory` refuses a scenario whose total exceeds the memory budget
  (:func:`toolkit.limits.memory_budget`), naming the field to change.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

from toolkit.control.laws import get_law
from toolkit.control.laws.layout import INPUT_ROWS
from toolkit.control.observer import LEVELS
from toolkit.errors import ScenarioError
from toolkit.limits import (
    CHUNK_NV,
    ENV_BUDGET,
    MAX_ROBOT_JOINTS,
    MAX_TEAM_JOINTS,
    format_bytes,
    memory_budget,
)

if TYPE_CHECKING:
    from toolkit.scenario.controller import ControllerSpec
    from toolkit.scenario.followers import FollowerSpec
    from toolkit.scenario.model import Scenario

__all__ = [
    "MAX_BLOCK",
    "MAX_EDGES",
    "MAX_FOLLOWERS",
    "MAX_LEADER_STATE",
    "MAX_LIST",
    "MAX_SCENARIO_BYTES",
    "MAX_STEPS",
    "MAX_WEIGHTS",
    "MemoryEstimate",
    "block_steps",
    "check_memory",
    "check_sizes",
    "estimate_memory",
]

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

MAX_BLOCK = 500
"""Most steps the observer side computes at once."""

_F = 8  # bytes per float


def check_sizes(followers: tuple[FollowerSpec, ...], controller: ControllerSpec) -> None:
    """Refuse a team too large to model, before any robot is loaded.

    Args:
        followers: The team.
        controller: The controller section (its RBF network's node count).

    Raises:
        ScenarioError: for more than :data:`~toolkit.limits.MAX_ROBOT_JOINTS` joints in
            one follower, :data:`~toolkit.limits.MAX_TEAM_JOINTS` over the team, or
            :data:`MAX_WEIGHTS` RBF weights.
    """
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


class MemoryEstimate(NamedTuple):
    """Estimated peak memory of a run [bytes], by part.

    Attributes:
        record: Recorded signals (buffers and copies).
        delay_lines: Packet history of the delayed follower edges.
        observer: One block of the observer side and the observer's matrices.
        plant: Pinocchio data of the merged plant models.
    """

    record: int
    delay_lines: int
    observer: int
    plant: int

    @property
    def total(self) -> int:
        """Sum of the parts [bytes]."""
        return sum(self)


def block_steps(n: int, m: int, min_delay: float, step: float, max_block: int = MAX_BLOCK) -> int:
    """Steps ``B`` of one observer block: ``B h`` within the shortest follower-edge delay,
    and the block's ``(2B + 1) n 4 m`` estimates near 32 MB.

    Args:
        n: Followers.
        m: Leader state size.
        min_delay: Shortest non-zero follower-edge delay [s] (``inf`` if none).
        step: Integrator step [s].
        max_block: Upper bound.
    """
    by_delay = math.floor(min_delay / step + 1e-9) if math.isfinite(min_delay) else max_block
    by_memory = max(1, int(4e6 // (8 * n * m)))
    return max(1, min(max_block, by_delay, by_memory))


def _plant_bytes(joint_counts: Sequence[int]) -> int:
    """Pinocchio data of the chunks :class:`~toolkit.plant.team.TeamPlant` makes."""
    total, start = 0, 0
    while start < len(joint_counts):
        nv, stop = 0, start
        while stop < len(joint_counts) and (stop == start or nv + joint_counts[stop] <= CHUNK_NV):
            nv += joint_counts[stop]
            stop += 1
        total += 32 * nv**3 + 48_000 * nv
        start = stop
    return total


def estimate_memory(scenario: Scenario) -> MemoryEstimate:
    """The run's peak memory by part, from the scenario alone (see the module docstring)."""
    sim = scenario.sim
    n = len(scenario.followers)
    counts = [len(f.q0) for f in scenario.followers]
    nv = sum(counts)
    m = len(scenario.leader.v0)
    names = {f.name for f in scenario.followers}
    delays = [e.delay for e in scenario.edges if e.source in names and e.delay > 0]
    e_f = len(delays)
    rows = sim.n_steps // sim.record_every + 1
    # the laws' own signals are recorded per joint too
    ctrl = scenario.controller
    extra = max(len(get_law(name).signals) for name in {ctrl.law, *ctrl.laws})
    record = 2 * rows * ((12 + extra) * nv + n + n * m + m) * _F
    block = block_steps(n, m, min(delays, default=math.inf), sim.step)
    ring = min(max(delays, default=0.0) / sim.step, sim.n_steps) + 2 * block + 3 if delays else 0
    delay_lines = math.ceil(ring) * n * LEVELS * m * _F + e_f * LEVELS * m * _F
    S = 2 * block + 1
    observer = (
        S * (2 * n * LEVELS * m + e_f * LEVELS * m + INPUT_ROWS * nv + 2 * m * m) * _F
        + 3 * n * n * _F
    )
    return MemoryEstimate(int(record), int(delay_lines), int(observer), _plant_bytes(counts))


_ADVICE = {
    "record": (
        "sim.record_every",
        "record less often (a larger sim.record_every) or shorten sim.horizon",
    ),
    "delay_lines": (
        "graph.edges",
        "a follower edge's delay keeps delay / sim.step steps of every follower's packets; "
        "shorten the longest delay or enlarge sim.step",
    ),
    "observer": ("leader", "use a smaller leader state or fewer followers"),
    "plant": ("followers", "use fewer followers or arms with fewer joints"),
}


def check_memory(scenario: Scenario, budget: int | None = None) -> MemoryEstimate:
    """Refuse a scenario whose run would not fit in the memory budget.

    Args:
        scenario: The scenario.
        budget: Bytes allowed; default :func:`toolkit.limits.memory_budget`.

    Returns:
        The estimate.

    Raises:
        ScenarioError: naming the field behind the largest part, with the estimate.
    """
    est = estimate_memory(scenario)
    budget = memory_budget() if budget is None else budget
    if est.total <= budget:
        return est
    largest = max(MemoryEstimate._fields, key=lambda k: getattr(est, k))
    field, advice = _ADVICE[largest]
    parts = ", ".join(f"{k.replace('_', ' ')} {format_bytes(v)}" for k, v in est._asdict().items())
    raise ScenarioError(
        field,
        f"the run would need about {format_bytes(est.total)} ({parts}), more than the memory "
        f"budget of {format_bytes(budget)}; {advice} (or raise the budget with {ENV_BUDGET}=...)",
    )
