"""The closed loop: plant, observers, channel and control laws, stepped with RK4.

This module only composes the others. Data flows one way::

    Scenario -> assemble (toolkit.sim.assemble): TeamPlant (plant side) + observers,
    laws (control side) = ClosedLoop -> simulate: prepare (toolkit.sim.stepping) ->
    the first driver of DRIVERS that supports the loop (drive_native |
    drive_sampled | drive_python) -> run_meta -> Record

:func:`simulate` takes the assembled :class:`~toolkit.sim.assemble.ClosedLoop`
(which holds its checked scenario); :func:`run_once` is "scenario in, record
out" (assemble, then simulate). The driver table :data:`DRIVERS` is the one place
that chooses how a run is stepped: each driver answers ``supports(loop)`` with
``None`` (yes) or why not, and the first that accepts runs it. Why the run did
not take the first driver (the native block) is the record's
``meta.dynamics_note``; nothing here prints it (the command line says it).

The plant is touched through one call, ``(q, q', tau) -> q''``. The control laws
are handed only measurements ``(q, q')``, their own observer's output, and the
packets their neighbours sent ``T`` ago through the :class:`~toolkit.sim.delay_line.DelayLine`.

Integration. ``(q, q', state)`` (``state``: the laws' adaptive state) is advanced
by classical fixed-step RK4, with the control law evaluated at every stage (a
continuous-time controller). The observers' innovation state is advanced exactly
by ``e^{(S - I) h}``, and the leader by ``e^{S h}``. Delayed packets at stage
times come from the channel's interpolated history.

``build`` (another name of ``assemble``), ``load_follower``, ``default_placements``,
``ClosedLoop`` and ``team_meta`` are re-exported from their homes
(:mod:`toolkit.sim.assemble`, :mod:`toolkit.sim.run_meta`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from toolkit.interrupts import Interrupts as _Interrupts
from toolkit.records.record import Record
from toolkit.scenario import Scenario
from toolkit.sim import drive_native, drive_python, drive_sampled
from toolkit.sim.assemble import DEFAULT_SPACING as DEFAULT_SPACING
from toolkit.sim.assemble import ClosedLoop as ClosedLoop
from toolkit.sim.assemble import Team as Team
from toolkit.sim.assemble import assemble as assemble
from toolkit.sim.assemble import assemble_team as assemble_team
from toolkit.sim.assemble import default_placements as default_placements
from toolkit.sim.assemble import group_by_joint_count as group_by_joint_count
from toolkit.sim.assemble import load_follower as load_follower
from toolkit.sim.run_meta import run_meta
from toolkit.sim.run_meta import team_meta as team_meta
from toolkit.sim.stepping import Driver, collect_signals, prepare

build = assemble
"""Another name of :func:`~toolkit.sim.assemble.assemble` (kept for existing callers)."""

DRIVERS: tuple[Driver, ...] = (
    drive_native.DRIVER,
    drive_native.ROWS_DRIVER,
    drive_sampled.DRIVER,
    drive_python.DRIVER,
)
"""How a run can be stepped, fastest first: the native block, the native stages over
the stream's input rows (timestamped packets), the sampled-data loop, the Python
``aba`` loop. The first whose ``supports(loop)`` is ``None`` runs it."""


def choose_driver(loop: ClosedLoop) -> tuple[Driver, str | None]:
    """``(driver, note)``: the first driver of :data:`DRIVERS` that supports ``loop``, and
    why the first one (the native block) did not (``None`` when it runs).

    Raises:
        NativePathError: under ``ELTEAM_NATIVE=1`` when the native shim cannot be built.
        ValueError: no driver supports the loop (cannot happen with :data:`DRIVERS`).
    """
    refused = []
    for driver in DRIVERS:
        reason = driver.supports(loop)
        if reason is None:
            return driver, (refused[0][1] if refused else None)
        refused.append((driver.name, reason))
    said = "; ".join(f"{name}: {reason}" for name, reason in refused)
    raise ValueError(f"no stepping driver supports this loop ({said})")


def simulate(
    loop: ClosedLoop,
    *,
    progress: bool = False,
    callback: Callable[[float, np.ndarray], None] | None = None,
) -> Record:
    """Run an assembled closed loop to its horizon, or until a fault or Ctrl-C.

    Args:
        loop: The closed loop, from :func:`~toolkit.sim.assemble.assemble` (its
            scenario, with ``controller.law`` and ``observer.compensate`` chosen,
            see :meth:`Scenario.with_run`); a loop may be run again (the runner,
            the live view, repeated benchmark runs of a large team).
        progress: Show a tqdm progress bar.
        callback: Called as ``callback(t, q)`` with recorded samples about 30 times
            per simulated second (every sample if the record is sparser), e.g. for
            a live viewer; ``q`` has shape (nv,).

    Returns:
        The record. Its ``meta.status`` is ``complete``, ``fault`` (with
        ``meta.fault`` saying when, which follower, which joint and what) or
        ``interrupted`` (Ctrl-C or SIGTERM); the signals up to the stop are kept.
        ``meta.dynamics`` names the path it ran on and ``meta.dynamics_note`` why
        it is not the native block, if it is not.

    Raises:
        TypeError: ``loop`` is not a :class:`~toolkit.sim.assemble.ClosedLoop` (e.g.
            a scenario: use :func:`run_once`).
    """
    if not isinstance(loop, ClosedLoop):
        raise TypeError(
            f"simulate takes an assembled ClosedLoop, got {type(loop).__name__}; "
            "call simulate(assemble(scenario)) or run_once(scenario)"
        )
    stop = _Interrupts()
    with stop:  # a signal from here on yields a partial record, never a lost one
        return _simulate(loop, progress, callback, stop)


def run_once(
    scenario: Scenario,
    *,
    progress: bool = False,
    callback: Callable[[float, np.ndarray], None] | None = None,
) -> Record:
    """Scenario in, record out: :func:`~toolkit.sim.assemble.assemble`, then :func:`simulate`.

    Args:
        scenario: The experiment, with ``controller.law`` and ``observer.compensate``
            chosen (see :meth:`Scenario.with_run`).
        progress: Show a tqdm progress bar.
        callback: As for :func:`simulate`.

    Raises:
        ToolkitError: for any inconsistency of the scenario (see ``assemble``).
    """
    return simulate(assemble(scenario), progress=progress, callback=callback)


def _simulate(loop: ClosedLoop, progress, callback, stop) -> Record:
    """Choose the driver, prepare, step, collect the record."""
    driver, note = choose_driver(loop)
    st = prepare(loop, stop, progress, callback)
    try:
        outcome = driver.run(st)
    finally:
        if st.bar is not None:
            st.bar.close()
    wall = time.perf_counter() - outcome.wall_start
    faults = st.faults
    if outcome.fault is not None:
        faults.append(outcome.fault)
    path = outcome.path or driver.path
    meta = run_meta(loop, outcome, faults, stop.requested, wall, path, note)
    return Record(collect_signals(st, outcome), meta)


__all__ = ["DRIVERS", "choose_driver", "run_once", "simulate"]
