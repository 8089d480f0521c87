"""Quick looks at any recorded signal: one panel per joint index, or one panel
(toolkit.viz.quicklook, also ``toolkit.viz.plot_signal`` and ``toolkit.plot_signal``)."""

from __future__ import annotations

import numpy as np
import pytest
from test_figures import make_record

from toolkit.viz.quicklook import plot_signal


def test_plot_signal_quick_look() -> None:
    rec = make_record((2, 3), T=500)
    assert len([ax for ax in plot_signal(rec, "qd").axes if ax.get_visible()]) == 3
    assert [ln.get_label() for ln in plot_signal(rec, "W_norm").axes[0].get_lines()] == [
        "f1",
        "f2",
    ]
    with pytest.raises(KeyError, match="tau"):
        plot_signal(rec, "nope")


def visible(fig):
    return [ax for ax in fig.axes if ax.get_visible()]


def test_a_per_joint_signal_gets_a_panel_per_joint_index_and_a_line_per_follower():
    rec = make_record((2, 3), T=300)
    fig = plot_signal(rec, "q")
    axes = visible(fig)
    assert len(axes) == 3  # the longest arm has three joints
    assert [len(ax.get_lines()) for ax in axes] == [2, 2, 1]  # f1 has no third joint
    third = axes[2].get_lines()[0]
    np.testing.assert_array_equal(third.get_ydata(), rec["q"][:, 4])  # f2's third joint
    assert [ln.get_label() for ln in axes[0].get_lines()] == ["f1", "f2"]
    assert any("[rad]" in ax.get_ylabel() for ax in axes)


def test_another_shape_is_flattened_into_one_panel():
    rec = make_record((2, 3), T=300)
    (ax,) = visible(plot_signal(rec, "eta"))  # (T, n, m): one line per entry
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert labels == [f"eta[{k}]" for k in range(2 * 3)]
    (ax,) = visible(plot_signal(rec, "v"))
    assert len(ax.get_lines()) == 3


def test_time_itself_is_no_signal():
    with pytest.raises(KeyError, match="no signal 't'"):
        plot_signal(make_record((2,), T=50), "t")


def test_the_quick_look_is_exported_by_viz_and_toolkit():
    import toolkit
    import toolkit.viz

    assert toolkit.plot_signal is toolkit.viz.plot_signal is plot_signal
    rec = make_record((2, 3), T=200)
    fig = toolkit.viz.plot_signal(rec, "qd")
    assert len(visible(fig)) == 3
