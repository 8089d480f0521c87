"""The sampled-data path: each follower samples, computes its torque, and holds it (ZOH).

With ``controller.rate`` (or sensor errors, :mod:`toolkit.sim.sensors`) the
closed loop is run by this module's :data:`DRIVER` (a row of the driver table,
:data:`toolkit.sim.loop.DRIVERS`) instead of the continuous stage loops of
:mod:`toolkit.sim.drive_native` and :mod:`toolkit.sim.drive_python`:

* every ``r`` steps (``r h = 1 / rate``), at ``t_k``, each law is evaluated once
  (:func:`toolkit.sim.kernels.evaluate_at`) on the **measured** ``(q, q')`` — the
  true state plus the sensor noise, ``q`` rounded to the encoder resolution —
  and the references of ``t_k``;
* its torque command is saturated and held until the next sample, and its
  adaptive state is advanced with the derivative computed at the sample (the
  forward-Euler update a discrete controller implements);
* the plant is integrated with RK4 at the step ``h`` under the held torque
  (:func:`toolkit.plant.hold.rk4_hold_step`); where the native shim is built, the
  steps of a whole block (measurement, a model-based law's nominal terms, sample,
  hold, record, RK4 on the shim's ``aba``) are one compiled call
  (:func:`toolkit.sim.sampled_block.sampled_steps`, the same bits); the record's
  ``meta.dynamics`` then says ``native``.

The record holds the commanded (held) torque in ``tau_cmd``, the applied one
in ``tau``, and the measurements the law saw in ``q_meas`` and ``qd_meas``.
``Z1`` is recorded as the true ``q - q_r(t)`` at every recorded step; ``Z2`` and
``r`` as the law computed them at its last sample. A barrier is checked at the
samples, on the measured ``Z1`` (what the controller sees).

:func:`run_sampled_loop` builds the run's sensors and :class:`ZeroOrderHold` and
hands them to :func:`run_sampled`, which steps the plant continuously between the
laws' samples.
"""

from __future__ import annotations

import time

import numpy as np

from toolkit.control.laws.layout import (
    F_INPUT,
    F_J0,
    F_NSTATE,
    F_P,
    F_STATE,
    FOLLOWER_COLS,
    H_CLOCK,
    H_K,
    H_M,
    H_N,
    H_NV,
    H_PARAMS,
    H_STATE_NORM,
    H_TAU_CMD,
    H_TAU_SAT,
    H_TAU_TV,
    H_XS,
    HEADER,
    OK,
    P_HEADER,
    P_SCALE,
    Q_R,
    R_Z1,
)
from toolkit.plant.hold import rk4_hold_step
from toolkit.plant.native import NATIVE, PYTHON_ABA
from toolkit.plant.native.kernel import load_rk4_hold, rk4_hold
from toolkit.records.meta import Fault, FaultKind
from toolkit.scenario.sensor import parse_rate
from toolkit.sim import kernels
from toolkit.sim.assemble import ClosedLoop, per_joint
from toolkit.sim.sensors import Sensors
from toolkit.sim.stepping import Outcome, Stepping, joint_fault, record_buffer


def overflow_message(what: str) -> str:
    """The fault message of a measured ``what`` (``"q"`` or ``"q'"``) that is not finite."""
    return (
        f"the measured {what} is not finite while the state is: a sensor overflow "
        "(controller.sensor noise or quantum out of range)"
    )


class ZeroOrderHold:
    """The laws sampled and held, and the plant stepped under the held torque, over one run.

    Args:
        buf: The stage buffers (work array and integer parameters).
        aba: Forward dynamics ``aba(model, data, q, qd, tau) -> qdd`` (the returned
            array may be overwritten by the next call).
        model, data: Its first two arguments.
        every_sample: Steps per sample ``r``.
        sensors: Measurement errors, drawn chunk by chunk.
        fill: The nominal model's ``fill(qs, qds, work)`` for a model-based law, or ``None``.
        native: The plant's :class:`~toolkit.plant.native.NativeDynamics`: the step then
            runs in compiled code on the shim's ``aba`` (the same bits), or ``None``.
        nominal: With ``native``, the nominal terms for compiled code
            (:meth:`toolkit.plant.nominal.NominalModel.native`) of a model-based law.
    """

    def __init__(
        self,
        buf,
        aba,
        model,
        data,
        every_sample: int,
        sensors: Sensors,
        fill=None,
        native=None,
        nominal=None,
    ):
        self.buf = buf
        self.aba, self.model, self.data = aba, model, data
        self.native = native
        self.nominal = nominal
        self.r = int(every_sample)
        self.sensors = sensors
        self.fill = fill
        ip = buf.iparams
        self.ip = ip
        self.nv, self.M, self.n = int(ip[H_NV]), int(ip[H_M]), int(ip[H_N])
        w = buf.work
        p0 = int(ip[H_PARAMS])
        self.h = float(w[p0])
        self.scale = float(w[p0 + P_SCALE])
        self.effort = w[p0 + P_HEADER : p0 + P_HEADER + self.nv].copy()
        nv, M = self.nv, self.M
        self.X = w[:M]
        self.Xs = w[int(ip[H_XS]) : int(ip[H_XS]) + M]
        self.K0 = w[int(ip[H_K]) : int(ip[H_K]) + M]  # slot 0: the law's state derivative
        self.cmd = w[int(ip[H_TAU_CMD]) : int(ip[H_TAU_CMD]) + nv]
        self.sat = w[int(ip[H_TAU_SAT]) : int(ip[H_TAU_SAT]) + nv]
        self.tv = w[int(ip[H_TAU_TV]) : int(ip[H_TAU_TV]) + nv]
        self.state_norm = w[int(ip[H_STATE_NORM]) : int(ip[H_STATE_NORM]) + self.n]
        self.tau_aba = np.zeros(nv)
        self.state_dot = np.zeros(M - 2 * nv)
        self.scratch = (np.zeros((4, nv)), np.zeros((4, nv)), np.zeros(nv), np.zeros(nv))
        self.q_meas = np.zeros(nv)
        self.qd_meas = np.zeros(nv)
        self.overflow: str | None = None  # set when a measurement is not finite
        # where q_r of each flat joint sits in an input row, and each follower's state
        self.qr_index = np.zeros(nv, dtype=np.int64)
        self.states = []
        for i in range(self.n):
            row = HEADER + i * FOLLOWER_COLS
            j0, p = int(ip[row + F_J0]), int(ip[row + F_P])
            self.qr_index[j0 : j0 + p] = int(ip[row + F_INPUT]) + Q_R * p + np.arange(p)
            s0 = 2 * nv + int(ip[row + F_STATE])
            self.states.append(slice(s0, s0 + int(ip[row + F_NSTATE])))

    @property
    def compiled(self) -> bool:
        """The steps run in one compiled call per block (:mod:`toolkit.sim.sampled_block`):
        on the shim, with a model-based law's nominal terms compiled too."""
        return self.native is not None and (self.fill is None or self.nominal is not None)

    def compiled_args(self) -> tuple[tuple, tuple, tuple, object]:
        """``(hold, dyn, step, nom)`` as :func:`~toolkit.sim.sampled_block.sampled_steps`
        takes them."""
        from toolkit.plant.native.nominal_kernel import no_nominal

        lo = np.array([sl.start for sl in self.states], dtype=np.int64)
        hi = np.array([sl.stop for sl in self.states], dtype=np.int64)
        hold = (self.X, self.Xs, self.K0, self.cmd, self.sat, self.tv, self.tau_aba,
                self.state_dot, self.effort, self.scale, self.qr_index, lo, hi,
                self.state_norm)  # fmt: skip
        dyn = (int(self.native.aba), int(self.native.handle))
        nom = self.nominal if self.nominal is not None else no_nominal()
        return hold, dyn, (self.h, *self.scratch), nom

    def sample(self, k: int, inputs: np.ndarray) -> int:
        """Measure, evaluate every law at step ``k`` and hold the torque; a stage code."""
        nv = self.nv
        qm, qdm = self.sensors.measure(k // self.r, self.X[:nv], self.X[nv : 2 * nv])
        self.q_meas[:], self.qd_meas[:] = qm, qdm
        bad = ~(np.isfinite(qm) & np.isfinite(qdm))
        if bad.any():  # the state itself is finite (checked after every step)
            j = int(np.flatnonzero(bad)[0])
            what = "q" if not np.isfinite(qm[j]) else "q'"
            self.overflow = overflow_message(what)
            return -2 - j
        self.Xs[:] = self.X
        self.Xs[:nv], self.Xs[nv : 2 * nv] = qm, qdm
        if self.fill is not None:
            self.fill(self.Xs[:nv], self.Xs[nv : 2 * nv], self.buf.work)
        code = kernels.evaluate_at(k * self.h, self.buf.work, self.ip, inputs)
        if code != OK:
            return code
        if not np.all(np.isfinite(self.cmd)):
            return -2 - int(np.flatnonzero(~np.isfinite(self.cmd))[0])
        held = np.clip(self.cmd, -self.effort, self.effort)
        if k > 0:
            self.tv += np.abs(held - self.sat)
        self.sat[:] = held
        self.tau_aba[:] = held * self.scale
        self.state_dot[:] = self.K0[2 * nv :]
        return OK

    def step(self) -> int:
        """One RK4 step of the plant under the held torque; a stage code."""
        nv, h = self.nv, self.h
        aba, model, data, tau = self.aba, self.model, self.data, self.tau_aba
        q, v = self.X[:nv].copy(), self.X[nv : 2 * nv].copy()
        if self.native is not None:
            a, s, q_out, v_out = self.scratch
            dyn = self.native
            if rk4_hold(dyn.aba, dyn.handle, q, v, tau, h, a, s, q_out, v_out):
                raise RuntimeError("Pinocchio's aba failed in the native shim")
            self.X[:nv], self.X[nv : 2 * nv] = q_out, v_out
        else:
            self.X[:nv], self.X[nv : 2 * nv] = rk4_hold_step(aba, model, data, q, v, tau, h)
        self.X[2 * nv :] += h * self.state_dot
        self.buf.work[int(self.ip[H_CLOCK])] += 1.0
        bad = ~np.isfinite(self.X)
        if bad.any():
            return -2 - int(np.flatnonzero(bad)[0] % nv) if np.flatnonzero(bad)[0] < 2 * nv else -2
        return kernels.count_saturation(self.buf.work, self.ip)

    def record(self, row: np.ndarray, inputs: np.ndarray) -> None:
        """Write one record row of the true state at the current step."""
        self.Xs[:] = self.X
        for i, sl in enumerate(self.states):
            self.state_norm[i] = float(np.sqrt(np.sum(self.X[sl] ** 2)))
        kernels.record_row(row, self.buf.work, self.ip, inputs)
        nv = self.nv
        row[R_Z1 * nv : (R_Z1 + 1) * nv] = self.X[:nv] - inputs[self.qr_index]


class SampledDriver:
    """The sampled-data loop: the laws sampled at ``controller.rate`` and held."""

    name = "sampled-data loop"
    path = PYTHON_ABA  # the fallback's; a run on the shim says native in its outcome

    def supports(self, loop: ClosedLoop) -> str | None:
        """``None`` for sampled-data control, else why not."""
        if not loop.scenario.controller.sampled:
            return "the control is continuous-time"
        return None

    def run(self, st: Stepping) -> Outcome:
        """The run on the sampled-data path (see :func:`run_sampled_loop`)."""
        return run_sampled_loop(st)


DRIVER = SampledDriver()
"""The sampled-data path's row of :data:`toolkit.sim.loop.DRIVERS`."""


def run_sampled_loop(st: Stepping) -> Outcome:
    """The sampled-data loop of a prepared run.

    Returns:
        How it ended, with ``meas``: what the laws measured ``(q, q')``, each of shape
        (rows, nv) (held between samples). Ctrl-C raised inside gives an empty outcome.
    """
    native = st.loop.team.plant.native_dynamics()
    if native is not None:  # load (or compile) the compiled step before the clock starts
        load_rk4_hold(native)
        _say_compiling(st)
    wall_start = time.perf_counter()
    try:
        return _run(st, wall_start)
    except KeyboardInterrupt:
        st.stop.requested = st.stop.requested or "SIGINT"
        return Outcome(None, 0, 0, wall_start)


def _say_compiling(st: Stepping) -> None:
    """On the progress line: the compiled steps load from numba's cache, or compile."""
    from toolkit.sim.sampled_block import sampled_steps

    if st.bar is None or sampled_steps.overloads:
        return
    from toolkit.sim.progress import CompileStep

    try:
        cached = kernels.kernel_cached(sampled_steps)
    except Exception:  # numba's cache layout changed: say nothing
        return
    st.bar.phase(CompileStep("the sampled-data loop", "the steps", 1, 1, cached))


def _run(st: Stepping, wall_start: float) -> Outcome:
    loop = st.loop
    sc, plant = loop.scenario, loop.team.plant
    r = parse_rate(sc.controller.rate, st.h) if sc.controller.rate is not None else 1
    sensors = Sensors(
        sc.controller.sensor,
        [f.name for f in sc.followers],
        loop.team.offsets,
        st.n_steps // r + 1,
        per_joint,
    )
    fill = None
    if loop.nominal is not None:
        loop.nominal.bind(st.buf.nominal)
        fill = loop.nominal.fill
    aba, model, data, _ = plant.forward_dynamics_call()
    native = plant.native_dynamics()  # None on the Python aba path
    nominal = None
    if native is not None and loop.nominal is not None:
        nominal = loop.nominal.native(st.buf.nominal)
    zoh = ZeroOrderHold(st.buf, aba, model, data, r, sensors, fill, native, nominal)
    n_rows = st.rec.shape[0]
    meas = (record_buffer((n_rows, plant.nv)), record_buffer((n_rows, plant.nv)))
    fault, k_done, rows_done = run_sampled(zoh, st, meas)
    path = NATIVE if native is not None else PYTHON_ABA
    return Outcome(fault, k_done, rows_done, wall_start, meas, path)


def run_sampled(
    zoh: ZeroOrderHold, st: Stepping, meas: tuple[np.ndarray, np.ndarray]
) -> tuple[Fault | None, int, int]:
    """Run the sampled-data loop to the horizon, a fault or a stop request.

    Args:
        zoh: The laws' sample-and-hold over the run.
        st: The prepared run: its observer stream, horizon, record buffers (written),
            fault bookkeeping (``st.fault``, ``st.faults``, ``st.continue_saturation``),
            stop request and callback (``st.on_row``).
        meas: Record buffers of the measured ``q`` and ``q'``, shapes (rows, nv).

    Returns:
        ``(fault, steps_done, rows_done)``.
    """
    h, n_steps, every = zoh.h, st.n_steps, st.every
    k_done, rows_done = 0, 0
    RE, B = None, 0

    def write(row: int, inputs: np.ndarray) -> None:
        zoh.record(st.rec[row], inputs)
        meas[0][row], meas[1][row] = zoh.q_meas, zoh.qd_meas
        st.on_row(row)

    if st.bar is not None:
        st.bar.started()
    while not st.stop.requested and k_done < n_steps:
        if st.bar is not None and k_done:
            st.bar.update(k_done)
        k0, B, RE, eta_b, v_b = st.stream.next_block(n_steps)
        ks = np.arange(k0, k0 + B + 1)
        sel = ks % every == 0
        st.rec_eta[ks[sel] // every] = eta_b[sel]
        st.rec_v[ks[sel] // every] = v_b[sel]
        if B == 0:
            break
        if zoh.compiled:
            fault, k_done, rows_done = compiled_block(zoh, st, meas, k0, B, RE, rows_done)
            if fault is not None:
                return fault, k_done, rows_done
            continue
        for j in range(B):  # step k: from t_k to t_{k+1}; RE[2 j] holds the inputs of t_k
            k = k0 + j
            if k % zoh.r == 0:
                code = zoh.sample(k, RE[2 * j])
                if code != OK and zoh.overflow is not None:
                    fault = joint_fault(
                        st.loop, FaultKind.NON_FINITE, k * h, -2 - code, zoh.overflow
                    )
                    return fault, k_done, rows_done
                if code != OK:
                    return st.fault(code, k * h), k_done, rows_done
            if k % every == 0:
                write(k // every, RE[2 * j])
                rows_done = k // every + 1
            try:
                code = zoh.step()
            except Exception as exc:
                msg = f"the plant raised {type(exc).__name__}: {exc}"
                return Fault(FaultKind.PLANT, k * h, msg), k_done, rows_done
            if code != OK:
                entry = st.fault(code, (k + 1) * h)
                if entry.kind == FaultKind.SATURATION and st.continue_saturation:
                    st.faults.append(entry)
                else:
                    return entry, k + 1, rows_done
            k_done = k + 1
            if st.stop.requested:
                break
    if k_done == n_steps and n_steps % every == 0 and RE is not None:
        write(n_steps // every, RE[2 * B])  # the horizon's row, with the torque held into it
        rows_done = n_steps // every + 1
    return None, k_done, rows_done


def compiled_block(
    zoh: ZeroOrderHold, st: Stepping, meas: tuple, k0: int, B: int, RE: np.ndarray, rows_done: int
) -> tuple[Fault | None, int, int]:
    """The block's steps in compiled calls (:func:`~toolkit.sim.sampled_block.sampled_steps`),
    with a callback in pieces of one callback period; faults as :func:`run_sampled` has them.

    Returns:
        ``(fault, steps_done, rows_done)``.
    """
    from toolkit.sim import sampled_block as sb

    h, r, every = zoh.h, zoh.r, st.every
    first = -(-k0 // r)  # the first sample at or after k0
    nq, nqd = zoh.sensors.rows(first, max(0, (k0 + B - 1) // r - first + 1))
    sense = (zoh.q_meas, zoh.qd_meas, nq, nqd, zoh.sensors.quantum)
    hold, dyn, step, nom = zoh.compiled_args()
    piece = st.cb_every * every if st.cb_every else None
    j0, k_done = 0, k0
    while j0 < B and not st.stop.requested:
        j1 = B if piece is None else min(B, (k0 + j0) // piece * piece + piece - k0)
        code, j, what = sb.sampled_steps(k0, j0, j1, r, every, RE, zoh.buf.work, zoh.ip, hold,
                                         sense, first, dyn, step, st.rec, meas, nom)  # fmt: skip
        k = k0 + j
        done = code == OK and what == sb.SAMPLE
        sampled = what in (sb.SAMPLE, sb.OVERFLOW_Q, sb.OVERFLOW_QD)
        last = k - 1 if done or sampled else k  # the last step whose record row is written
        rows_new = max(rows_done, last // every + 1) if last >= 0 else rows_done
        for row in range(rows_done, rows_new):
            st.on_row(row)
        rows_done = rows_new
        if done:
            k_done, j0 = k, j1
            continue
        if what in (sb.OVERFLOW_Q, sb.OVERFLOW_QD):
            message = overflow_message("q" if what == sb.OVERFLOW_Q else "q'")
            fault = joint_fault(st.loop, FaultKind.NON_FINITE, k * h, -2 - code, message)
            return fault, k, rows_done
        if what == sb.SAMPLE:
            return st.fault(code, k * h), k, rows_done
        if what == sb.PLANT_FAILED:
            msg = "the plant raised RuntimeError: Pinocchio's aba failed in the native shim"
            return Fault(FaultKind.PLANT, k * h, msg), k, rows_done
        entry = st.fault(code, (k + 1) * h)  # a step's fault: the step is complete
        if not (entry.kind == FaultKind.SATURATION and st.continue_saturation):
            return entry, k + 1, rows_done
        st.faults.append(entry)
        k_done, j0 = k + 1, j + 1
    return None, k_done, rows_done


__all__ = [
    "DRIVER",
    "SampledDriver",
    "ZeroOrderHold",
    "compiled_block",
    "overflow_message",
    "run_sampled",
    "run_sampled_loop",
]
