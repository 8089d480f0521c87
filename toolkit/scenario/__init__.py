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

The names are imported on first use: reading a constant (a record's metric windows)
does not import the laws' compiled kernels the controller section checks against.
"""

from __future__ import annotations

from toolkit.lazy import lazy_exports

_EXPORTS = {
    "COMPENSATION_CHOICES": "toolkit.scenario.observer",
    "CONSTRAINT_KEYS": "toolkit.scenario.constraint",
    "ConstraintSpec": "toolkit.scenario.constraint",
    "ControllerSpec": "toolkit.scenario.controller",
    "CurveSpec": "toolkit.scenario.constraint",
    "FOLLOWER_FIELDS": "toolkit.scenario.followers",
    "FOLLOWER_KEYS": "toolkit.scenario.followers",
    "FOLLOWER_KINDS": "toolkit.scenario.followers",
    "Field": "toolkit.scenario.followers",
    "FollowerSpec": "toolkit.scenario.followers",
    "LIMIT_OVERRIDES": "toolkit.scenario.followers",
    "LeaderSpec": "toolkit.scenario.leader",
    "MAX_EDGES": "toolkit.scenario.caps",
    "MAX_FOLLOWERS": "toolkit.scenario.caps",
    "MAX_LEADER_STATE": "toolkit.scenario.caps",
    "MAX_LIST": "toolkit.scenario.caps",
    "MAX_SCENARIO_BYTES": "toolkit.scenario.caps",
    "MAX_STEPS": "toolkit.scenario.caps",
    "MAX_WEIGHTS": "toolkit.scenario.caps",
    "MemoryEstimate": "toolkit.scenario.budget",
    "MetricsSpec": "toolkit.scenario.sim",
    "NOMINAL_KEYS": "toolkit.scenario.controller",
    "NetworkSpec": "toolkit.scenario.controller",
    "NominalSpec": "toolkit.scenario.controller",
    "ObserverSpec": "toolkit.scenario.observer",
    "PostureSpec": "toolkit.scenario.leader",
    "Scenario": "toolkit.scenario.model",
    "SensorSpec": "toolkit.scenario.sensor",
    "SimSpec": "toolkit.scenario.sim",
    "WINDOW_FRACTIONS": "toolkit.scenario.sim",
    "check_memory": "toolkit.scenario.budget",
    "estimate_memory": "toolkit.scenario.budget",
    "load_scenario": "toolkit.scenario.load",
    "parse_scenario": "toolkit.scenario.load",
    "read_toml": "toolkit.scenario.load",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
