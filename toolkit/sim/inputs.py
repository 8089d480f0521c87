"""The laws' input rows: references from the observer estimates, and the envelope.

An input row (length ``10 nv``) holds, for each follower, the (10, p) block a law
reads: ``q_r = F_i eta_i`` with three derivatives, then the envelope ``ka, kb`` with two
derivatives (``toolkit.control.laws.layout``). Both forward-dynamics paths build their
rows with these kernels: the Python ``aba`` path a block of rows at once, the native
block one row per stage.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from toolkit.control.constraint import ErrorEnvelope, OutputBounds
from toolkit.control.laws.layout import DDKA, DDKB, DKA, DKB, KA, KB, REF_ROWS

ERROR_ENVELOPE, OUTPUT_BOUNDS = 0, 1
"""Envelope kinds: bounds on ``Z1`` (:class:`ErrorEnvelope`) or on ``q`` (:class:`OutputBounds`)."""


def envelope_table(envelope: ErrorEnvelope | OutputBounds, nv: int) -> tuple[int, np.ndarray]:
    """The envelope's curves as a table for :func:`envelope_row`.

    Returns:
        ``(kind, curves)``: :data:`ERROR_ENVELOPE` or :data:`OUTPUT_BOUNDS`, and rows
        ``offset, amplitude, rate`` of the low (``ka`` or lower) then the high curve,
        per flat joint. Shape (6, nv).
    """
    if isinstance(envelope, ErrorEnvelope):
        kind, low, high = ERROR_ENVELOPE, envelope.ka, envelope.kb
    else:
        kind, low, high = OUTPUT_BOUNDS, envelope.lower, envelope.upper
    rows = [low.offset, low.amplitude, low.rate, high.offset, high.amplitude, high.rate]
    return kind, np.ascontiguousarray([np.broadcast_to(r, (nv,)) for r in rows], dtype=float)


@njit(cache=True)
def envelope_row(t, kind, curves, offsets, input_offsets, row):
    """Write the envelope rows of every follower's block of one input row.

    ``c(t) = offset + amplitude e^{-rate t}``, ``c' = -rate (c - offset)``,
    ``c'' = rate² (c - offset)``, as :class:`~toolkit.control.constraint.ExpCurve`.

    Args:
        t: Time [s].
        kind: :data:`ERROR_ENVELOPE` or :data:`OUTPUT_BOUNDS`.
        curves: From :func:`envelope_table`. Shape (6, nv).
        offsets: Joint offsets. Shape (n + 1,).
        input_offsets: Start of each follower's block in the row. Shape (n,).
        row: The input row; its reference rows are read (output bounds), its envelope
            rows written. Shape (10 nv,).
    """
    n = offsets.shape[0] - 1
    last_r, last_exp = np.nan, np.nan  # curves mostly share their rates: one exp for them
    for i in range(n):
        j0 = offsets[i]
        p = offsets[i + 1] - j0
        base = input_offsets[i]
        for j in range(p):
            c = j0 + j
            r_lo = curves[2, c]
            r_hi = curves[5, c]
            if r_lo != last_r:
                last_r, last_exp = r_lo, np.exp(-r_lo * t)
            e_lo = curves[1, c] * last_exp
            if r_hi != last_r:
                last_r, last_exp = r_hi, np.exp(-r_hi * t)
            e_hi = curves[4, c] * last_exp
            lo, dlo, ddlo = curves[0, c] + e_lo, -r_lo * e_lo, r_lo * r_lo * e_lo
            hi, dhi, ddhi = curves[3, c] + e_hi, -r_hi * e_hi, r_hi * r_hi * e_hi
            env = base + REF_ROWS * p + j
            if kind == ERROR_ENVELOPE:
                row[env + KA * p] = lo
                row[env + KB * p] = hi
                row[env + DKA * p] = dlo
                row[env + DKB * p] = dhi
                row[env + DDKA * p] = ddlo
                row[env + DDKB * p] = ddhi
            else:
                q_r = row[base + j]
                dq_r = row[base + p + j]
                ddq_r = row[base + 2 * p + j]
                row[env + KA * p] = q_r - lo
                row[env + KB * p] = hi - q_r
                row[env + DKA * p] = dq_r - dlo
                row[env + DKB * p] = dhi - dq_r
                row[env + DDKA * p] = ddq_r - ddlo
                row[env + DDKB * p] = ddhi - ddq_r


@njit(cache=True)
def reference_row(est, F, offsets, input_offsets, row):
    """``q_r^(k) = F_i eta_i^(k)``, k = 0..3, into each follower's block of one row.

    Args:
        est: Estimates ``eta_i`` and derivatives at one time. Shape (n, 4, m).
        F: Output maps, one row per flat joint. Shape (nv, m).
        offsets: Joint offsets. Shape (n + 1,).
        input_offsets: Start of each follower's block in the row. Shape (n,).
        row: Out: rows 0-3 of each block are written. Shape (10 nv,).
    """
    n, _, m = est.shape
    for i in range(n):
        j0 = offsets[i]
        p = offsets[i + 1] - j0
        base = input_offsets[i]
        for k in range(REF_ROWS):
            for j in range(p):
                acc = 0.0
                for c in range(m):
                    acc += est[i, k, c] * F[j0 + j, c]
                row[base + k * p + j] = acc


@njit(cache=True)
def input_rows(est, t, F, kind, curves, offsets, input_offsets, RE):
    """:func:`reference_row` and :func:`envelope_row` for a block of times.

    Args:
        est: Estimates at each time. Shape (S, n, 4, m).
        t: The times [s]. Shape (S,).
        RE: Out: the input rows. Shape (S, 10 nv).
    """
    for s in range(est.shape[0]):
        reference_row(est[s], F, offsets, input_offsets, RE[s])
        envelope_row(t[s], kind, curves, offsets, input_offsets, RE[s])
