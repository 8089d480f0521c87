"""The closed loop: plant, observers, channel and control laws, stepped with RK4.

This module only composes the others. Data flows one way::

    Scenario -> assemble (toolkit.sim.assemble): TeamPlant (plant side) + observers,
    laws (control side) -> prepare (toolkit.sim.stepping) -> one driver
    (drive_python | drive_native | drive_sampled) -> run_meta -> Record

The plant is touched through one call, ``(q, q', tau) -> q''``. The control laws
are handed only measurements ``(q, q')``, their own observer's output, and the
packets their neighbours sent ``T`` ago through the :class:`~toolkit.sim.delay_line.DelayLine`.

Integration. ``(q, q', state)`` (``state``: the laws' adaptive state) is advanced
by classical fixed-step RK4, with the control law evaluated at every stage (a
continuous-time controller). The observers' innovation state is advanced exactly
by ``e^{(S - I) h}``, and the leader by ``e^{S h}``. Delayed packets at stage
times come from the channel's interpolated history.

``build``, ``load_follower``, ``default_placements``, ``ClosedLoop`` and
``team_meta`` are re-exported from their homes (:mod:`toolkit.sim.assemble`,
:mod:`toolkit.sim.run_meta`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from toolkit.interrupts import Interrupts as _Interrupts
from toolkit.records.record import Record
from toolkit.scenario import Scenario
from toolkit.sim.assemble import DEFAULT_SPACING as DEFAULT_SPACING
from toolkit.sim.assemble import ClosedLoop as ClosedLoop
from toolkit.sim.assemble import Team as Team
from toolkit.sim.assemble import assemble as assemble
from toolkit.sim.assemble import assemble as build
from toolkit.sim.assemble import assemble_team as assemble_team
from toolkit.sim.assemble import default_placements as default_placements
from toolkit.sim.assemble import group_by_joint_count as group_by_joint_count
from toolkit.sim.assemble import load_follower as load_follower
from toolkit.sim.drive_native import choose_path, run_native
from toolkit.sim.drive_python import run_python, stages
from toolkit.sim.drive_sampled import run_sampled_loop
from toolkit.sim.run_meta import run_meta
from toolkit.sim.run_meta import team_meta as team_meta
from toolkit.sim.stepping import Outcome, Stepping, collect_signals, prepare


def simulate(
    scenario: Scenario,
    *,
    progress: bool = False,
    callback: Callable[[float, np.ndarray], None] | None = None,
    loop: ClosedLoop | None = None,
) -> Record:
    """Run a scenario's closed loop to its horizon, or until a fault or Ctrl-C.

    Args:
        scenario: The experiment, with ``controller.law`` and ``observer.compensate``
            chosen (see :meth:`Scenario.with_run`).
        progress: Show a tqdm progress bar.
        callback: Called as ``callback(t, q)`` with recorded samples about 30 times
            per simulated second (every sample if the record is sparser), e.g. for
            a live viewer; ``q`` has shape (nv,).
        loop: The assembled closed loop of ``scenario``, from
            :func:`~toolkit.sim.assemble.assemble`, to reuse a team across runs (the
            runner, the live view, repeated benchmark runs of a large team).

    Returns:
        The record. Its ``meta.status`` is ``complete``, ``fault`` (with
        ``meta.fault`` saying when, which follower, which joint and what) or
        ``interrupted`` (Ctrl-C or SIGTERM); the signals up to the stop are kept.
    """
    stop = _Interrupts()
    with stop:  # a signal from here on yields a partial record, never a lost one
        return _simulate(scenario, progress, callback, loop, stop)


def _simulate(scenario, progress, callback, loop, stop) -> Record:
    """Assemble (unless given), prepare, step on the run's path, collect the record."""
    if loop is None:
        loop = build(scenario)
    elif loop.scenario != scenario:
        raise ValueError("simulate: `loop` was built from another scenario; call build(scenario)")
    st = prepare(loop, stop, progress, callback)
    path, native = choose_path(st)
    try:
        outcome = _drive(st, native)
    finally:
        if st.bar is not None:
            st.bar.close()
    wall = time.perf_counter() - outcome.wall
    faults = st.faults
    if outcome.fault is not None:
        faults.append(outcome.fault)
    meta = run_meta(loop, outcome, faults, stop.requested, wall, path)
    return Record(collect_signals(st, outcome), meta)


def _drive(st: Stepping, native) -> Outcome:
    """Step the run on its path: sampled-data, native block, or Python ``aba``."""
    if st.loop.scenario.controller.sampled:  # sampled-data control, zero-order hold
        return run_sampled_loop(st)
    if native is not None:
        return run_native(st, native)
    stage, stage_mid = stages(st)
    return run_python(st, stage, stage_mid)


__all__ = ["simulate"]
