"""Tests of toolkit.channel.loss: each loss model's long-run rate from seeded draws, within
a tolerance computed from the count, the Gilbert–Elliott chain's stationary start and
bursts, and the plain forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit.channel.loss import BernoulliLoss, GilbertElliott, NoLoss
from toolkit.channel.streams import stream

# ----------------------------------------------------------- moved from test_channel_packets


def test_loss_models_reach_their_rates():
    n = 200_000
    assert abs(BernoulliLoss(0.2).lost(n, stream(1, "e", 1)).mean() - 0.2) < 0.01
    ge = GilbertElliott(0.05, 0.2, 0.0, 1.0)
    lost = ge.lost(n, stream(1, "e", 1))
    assert abs(lost.mean() - ge.rate) < 0.02
    runs = np.diff(np.flatnonzero(np.diff(lost.astype(int)) != 0))
    assert runs.mean() > 3  # bursts, not independent losses (mean run 1/(1 - 0.2) for iid)


# ----------------------------------------------------------------------- rates

N = 200_000
SIGMAS = 5.0
"""Tolerances: this many standard deviations of the sample mean."""


def test_no_loss():
    assert not NoLoss().lost(1000).any() and NoLoss().rate == 0.0
    assert NoLoss().lost(0).shape == (0,) and not NoLoss.random


@pytest.mark.parametrize("p", [0.0, 0.01, 0.2, 0.5, 0.9])
def test_bernoulli_rate(p):
    lost = BernoulliLoss(p).lost(N, stream(11, "f1->f2", 1))
    assert lost.dtype == bool and lost.shape == (N,)
    tol = SIGMAS * math.sqrt(p * (1 - p) / N)
    assert abs(lost.mean() - p) <= tol
    assert BernoulliLoss(p).rate == p


def chain_tolerance(ge: GilbertElliott, n: int) -> float:
    """SIGMAS standard deviations of the mean loss of ``n`` packets of a stationary chain.

    The state's autocorrelation at lag k is ``lam^k``, ``lam = 1 - p_gb - p_bg``, so its
    mean has variance ``b (1 - b) (1 + lam) / (1 - lam) / n``; the per-packet draw adds
    its own Bernoulli variance.
    """
    b, lam = ge.bad_fraction, 1 - ge.p_gb - ge.p_bg
    gap = ge.loss_bad - ge.loss_good
    within = (1 - b) * ge.loss_good * (1 - ge.loss_good) + b * ge.loss_bad * (1 - ge.loss_bad)
    var = (within + gap**2 * b * (1 - b) * (1 + lam) / (1 - lam)) / n
    return SIGMAS * math.sqrt(var)


@pytest.mark.parametrize(
    "ge",
    [
        GilbertElliott(0.05, 0.2),
        GilbertElliott(0.01, 0.1, 0.02, 0.7),
        GilbertElliott(0.3, 0.6, 0.1, 0.9),
        GilbertElliott(1.0, 1.0),  # alternates good, bad, good, ...
    ],
)
def test_gilbert_elliott_reaches_its_stationary_rate(ge):
    b = ge.p_gb / (ge.p_gb + ge.p_bg)
    assert ge.bad_fraction == pytest.approx(b, rel=1e-15)
    assert ge.rate == pytest.approx((1 - b) * ge.loss_good + b * ge.loss_bad, rel=1e-15)
    lost = ge.lost(N, stream(12, "f3->f4", 1))
    assert abs(lost.mean() - ge.rate) <= chain_tolerance(ge, N)


def test_gilbert_elliott_bursts_last_one_over_p_bg():
    ge = GilbertElliott(0.02, 0.25)  # lost exactly in the bad state
    lost = ge.lost(N, stream(13, "e", 1)).astype(int)
    edges = np.diff(np.concatenate([[0], lost, [0]]))
    runs = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    # geometric run lengths, mean 1 / p_bg = 4, variance (1 - p_bg) / p_bg^2 = 12
    assert abs(runs.mean() - 4.0) < SIGMAS * math.sqrt(12 / runs.size)


def test_the_chain_starts_in_its_stationary_distribution():
    ge = GilbertElliott(0.05, 0.2)  # bad fraction 0.2
    n = 4000
    first = np.array([ge.lost(1, stream(seed, "e", 1))[0] for seed in range(n)])
    assert abs(first.mean() - 0.2) < SIGMAS * math.sqrt(0.2 * 0.8 / n)
    assert ge.lost(0, stream(0, "e", 1)).shape == (0,)


def test_draws_are_reproducible():
    ge = GilbertElliott(0.05, 0.2, 0.01, 0.9)
    a, b = ge.lost(500, stream(5, "e", 1)), ge.lost(500, stream(5, "e", 1))
    np.testing.assert_array_equal(a, b)


def test_plain_forms():
    assert NoLoss().to_dict() == {"kind": "none"}
    assert BernoulliLoss(0.1).to_dict() == {"kind": "bernoulli", "p": 0.1}
    assert GilbertElliott(0.05, 0.2).to_dict() == {
        "kind": "gilbert", "p_gb": 0.05, "p_bg": 0.2, "loss_good": 0.0, "loss_bad": 1.0
    }  # fmt: skip


@pytest.mark.parametrize(
    "model",
    [NoLoss(), BernoulliLoss(0.3), GilbertElliott(0.05, 0.3, 0.1, 0.9), GilbertElliott(0.5, 1e-7)],
    ids=["none", "bernoulli", "gilbert", "stuck"],
)
@pytest.mark.parametrize("count", [0, 1, 999, 1000, 2500])
def test_losses_drawn_in_chunks_are_the_losses_drawn_at_once(model, count):
    """A run draws each edge's losses a chunk at a time: the same flags, whatever the chunk
    (a Gilbert chain's loss draws come after all its state draws in the stream)."""
    whole = model.lost(count, stream(3, "f1->f2", 1))
    chunks = list(model.lost_chunks(count, stream(3, "f1->f2", 1), 1000))
    assert [c.size for c in chunks] == [1000] * (count // 1000) + [count % 1000] * (
        count % 1000 > 0
    )
    np.testing.assert_array_equal(np.concatenate([np.zeros(0, bool), *chunks]), whole)
