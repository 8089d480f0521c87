"""Scenario files: TOML -> frozen, validated dataclasses.

A scenario describes one experiment: the followers and their initial states,
the communication graph with per-edge delays, the leader exosystem, the output
constraints, the controller laws and gains, the observer options, and the time
grid. :func:`~toolkit.scenario.load.load_scenario` with no argument returns the embedded paper
scenario (``toolkit/scenarios/paper.toml``).

Numbers may be written as TOML numbers or as short arithmetic strings over
``pi`` (``"pi/5"``, ``"-2*pi/3"``), which are evaluated safely.

One module per concern, each section owning its spec, its parser and its
plain-data form:

- :mod:`~toolkit.scenario.load`: files, size cap, TOML, and the whole-scenario checks;
- :mod:`~toolkit.scenario.model`: :class:`~toolkit.scenario.model.Scenario` and its ``to_dict``;
- :mod:`~toolkit.scenario.followers`: ``[[followers]]``, from one field table;
- :mod:`~toolkit.scenario.graph`: ``[graph]`` edges, channels and schedule;
- :mod:`~toolkit.scenario.channel`: the edge channel fields (delay, loss, send schedule, seed);
- :mod:`~toolkit.scenario.leader`: ``[leader]`` and ``[leader.posture]``;
- :mod:`~toolkit.scenario.constraint`: ``[constraint]``;
- :mod:`~toolkit.scenario.controller`: ``[controller]``, gains, network, nominal model;
- :mod:`~toolkit.scenario.sensor`: ``controller.rate`` and ``[controller.sensor]``;
- :mod:`~toolkit.scenario.observer`: ``[observer]``;
- :mod:`~toolkit.scenario.sim`: ``[sim]`` and ``[metrics]``;
- :mod:`~toolkit.scenario.budget`: what a run may take: the size caps and the memory estimate;
- :mod:`~toolkit.scenario.values`: readers of numbers, vectors, strings.

The names in ``__all__`` are importable from :mod:`toolkit.scenario` itself; the
section parsers and value readers are public in their modules, for the package's own use.
"""

from __future__ import annotations

from toolkit.scenario.budget import MemoryEstimate, check_memory, estimate_memory
from toolkit.scenario.caps import (
    MAX_EDGES,
    MAX_FOLLOWERS,
    MAX_LEADER_STATE,
    MAX_LIST,
    MAX_SCENARIO_BYTES,
    MAX_STEPS,
    MAX_WEIGHTS,
)
from toolkit.scenario.constraint import CONSTRAINT_KEYS, ConstraintSpec, CurveSpec
from toolkit.scenario.controller import NOMINAL_KEYS, ControllerSpec, NetworkSpec, NominalSpec
from toolkit.scenario.followers import (
    FOLLOWER_FIELDS,
    FOLLOWER_KEYS,
    FOLLOWER_KINDS,
    LIMIT_OVERRIDES,
    Field,
    FollowerSpec,
)
from toolkit.scenario.leader import LeaderSpec, PostureSpec
from toolkit.scenario.load import load_scenario, parse_scenario, read_toml
from toolkit.scenario.model import Scenario
from toolkit.scenario.observer import COMPENSATION_CHOICES, ObserverSpec
from toolkit.scenario.sensor import SensorSpec
from toolkit.scenario.sim import WINDOW_FRACTIONS, MetricsSpec, SimSpec

__all__ = [
    "COMPENSATION_CHOICES",
    "CONSTRAINT_KEYS",
    "FOLLOWER_FIELDS",
    "FOLLOWER_KEYS",
    "FOLLOWER_KINDS",
    "LIMIT_OVERRIDES",
    "MAX_EDGES",
    "MAX_FOLLOWERS",
    "MAX_LEADER_STATE",
    "MAX_LIST",
    "MAX_SCENARIO_BYTES",
    "MAX_STEPS",
    "MAX_WEIGHTS",
    "NOMINAL_KEYS",
    "WINDOW_FRACTIONS",
    "ConstraintSpec",
    "ControllerSpec",
    "CurveSpec",
    "Field",
    "FollowerSpec",
    "LeaderSpec",
    "MemoryEstimate",
    "MetricsSpec",
    "NetworkSpec",
    "NominalSpec",
    "ObserverSpec",
    "PostureSpec",
    "Scenario",
    "SensorSpec",
    "SimSpec",
    "check_memory",
    "estimate_memory",
    "load_scenario",
    "parse_scenario",
    "read_toml",
]
