"""Metrics against values computed by hand on a synthetic record."""

from __future__ import annotations

import numpy as np

from toolkit.sim.metrics import compute_metrics, format_metrics
from toolkit.sim.record import Record


def _record(status: str = "complete", horizon: float = 20.0) -> Record:
    t = np.arange(0.0, horizon + 1e-9, 0.01)
    T = t.size
    nv = 3  # follower a: 2 joints, follower b: 1 joint
    Z1 = np.zeros((T, nv))
    Z1[:, 0] = 0.2 * np.exp(-t)  # decaying
    Z1[:, 1] = 0.01 * np.sin(t)
    Z1[:, 2] = -0.05
    q = Z1 + 1.0
    ql = np.ones((T, nv))
    tau = np.zeros((T, nv))
    tau[:, 0] = 3.0 * np.sign(np.sin(50 * t))
    tv = np.cumsum(np.r_[np.zeros((1, nv)), np.abs(np.diff(tau, axis=0))], axis=0)
    sig = {
        "t": t,
        "Z1": Z1,
        "q": q,
        "q_leader": ql,
        "tau": tau,
        "tau_tv": tv,
        "ka": np.full((T, nv), 1.0),
        "kb": np.full((T, nv), 2.0),
    }
    meta = {
        "followers": ["a", "b"],
        "joint_offsets": [0, 2, 3],
        "law": "algorithm2",
        "compensate": True,
        "status": status,
        "fault": None,
        "wall_time": 1.5,
    }
    return Record(sig, meta)


def test_metrics_match_hand_computation():
    rec = _record()
    m = compute_metrics(rec)
    t = rec.t
    w3, w10 = t >= 3, t >= 10
    # joint index 1 covers column 0 (a) and column 2 (b); joint index 2 only column 1
    assert np.isclose(m.max_z1_after_3s[0], max(0.2 * np.exp(-3.0), 0.05), rtol=1e-3)
    assert np.isclose(m.max_z1_after_3s[1], np.abs(rec["Z1"][w3, 1]).max())
    assert np.isclose(m.rms_z1_after_10s, np.sqrt(np.mean(rec["Z1"][w10] ** 2)))
    assert np.isclose(m.leader_error_after_10s[0], 0.05)
    assert m.max_tau_after_3s[0] == 3.0
    i5 = np.searchsorted(t, 5.0)
    assert np.isclose(m.torque_tv_after_5s, (rec["tau_tv"][-1] - rec["tau_tv"][i5]).sum() / 2)
    # margin: min over time of min(Z1 + ka, kb - Z1); column 2 gives 1 - 0.05
    assert np.isclose(m.min_barrier_margin, 0.95)
    assert m.barrier_violations == 0
    assert m.law == "algorithm2" and m.compensate


def test_short_run_gives_nan_for_unreached_windows():
    m = compute_metrics(_record(status="interrupted", horizon=2.0))
    assert np.isnan(m.rms_z1_after_10s)
    assert all(np.isnan(x) for x in m.max_z1_after_3s)
    assert m.status == "interrupted"
    assert "n/a" in format_metrics([m])


def test_table_has_one_row_per_run():
    text = format_metrics([compute_metrics(_record()), compute_metrics(_record())])
    assert len(text.splitlines()) == 4
    md = format_metrics([compute_metrics(_record())], markdown=True)
    assert md.startswith("| law") and md.count("\n") == 2
