"""What a scenario's run may take: the whole team's sizes and the memory estimate.

Both are checked once :func:`~toolkit.scenario.load.parse_scenario` has read every
section (each against its own cap, :mod:`toolkit.scenario.caps`), before any robot is
loaded or any buffer allocated:

* the **team's sizes**: the joints and RBF weights of the whole team
  (:func:`check_sizes`), against the caps shared with the plant side
  (:mod:`toolkit.limits`);
* the **memory estimate** (:func:`estimate_memory`), which adds up everything a run
  allocates in proportion to its size (the memory model of ``docs/reliability.md``):

  * the **record**: every recorded signal over the horizon, counted twice (the
    buffers and the signals copied out of them; the metrics' temporaries fit in
    the second copy);
  * the **delay lines**: on an ideal network one interpolating ring of packets
    ``(n, 4, m)`` per step over the longest follower-edge delay (at most the
    horizon) per edge set; with timestamped packets one ring shared by every link,
    over the longest delay *bound*, and one held packet per follower edge (a hold
    longer than the ring keeps that packet, not the ring);
  * the **packets**: per edge, the packets sent within its jitter window (at most
    the horizon) and a block, 16 bytes each, plus a chunk being drawn;
  * the **observer blocks**: the estimates, packets and references of one block of
    ``B`` steps (see :func:`block_steps`), and the observer's ``n x n`` matrices;
  * the **links**: the observer of each further edge set of a schedule (its switch
    steps are computed one ahead, never listed);
  * the **sensors**: a sampled run's recorded measurements and one chunk of
    :data:`NOISE_CHUNK` samples of noise;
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

from toolkit.channel.packets import CHUNK, packet_range
from toolkit.channel.trace import TraceDelay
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
from toolkit.scenario.caps import MAX_WEIGHTS

if TYPE_CHECKING:
    from toolkit.scenario.controller import ControllerSpec
    from toolkit.scenario.followers import FollowerSpec
    from toolkit.scenario.model import Scenario

__all__ = [
    "MAX_BLOCK",
    "NOISE_CHUNK",
    "MemoryEstimate",
    "block_steps",
    "check_memory",
    "check_sizes",
    "estimate_memory",
]

MAX_BLOCK = 500
"""Most steps the observer side computes at once."""
NOISE_CHUNK = 4096
"""Samples of sensor noise a sampled run draws at once (:mod:`toolkit.sim.sensors`)."""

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
        delay_lines: History of every follower's estimates: the interpolating delay line of
            each edge set (ideal channel), or the one ring the packet channels share and
            the packet each follower edge holds beyond it.
        observer: One block of the observer side and the observer's matrices.
        plant: Pinocchio data of the merged plant models.
        packets: Timestamped packets kept per edge (those sent within its delay window of
            the block being read) and the chunk being drawn.
        links: The observer and channel of every further edge set of a schedule.
        sensors: A sampled run's measurements (recorded) and its chunk of sensor noise.
    """

    record: int
    delay_lines: int
    observer: int
    plant: int
    packets: int = 0
    links: int = 0
    sensors: int = 0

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


def _edge_sets(scenario: Scenario) -> list[tuple]:
    """The edge sets a run builds one observer link for: the graph's, then each entry's."""
    sw = scenario.switching
    return [scenario.edges] if sw is None else [sw.base, *sw.edge_sets]


def _packet_bytes(scenario: Scenario, edges: dict, block: int) -> tuple[int, int]:
    """``(kept, transient)`` bytes of the timestamped packets of ``edges`` (name pairs ->
    channel): each edge keeps at most the packets sent within its delay window ``hi - lo``
    (at most the horizon: a packet arriving later is never kept) and a block, 16 bytes
    each, plus a chunk being drawn; one edge at a time merges them (about 64 bytes each).
    A traced edge also holds its whole trace (:data:`~toolkit.channel.trace.PACKET_BYTES`
    a packet)."""
    sim = scenario.sim
    kept, largest = 0, 0
    for ch in edges.values():
        lo, hi = (b / sim.step for b in ch.delay.bounds)
        first, last = packet_range(ch, sim.step, sim.n_steps)
        window = math.ceil((min(hi - lo, sim.n_steps) + block + 4) / ch.send_every)
        count = min(window, last - first + 1) + min(CHUNK, last - first + 1)
        kept += 16 * count + (ch.delay.nbytes if isinstance(ch.delay, TraceDelay) else 0)
        largest = max(largest, count)
    return kept, 64 * largest


def _ring_bytes(scenario: Scenario, delays: list[float], block: int, pad: int) -> int:
    """A ring of every follower's ``(4, m)`` packets over the longest of ``delays`` [s] (at
    most the horizon), two blocks and ``pad`` steps."""
    sim = scenario.sim
    if not delays:
        return 0
    n, m = len(scenario.followers), len(scenario.leader.v0)
    steps = math.ceil(min(max(delays) / sim.step, sim.n_steps)) + 2 * block + pad
    return steps * n * LEVELS * m * _F


def _sensor_bytes(scenario: Scenario, nv: int, rows: int) -> int:
    """A sampled run records what its laws measured (``q`` and ``q'``, buffers and copies)
    and holds one chunk of noise (:data:`NOISE_CHUNK` samples, the
    chunk and its draws)."""
    ctrl = scenario.controller
    if not ctrl.sampled:
        return 0
    noise = 4 * min(NOISE_CHUNK, scenario.sim.n_steps + 1) * nv * _F if ctrl.sensor.active else 0
    return 2 * 2 * rows * nv * _F + noise


def estimate_memory(scenario: Scenario) -> MemoryEstimate:
    """The run's peak memory by part, from the scenario alone (see the module docstring)."""
    sim = scenario.sim
    n = len(scenario.followers)
    counts = [len(f.q0) for f in scenario.followers]
    nv = sum(counts)
    m = len(scenario.leader.v0)
    names = {f.name for f in scenario.followers}
    sets = _edge_sets(scenario)
    packets = scenario.packet_mode
    of = scenario.channel.of

    def follower_delays(edges) -> list[float]:
        if packets:  # every follower edge; a ring spans the delay bound
            return [of(e.source, e.target).delay.bounds[1] for e in edges if e.source in names]
        return [e.delay for e in edges if e.source in names and e.delay > 0]

    per_set = [follower_delays(es) for es in sets]
    if packets:
        lows = [of(e.source, e.target).delay.bounds[0] for es in sets for e in es
                if e.source in names]  # fmt: skip
    else:
        lows = [d for ds in per_set for d in ds]
    e_f = max(len(ds) for ds in per_set)
    rows = sim.n_steps // sim.record_every + 1
    # the laws' own signals are recorded per joint too
    ctrl = scenario.controller
    extra = max(len(get_law(name).signals) for name in {ctrl.law, *ctrl.laws})
    record = 2 * rows * ((12 + extra) * nv + n + n * m + m) * _F
    block = block_steps(n, m, min(lows, default=math.inf), sim.step)
    packet_part, links = 0, 0
    if packets:  # one ring shared by the links, one store and held packet per edge
        unique = {(e.source, e.target): of(e.source, e.target) for es in sets for e in es}
        f_unique = [k for k in unique if k[0] in names]
        delay_lines = _ring_bytes(scenario, [d for ds in per_set for d in ds], block, 4)
        delay_lines += len(f_unique) * LEVELS * m * _F
        stored = {k: c for k, c in unique.items() if k[0] in names or c.delay.bounds[1] > 0}
        kept, transient = _packet_bytes(scenario, stored, block)
        packet_part = kept + transient + 40 * CHUNK
    else:  # one interpolating delay line per edge set
        delay_lines = sum(
            _ring_bytes(scenario, ds, block, 3) + len(ds) * LEVELS * m * _F for ds in per_set
        )
    for es in sets[1:]:  # each further link: its observer's matrices and edge transitions
        links += (3 * n * n + 2 * n * len(es) + 3 * len(es) * m * m) * _F
    S = 2 * block + 1
    observer = (
        S * (2 * n * LEVELS * m + e_f * LEVELS * m + INPUT_ROWS * nv + 2 * m * m) * _F
        + 3 * n * n * _F
    )
    return MemoryEstimate(
        int(record),
        int(delay_lines),
        int(observer),
        _plant_bytes(counts),
        int(packet_part),
        int(links),
        _sensor_bytes(scenario, nv, rows),
    )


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
    "packets": (
        "graph.edges",
        "an edge keeps the packets sent within its delay window (high - low, at most the "
        "horizon) of every send; narrow the jitter window, send less often (send_every) or "
        "use fewer edges",
    ),
    "links": ("graph.schedule", "each schedule entry keeps its own observer; use fewer entries"),
    "sensors": (
        "sim.record_every",
        "a sampled run records what its laws measured; record less often (a larger "
        "sim.record_every) or shorten sim.horizon",
    ),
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
