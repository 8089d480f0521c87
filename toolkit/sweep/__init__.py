"""Sweeps: Monte Carlo and parameter studies over any scenario field, on Dask or a process pool.

A sweep spec (TOML) names a base scenario and how to vary it::

    name = "delay_study"
    base = "paper"            # or a scenario TOML path, relative to this spec file
    seed = 2024               # root of every run's numpy SeedSequence
    replicates = 8            # random draws (child seeds) per grid point
    metrics = ["rms_z1_tail", "leader_error_tail", "max_tau_transient"]

    [set]                     # fixed overrides, applied to the base first
    "sim.horizon" = 10.0

    [grid]                    # full factorial over these values
    "graph.delay" = [0.0, 0.5, 1.0, 1.5]
    "controller.law" = ["algorithm1", "algorithm2", "sign"]
    "observer.compensate" = [false, true]
    "graph.topology" = ["paper", "chain"]      # names of [topologies]

    [random]                  # drawn per replicate from its child seed
    "followers.*.q0" = { normal = 0.1 }        # additive N(0, 0.1²) noise [rad]
    "followers.*.mass_scale" = { uniform = [0.8, 1.2] }
    "sim.disturbance" = { choice = [0.0, 0.05, 0.1] }

    [topologies]              # named edge sets, written like graph.edges
    chain = [["leader", "f1"], ["f1", "f2"], ["f2", "f3"], ["f3", "f4"]]

Paths are dotted paths into :meth:`~toolkit.scenario.model.Scenario.to_dict`: table
keys, list indices, ``*`` (every element or key), or a follower name in the
``followers`` list (``"followers.f3.q0"``). Special paths:

* ``graph.delay``: every edge's delay [s] (``0``, or at least one step), or a
  delay model table (``{ kind = "uniform", low = 0.3, high = 0.7 }``);
* ``graph.loss``, ``graph.send_every``, ``graph.send_rate``: that channel field
  of every edge (:mod:`toolkit.scenario.channel`); ``graph.seed`` seeds the channel;
* ``graph.topology``: a name from ``[topologies]``; its edges replace
  ``graph.edges`` (edges without their own delay keep the base's common delay,
  and a swept ``graph.delay`` is applied after the topology);
* ``followers.<sel>.mass_scale``: model mismatch. The follower's URDF inertials
  (every link's mass and rotational inertia) are multiplied by this factor
  before the plant is built, i.e. the arm's density is scaled; the controllers
  are model-free and never see it. The scaled URDF is written into the worker
  process's own temporary folder (``mkdtemp``, removed at exit) and the follower
  points to it.

Random draws: ``normal = STD`` adds zero-mean Gaussian noise of that standard
deviation to the (numeric, scalar or list) base value; ``uniform = [LO, HI]``
replaces the value by a uniform draw of the same shape; ``choice = [A, B, …]``
replaces it by one of the options. With ``*`` every matched element is drawn
independently. Replicate ``r`` draws path ``P`` from
``SeedSequence(seed, spawn_key=(r, key(P)))``, so every grid point sees the
same draws (common random numbers) and adding an axis does not change the
others' draws.

Each run has a stable id: a hash of the base scenario, the seed, the replicate
and the expanded values. Its row goes into ``runs.csv`` (append-only, flushed
and fsynced per row) as soon as it finishes; on a restart with the same spec and
folder, runs whose id is in the table are skipped.

Windows: every metric is taken over the base scenario's windows (its
``[metrics]`` table, by default fractions of the horizon; see
:mod:`toolkit.records.metrics`). The *tail* metrics are scalar forms of the
steady-state ones, over ``t >= tail_start`` (the steady window): ``rms_z1_tail``
(RMS of Z1 [rad]), ``leader_error_tail`` (``max |q - q_leader|`` over every joint
[rad]) and ``rms_leader_error_tail`` [rad]. The summary uses them.

Example:
    >>> from toolkit.sweep import SweepOptions, load_sweep, run_sweep
    >>> spec = load_sweep("examples/delay_study.toml")
    >>> result = run_sweep(spec, "sweeps/delay_study", SweepOptions(workers=2, progress=True))
    >>> print(result.summary.text)
"""

from __future__ import annotations

from typing import Any

from toolkit.sweep.cluster import close_worker_http, local_dask_cluster
from toolkit.sweep.engines import CONNECT_TIMEOUT, default_workers, process_pool
from toolkit.sweep.parse import RENAMED_METRICS, load_sweep, parse_sweep
from toolkit.sweep.plots import FIGURES, write_sweep_figures
from toolkit.sweep.runner import MANIFEST, RECORDS, SweepOptions, SweepResult, run_sweep
from toolkit.sweep.spec import (
    DEFAULT_METRICS,
    MAX_AXIS_VALUES,
    MAX_DEPTH,
    MAX_INT,
    MAX_RUNS,
    MAX_SPEC_BYTES,
    SPECIAL_PATHS,
    GridAxis,
    RandomAxis,
    RunPlan,
    SweepSpec,
    describe,
)
from toolkit.sweep.summary import (
    FACTOR_METRICS,
    SUMMARY,
    AxisSummary,
    FactorTable,
    SweepSummary,
    factor_table,
    summarize,
)
from toolkit.sweep.table import TABLE, TEXT_COLUMNS, read_table, shape_of, table_columns
from toolkit.sweep.worker import TAIL_METRICS, RunTask, run_task, tail_metrics

__all__ = [
    "CONNECT_TIMEOUT",
    "DEFAULT_METRICS",
    "FACTOR_METRICS",
    "FIGURES",
    "MANIFEST",
    "MAX_AXIS_VALUES",
    "MAX_DEPTH",
    "MAX_INT",
    "MAX_RUNS",
    "MAX_SPEC_BYTES",
    "RECORDS",
    "RENAMED_METRICS",
    "SPECIAL_PATHS",
    "SUMMARY",
    "TABLE",
    "TAIL_METRICS",
    "TEXT_COLUMNS",
    "AxisSummary",
    "FactorTable",
    "GridAxis",
    "RandomAxis",
    "RunPlan",
    "RunTask",
    "SweepOptions",
    "SweepResult",
    "SweepSpec",
    "SweepSummary",
    "close_worker_http",
    "default_workers",
    "describe",
    "factor_table",
    "load_sweep",
    "local_dask_cluster",
    "parse_sweep",
    "process_pool",
    "read_table",
    "run_sweep",
    "run_task",
    "shape_of",
    "summarize",
    "table_columns",
    "tail_metrics",
    "write_sweep_figures",
]


def __getattr__(name: str) -> Any:
    # scale_urdf_masses (the plant's, not in __all__): the plant side (and Pinocchio) is
    # imported only when mass scaling is asked for
    if name == "scale_urdf_masses":
        from toolkit.plant.scaling import scale_urdf_masses

        return scale_urdf_masses
    raise AttributeError(f"module 'toolkit.sweep' has no attribute {name!r}")
