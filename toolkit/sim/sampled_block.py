"""The sampled-data loop's steps in one compiled call, on the native shim.

:mod:`toolkit.sim.drive_sampled` runs a sampled-data run (``controller.rate``, sensor
errors) step by step: every ``r`` steps it measures, evaluates every law once and
holds the torque (:class:`~toolkit.sim.drive_sampled.ZeroOrderHold`), and between
samples it steps the plant under the held torque. Where the shim is built, each
plant step is already compiled; :func:`sampled_steps` runs the whole loop over a
range of a block's steps in one call instead — the measurement (noise, encoder
quantisation), a model-based law's nominal terms, the laws' sample, the hold, the
record rows and the RK4 step on the shim's ``aba`` — so that Python runs once per
block, not several times per step.

The arithmetic is :class:`~toolkit.sim.drive_sampled.ZeroOrderHold`'s, operation for
operation, with one exception: a follower's weight norm in the record sums its
squares in sequence, where numpy sums them pairwise (a difference in the last bits
of ``W_norm``, which nothing reads back). The noise of the block's samples is drawn
in Python beforehand (:meth:`~toolkit.sim.sensors.Sensors.rows`), from the same
streams.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from toolkit.control.laws.layout import H_CLOCK, OK, R_Z1
from toolkit.plant.native.kernel import rk4_hold
from toolkit.plant.native.nominal_kernel import has_terms, nominal_fill
from toolkit.sim.kernels import count_saturation, evaluate_at, record_row

SAMPLE, OVERFLOW_Q, OVERFLOW_QD, STEP, PLANT_FAILED = 0, 1, 2, 3, 4
"""What :func:`sampled_steps` stopped at: a law's sample, a measured ``q`` or ``q'``
that is not finite (its joint in the code), a step's fault (a stage code), the shim."""


@njit(cache=True)
def _after_step(work, ip, X, nv):
    """The step's clock, its finite check and the saturation timers (as
    :meth:`~toolkit.sim.drive_sampled.ZeroOrderHold.step` ends); a stage code."""
    work[ip[H_CLOCK]] += 1.0
    for c in range(X.shape[0]):
        if not np.isfinite(X[c]):
            return -2 - (c % nv) if c < 2 * nv else -2
    return count_saturation(work, ip)


@njit(cache=True)
def _sample_and_hold(k, h, work, ip, inputs, hold):
    """Every law at step ``k`` on the measured state in ``Xs``, its torque saturated and
    held (as :meth:`~toolkit.sim.drive_sampled.ZeroOrderHold.sample`); a stage code."""
    K0, cmd, sat, tv, tau_aba, state_dot, effort, scale = hold[2:10]
    code = evaluate_at(k * h, work, ip, inputs)
    if code != OK:
        return code
    nv = cmd.shape[0]
    for c in range(nv):
        if not np.isfinite(cmd[c]):
            return -2 - c
    for c in range(nv):
        held = min(max(cmd[c], -effort[c]), effort[c])
        if k > 0:
            tv[c] += abs(held - sat[c])
        sat[c] = held
        tau_aba[c] = held * scale
    for c in range(state_dot.shape[0]):
        state_dot[c] = K0[2 * nv + c]
    return OK


@njit(cache=True)
def measure(sample, X, noise_q, noise_qd, quantum, q_meas, qd_meas):
    """``(q, q')`` as measured at the block's sample ``sample`` into ``q_meas, qd_meas``
    (:meth:`~toolkit.sim.sensors.Sensors.measure`). Returns -1, or the first joint
    whose measurement is not finite (``nv + c`` for ``q'``)."""
    nv = q_meas.shape[0]
    for c in range(nv):
        qm = X[c] + noise_q[sample, c]
        if quantum[c] > 0:
            qm = np.rint(qm / quantum[c]) * quantum[c]
        q_meas[c] = qm
        qd_meas[c] = X[nv + c] + noise_qd[sample, c]
    for c in range(nv):
        if not np.isfinite(q_meas[c]):
            return c
        if not np.isfinite(qd_meas[c]):
            return nv + c
    return -1


@njit(cache=True)
def sampled_steps(k0, j0, j1, r, every, RE, work, ip, hold, sense, first, dyn, step, rec, meas,
                  nom):  # fmt: skip
    """Steps ``k0 + j0 .. k0 + j1 - 1`` of the sampled-data loop.

    Args:
        k0: The block's first step; ``RE[2 j]`` holds the inputs of step ``k0 + j``.
        j0, j1: The range of the block's steps to run.
        r: Steps per sample.
        every: Steps per record row.
        RE: The block's input rows. Shape (2B + 1, 10 nv).
        work, ip: The stage's work array and integer parameters.
        hold: Views of ``work`` and the hold's arrays: ``(X, Xs, K0, cmd, sat, tv,
            tau_aba, state_dot, effort, scale, qr_index, state_lo, state_hi,
            state_norm)`` as :class:`~toolkit.sim.drive_sampled.ZeroOrderHold` names
            them (``state_lo, state_hi``: each follower's adaptive state in ``X``).
        sense: ``(q_meas, qd_meas, noise_q, noise_qd, quantum)``: the last measurement,
            the noise of the block's samples from sample ``first`` on, shapes
            (samples, nv), and the encoder resolution per joint.
        first: The first sample of ``noise_q``.
        dyn: ``(aba, handle)``: the shim's ``aba`` and the model handle.
        step: ``(h, a, s, q_out, v_out)``: the step [s] and :func:`rk4_hold`'s scratch.
        rec: The record. Shape (rows, columns).
        meas: The record of the measurements ``(q, q')``, each (rows, nv).
        nom: A model-based law's nominal terms, evaluated at each measured state
            (:class:`~toolkit.plant.native.nominal_kernel.NativeNominal`;
            ``no_nominal()`` for the other laws).

    Returns:
        ``(code, j, what)``: ``OK`` and ``j1`` when every step ran; else the code, the
        block step ``j`` it came at and what it was (:data:`SAMPLE`, ...): a sample's
        fault leaves step ``j`` not run; a step's (:data:`STEP`) has run it.
    """
    X, Xs, tau_aba, state_dot = hold[0], hold[1], hold[6], hold[7]
    qr_index, state_lo, state_hi, state_norm = hold[10], hold[11], hold[12], hold[13]
    q_meas, qd_meas, noise_q, noise_qd, quantum = sense
    h, a, s, q_out, v_out = step
    address, handle = dyn
    nv = q_meas.shape[0]
    M = X.shape[0]
    nominal = has_terms(nom)
    for j in range(j0, j1):
        k = k0 + j
        inputs = RE[2 * j]
        if k % r == 0:
            bad = measure(k // r - first, X, noise_q, noise_qd, quantum, q_meas, qd_meas)
            if bad >= 0:
                return -2 - (bad % nv), j, OVERFLOW_Q if bad < nv else OVERFLOW_QD
            for c in range(M):
                Xs[c] = X[c]
            for c in range(nv):
                Xs[c] = q_meas[c]
                Xs[nv + c] = qd_meas[c]
            if nominal and nominal_fill(nom, q_meas, qd_meas, work):
                return OK, j, PLANT_FAILED
            code = _sample_and_hold(k, h, work, ip, inputs, hold)
            if code != OK:
                return code, j, SAMPLE
        if k % every == 0:
            row = k // every
            for c in range(M):
                Xs[c] = X[c]
            for i in range(state_norm.shape[0]):
                acc = 0.0
                for c in range(state_lo[i], state_hi[i]):
                    acc += X[c] ** 2
                state_norm[i] = np.sqrt(acc)
            record_row(rec[row], work, ip, inputs)
            for c in range(nv):
                rec[row, R_Z1 * nv + c] = X[c] - inputs[qr_index[c]]
                meas[0][row, c] = q_meas[c]
                meas[1][row, c] = qd_meas[c]
        if rk4_hold(address, handle, X[:nv].copy(), X[nv : 2 * nv].copy(), tau_aba, h, a, s,
                    q_out, v_out):  # fmt: skip
            return OK, j, PLANT_FAILED
        for c in range(nv):
            X[c] = q_out[c]
            X[nv + c] = v_out[c]
        for c in range(M - 2 * nv):
            X[2 * nv + c] += h * state_dot[c]
        code = _after_step(work, ip, X, nv)
        if code != OK:
            return code, j, STEP
    return OK, j1, SAMPLE


__all__ = [
    "OVERFLOW_Q",
    "OVERFLOW_QD",
    "PLANT_FAILED",
    "SAMPLE",
    "STEP",
    "measure",
    "sampled_steps",
]
