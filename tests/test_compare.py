"""The run-set comparison figure: laws, and delay compensation off and on."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.records.record import Record
from toolkit.viz.compare import plot_comparison, trace, write_comparison
from toolkit.viz.plotting import BUCKETS


def _rec(law: str, comp: bool, lag: float, n_t: int = 1001, z1: float = 0.1) -> Record:
    t = np.linspace(0, 10, n_t)
    v = np.c_[np.sin(t), np.cos(t)]
    eta = np.stack([np.c_[np.sin(t - lag), np.cos(t - lag)]] * 2, axis=1)
    Z1 = z1 * np.c_[np.sin(t), -2 * np.cos(t), 0 * t, 0.5 * t / 10]
    tau = np.c_[np.cos(t), 3 * np.sin(t), -4 * np.ones_like(t), 0 * t]
    meta = {
        "followers": ["f1", "f2"],
        "joint_offsets": [0, 2, 4],
        "law": law,
        "compensate": comp,
        "status": "complete",
    }
    return Record({"t": t, "v": v, "eta": eta, "Z1": Z1, "tau": tau}, meta)


def test_trace_keeps_the_team_maxima():
    tr = trace(_rec("algorithm1", False, 0.5), "a1")
    assert (tr.law, tr.compensate) == ("algorithm1", False)
    # the running maximum lies on or above every sample, and close to the closed form
    exact = 0.1 * np.maximum(np.abs(np.sin(tr.t)), 2 * np.abs(np.cos(tr.t)))
    assert np.all(tr.z1_max >= exact - 1e-12) and np.allclose(tr.z1_max, exact, atol=0.01)
    assert np.allclose(tr.tau_max, 4.0)
    # a phase lag of 0.5 rad gives ||eta - v|| = 2 sin(0.25) for every follower
    assert np.allclose(tr.obs_max, 2 * np.sin(0.25))


def test_trace_thins_long_records_without_losing_peaks():
    rec = _rec("pd", False, 0.0, n_t=10 * BUCKETS + 7)
    rec.signals["Z1"][12345, 2] = 50.0  # one spike on one joint
    tr = trace(rec, "pd")
    assert tr.t.size == tr.z1_max.size == tr.tau_max.size <= BUCKETS + 1
    assert tr.z1_max.max() == 50.0


def test_one_colour_per_law_and_dashes_for_compensation():
    traces = [
        trace(_rec("algorithm1", False, 0.5), "a1"),
        trace(_rec("algorithm1", True, 1e-3), "a1_comp"),
        trace(_rec("pd", False, 0.5, z1=0.3), "pd"),
    ]
    fig = plot_comparison(traces)
    z1_ax, tau_ax, obs_ax = (ax for ax in fig.axes if ax.get_visible())
    assert z1_ax.get_yscale() == obs_ax.get_yscale() == "log"
    assert tau_ax.get_yscale() == "linear"
    lines = {ln.get_label(): ln for ln in z1_ax.get_lines()}
    assert lines["a1"].get_color() == lines["a1_comp"].get_color() != lines["pd"].get_color()
    assert lines["a1"].get_linestyle() == "-"
    assert lines["a1_comp"].get_linestyle() != "-"
    # the compensated run's observer error is the small one
    obs = {ln.get_label(): ln.get_ydata() for ln in obs_ax.get_lines()}
    assert obs["a1_comp"].max() < 1e-2 < obs["a1"].min()
    assert "dashed" in fig._suptitle.get_text()


def test_records_without_observer_signals_get_two_panels():
    rec = _rec("pd", False, 0.0)
    for k in ("eta", "v"):
        del rec.signals[k]
    fig = plot_comparison([trace(rec, "pd"), trace(_rec("sign", False, 0.0), "sign")])
    assert len([ax for ax in fig.axes if ax.get_visible()]) == 3
    fig = plot_comparison([trace(rec, "pd")])
    assert len([ax for ax in fig.axes if ax.get_visible()]) == 2


def test_the_figure_needs_two_runs(tmp_path):
    assert write_comparison([trace(_rec("pd", False, 0.0), "pd")], tmp_path) == []
    traces = [trace(_rec("pd", False, 0.0), "pd"), trace(_rec("pd", True, 0.0), "pd_comp")]
    (path,) = write_comparison(traces, tmp_path)
    assert path.name == "compare.png" and path.stat().st_size > 5000
    (svg,) = write_comparison(traces, tmp_path, fmt="svg")
    assert svg.read_text().lstrip().startswith("<?xml")
    with pytest.raises(ValueError, match="at least one"):
        plot_comparison([])
