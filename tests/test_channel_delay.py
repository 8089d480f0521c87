"""Tests of toolkit.channel.delay: each delay model's values, bounds, nominal delay,
rate ``|dT/dt|`` and plain form; the random ones' statistics from seeded draws."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit.channel.delay import (
    RATE_LIMIT,
    ConstantDelay,
    NormalDelay,
    SineDelay,
    TableDelay,
    UniformDelay,
)
from toolkit.channel.streams import stream

# ----------------------------------------------------------- moved from test_channel_packets


def test_delay_models_stay_in_their_bounds():
    t = np.linspace(0, 20, 5001)
    for model in (
        UniformDelay(0.3, 0.7),
        NormalDelay(0.5, 0.2, 0.3, 0.8),
        SineDelay(0.5, 0.1, 4.0),
    ):
        d = model.sample(t, stream(5, "f1->f2", 0))
        lo, hi = model.bounds
        assert d.min() >= lo and d.max() <= hi and d.max() - d.min() > 0.5 * (hi - lo)


# ----------------------------------------------------------------------- deterministic models


def test_constant():
    d = ConstantDelay(0.5)
    np.testing.assert_array_equal(d.sample(np.array([0.0, 3.0, 7.5])), [0.5, 0.5, 0.5])
    assert d.sample(np.zeros((2, 3))).shape == (2, 3)
    assert d.bounds == (0.5, 0.5) and d.nominal == 0.5 and not d.random
    assert d.to_dict() == 0.5


def test_sine_values_bounds_and_rate():
    d = SineDelay(mean=0.5, amplitude=-0.1, period=4.0, phase=math.pi / 2)
    # T(t) = 0.5 - 0.1 sin(pi t / 2 + pi / 2) = 0.5 - 0.1 cos(pi t / 2)
    np.testing.assert_allclose(d.sample(np.array([0.0, 1.0, 2.0, 3.0])), [0.4, 0.5, 0.6, 0.5])
    assert d.bounds == (0.4, 0.6)  # |amplitude|
    assert d.max_rate == pytest.approx(0.1 * 2 * math.pi / 4.0, rel=1e-15)
    t = np.linspace(0, 8, 80_001)
    slope = np.abs(np.diff(d.sample(t)) / np.diff(t)).max()
    assert slope == pytest.approx(d.max_rate, rel=1e-6)
    assert d.nominal == 0.5 and SineDelay(0.5, 0.1, 4.0, nominal_value=0.45).nominal == 0.45
    assert not d.random


def test_table_interpolates_and_holds_outside():
    d = TableDelay((1.0, 2.0, 4.0), (0.2, 0.4, 0.3))
    t = np.array([0.0, 1.0, 1.5, 2.0, 3.0, 4.0, 10.0])
    np.testing.assert_allclose(d.sample(t), [0.2, 0.2, 0.3, 0.4, 0.35, 0.3, 0.3], rtol=1e-15)
    assert d.bounds == (0.2, 0.4)
    assert d.nominal == pytest.approx(0.3)  # midpoint of the bounds
    assert d.max_rate == pytest.approx(0.2)  # (0.4 - 0.2) / 1 beats 0.1 / 2
    assert TableDelay((0.0,), (0.25,)).max_rate == 0.0
    assert TableDelay((0.0,), (0.25,), 0.1).nominal == 0.1


def test_rate_limit():
    assert RATE_LIMIT == 1.0


# ----------------------------------------------------------------------- random models

N = 200_000


def test_uniform_mean_and_spread():
    d = UniformDelay(0.3, 0.7)
    x = d.sample(np.zeros(N), stream(1, "e", 0))
    sigma = 0.4 / math.sqrt(12)
    assert abs(x.mean() - 0.5) < 5 * sigma / math.sqrt(N)
    assert abs(x.std() - sigma) < 0.01 * sigma
    assert x.min() >= 0.3 and x.max() < 0.7 and d.random
    assert d.nominal == 0.5 and UniformDelay(0.3, 0.7, 0.35).nominal == 0.35


def truncated_normal_mean(mean, std, low, high) -> float:
    def pdf(x):
        return math.exp(-x * x / 2) / math.sqrt(2 * math.pi)

    def cdf(x):
        return 0.5 * (1 + math.erf(x / math.sqrt(2)))

    a, b = (low - mean) / std, (high - mean) / std
    return mean + std * (pdf(a) - pdf(b)) / (cdf(b) - cdf(a))


@pytest.mark.parametrize(
    ("mean", "std", "low", "high"),
    [(0.5, 0.1, 0.3, 0.7), (0.5, 0.2, 0.45, 0.9), (0.2, 0.3, 0.1, 0.4)],
)
def test_normal_is_truncated_with_the_closed_form_mean(mean, std, low, high):
    d = NormalDelay(mean, std, low, high)
    x = d.sample(np.zeros(N), stream(2, "e", 0))
    assert x.min() >= low and x.max() <= high
    want = truncated_normal_mean(mean, std, low, high)
    assert abs(x.mean() - want) < 5 * std / math.sqrt(N)
    assert d.bounds == (low, high) and d.nominal == mean and d.random


def test_draws_come_from_the_generator_only():
    d = UniformDelay(0.3, 0.7)
    t = np.linspace(0, 1, 50)
    a, b = d.sample(t, stream(3, "e", 0)), d.sample(t, stream(3, "e", 0))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, d.sample(t, stream(4, "e", 0)))


# ----------------------------------------------------------------------- plain forms


@pytest.mark.parametrize(
    ("model", "plain"),
    [
        (SineDelay(0.5, 0.1, 4.0), {"kind": "sine", "mean": 0.5, "amplitude": 0.1,
                                    "period": 4.0, "phase": 0.0}),
        (TableDelay((0.0, 1.0), (0.2, 0.3), 0.25), {"kind": "table", "times": [0.0, 1.0],
                                                    "delays": [0.2, 0.3], "nominal": 0.25}),
        (UniformDelay(0.3, 0.7), {"kind": "uniform", "low": 0.3, "high": 0.7}),
        (NormalDelay(0.5, 0.1, 0.3, 0.7), {"kind": "normal", "mean": 0.5, "std": 0.1,
                                           "low": 0.3, "high": 0.7}),
    ],
)  # fmt: skip
def test_plain_forms(model, plain):
    assert model.to_dict() == plain
    assert list(model.to_dict()) == list(plain)  # the fields in order


def tail_excess_mean(std: float, alpha: float) -> float:
    """``E[X - low | X > low]`` of a normal ``alpha`` σ below ``low`` (no upper bound):
    ``σ (φ(α)/Q(α) - α)``, with the Mills ratio through ``erfcx`` (exact in the tail)."""
    from scipy.special import erfcx

    return std * (math.sqrt(2 / math.pi) / erfcx(alpha / math.sqrt(2)) - alpha)


@pytest.mark.parametrize("sigmas", [8.0, 40.0])
@pytest.mark.parametrize("side", [1, -1])
def test_a_mean_far_outside_the_bounds_draws_near_the_near_bound(sigmas, side):
    # before: the CDF rounded both bounds to 0 (or 1) and every packet got the far bound
    std, near = 0.01, 0.5
    mean = near - side * sigmas * std  # side 1: mean below low; -1: above high
    far = near + side * 20 * std
    d = NormalDelay(mean, std, min(near, far), max(near, far))
    x = d.sample(np.zeros(N), stream(5, "e", 0))
    excess = side * (x - near)
    want = tail_excess_mean(std, sigmas)  # about σ/α: the exponential tail
    assert np.all(np.isfinite(x)) and excess.min() >= 0 and excess.max() < 20 * want
    assert abs(excess.mean() - want) < 5 * want / math.sqrt(N)
    np.testing.assert_array_equal(x, d.sample(np.zeros(N), stream(5, "e", 0)))


def test_bounds_around_the_mean_draw_as_the_plain_inverse_cdf():
    from scipy.special import ndtr, ndtri

    d = NormalDelay(0.5, 0.1, 0.3, 0.8)
    u = stream(6, "e", 0).uniform(ndtr(-2.0), ndtr(3.0), 500)
    want = np.clip(0.5 + 0.1 * ndtri(u), 0.3, 0.8)
    np.testing.assert_array_equal(d.sample(np.zeros(500), stream(6, "e", 0)), want)


def test_a_table_gives_the_same_lists_at_every_call():
    """A record's metadata holds the table once per edge and in the scenario: one list."""
    from toolkit.channel.delay import TableDelay

    d = TableDelay((0.0, 1.0), (0.01, 0.02))
    a, b = d.to_dict(), d.to_dict()
    assert a == b == {"kind": "table", "times": [0.0, 1.0], "delays": [0.01, 0.02]}
    assert a["times"] is b["times"] and a["delays"] is b["delays"]
