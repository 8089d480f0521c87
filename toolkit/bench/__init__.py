"""``elteam bench``: the closed loop's speed against its floor, a naive loop and MuJoCo.

One run measures, on the same teams and in the same process (variants
interleaved, so that a change of machine load hits every variant alike):

* ``toolkit``: :func:`toolkit.sim.loop.simulate` (Algorithm 2, observer, channel,
  record). The loop time is ``record.meta.wall_time``; the total
  (``build`` included) is reported beside it.
* ``aba floor``: 4 ``pinocchio.aba`` calls per step on the merged team model of
  :class:`~toolkit.plant.team.TeamPlant`, nothing else.
* ``native aba floor``: 4 calls per step of Pinocchio's C++ ``aba`` through the shim
  (:mod:`toolkit.plant.native`) in a compiled loop, nothing else: the floor of the
  native path. Skipped, with the reason, on the Python ``aba`` path.
* ``naive loop``: the same closed loop as a user would write it from the
  toolkit's parts: numpy RK4, one ``pinocchio.aba`` and one call of the law's
  kernel per arm per stage, and the observer through
  :class:`~toolkit.control.observer.DistributedObserver` and
  :class:`~toolkit.sim.delay_line.DelayLine` step by step.
* ``toolkit, once per step``: the same with ``controller.rate = 1 / step``: the
  law sampled once per step and its torque held over the step, the work of
  MuJoCo's ``mj_step`` with a held ``ctrl``.
* ``mujoco + law per arm`` / ``mujoco + compiled law, once per step``: MuJoCo
  (``mjINT_RK4``, ``timestep = h``, no contacts, damping or armature) with the
  controller sampled once per step (MuJoCo holds ``ctrl`` over its RK4 step): the
  law's kernel called from Python once per arm, with the observer stepped in
  numpy, or one compiled call for the team
  (:func:`toolkit.sim.kernels.evaluate_at`) fed by the toolkit's block observer.
* ``mujoco rk4 + compiled law, every stage``: MuJoCo's ``mj_forward`` at each of
  the four stages of the toolkit's own RK4, between its compiled stage kernels
  (the laws at every stage, as the ``toolkit`` row): the same ``q`` to round-off.
* ``toolkit, <law>``: ``simulate()`` with another registered law (e.g. a plug-in,
  ``--plugin FILE --law NAME``), on the same team, for its cost per step.
  ``mujoco mj_step only`` is MuJoCo's own floor. Needs the ``bench`` extra
  (``pip install elteam[bench]``); without it those rows are skipped.

Two pairs do equal work: ``toolkit`` against ``mujoco rk4 + compiled law, every
stage``, and ``toolkit, once per step`` against ``mujoco + compiled law, once per
step``; the targets compare within each pair.

Every variant's final ``q`` is compared with the toolkit's at the same step, so
that no fast wrong answer counts. MuJoCo's model is checked separately against
Pinocchio's ``aba`` at random states.

The end-to-end table times ``elteam run --law algorithm1`` on the paper scenario
in a subprocess and breaks it down; the peak memory of a 256-arm × 20 s run is
read with ``getrusage(RUSAGE_CHILDREN)`` in a wrapper process.

The package, one concern per module:

* :mod:`~toolkit.bench.teams`: the benchmark's teams (:func:`arm_team`, :func:`ur5_team`);
* :mod:`~toolkit.bench.floor`: the toolkit's run and the ``aba`` floors;
* :mod:`~toolkit.bench.naive`: the naive loop;
* :mod:`~toolkit.bench.mujoco_peer`: the MuJoCo variants (the model is written by
  :mod:`toolkit.plant.mjcf`);
* :mod:`~toolkit.bench.rows`: the table's rows, the checks and the targets;
* :mod:`~toolkit.bench.report`: the printout and the JSON file;
* :mod:`~toolkit.bench.e2e` and :mod:`~toolkit.bench.memory`: the end-to-end
  breakdown and the peak memory;
* :mod:`~toolkit.bench.deployment`: ``elteam bench --deploy``, the transport's figures
  (:func:`run_deploy_bench`);
* :mod:`~toolkit.bench.hop`: one wire message's hop between two processes on
  loopback, at the session level (:func:`measure_hop`);
* :mod:`~toolkit.bench.figure`: µs per step against team size, per pairing of equal
  work, from the results (:func:`write_figure`, ``elteam bench --figure FILE``);
* :mod:`~toolkit.bench.runner`: :func:`run_bench` (what it runs: :class:`BenchOptions`),
  behind ``elteam bench``.

Every public name is re-exported here (``from toolkit.bench import run_bench``).
"""

from __future__ import annotations

from toolkit.bench.deployment import (
    DEPLOY_HORIZON,
    DEPLOY_RATES,
    DEPLOY_TEAMS,
    deploy_row,
    format_deploy_rows,
    run_deploy_bench,
    team_toml,
)
from toolkit.bench.e2e import end_to_end
from toolkit.bench.figure import (
    MAX_RESULTS_BYTES,
    PAIRINGS,
    pairing_figure,
    read_results,
    write_figure,
)
from toolkit.bench.floor import run_floor, run_native_floor, run_toolkit
from toolkit.bench.hop import HOP_COUNT, HOP_FLOATS, format_hop, hop_percentiles, measure_hop
from toolkit.bench.memory import (
    MEMORY_ARMS,
    MEMORY_HORIZON,
    MEMORY_RECORD_EVERY,
    peak_memory,
    rss_mib,
)
from toolkit.bench.mujoco_peer import (
    MUJOCO_HINT,
    mujoco_available,
    mujoco_model,
    mujoco_model_error,
    run_mujoco_compiled,
    run_mujoco_floor,
    run_mujoco_per_arm,
)
from toolkit.bench.naive import NAIVE_ARM_STEPS, run_naive
from toolkit.bench.report import (
    NOTES,
    format_end_to_end,
    format_report,
    format_table,
    format_targets,
    save_json,
)
from toolkit.bench.rows import (
    FLOOR,
    MJ_COMPILED,
    MJ_FLOOR,
    MJ_PER_ARM,
    MJ_STAGES,
    MODEL_TOL,
    MUJOCO_TOL,
    NAIVE,
    NAIVE_TOL,
    NATIVE_FLOOR,
    ONCE_TOL,
    STAGES_TOL,
    TOOLKIT,
    TOOLKIT_ONCE,
    VARIANTS,
    Outcome,
    Row,
    checks,
    law_variant,
    targets,
)
from toolkit.bench.runner import DEFAULT_REPEATS, BenchOptions, parse_sizes, run_bench, run_team
from toolkit.bench.teams import (
    ARM_SIZES,
    LONG_HORIZON,
    QUICK_SIZES,
    SHORT_HORIZON,
    UR5_SIZES,
    arm_team,
    ur5_team,
    ur5_urdf_path,
)
from toolkit.plant.mjcf import mjcf_from_arm_parameters, mjcf_from_pinocchio

__all__ = [
    "ARM_SIZES",
    "DEFAULT_REPEATS",
    "DEPLOY_HORIZON",
    "DEPLOY_RATES",
    "DEPLOY_TEAMS",
    "FLOOR",
    "HOP_COUNT",
    "HOP_FLOATS",
    "LONG_HORIZON",
    "MAX_RESULTS_BYTES",
    "MEMORY_ARMS",
    "MEMORY_HORIZON",
    "MEMORY_RECORD_EVERY",
    "MJ_COMPILED",
    "MJ_FLOOR",
    "MJ_PER_ARM",
    "MJ_STAGES",
    "MODEL_TOL",
    "MUJOCO_HINT",
    "MUJOCO_TOL",
    "NAIVE",
    "NAIVE_ARM_STEPS",
    "NAIVE_TOL",
    "NATIVE_FLOOR",
    "NOTES",
    "ONCE_TOL",
    "PAIRINGS",
    "QUICK_SIZES",
    "SHORT_HORIZON",
    "STAGES_TOL",
    "TOOLKIT",
    "TOOLKIT_ONCE",
    "UR5_SIZES",
    "VARIANTS",
    "BenchOptions",
    "Outcome",
    "Row",
    "arm_team",
    "checks",
    "deploy_row",
    "end_to_end",
    "format_deploy_rows",
    "format_end_to_end",
    "format_hop",
    "format_report",
    "format_table",
    "format_targets",
    "hop_percentiles",
    "law_variant",
    "measure_hop",
    "mjcf_from_arm_parameters",
    "mjcf_from_pinocchio",
    "mujoco_available",
    "mujoco_model",
    "mujoco_model_error",
    "pairing_figure",
    "parse_sizes",
    "peak_memory",
    "read_results",
    "rss_mib",
    "run_bench",
    "run_deploy_bench",
    "run_floor",
    "run_mujoco_compiled",
    "run_mujoco_floor",
    "run_mujoco_per_arm",
    "run_naive",
    "run_native_floor",
    "run_team",
    "run_toolkit",
    "save_json",
    "targets",
    "team_toml",
    "ur5_team",
    "ur5_urdf_path",
    "write_figure",
]
