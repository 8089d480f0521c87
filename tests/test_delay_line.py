"""Tests of toolkit.sim.delay_line.DelayLine: Hermite reads, history, refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.errors import ScenarioError
from toolkit.sim.delay_line import STAGES, DelayLine

LEVELS = 4


def drive(line: DelayLine, packet, n_steps: int, h: float):
    """Push ``packet(t)`` (shape (n, L, m)) at every step; yield (k, stage, t, read)."""
    for k in range(n_steps):
        line.push(k, packet(k * h))
        for stage, c in enumerate(STAGES):
            yield k, stage, (k + c) * h, line.read(k, stage)


def cubic_packet(coeffs: np.ndarray):
    """Packet of the cubic ``sum_p coeffs[p] t^p`` per (node, component), exact derivatives.

    coeffs: shape (4, n, m).
    """
    c0, c1, c2, c3 = coeffs

    def packet(t):
        return np.stack(
            [
                c0 + c1 * t + c2 * t**2 + c3 * t**3,
                c1 + 2 * c2 * t + 3 * c3 * t**2,
                2 * c2 + 6 * c3 * t,
                6 * c3 + 0 * t,
            ],
            axis=1,
        )

    return packet


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(1.0, 7.0), min_size=1, max_size=4),  # delays in steps
    st.floats(1e-3, 0.1),  # step
    st.integers(0, 2**32 - 1),
)
def test_hermite_exact_for_cubics(lags, h, seed):
    rng = np.random.default_rng(seed)
    n, m = 3, 2
    coeffs = rng.normal(size=(4, n, m))
    packet = cubic_packet(coeffs)
    source = rng.integers(0, n, size=len(lags))
    delay = np.array(lags) * h
    line = DelayLine(source, delay, h, packet(0.0))
    checked = 0
    for _k, _stage, t, got in drive(line, packet, 20, h):
        for e in range(len(lags)):
            tr = t - delay[e]
            if tr < 0:
                continue
            want = packet(tr)[source[e]]
            scale = 1 + np.abs(want).max()
            np.testing.assert_allclose(got[e], want, atol=1e-9 * scale, rtol=0)
            checked += 1
    assert checked > 0


def test_history_before_zero():
    h = 0.01
    rng = np.random.default_rng(1)
    initial = rng.normal(size=(2, LEVELS, 3))  # derivatives in the initial packet are ignored
    delay = np.array([0.05, 0.013, 0.01])
    source = np.array([1, 0, 1])
    line = DelayLine(source, delay, h, initial)

    def packet(t):
        return initial + 100.0 * (1 + t)  # anything: must not show before t = 0

    for _k, _stage, t, got in drive(line, packet, 4, h):
        for e in range(3):
            if t - delay[e] < -1e-12:
                np.testing.assert_array_equal(got[e, 0], initial[source[e], 0])
                np.testing.assert_array_equal(got[e, 1:], 0.0)


def test_delay_of_exactly_one_step_reads_last_sample():
    h = 0.01
    initial = np.zeros((1, LEVELS, 1))
    line = DelayLine(np.array([0]), np.array([h]), h, initial)
    samples = {}
    for k in range(6):
        pk = np.full((1, LEVELS, 1), float(k + 1))
        samples[k] = pk
        line.push(k, pk)
        end = line.read(k, 2)  # t_k + h - h = t_k
        np.testing.assert_array_equal(end[0], pk[0])
        if k >= 1:
            np.testing.assert_array_equal(line.read(k, 0)[0], samples[k - 1][0])


@pytest.mark.parametrize("delay", [1e-4, 0.5e-3, 0.999e-3])
def test_refuses_delay_below_one_step(delay):
    with pytest.raises(ScenarioError) as info:
        DelayLine(np.array([0, 0]), np.array([0.5, delay]), 1e-3, np.zeros((1, LEVELS, 1)))
    assert info.value.field.startswith("graph")
    assert info.value.value == pytest.approx(delay)


def test_no_edges():
    line = DelayLine(np.array([], int), np.array([]), 1e-3, np.zeros((2, LEVELS, 3)))
    line.push(0, np.ones((2, LEVELS, 3)))
    assert line.read(0, 1).shape == (0, LEVELS, 3)


@pytest.mark.parametrize(("T", "h"), [(0.0123, 0.001), (0.5, 0.001), (0.0371, 0.002)])
def test_non_integer_delay_sinusoid(T, h):
    w, phi = 2 * math.pi, 0.3  # 1 Hz

    def packet(t):
        return np.array(
            [
                [
                    [math.sin(w * t + phi)],
                    [w * math.cos(w * t + phi)],
                    [-(w**2) * math.sin(w * t + phi)],
                    [-(w**3) * math.cos(w * t + phi)],
                ]
            ]
        )

    line = DelayLine(np.array([0]), np.array([T]), h, packet(0.0))
    n_steps = round((T + 0.3) / h)
    worst = np.zeros(LEVELS)
    for _k, _stage, t, got in drive(line, packet, n_steps, h):
        if t - T < 0:
            continue
        err = np.abs(got[0, :, 0] - packet(t - T)[0, :, 0]) / w ** np.arange(LEVELS)
        worst = np.maximum(worst, err)
    # Hermite levels (0..2): O(h^4 w^4 / 384); the top level is linear: O(h^2 w^2 / 8)
    assert worst[:3].max() < 1e-9
    assert worst[3] < (h * w) ** 2 / 8 * 1.01
