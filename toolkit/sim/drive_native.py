"""The native path: whole blocks of RK4 steps in compiled code (:mod:`toolkit.sim.native_block`).

:func:`choose_path` says which forward-dynamics path a run takes; :func:`run_native`
steps it block after block on the native path, handing the live view its samples
in time (a block runs in pieces of one callback period).
"""

from __future__ import annotations

import sys
import time

from toolkit.records.meta import Fault, FaultKind
from toolkit.sim import kernels
from toolkit.sim.stepping import Outcome, Stepping

_NOTICES: set[str] = set()

_PLANT_FAILED = "the plant (Pinocchio's aba in the native shim) failed"

_STAGE_TIME = {kernels.STAGE2: 0.5, kernels.STAGE3: 0.5, kernels.STAGE4: 1.0}
"""When each mid-step stage is evaluated, in steps after the step's start."""


def choose_path(st: Stepping):
    """``(path, native)``: the forward-dynamics path of this run, and the native block
    (``None`` on the Python ``aba`` path). A model-based law runs on the Python path."""
    from toolkit.plant.native import NATIVE, PYTHON_ABA, dynamics_path

    if dynamics_path() != NATIVE:
        return PYTHON_ABA, None
    loop, stream = st.loop, st.stream
    sc = loop.scenario
    if sc.controller.sampled or len(stream.links) > 1 or stream.channel is None:
        # sampled-data control, switching topologies and timestamped packets are the
        # Python path's (the native block reads one interpolating delay line)
        return PYTHON_ABA, None
    if loop.nominal is not None:
        _say_model_based(sc.controller.law)
        return PYTHON_ABA, None
    from toolkit.sim.native_block import NativeLoop

    dynamics = loop.plant.native_dynamics()
    kind, curves = stream.envelope
    buf = st.buf
    return NATIVE, NativeLoop(stream, buf.work, buf.iparams, dynamics, kind, curves, st.every)


def _say_model_based(name: str) -> None:
    """Say once per law that a model-based law runs on the Python path."""
    if name in _NOTICES:
        return
    _NOTICES.add(name)
    print(
        f"elteam: {name} is model-based; its nominal model is evaluated from Python, "
        "so it runs on the Python aba path",
        file=sys.stderr,
        flush=True,
    )


def run_native(st: Stepping, native) -> Outcome:
    """The run on the native path, block after block.

    Args:
        st: The prepared run.
        native: Its :class:`~toolkit.sim.native_block.NativeLoop` (:func:`choose_path`).

    Returns:
        How it ended; ``wall`` is when the loop proper started (compiled code loaded).
    """
    from toolkit.sim.native_block import PLANT

    out = Outcome(None, 0, 0, time.perf_counter())
    try:
        k0, B = native.observe(st.n_steps, st.rec_eta, st.rec_v)
        code, _, which = native.start(st.rec)
        if code != kernels.OK:
            out.fault = st.fault(code, 0.0)
            return out
        if which == PLANT:
            out.fault, out.rows_done = Fault(FaultKind.PLANT, 0.0, _PLANT_FAILED), 1
            return out
        out.rows_done = 1
        out.wall = time.perf_counter()  # the loop proper: compiled code is loaded by now
        while not st.stop.requested and B > 0:
            _run_block(st, native, k0, B, out)
            if st.bar is not None:
                st.bar.update(out.k_done - st.bar.n)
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


__all__ = ["choose_path", "run_native"]
