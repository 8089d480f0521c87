"""Sampled-data control: each follower samples, computes its torque, and holds it (ZOH).

With ``controller.rate`` (or sensor errors, :mod:`toolkit.sim.sensors`) the
closed loop is run by :func:`run_sampled` instead of the continuous stage loop
of :mod:`toolkit.sim.loop`:

* every ``r`` steps (``r h = 1 / rate``), at ``t_k``, each law is evaluated once
  (:func:`toolkit.sim.kernels.evaluate_at`) on the **measured** ``(q, q')`` — the
  true state plus the sensor noise, ``q`` rounded to the encoder resolution —
  and the references of ``t_k``;
* its torque command is saturated and held until the next sample, and its
  adaptive state is advanced with the derivative computed at the sample (the
  forward-Euler update a discrete controller implements);
* the plant is integrated with RK4 at the step ``h`` under the held torque.

The record holds the commanded (held) torque in ``tau_cmd``, the applied one
in ``tau``, and the measurements the law saw in ``q_meas`` and ``qd_meas``.
``Z1`` is recorded as the true ``q - q_r(t)`` at every recorded step; ``Z2`` and
``r`` as the law computed them at its last sample. A barrier is checked at the
samples, on the measured ``Z1`` (what the controller sees).
"""

from __future__ import annotations

from collections.abc import Callable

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
from toolkit.records.meta import Fault, FaultKind
from toolkit.sim import kernels
from toolkit.sim.sensors import Sensors


class SampledDriver:
    """The zero-order-hold loop over one run.

    Args:
        buf: The stage buffers (work array and integer parameters).
        aba: Forward dynamics ``aba(model, data, q, qd, tau) -> qdd`` (the returned
            array may be overwritten by the next call).
        model, data: Its first two arguments.
        every_sample: Steps per sample ``r``.
        sensors: Measurement errors, drawn up front.
        fill: The nominal model's ``fill(qs, qds, work)`` for a model-based law, or ``None``.
    """

    def __init__(self, buf, aba, model, data, every_sample: int, sensors: Sensors, fill=None):
        self.buf = buf
        self.aba, self.model, self.data = aba, model, data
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
        self.q_meas = np.zeros(nv)
        self.qd_meas = np.zeros(nv)
        # where q_r of each flat joint sits in an input row, and each follower's state
        self.qr_index = np.zeros(nv, dtype=np.int64)
        self.states = []
        for i in range(self.n):
            row = HEADER + i * FOLLOWER_COLS
            j0, p = int(ip[row + F_J0]), int(ip[row + F_P])
            self.qr_index[j0 : j0 + p] = int(ip[row + F_INPUT]) + Q_R * p + np.arange(p)
            s0 = 2 * nv + int(ip[row + F_STATE])
            self.states.append(slice(s0, s0 + int(ip[row + F_NSTATE])))

    def sample(self, k: int, inputs: np.ndarray) -> int:
        """Measure, evaluate every law at step ``k`` and hold the torque; a stage code."""
        nv = self.nv
        qm, qdm = self.sensors.measure(k // self.r, self.X[:nv], self.X[nv : 2 * nv])
        self.q_meas[:], self.qd_meas[:] = qm, qdm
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
        a1 = aba(model, data, q, v, tau).copy()
        v2 = v + 0.5 * h * a1
        a2 = aba(model, data, q + 0.5 * h * v, v2, tau).copy()
        v3 = v + 0.5 * h * a2
        a3 = aba(model, data, q + 0.5 * h * v2, v3, tau).copy()
        v4 = v + h * a3
        a4 = aba(model, data, q + h * v3, v4, tau).copy()
        self.X[:nv] = q + (h / 6.0) * (v + 2 * v2 + 2 * v3 + v4)
        self.X[nv : 2 * nv] = v + (h / 6.0) * (a1 + 2 * a2 + 2 * a3 + a4)
        self.X[2 * nv :] += h * self.state_dot
        self.buf.work[int(self.ip[H_CLOCK])] += 1.0
        bad = ~np.isfinite(self.X)
        if bad.any():
            return -2 - int(np.flatnonzero(bad)[0] % nv) if np.flatnonzero(bad)[0] < 2 * nv else -2
        return kernels._count_saturation(self.buf.work, self.ip)

    def record(self, row: np.ndarray, inputs: np.ndarray) -> None:
        """Write one record row of the true state at the current step."""
        self.Xs[:] = self.X
        for i, sl in enumerate(self.states):
            self.state_norm[i] = float(np.sqrt(np.sum(self.X[sl] ** 2)))
        kernels._record(row, self.buf.work, self.ip, inputs)
        nv = self.nv
        row[R_Z1 * nv : (R_Z1 + 1) * nv] = self.X[:nv] - inputs[self.qr_index]


def run_sampled(
    driver: SampledDriver,
    stream,
    n_steps: int,
    every: int,
    rec: np.ndarray,
    rec_eta: np.ndarray,
    rec_v: np.ndarray,
    meas: tuple[np.ndarray, np.ndarray],
    fault_of: Callable[[int, float], Fault],
    faults: list[Fault],
    continue_saturation: bool,
    stop,
    on_row: Callable[[int], None] | None = None,
) -> tuple[Fault | None, int, int]:
    """Run the sampled-data loop to the horizon, a fault or a stop request.

    Args:
        driver: The ZOH driver.
        stream: The observers' reference stream (``next_block``).
        n_steps: Steps of the run.
        every: Record every this many steps.
        rec, rec_eta, rec_v: Record buffers.
        meas: Record buffers of the measured ``q`` and ``q'``, shapes (rows, nv).
        fault_of: ``(code, t) -> Fault`` for a stage code.
        faults: Saturation faults recorded while running on.
        continue_saturation: Run on past saturation faults.
        stop: Has ``requested`` set on Ctrl-C or SIGTERM.
        on_row: Called with each recorded row index.

    Returns:
        ``(fault, steps_done, rows_done)``.
    """
    h = driver.h
    k_done, rows_done = 0, 0
    RE, B = None, 0

    def write(row: int, inputs: np.ndarray) -> None:
        driver.record(rec[row], inputs)
        meas[0][row], meas[1][row] = driver.q_meas, driver.qd_meas
        if on_row is not None:
            on_row(row)

    while not stop.requested and k_done < n_steps:
        k0, B, RE, eta_b, v_b = stream.next_block(n_steps)
        ks = np.arange(k0, k0 + B + 1)
        sel = ks % every == 0
        rec_eta[ks[sel] // every] = eta_b[sel]
        rec_v[ks[sel] // every] = v_b[sel]
        if B == 0:
            break
        for j in range(B):  # step k: from t_k to t_{k+1}; RE[2 j] holds the inputs of t_k
            k = k0 + j
            if k % driver.r == 0:
                code = driver.sample(k, RE[2 * j])
                if code != OK:
                    return fault_of(code, k * h), k_done, rows_done
            if k % every == 0:
                write(k // every, RE[2 * j])
                rows_done = k // every + 1
            try:
                code = driver.step()
            except Exception as exc:
                msg = f"the plant raised {type(exc).__name__}: {exc}"
                return Fault(FaultKind.PLANT, k * h, msg), k_done, rows_done
            if code != OK:
                entry = fault_of(code, (k + 1) * h)
                if entry.kind == FaultKind.SATURATION and continue_saturation:
                    faults.append(entry)
                else:
                    return entry, k + 1, rows_done
            k_done = k + 1
            if stop.requested:
                break
    if k_done == n_steps and n_steps % every == 0 and RE is not None:
        write(n_steps // every, RE[2 * B])  # the horizon's row, with the torque held into it
        rows_done = n_steps // every + 1
    return None, k_done, rows_done
