"""What the three stepping drivers share: one run's buffers, its outcome, its faults.

:func:`prepare` turns an assembled :class:`~toolkit.sim.assemble.ClosedLoop` into
a :class:`Stepping`: the packed laws and stage buffers (initial state set), the
record buffers, the observer stream and the callback and progress bookkeeping.
A :class:`Driver` (:mod:`toolkit.sim.drive_native`, :mod:`toolkit.sim.drive_python`,
:mod:`toolkit.sim.drive_sampled`; the table is :data:`toolkit.sim.loop.DRIVERS`)
steps it and returns an :class:`Outcome`; :func:`collect_signals` turns the
buffers into the record's signals.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from toolkit.control.laws.layout import PER_JOINT_SIGNALS, decode_fault, record_width
from toolkit.interrupts import Interrupts
from toolkit.plant.nominal import NominalModel
from toolkit.records.meta import Fault, FaultKind
from toolkit.sim import controllers, kernels
from toolkit.sim.assemble import ClosedLoop
from toolkit.sim.checks import likely_cause
from toolkit.sim.stream import ReferenceStream

STREAM_BYTES = 256 * 2**20
"""Record buffers larger than this are streamed to an unlinked file on disk."""


def record_buffer(shape: tuple[int, int]) -> np.ndarray:
    """A zeroed float buffer; memory-mapped to an anonymous temporary file when large."""
    if shape[0] * shape[1] * 8 <= STREAM_BYTES:
        return np.zeros(shape)
    fh = tempfile.TemporaryFile(prefix="elteam-record-")  # noqa: SIM115 - lives with the map
    fh.truncate(shape[0] * shape[1] * 8)
    return np.memmap(fh, dtype=np.float64, mode="r+", shape=shape)


@dataclass
class Stepping:
    """One run, ready to step.

    Attributes:
        loop: The assembled closed loop.
        packed: The laws packed for the compiled kernels (:func:`controllers.pack`).
        buf: The stage buffers (state, work arrays), initial state set.
        stream: The observers' side, block after block.
        rec: Per-step record rows. Shape (rows, record width).
        rec_eta: Recorded estimates. Shape (rows, n, m).
        rec_v: Recorded leader states. Shape (rows, m).
        stop: The run's signal handler (``stop.requested`` ends the run).
        callback: ``callback(t, q)`` for the live view, or ``None``.
        cb_every: Call the callback every this many record rows (0: never).
        bar: The progress line (:class:`~toolkit.sim.progress.StepProgress`), or ``None``.
        faults: Faults recorded so far (continued saturations, then the stopping one).
    """

    loop: ClosedLoop
    packed: Any
    buf: kernels.StageBuffers
    stream: ReferenceStream
    rec: np.ndarray
    rec_eta: np.ndarray
    rec_v: np.ndarray
    stop: Interrupts
    callback: Callable[[float, np.ndarray], None] | None
    cb_every: int
    bar: Any = None
    faults: list[Fault] = field(default_factory=list)

    @property
    def h(self) -> float:
        """Step [s]."""
        return self.loop.scenario.sim.step

    @property
    def n_steps(self) -> int:
        """Steps to the horizon."""
        return self.loop.scenario.sim.n_steps

    @property
    def every(self) -> int:
        """Record every this many steps."""
        return self.loop.scenario.sim.record_every

    @property
    def nv(self) -> int:
        """Joints of the team."""
        return self.loop.team.plant.nv

    @property
    def continue_saturation(self) -> bool:
        """A saturation fault is recorded and the run goes on (``on_fault = "continue"``)."""
        return self.loop.scenario.sim.on_fault == "continue"

    def on_row(self, row: int) -> None:
        """Hand the callback record row ``row`` when it is one of its rows."""
        if self.cb_every and row % self.cb_every == 0:
            self.callback(row * self.every * self.h, self.rec[row, : self.nv].copy())

    def fault(self, code: int, t: float) -> Fault:
        """The fault of a compiled-stage return code at time ``t`` [s]."""
        return stage_fault(self.loop, code, t)


@dataclass
class Outcome:
    """How a driver's stepping ended.

    Attributes:
        fault: The fault that stopped the run, or ``None``.
        k_done: Steps completed.
        rows_done: Record rows written.
        wall_start: ``time.perf_counter()`` when the loop proper started (the run's
            ``wall_time`` is measured from it).
        meas: With sampled-data control, what the laws measured ``(q, q')``, else ``None``.
        path: The forward-dynamics path that ran, when the driver chose it at run time
            (else the driver's own ``path``).
    """

    fault: Fault | None
    k_done: int
    rows_done: int
    wall_start: float
    meas: tuple[np.ndarray, np.ndarray] | None = None
    path: str | None = None


class Driver(Protocol):
    """One way of stepping a prepared run: a row of :data:`toolkit.sim.loop.DRIVERS`.

    Attributes:
        name: What it is called in a fallback note (e.g. ``"native block"``).
        path: The forward-dynamics path it runs, as the record's ``meta.dynamics``
            says it (``"native"`` or ``"python-aba"``).
    """

    name: str
    path: str

    def supports(self, loop: ClosedLoop) -> str | None:
        """``None`` when it can run ``loop``, else why not (one line, for the record)."""

    def run(self, st: Stepping) -> Outcome:
        """Step the prepared run to its horizon, a fault or a stop request."""


def prepare(
    loop: ClosedLoop,
    stop: Interrupts,
    progress: bool = False,
    callback: Callable[[float, np.ndarray], None] | None = None,
) -> Stepping:
    """Pack the laws, set the initial state, allocate the record and start the stream."""
    sc, plant = loop.scenario, loop.team.plant
    h, every = sc.sim.step, sc.sim.record_every
    n, m, nv = loop.observer.n, loop.observer.m, plant.nv
    _, _, _, scale = plant.forward_dynamics_call()
    max_sat = sc.sim.max_saturation if sc.sim.max_saturation is not None else np.inf
    packed = controllers.pack(
        loop.law,
        loop.follower_laws,
        loop.team.offsets,
        loop.team.input_offsets,
        effort=plant.effort_limit,
        h=h,
        scale=scale,
        max_saturation=max_sat,
    )
    buf = kernels.StageBuffers(packed)
    buf.q[:] = np.concatenate([f.q0 for f in sc.followers])
    buf.qd[:] = np.concatenate([f.qd0 for f in sc.followers])
    n_rows = sc.sim.n_steps // every + 1
    rec = record_buffer((n_rows, record_width(nv, n, len(loop.law.signals))))
    rec_eta = record_buffer((n_rows, n * m)).reshape(n_rows, n, m)
    rec_v = record_buffer((n_rows, m))
    stream = ReferenceStream(loop)
    cb_every = max(1, round(1.0 / (30.0 * every * h))) if callback is not None else 0
    bar = _progress_bar(loop) if progress else None
    return Stepping(loop, packed, buf, stream, rec, rec_eta, rec_v, stop, callback, cb_every, bar)


def _progress_bar(loop: ClosedLoop):
    """The run's progress line (:class:`~toolkit.sim.progress.StepProgress`)."""
    from toolkit.sim.progress import StepProgress

    sc = loop.scenario
    desc = f"{sc.name}:{sc.controller.law}" + (":comp" if sc.observer.compensate else "")
    return StepProgress(desc, sc.sim.n_steps)


_CACHE_READY: dict[bool, bool] = {}


def show_compile_step(
    st: Stepping, kernel: Any, what: str, part: str, index: int, count: int, native: bool
) -> None:
    """Say on the run's progress line that ``kernel`` (a numba dispatcher) loads, or
    compiles, now: step ``index`` of ``count`` of ``what``. Nothing when there is no
    progress line or this process has the kernel already.

    Whether it loads or compiles is numba's cache index
    (:func:`~toolkit.sim.kernels.compiled_cache_ready`), read once per process and path.
    """
    if st.bar is None or getattr(kernel, "overloads", None):
        return
    from toolkit.sim.progress import CompileStep

    if native not in _CACHE_READY:
        _CACHE_READY[native] = kernels.compiled_cache_ready(native)
    st.bar.phase(CompileStep(what, part, index, count, _CACHE_READY[native]))


def nominal_stages(nominal: NominalModel, buf: kernels.StageBuffers) -> tuple[Callable, Callable]:
    """``(stage, stage_mid)`` of a model-based law: the nominal terms are evaluated at the
    stage state between :func:`kernels.advance` and :func:`kernels.finish`."""
    advance, finish, ok = kernels.advance, kernels.finish, kernels.OK
    qs, qds, work = buf.qs, buf.qds, buf.work
    nominal.bind(buf.nominal)
    fill = nominal.fill

    def stage(which, work_, ipar, qdd, RE, s, rec, row):
        code = advance(which, work_, ipar, qdd)
        if code != ok:
            return code
        fill(qs, qds, work)
        return finish(which, work_, ipar, RE, s, rec, row)

    def stage_mid(which, work_, ipar, qdd, RE, s):
        return stage(which, work_, ipar, qdd, RE, s, RE, -1)

    return stage, stage_mid


def stages(st: Stepping) -> tuple[Callable, Callable]:
    """``(stage, stage_mid)`` of the run: the compiled kernels, or with the nominal model."""
    if st.loop.nominal is not None:
        return nominal_stages(st.loop.nominal, st.buf)
    return kernels.stage, kernels.stage_mid


def run_stream_blocks(
    st: Stepping,
    stage: Callable,
    run_block: Callable,
    first_block_ready: Callable[[], None] = lambda: None,
) -> Outcome:
    """The run block after block of the observer stream, to the horizon, a fault or a
    stop: the loop of the drivers that step the stream's input rows (the Python ``aba``
    loop, the native stages).

    Args:
        st: The prepared run.
        stage: The compiled stage that starts the run (``START``) and records row 0.
        run_block: ``run_block(k0, B, RE, out)`` steps one block (``out`` follows it).
        first_block_ready: Called once the first block's rows are computed, before the
            first stage (e.g. to say that the stage kernels load now).

    Returns:
        How it ended; ``wall_start`` is when the loop proper started (compiled code
        loaded).
    """
    import time

    out = Outcome(None, 0, 0, time.perf_counter())
    try:
        k0, B, RE, eta_b, v_b = st.stream.next_block(st.n_steps)
        buf = st.buf
        first_block_ready()
        code = stage(kernels.START, buf.work, buf.iparams, buf.tau_aba, RE, 0, st.rec, 0)
        if code != kernels.OK:
            out.fault = st.fault(code, 0.0)
        else:
            out.rows_done = 1
        out.wall_start = time.perf_counter()  # the loop proper: compiled code is loaded by now
        if st.bar is not None:
            st.bar.started()
        while out.fault is None and not st.stop.requested:
            record_observer_side(st, k0, B, eta_b, v_b)
            if B == 0:
                break
            run_block(k0, B, RE, out)
            if st.bar is not None:
                st.bar.update(out.k_done)
            if out.fault is not None or st.stop.requested or out.k_done >= st.n_steps:
                break
            k0, B, RE, eta_b, v_b = st.stream.next_block(st.n_steps)
    except KeyboardInterrupt:
        st.stop.requested = st.stop.requested or "SIGINT"
    return out


def record_observer_side(st: Stepping, k0: int, B: int, eta_b, v_b) -> None:
    """Record the estimates and leader states of a block's step times that are record rows.

    Args:
        st: The prepared run.
        k0, B: The block's first step and its number of steps.
        eta_b, v_b: The estimates and leader states at its ``B + 1`` step times.
    """
    every = st.every
    ks = np.arange(k0, k0 + B + 1)
    sel = ks % every == 0
    rows = ks[sel] // every
    st.rec_eta[rows] = eta_b[sel]
    st.rec_v[rows] = v_b[sel]


def collect_signals(st: Stepping, outcome: Outcome) -> dict[str, np.ndarray]:
    """The record's signals: the buffers' first ``rows_done`` rows, by name.

    A buffer streamed to disk is handed on as a view, not copied into memory.
    """
    rows, nv, rec = outcome.rows_done, st.nv, st.rec
    law = st.loop.law
    signals = {"t": np.arange(rows) * (st.every * st.h)}
    take = (lambda a: a) if isinstance(rec, np.memmap) else np.copy
    for k, name in enumerate((*PER_JOINT_SIGNALS, *(sig.name for sig in law.signals))):
        signals[name] = take(rec[:rows, k * nv : (k + 1) * nv])
    signals["W_norm"] = take(rec[:rows, (len(PER_JOINT_SIGNALS) + len(law.signals)) * nv :])
    if outcome.meas is not None:  # what the sampled laws measured (held between samples)
        signals["q_meas"], signals["qd_meas"] = (take(x[:rows]) for x in outcome.meas)
    signals["eta"] = take(st.rec_eta[:rows])
    signals["v"] = take(st.rec_v[:rows])
    signals["q_leader"] = signals["v"] @ st.stream.F_flat.T
    return signals


_FAULT_KINDS = {
    "barrier": FaultKind.BARRIER,
    "non_finite": FaultKind.NON_FINITE,
    "saturation": FaultKind.SATURATION,
}


def stage_fault(loop: ClosedLoop, code: int, t: float) -> Fault:
    """Fault entry for a compiled-stage return code (see ``layout.decode_fault``)."""
    kind, joint = decode_fault(code, int(loop.team.offsets[-1]))
    if kind == "barrier":
        return joint_fault(loop, FaultKind.BARRIER, t, joint, "Z1 reached its barrier")
    if kind == "non_finite":
        what = "the state became non-finite (diverging gains?)"
        return joint_fault(loop, FaultKind.NON_FINITE, t, joint, what)
    limit = loop.scenario.sim.max_saturation
    what = f"the torque command stayed beyond the effort limit for more than {limit} s"
    return joint_fault(loop, _FAULT_KINDS[kind], t, joint, what)


def joint_fault(loop: ClosedLoop, kind: FaultKind, t: float, flat_joint: int, what: str) -> Fault:
    """A fault of flat joint ``flat_joint``, naming its follower and its joint."""
    i = int(np.searchsorted(loop.team.offsets, flat_joint, side="right") - 1)
    name = loop.scenario.followers[i].name
    joint = flat_joint - int(loop.team.offsets[i])
    cause = likely_cause(loop.checks, name, joint)
    if cause:
        what = f"{what}; likely cause: {cause} (see the checks before the run)"
    return Fault(kind, float(t), f"{name} joint {joint + 1}: {what}", name, joint)


__all__ = [
    "STREAM_BYTES",
    "Driver",
    "Outcome",
    "Stepping",
    "collect_signals",
    "nominal_stages",
    "prepare",
    "record_buffer",
    "record_observer_side",
    "run_stream_blocks",
    "show_compile_step",
    "stages",
]
