"""Size caps of a scenario: how large each part may be, checked where it is parsed.

Each section of a scenario is checked against its cap as it is read, before any robot
is loaded or anything is allocated for it: the file (:data:`MAX_SCENARIO_BYTES`), the
time grid (:data:`MAX_STEPS`), the team (:data:`MAX_FOLLOWERS`), the graph
(:data:`MAX_EDGES`), the leader (:data:`MAX_LEADER_STATE`), per-joint lists
(:data:`MAX_LIST`) and the RBF network (:data:`MAX_WEIGHTS`). What a whole run will
allocate is the memory estimate of :mod:`toolkit.scenario.budget`; the per-robot and
per-team joint caps are shared with the plant side (:mod:`toolkit.limits`).
"""

__all__ = [
    "MAX_EDGES",
    "MAX_FOLLOWERS",
    "MAX_LEADER_STATE",
    "MAX_LIST",
    "MAX_SCENARIO_BYTES",
    "MAX_STEPS",
    "MAX_WEIGHTS",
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
