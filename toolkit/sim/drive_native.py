"""The native path: whole blocks of RK4 steps in compiled code (:mod:`toolkit.sim.native_block`).

:data:`DRIVER` is the native block's row of the driver table
(:data:`toolkit.sim.loop.DRIVERS`): :meth:`NativeBlockDriver.supports` says whether a
run can take this path (and if not, why), :func:`run_native` steps it block after
block, handing the live view its samples in time (a block runs in pieces of one
callback period). :data:`ROWS_DRIVER`, the next row, takes the runs the native block
declines for their observer side (timestamped packets): :func:`run_rows` steps the
stream's input rows in compiled stages on the shim's ``aba``.
"""

from __future__ import annotations

import time

import numpy as np

from toolkit.plant.native import NATIVE, dynamics_path
from toolkit.plant.native.library import path_note
from toolkit.records.meta import Fault, FaultKind
from toolkit.sim import kernels
from toolkit.sim.assemble import ClosedLoop
from toolkit.sim.stepping import (
    Outcome,
    Stepping,
    prepare,
    run_stream_blocks,
    show_compile_step,
    stages,
)

# toolkit.sim.native_block (the compiled block) is imported when a run takes it

_PLANT_FAILED = "the plant (Pinocchio's aba in the native shim) failed"

_STAGE_TIME = {kernels.STAGE2: 0.5, kernels.STAGE3: 0.5, kernels.STAGE4: 1.0}
"""When each mid-step stage is evaluated, in steps after the step's start."""


class NativeBlockDriver:
    """The native block: the laws, the observers and Pinocchio's C++ ``aba`` compiled
    together (:mod:`toolkit.sim.native_block`)."""

    name = "native block"
    path = NATIVE

    def supports(self, loop: ClosedLoop) -> str | None:
        """``None`` for a continuous run on ideal delay lines in a process whose native
        shim is built; else why not.

        Raises:
            NativePathError: under ``ELTEAM_NATIVE=1`` when the shim cannot be built.
        """
        if dynamics_path() != NATIVE:
            return path_note()
        return native_unsupported(loop)

    def run(self, st: Stepping) -> Outcome:
        """The run on the native path (see :func:`run_native`)."""
        return run_native(st, native_loop(st))


def native_unsupported(loop: ClosedLoop) -> str | None:
    """Why the native block cannot run ``loop`` whatever the shim (``None`` when it can):
    the native block reads interpolating delay lines and evaluates the laws at every
    stage; the other cases are the other drivers'."""
    sc = loop.scenario
    if sc.controller.sampled:
        return "sampled-data control runs the sampled-data loop"
    if sc.packet_mode:
        return "timestamped packets are read by the stream's receivers (the native stages run them)"
    return None


DRIVER = NativeBlockDriver()
"""The native block's row of :data:`toolkit.sim.loop.DRIVERS`."""


class NativeRowsDriver:
    """The stages from the stream's input rows, compiled with the shim's ``aba``
    (:func:`~toolkit.sim.native_block.row_steps`): the native path of a run whose
    observer side only the stream computes (timestamped packets)."""

    name = "native stages over the stream's rows"
    path = NATIVE

    def supports(self, loop: ClosedLoop) -> str | None:
        """``None`` for a continuous run in a process whose shim is built."""
        if dynamics_path() != NATIVE:
            return path_note()
        if loop.scenario.controller.sampled:
            return "sampled-data control holds its torque between samples"
        return None

    def run(self, st: Stepping) -> Outcome:
        """The run, block after block (see :func:`run_rows`)."""
        return run_rows(st)


ROWS_DRIVER = NativeRowsDriver()
"""The native stages' row of :data:`toolkit.sim.loop.DRIVERS`, after the native block."""


def run_rows(st: Stepping) -> Outcome:
    """The run on the native stages, block after block, from the stream's input rows.

    Returns:
        How it ended; ``wall_start`` is when the loop proper started.
    """
    from toolkit.sim.native_block import row_steps

    dyn = st.loop.team.plant.native_dynamics()  # one handle for the run
    nom = _nominal(st)
    show_compile_step(st, row_steps, "the native stages", "the steps", 1, 1, True)

    def block(k0: int, B: int, RE: np.ndarray, out: Outcome) -> None:
        _rows_block(st, dyn, nom, k0, B, RE, out)

    return run_stream_blocks(st, stages(st)[0], block)  # the first stage: as in Python


def _nominal(st: Stepping):
    """The run's nominal terms for compiled code (``no_nominal()`` for a model-free law)."""
    from toolkit.plant.native.nominal_kernel import no_nominal

    nominal = st.loop.nominal
    return no_nominal() if nominal is None else nominal.native(st.buf.nominal)


def _rows_block(st: Stepping, dyn, nom, k0: int, B: int, RE: np.ndarray, out: Outcome) -> None:
    """One block from its input rows, in pieces of one callback period with a callback;
    faults where the Python ``aba`` loop has them."""
    from toolkit.sim.native_block import PLANT, row_steps

    buf = st.buf
    views = (buf.q, buf.qd, buf.qs, buf.qds, buf.tau_aba, np.zeros(st.nv))
    address = (int(dyn.aba), int(dyn.handle))
    piece = st.cb_every * st.every if st.cb_every else None
    j0, h = 0, st.h
    while out.fault is None and j0 < B and not st.stop.requested:
        j1 = B if piece is None else min(B, (k0 + j0) // piece * piece + piece - k0)
        code, j, which = row_steps(j0, j1, k0, buf.work, buf.iparams, RE, address, st.every,
                                   st.rec, views, nom)  # fmt: skip
        k = k0 + j
        done = k  # steps complete before the one that stopped (as the Python loop counts)
        if which == PLANT:
            out.fault = Fault(FaultKind.PLANT, k * h, _PLANT_FAILED)
        elif which != kernels.COMBINE:
            out.fault = st.fault(code, (k + _STAGE_TIME[which]) * h)
        elif code != kernels.OK:
            entry = st.fault(code, (k + 1) * h)
            if entry.kind == FaultKind.SATURATION and st.continue_saturation:
                st.faults.append(entry)
                done = k + 1  # recorded and continued: the step is complete
            else:
                out.fault = entry
        out.k_done = max(out.k_done, done)
        rows_new = out.k_done // st.every + 1
        for row in range(out.rows_done, rows_new):
            st.on_row(row)
        out.rows_done = max(out.rows_done, rows_new)
        j0 = j1 if code == kernels.OK and which == kernels.COMBINE else j + 1


def native_loop(st: Stepping):
    """The compiled block's arrays (a :class:`~toolkit.sim.native_block.NativeLoop`) for a
    prepared run the native block supports."""
    from toolkit.sim.native_block import NativeLoop

    dynamics = st.loop.team.plant.native_dynamics()
    kind, curves = st.stream.envelope
    buf = st.buf
    nom = None if st.loop.nominal is None else _nominal(st)
    return NativeLoop(st.stream, buf.work, buf.iparams, dynamics, kind, curves, st.every, nom)


def compile_ahead(loop: ClosedLoop) -> bool:
    """Compile the native block's kernels for ``loop`` (or load them from numba's cache)
    without the shim, e.g. while the shim builds on the other core.

    A run of the loop prepared here stands in for the real one: its observers run for
    real (:func:`~toolkit.sim.native_block.observe_steps` calls no shim), its steps are
    compiled for their argument types (:func:`~toolkit.sim.native_block.run_steps`'s
    ``compile``), with a stand-in for the plant's kernel handle of the same types. Use
    a loop of its own (assembled for this), not the one that will run: its observers'
    state is advanced.

    Returns:
        True when the kernels are compiled; False when the native block cannot run the
        loop (:func:`native_unsupported`).
    """
    from numba import typeof

    from toolkit.interrupts import Interrupts
    from toolkit.plant.native import NativeDynamics
    from toolkit.sim.native_block import NativeLoop, run_steps

    if native_unsupported(loop) is not None:
        return False
    st = prepare(loop, Interrupts())  # the laws' team evaluators compile here
    stand_in = NativeDynamics(0, 0, np.zeros(st.nv), 1.0, None)
    kind, curves = st.stream.envelope
    native = NativeLoop(st.stream, st.buf.work, st.buf.iparams, stand_in, kind, curves, st.every)
    k0, _ = native.observe(st.n_steps, st.rec_eta, st.rec_v)
    args = (-1, 0, k0, native.work, native.iparams, native.arrays, native.ref, native.dyn,
            native.every, st.rec, native.scratch, native.nom)  # fmt: skip
    run_steps.compile(tuple(typeof(a) for a in args))
    return True


def run_native(st: Stepping, native) -> Outcome:
    """The run on the native path, block after block.

    Args:
        st: The prepared run.
        native: Its :class:`~toolkit.sim.native_block.NativeLoop` (:func:`native_loop`).

    Returns:
        How it ended; ``wall_start`` is when the loop proper started (compiled code
        loaded).
    """
    from toolkit.sim.native_block import PLANT, observe_steps, run_steps

    out = Outcome(None, 0, 0, time.perf_counter())
    try:
        show_compile_step(st, observe_steps, "the native block", "the observers", 1, 2, True)
        k0, B = native.observe(st.n_steps, st.rec_eta, st.rec_v)
        show_compile_step(st, run_steps, "the native block", "the steps", 2, 2, True)
        code, _, which = native.start(st.rec)
        if code != kernels.OK:
            out.fault = st.fault(code, 0.0)
            return out
        if which == PLANT:
            out.fault, out.rows_done = Fault(FaultKind.PLANT, 0.0, _PLANT_FAILED), 1
            return out
        out.rows_done = 1
        out.wall_start = time.perf_counter()  # the loop proper: compiled code is loaded by now
        if st.bar is not None:
            st.bar.started()
        while not st.stop.requested and B > 0:
            _run_block(st, native, k0, B, out)
            if st.bar is not None:
                st.bar.update(out.k_done)
            if out.fault is not None or out.k_done >= st.n_steps or st.stop.requested:
                break
            native.finish_block()
            k0, B = native.observe(st.n_steps, st.rec_eta, st.rec_v)
    except KeyboardInterrupt:
        st.stop.requested = st.stop.requested or "SIGINT"
    return out


def _run_block(st: Stepping, native, k0: int, B: int, out: Outcome) -> None:
    """One block of ``B`` steps from step ``k0``; ``out`` follows the progress.

    With a callback, the block runs in pieces of one callback period: the callback
    sees its samples in time, and a stop it causes is honoured at once.
    """
    piece = st.cb_every * st.every if st.cb_every else None
    j0 = 0
    while out.fault is None and j0 < B and not st.stop.requested:
        j1 = B if piece is None else min(B, (k0 + j0) // piece * piece + piece - k0)
        code, j, which = native.run(j0, j1, st.rec)
        out.k_done = k0 + j  # steps complete before the one that stopped
        j0 = j1
        resume = _piece_fault(st, code, which, out)
        if resume:  # a continued saturation: the step is complete, go on after it
            j0 = j + 1
            out.k_done += 1
        rows_new = out.k_done // st.every + 1
        for row in range(out.rows_done, rows_new):
            st.on_row(row)
        out.rows_done = rows_new


def _piece_fault(st: Stepping, code: int, which: int, out: Outcome) -> bool:
    """Set ``out.fault`` from a piece's return code; True for a saturation recorded and
    continued (``on_fault = "continue"``)."""
    from toolkit.sim.native_block import PLANT

    h = st.h
    if which == PLANT:
        out.fault = Fault(FaultKind.PLANT, out.k_done * h, _PLANT_FAILED)
    elif code != kernels.OK and which == kernels.COMBINE:
        entry = st.fault(code, (out.k_done + 1) * h)
        if entry.kind == FaultKind.SATURATION and st.continue_saturation:
            st.faults.append(entry)
            return True
        out.fault = entry
    elif code != kernels.OK:
        out.fault = st.fault(code, (out.k_done + _STAGE_TIME[which]) * h)
    return False


__all__ = [
    "DRIVER",
    "ROWS_DRIVER",
    "NativeBlockDriver",
    "NativeRowsDriver",
    "compile_ahead",
    "native_loop",
    "native_unsupported",
    "run_native",
    "run_rows",
]
