"""What a worker does with one run: materialise the scenario (mass scales), simulate, measure."""

from __future__ import annotations

import atexit
import copy
import hashlib
import math
import multiprocessing
import multiprocessing.util
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from toolkit.errors import ScenarioError, ToolkitError
from toolkit.files import write_text
from toolkit.interrupts import ignore_interrupts
from toolkit.records.meta import Status
from toolkit.scenario import parse_scenario

TAIL_METRICS = ("tail_start", "rms_z1_tail", "leader_error_tail", "rms_leader_error_tail")
"""Metrics the sweep computes besides :class:`~toolkit.records.metrics.Metrics` fields."""

_SOURCE_KEYS = ("robot", "urdf", "urdf_text")


@dataclass(frozen=True)
class RunTask:
    """What a worker gets for one run (plain data; pickles in a few kB).

    Attributes:
        run_id: The run's id.
        data: Scenario in ``to_dict`` form (may carry follower ``mass_scale`` keys).
        base_dir: Folder relative URDF paths resolve against (must exist on the worker).
        metrics: Metric names to return.
        records_dir: Save the full record as ``<records_dir>/<run_id>.npz``, or ``None``.
    """

    run_id: str
    data: dict[str, Any]
    base_dir: str
    metrics: tuple[str, ...]
    records_dir: str | None = None


def run_task(task: RunTask) -> dict[str, Any]:
    """Simulate one run and return its row (without the axis columns).

    Never raises for a bad run: a fault of the closed loop gives ``status =
    "fault"``; an exception (an infeasible envelope, a bad draw) gives
    ``status = "error"`` for a :class:`~toolkit.errors.ToolkitError` (bad input,
    e.g. an infeasible envelope: a result, kept on resume) and ``status =
    "crash"`` for any other exception (a bug or a resource problem: written, but
    redone on resume); ``fault_kind`` is the exception's class.

    Returns:
        ``status``, ``fault_kind``, ``fault_time`` [s], ``fault_message``, the
        metrics, ``wall_time`` (the closed loop's own time [s]) and
        ``worker_time`` (everything inside the worker [s]).
    """
    t0 = time.perf_counter()
    row: dict[str, Any] = {"run_id": task.run_id}
    try:
        from toolkit.records.metrics import compute_metrics
        from toolkit.sim.loop import run_once

        scenario = _materialize(task.data, task.base_dir)
        record = run_once(scenario)
        m = compute_metrics(record)
        metrics = {**m.to_dict(), **tail_metrics(m)}
        meta = record.meta
        # the fault that stopped the run, else the first one recorded (on_fault = "continue")
        fault = meta.fault or (meta.faults[0] if meta.faults else None)
        row.update(
            status=str(meta.status),
            fault_kind=None if fault is None else str(fault.kind),
            fault_time=None if fault is None else fault.time,
            fault_message=None if fault is None else fault.message,
            wall_time=meta.wall_time,
        )
        row.update({m: metrics[m] for m in task.metrics})
        if task.records_dir is not None and meta.status != Status.INTERRUPTED:
            record.save(Path(task.records_dir) / f"{task.run_id}.npz")
    except Exception as exc:  # a bad run must not stop the sweep
        row.update(
            status="error" if isinstance(exc, ToolkitError) else "crash",
            fault_kind=type(exc).__name__,
            fault_time=None,
            fault_message=str(exc),
            wall_time=None,
        )
        row.update({m: None for m in task.metrics})
    row["worker_time"] = time.perf_counter() - t0
    return row


def tail_metrics(metrics: Any) -> dict[str, float]:
    """Scalar steady-state metrics of a run (see the module docstring).

    Args:
        metrics: The run's :class:`~toolkit.records.metrics.Metrics`.

    Returns:
        ``tail_start`` [s] (the steady window's start), ``rms_z1_tail``,
        ``leader_error_tail`` (worst joint) and ``rms_leader_error_tail`` [rad];
        ``nan`` when the window holds too few samples.
    """
    worst = [v for v in metrics.leader_error_steady if math.isfinite(v)]
    return {
        "tail_start": metrics.steady_start,
        "rms_z1_tail": metrics.rms_z1_steady,
        "leader_error_tail": max(worst) if worst else float("nan"),
        "rms_leader_error_tail": metrics.rms_leader_error_steady,
    }


_URDF_CACHE: dict[str, str] = {}


def _materialize(data: dict[str, Any], base_dir: str) -> Any:
    """The :class:`~toolkit.scenario.model.Scenario` of a task, with mass scales applied."""
    data = copy.deepcopy(data)
    scales = [f.pop("mass_scale", 1.0) for f in data["followers"]]
    scenario = parse_scenario(data, base_dir=base_dir)
    if all(s == 1.0 for s in scales):
        return scenario
    from toolkit.plant.scaling import scale_urdf_masses
    from toolkit.sim.assemble import load_follower

    for i, s in enumerate(scales):
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0 < s < math.inf:
            raise ScenarioError(f"followers[{i}].mass_scale", "must be a number > 0", s)
        if s == 1.0:
            continue
        text = scale_urdf_masses(load_follower(scenario, i).urdf_text, float(s))
        f = data["followers"][i]
        for k in _SOURCE_KEYS:
            f.pop(k, None)
        f["urdf"] = _cached_urdf(text)
    return parse_scenario(data, base_dir=base_dir)


_PRIVATE_DIR: list[str] = []  # this process's own temporary folder, made on first use


def _private_dir() -> Path:
    """A folder of this process's own (``mkdtemp``: mode 0700, a fresh random name).

    Nothing another user put in a shared temporary folder is ever read; the
    folder is removed when the process exits.
    """
    if not _PRIVATE_DIR or not Path(_PRIVATE_DIR[0]).is_dir():
        folder = tempfile.mkdtemp(prefix="elteam-sweep-")
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        # pool workers end with os._exit, which skips atexit; multiprocessing's
        # own exit hook runs finalizers that have an exit priority
        multiprocessing.util.Finalize(
            None, shutil.rmtree, args=(folder,), kwargs={"ignore_errors": True}, exitpriority=10
        )
        _PRIVATE_DIR[:] = [folder]
    return Path(_PRIVATE_DIR[0])


def _cached_urdf(text: str) -> str:
    """Write ``text`` once into this process's private temporary folder; return the path."""
    key = hashlib.sha256(text.encode()).hexdigest()[:24]
    path = _private_dir() / f"{key}.urdf"
    if _URDF_CACHE.get(key) != str(path) or not path.is_file():
        write_text(path, text)
        _URDF_CACHE[key] = str(path)
    return str(path)


def worker_init() -> None:
    """Pool workers ignore Ctrl-C between runs (the parent stops the sweep), and run
    the native ``aba`` on one thread unless ``ELTEAM_THREADS`` says otherwise (the pool
    already fills the CPUs)."""
    import os

    from toolkit.plant.native import ENV_THREADS

    ignore_interrupts()
    os.environ.setdefault(ENV_THREADS, "1")
