"""The paper's Section-4 claims on full 20 s runs of the embedded scenario (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.records.metrics import compute_metrics
from toolkit.sim.loop import run_once

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs(paper):
    out = {}
    for law, comp in [
        ("algorithm1", False),
        ("algorithm2", False),
        ("sign", False),
        ("algorithm1", True),
        ("algorithm2", True),
    ]:
        rec = run_once(paper.with_run(law=law, compensate=comp))
        out[law, comp] = (rec, compute_metrics(rec))
    return out


def test_every_run_completes_without_barrier_violation(runs):
    for (law, comp), (rec, m) in runs.items():
        assert rec.meta.status == "complete", (law, comp, rec.meta.fault)
        assert m.barrier_violations == 0
        assert m.min_barrier_margin > 0


def test_algorithm1_keeps_z1_small_after_3s(runs):
    m = runs["algorithm1", False][1]
    assert m.max_z1_transient[0] < 0.1
    assert m.max_z1_transient[1] < 0.05


def test_algorithm2_is_at_least_5x_more_accurate(runs):
    a1 = runs["algorithm1", False][1].rms_z1_steady
    a2 = runs["algorithm2", False][1].rms_z1_steady
    assert a2 * 5 <= a1


def test_sign_variant_chatters(runs):
    tv_sign = runs["sign", False][1].torque_tv_settled
    tv_a2 = runs["algorithm2", False][1].torque_tv_settled
    assert tv_sign >= 3 * tv_a2


@pytest.mark.parametrize("law", ["algorithm1", "algorithm2"])
def test_delay_compensation_cuts_leader_error_5x(runs, law):
    plain = np.max(runs[law, False][1].leader_error_steady)
    comp = np.max(runs[law, True][1].leader_error_steady)
    assert comp * 5 <= plain


def test_without_compensation_two_hop_followers_lag_the_leader(runs):
    # the notes: a follower k hops away tracks about v(t - kT); f3 and f4 are two hops away
    rec = runs["algorithm1", False][0]
    err = np.abs(rec["q"] - rec["q_leader"])[rec.t >= 10]
    one_hop = err[:, rec.joints(0)].max()
    two_hop = err[:, rec.joints(3)].max()
    assert two_hop > 1.5 * one_hop
