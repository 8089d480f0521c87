"""The overlay figure of two records (toolkit.viz.overlay)."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import RecordError
from toolkit.records.record import Record
from toolkit.viz.overlay import plot_overlay, write_overlay


def _rec(t, q, followers=("f1", "f2"), offsets=(0, 2, 3)) -> Record:
    meta = {"followers": list(followers), "joint_offsets": list(offsets), "status": "complete"}
    return Record({"t": t, "q": q}, meta)


def test_the_overlay_has_a_q_and_a_difference_panel_per_joint(tmp_path):
    t = np.linspace(0, 1, 101)
    a = _rec(t, np.c_[np.sin(t), np.cos(t), t])
    b = _rec(t[::2], np.c_[np.sin(t), np.cos(t), 2 * t][::2])
    fig = plot_overlay(a, b)
    assert len([ax for ax in fig.axes if ax.get_visible()]) == 4
    diff = fig.axes[1].lines[-1].get_ydata()
    assert np.all(np.isfinite(diff))
    path = write_overlay(a, b, tmp_path / "out", "svg")
    assert path.name == "compare.svg" and path.stat().st_size > 1000
    with pytest.raises(RecordError):
        plot_overlay(a, _rec(t, np.zeros((101, 3)), followers=("f1", "f3")))
