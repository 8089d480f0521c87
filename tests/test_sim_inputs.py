"""The laws' input rows: references ``F_i eta_i`` and the envelope with its derivatives,
against a hand computation (toolkit.sim.inputs)."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.control.constraint import ErrorEnvelope, ExpCurve, OutputBounds
from toolkit.control.laws.layout import DDKA, DDKB, DKA, DKB, INPUT_ROWS, KA, KB, REF_ROWS
from toolkit.sim.inputs import (
    ERROR_ENVELOPE,
    OUTPUT_BOUNDS,
    envelope_row,
    envelope_table,
    input_rows,
    reference_row,
)

OFFSETS = np.array([0, 2, 5])  # two followers: 2 and 3 joints
INPUT_OFFSETS = np.array([0, INPUT_ROWS * 2])
NV, N, M = 5, 2, 3


def curve(offset, amplitude, rate) -> ExpCurve:
    return ExpCurve(
        np.asarray(offset, float), np.asarray(amplitude, float), np.asarray(rate, float)
    )


# rates differ from joint to joint and between the two curves (the kernel shares exp())
LOW = curve([0.1, 0.2, 0.3, 0.4, 0.5], [1.0, 2.0, 0.5, 0.0, 1.5], [0.8, 0.8, 2.0, 0.0, 0.8])
HIGH = curve([0.6, 0.7, 0.8, 0.9, 1.0], [0.5, 0.5, 1.0, 3.0, 2.5], [0.8, 1.5, 1.5, 0.8, 0.0])


def block(row: np.ndarray, i: int, r: int) -> np.ndarray:
    """Row ``r`` (0-9) of follower ``i``'s (10, p) block of an input row."""
    p = OFFSETS[i + 1] - OFFSETS[i]
    start = INPUT_OFFSETS[i] + r * p
    return row[start : start + p]


def per_follower(row: np.ndarray, r: int) -> np.ndarray:
    """Row ``r`` of every follower's block, side by side. Shape (nv,)."""
    return np.concatenate([block(row, i, r) for i in range(N)])


def hand_curve(c: ExpCurve, t: float):
    """``c, c', c''`` at ``t``, written out."""
    e = c.amplitude * np.exp(-c.rate * t)
    return c.offset + e, -c.rate * e, c.rate**2 * e


def test_the_envelope_table_holds_both_curves_per_joint():
    kind, curves = envelope_table(ErrorEnvelope(LOW, HIGH), NV)
    assert kind == ERROR_ENVELOPE and curves.shape == (6, NV)
    want = [LOW.offset, LOW.amplitude, LOW.rate, HIGH.offset, HIGH.amplitude, HIGH.rate]
    np.testing.assert_array_equal(curves, want)
    kind, curves = envelope_table(OutputBounds(LOW, HIGH), NV)
    assert kind == OUTPUT_BOUNDS
    np.testing.assert_array_equal(curves, want)
    _, flat = envelope_table(ErrorEnvelope(curve(0.1, 1.0, 2.0), curve(0.2, 1.0, 2.0)), NV)
    np.testing.assert_array_equal(flat[:, 3], [0.1, 1.0, 2.0, 0.2, 1.0, 2.0])  # broadcast


def test_reference_rows_are_the_output_maps_times_the_estimates():
    rng = np.random.default_rng(0)
    est = rng.normal(size=(N, 4, M))
    F = rng.normal(size=(NV, M))
    row = np.full(INPUT_ROWS * NV, 7.0)
    reference_row(est, F, OFFSETS, INPUT_OFFSETS, row)
    for i in range(N):
        sl = slice(OFFSETS[i], OFFSETS[i + 1])
        for k in range(REF_ROWS):
            want = [sum(est[i, k, c] * F[j, c] for c in range(M)) for j in range(sl.start, sl.stop)]
            np.testing.assert_allclose(block(row, i, k), want, rtol=1e-14)
        for r in range(REF_ROWS, INPUT_ROWS):
            assert np.all(block(row, i, r) == 7.0)  # the envelope rows are not touched


@pytest.mark.parametrize("t", [0.0, 0.37, 5.0])
def test_error_envelope_rows_by_hand(t):
    kind, curves = envelope_table(ErrorEnvelope(LOW, HIGH), NV)
    row = np.zeros(INPUT_ROWS * NV)
    envelope_row(t, kind, curves, OFFSETS, INPUT_OFFSETS, row)
    lo, dlo, ddlo = hand_curve(LOW, t)
    hi, dhi, ddhi = hand_curve(HIGH, t)
    for r, want in [(KA, lo), (KB, hi), (DKA, dlo), (DKB, dhi), (DDKA, ddlo), (DDKB, ddhi)]:
        np.testing.assert_allclose(per_follower(row, REF_ROWS + r), want, rtol=1e-14, atol=1e-15)
    assert np.all(per_follower(row, 0) == 0)  # references untouched
    values = ErrorEnvelope(LOW, HIGH).evaluate(t, None, None, None)
    np.testing.assert_allclose(per_follower(row, REF_ROWS + KA), values[0], rtol=1e-14)
    np.testing.assert_allclose(per_follower(row, REF_ROWS + DDKB), values[5], rtol=1e-14)


def test_output_bound_rows_are_the_distances_of_the_reference_to_the_bounds():
    t = 0.5
    rng = np.random.default_rng(1)
    kind, curves = envelope_table(OutputBounds(LOW, HIGH), NV)
    row = np.zeros(INPUT_ROWS * NV)
    q_r, dq_r, ddq_r = (rng.normal(size=NV) for _ in range(3))
    for i in range(N):  # the reference rows, as reference_row writes them
        sl = slice(OFFSETS[i], OFFSETS[i + 1])
        block(row, i, 0)[:], block(row, i, 1)[:], block(row, i, 2)[:] = q_r[sl], dq_r[sl], ddq_r[sl]
    envelope_row(t, kind, curves, OFFSETS, INPUT_OFFSETS, row)
    lo, dlo, ddlo = hand_curve(LOW, t)
    hi, dhi, ddhi = hand_curve(HIGH, t)
    for r, want in [
        (KA, q_r - lo),
        (KB, hi - q_r),
        (DKA, dq_r - dlo),
        (DKB, dhi - dq_r),
        (DDKA, ddq_r - ddlo),
        (DDKB, ddhi - ddq_r),
    ]:
        np.testing.assert_allclose(per_follower(row, REF_ROWS + r), want, rtol=1e-13, atol=1e-15)


def test_a_block_of_rows_is_each_time_row_by_row():
    rng = np.random.default_rng(2)
    S = 4
    est = rng.normal(size=(S, N, 4, M))
    F = rng.normal(size=(NV, M))
    t = np.array([0.0, 0.25, 0.5, 3.0])
    kind, curves = envelope_table(OutputBounds(LOW, HIGH), NV)
    RE = np.empty((S, INPUT_ROWS * NV))
    input_rows(est, t, F, kind, curves, OFFSETS, INPUT_OFFSETS, RE)
    for s in range(S):
        row = np.zeros(INPUT_ROWS * NV)
        reference_row(est[s], F, OFFSETS, INPUT_OFFSETS, row)
        envelope_row(t[s], kind, curves, OFFSETS, INPUT_OFFSETS, row)
        np.testing.assert_array_equal(RE[s], row)
        q_r = est[s, :, 0, :]  # q_r of follower 1's first joint, by hand
        lower0 = LOW.offset[0] + LOW.amplitude[0] * np.exp(-LOW.rate[0] * t[s])
        assert RE[s][REF_ROWS * 2 + KA * 2] == pytest.approx(q_r[0] @ F[0] - lower0, rel=1e-13)
