"""Metrics against values computed by hand on a synthetic record, and honest windows."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import ScenarioError
from toolkit.records.metrics import (
    MIN_WINDOW_SAMPLES,
    compute_metrics,
    format_metrics,
    markdown_cell,
    metrics_rows,
    window_starts,
)
from toolkit.records.record import Record
from toolkit.scenario import load_scenario, parse_scenario


def _record(
    status: str = "complete", horizon: float = 20.0, dt: float = 0.01, windows: dict | None = None
) -> Record:
    t = np.arange(0.0, horizon + 1e-9, dt)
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
    v = np.c_[np.sin(t), np.cos(t)]
    eta = np.stack([v + 0.1 * np.exp(-t)[:, None], v - 0.3 * np.exp(-0.1 * t)[:, None]], axis=1)
    sig = {
        "t": t,
        "Z1": Z1,
        "Z2": 2 * Z1,
        "q": q,
        "q_leader": ql,
        "tau": tau,
        "tau_tv": tv,
        "ka": np.full((T, nv), 1.0),
        "kb": np.full((T, nv), 2.0),
        "v": v,
        "eta": eta,
    }
    meta = {
        "followers": ["a", "b"],
        "joint_offsets": [0, 2, 3],
        "law": "algorithm2",
        "compensate": True,
        "status": status,
        "fault": None,
        "wall_time": 1.5,
        "scenario": {"sim": {"horizon": 20.0}, "metrics": windows or {}},
    }
    return Record(sig, meta)


def test_metrics_match_hand_computation():
    rec = _record()
    m = compute_metrics(rec)
    t = rec.t
    w3, w10 = t >= 3 - 1e-12, t >= 10 - 1e-12
    # default windows on a 20 s horizon are the paper's 3, 5 and 10 s
    assert (m.transient_start, m.settled_start, m.steady_start) == (3.0, 5.0, 10.0)
    # joint index 1 covers column 0 (a) and column 2 (b); joint index 2 only column 1
    assert np.isclose(m.max_z1_transient[0], max(0.2 * np.exp(-3.0), 0.05), rtol=1e-3)
    assert np.isclose(m.max_z1_transient[1], np.abs(rec["Z1"][w3, 1]).max())
    assert np.isclose(m.max_z2_transient[0], 2 * m.max_z1_transient[0])
    assert np.isclose(m.rms_z1_steady, np.sqrt(np.mean(rec["Z1"][w10] ** 2)))
    assert np.isclose(m.leader_error_steady[0], 0.05)
    assert m.max_tau_transient[0] == 3.0
    i5 = np.searchsorted(t, 5.0 - 1e-12)
    assert np.isclose(m.torque_tv_settled, (rec["tau_tv"][-1] - rec["tau_tv"][i5]).sum() / 2)
    # observer error: follower b's 0.3 e^{-0.1 t} * sqrt(2) is largest at t = 10
    assert np.isclose(m.observer_error_steady, 0.3 * np.exp(-1.0) * np.sqrt(2), rtol=1e-9)
    # margin: min over time of min(Z1 + ka, kb - Z1); column 2 gives 1 - 0.05
    assert np.isclose(m.min_barrier_margin, 0.95)
    assert m.barrier_violations == 0
    assert m.law == "algorithm2" and m.compensate


def test_scenario_windows_are_used_and_named_in_headers():
    rec = _record(windows={"transient": 1.0, "settled": 2.0, "steady": 15.0})
    m = compute_metrics(rec)
    assert (m.transient_start, m.settled_start, m.steady_start) == (1.0, 2.0, 15.0)
    w15 = rec.t >= 15 - 1e-12
    assert np.isclose(m.rms_z1_steady, np.sqrt(np.mean(rec["Z1"][w15] ** 2)))
    assert np.isclose(m.max_z1_transient[0], 0.2 * np.exp(-1.0), rtol=1e-3)
    header, _ = metrics_rows([m])
    assert "RMS Z1 [rad] t≥15 s" in header
    assert any(h.startswith("max|Z1| [rad] t≥1 s") for h in header)
    assert "TV(tau) [N·m] t≥2 s" in header


def test_default_windows_are_fractions_of_the_horizon():
    rec = _record(horizon=8.0)
    rec.meta.scenario["sim"]["horizon"] = 8.0
    assert window_starts(rec) == {"transient": 1.2, "settled": 2.0, "steady": 4.0}
    header, _ = metrics_rows([compute_metrics(rec)])
    assert "RMS Z1 [rad] t≥4 s" in header


def test_window_with_too_few_samples_is_na():
    # a 10 s record at 100 Hz and a steady window at 9.5 s: 51 samples, below the minimum
    rec = _record(horizon=10.0, windows={"steady": 9.5, "settled": 9.0})
    rec.meta.scenario["sim"]["horizon"] = 10.0
    n = int(np.count_nonzero(rec.t >= 9.5 - 1e-12))
    assert n < MIN_WINDOW_SAMPLES
    m = compute_metrics(rec)
    assert np.isnan(m.rms_z1_steady)
    assert all(np.isnan(x) for x in m.leader_error_steady)
    assert np.isnan(m.observer_error_steady)
    # the TV window (101 samples from 9 s) is just long enough
    assert np.isfinite(m.torque_tv_settled)
    assert "n/a" in format_metrics([m])


def test_short_run_gives_na_for_every_window_not_zero():
    # 2 s of a 20 s scenario (interrupted): no window is reached, nothing reads 0
    m = compute_metrics(_record(status="interrupted", horizon=2.0))
    assert np.isnan(m.rms_z1_steady)
    assert all(np.isnan(x) for x in m.max_z1_transient)
    assert np.isnan(m.torque_tv_settled)
    assert m.status == "interrupted"
    _, rows = metrics_rows([m])
    assert rows[0][3:8] == ["n/a / n/a", "n/a", "n/a / n/a", "n/a / n/a", "n/a"]


def test_table_has_one_row_per_run():
    text = format_metrics([compute_metrics(_record()), compute_metrics(_record())])
    assert len(text.splitlines()) == 4
    md = format_metrics([compute_metrics(_record())], markdown=True)
    assert md.startswith("| law") and md.count("\n") == 2


def test_markdown_table_escapes_pipes_so_every_row_has_the_header_cells():
    md = format_metrics([compute_metrics(_record())], markdown=True)
    lines = md.splitlines()
    # an unescaped pipe in "max|Z1|" would add cells; count the real separators
    cells = [len(line.replace("\\|", "").strip("|").split("|")) for line in lines]
    assert len(set(cells)) == 1
    assert markdown_cell("a|b<i>") == "a\\|b&lt;i&gt;"


def test_metrics_table_parses_in_scenario():
    sc = parse_scenario(
        {**load_scenario().to_dict(), "metrics": {"transient": 2.0, "steady": 12.0}}
    )
    assert sc.metrics.resolve(sc.sim.horizon) == {"transient": 2.0, "settled": 5.0, "steady": 12.0}
    assert sc.to_dict()["metrics"] == {"transient": 2.0, "steady": 12.0}


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ({"steady": 25.0}, "metrics.steady"),
        ({"transient": -1.0}, "metrics.transient"),
        ({"tail": 3.0}, "metrics.tail"),
    ],
)
def test_bad_metric_windows_are_refused(table, field):
    with pytest.raises(ScenarioError) as err:
        parse_scenario({**load_scenario().to_dict(), "metrics": table})
    assert err.value.field == field


def test_crossings_of_a_law_without_barrier_are_counted_from_the_record():
    rec = _record()
    Z1 = rec["Z1"].copy()
    Z1[100:120, 1] = 2.5  # outside (kb = 2) twice on one joint, once on another
    Z1[300:310, 1] = 2.0  # on the barrier counts
    Z1[500:600, 2] = -1.5  # below -ka = -1
    rec = Record({**rec.signals, "Z1": Z1}, rec.meta)
    m = compute_metrics(rec)
    assert m.barrier_violations == 3
    assert np.isclose(m.min_barrier_margin, -0.5)
    fault = {"kind": "barrier", "time": 1.0, "follower": "a", "joint": 0, "message": "x"}
    faulted = Record(rec.signals, {**rec.meta.to_dict(), "fault": fault})
    assert compute_metrics(faulted).barrier_violations == 4


def test_a_deployment_shows_its_late_ticks_and_hop_latency():
    from toolkit.records.metrics import Metrics, metrics_rows

    base = dict.fromkeys(Metrics.__dataclass_fields__, 0.0)
    base |= {"law": "algorithm1", "compensate": False, "status": "complete"}
    for k in ("max_z1_transient", "max_z2_transient", "max_tau_transient",
              "leader_error_settled", "leader_error_steady"):  # fmt: skip
        base[k] = [0.0]
    sim = Metrics(**(base | {"deadline_misses": None, "hop_latency_p99": float("nan")}))
    dep = Metrics(**(base | {"deadline_misses": 3, "hop_latency_p99": 4.2e-4}))
    head, _ = metrics_rows([sim])
    assert "late ticks" not in head
    head, rows = metrics_rows([sim, dep])
    assert head[-2:] == ["late ticks", "hop p99 [s]"]
    assert rows[0][-2] == "n/a" and rows[1][-2:] == ["3", "0.00042"]
