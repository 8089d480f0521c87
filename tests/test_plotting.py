"""Drawing helpers: min/max decimation, bucket bands, envelopes, styles, labels and
deterministic files (toolkit.viz.plotting)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.records.meta import RunMeta
from toolkit.viz.plotting import (
    FORMATS,
    LINESTYLES,
    bucket_stats,
    color,
    decimate_minmax,
    envelope_window,
    finish,
    law_label,
    line,
    linestyle,
    log_limits,
    minmax_indices,
    new_figure,
    running_max,
    save,
    upper_envelope,
)


def test_bucket_stats() -> None:
    y = np.arange(10.0)
    tc, lo, mean, hi = bucket_stats(np.arange(10.0), y, buckets=5)
    np.testing.assert_array_equal(lo, [0, 2, 4, 6, 8])
    np.testing.assert_array_equal(hi, [1, 3, 5, 7, 9])
    np.testing.assert_array_equal(mean, [0.5, 2.5, 4.5, 6.5, 8.5])
    np.testing.assert_array_equal(tc, [0, 2, 4, 6, 8])


def test_decimation_keeps_chatter_extremes() -> None:
    n = 20001
    rng = np.random.default_rng(0)
    y = np.sin(np.linspace(0, 6, n)) + np.where(np.arange(n) % 2, 1.0, -1.0)
    y[rng.integers(0, n)] = 7.0
    y[rng.integers(0, n)] = -9.0
    t = np.arange(n) * 1e-3
    tt, yy = decimate_minmax(t, y, 4000)
    assert len(tt) <= 4000
    assert yy.max() == 7.0 and yy.min() == -9.0
    # the chattering band survives across the run, not just the global extremes
    for start in range(0, n - 1000, 1000):
        window = yy[(tt >= t[start]) & (tt < t[start + 1000])]
        assert np.ptp(window) > 1.7  # chatter amplitude 2, the sine moves < 0.3
    assert tt[0] == t[0] and tt[-1] == t[-1]


def test_decimation_ignores_nan() -> None:
    y = np.sin(np.linspace(0, 20, 10000))
    y[100:5000] = np.nan
    idx = minmax_indices(y, 500)
    assert len(idx) <= 500
    assert np.nanmax(y[idx]) == np.nanmax(y) and np.nanmin(y[idx]) == np.nanmin(y)


@settings(max_examples=200, deadline=None)
@given(
    y=st.lists(
        st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False), min_size=1, max_size=3000
    ),
    max_points=st.integers(4, 500),
)
def test_minmax_indices_property(y: list[float], max_points: int) -> None:
    arr = np.asarray(y)
    idx = minmax_indices(arr, max_points)
    assert len(idx) <= max_points
    assert np.all(np.diff(idx) > 0)
    assert idx[0] == 0 and idx[-1] == len(arr) - 1
    assert arr[idx].max() == arr.max()
    assert arr[idx].min() == arr.min()
    # Local extremes survive too: split at a bucket boundary, both sides keep theirs.
    if len(arr) > max_points:
        size = -(-len(arr) // ((max_points - 2) // 2))
        cut = (len(arr) // 2 // size) * size
        if 0 < cut < len(arr):
            left, right = idx[idx < cut], idx[idx >= cut]
            assert arr[left].max() == arr[:cut].max() and arr[left].min() == arr[:cut].min()
            assert arr[right].max() == arr[cut:].max() and arr[right].min() == arr[cut:].min()


@pytest.mark.parametrize(
    ("y", "max_points", "match"),
    [(np.zeros((3, 2)), 10, "must be 1-D"), (np.zeros(10), 3, "must be >= 4")],
)
def test_minmax_indices_refuses_naming_the_value(y, max_points, match):
    with pytest.raises(ValueError, match=match):
        minmax_indices(y, max_points)


def test_a_short_signal_is_drawn_whole():
    y = np.array([3.0, -1.0, 2.0])
    np.testing.assert_array_equal(minmax_indices(y, 4), [0, 1, 2])
    tc, lo, mean, hi = bucket_stats(np.arange(3.0), y, buckets=5)
    for a in (lo, mean, hi):
        np.testing.assert_array_equal(a, y)
    np.testing.assert_array_equal(tc, [0.0, 1.0, 2.0])


def test_bucket_stats_ignore_nan_and_give_nan_for_an_all_nan_bucket():
    y = np.array([1.0, np.nan, np.nan, np.nan, 5.0, 7.0])
    tc, lo, mean, hi = bucket_stats(np.arange(6.0), y, buckets=3)
    np.testing.assert_array_equal(tc, [0.0, 2.0, 4.0])
    np.testing.assert_array_equal(lo, [1.0, np.nan, 5.0])
    np.testing.assert_array_equal(mean, [1.0, np.nan, 6.0])
    np.testing.assert_array_equal(hi, [1.0, np.nan, 7.0])


def test_a_last_short_bucket_keeps_its_samples():
    tc, lo, mean, hi = bucket_stats(np.arange(7.0), np.arange(7.0), buckets=3)  # 3 + 3 + 1
    np.testing.assert_array_equal(tc, [0.0, 3.0, 6.0])
    np.testing.assert_array_equal(lo, [0.0, 3.0, 6.0])
    np.testing.assert_array_equal(mean, [1.0, 4.0, 6.0])
    np.testing.assert_array_equal(hi, [2.0, 5.0, 6.0])


def test_the_upper_envelope_is_above_every_sample_and_near_the_peaks():
    t = np.linspace(0.0, 20.0, 20001)
    y = np.abs(np.sin(3.0 * t)) * np.exp(-0.1 * t)
    tc, env = upper_envelope(t, y)
    assert len(tc) <= 1500
    for k in range(len(tc)):
        sel = (t >= tc[k]) & (t < (tc[k + 1] if k + 1 < len(tc) else np.inf))
        assert env[k] >= y[sel].max()
    assert env.max() == pytest.approx(y.max())
    assert envelope_window(t) == pytest.approx(101 * 20.0 / 20000)  # 0.5 % of 20001 samples
    assert envelope_window(np.array([1.0])) == 0.0
    empty_t, empty = upper_envelope(np.array([]), np.array([]))
    assert empty_t.size == empty.size == 0


def test_colours_and_line_styles_cycle_per_follower():
    assert [color(i) for i in (0, 1, 9, 10)] == ["C0", "C1", "C9", "C0"]
    assert [linestyle(i) for i in range(5)] == [*LINESTYLES, LINESTYLES[0]]
    assert len(set(map(str, LINESTYLES))) == 4


@pytest.mark.parametrize(
    ("meta", "label"),
    [
        ({"law": "algorithm1", "compensate": True, "status": "complete"},
         "Algorithm 1, delay-compensated"),
        ({"law": "sign", "compensate": False, "status": "fault"},
         "sign-function law, uncompensated (partial: fault)"),
        ({"law": "rbf", "status": "complete"}, "rbf"),
        ({"status": None}, "unknown law (partial)"),
    ],
)  # fmt: skip
def test_law_labels(meta, label):
    assert law_label(RunMeta(**meta)) == label


def test_new_figure_lays_out_the_panels_and_hides_the_spare_one():
    fig, axes = new_figure(3)
    assert len(axes) == 3 and len(fig.axes) == 3
    assert [ax.get_xlabel() for ax in axes] == ["", "", "time [s]"]
    fig, axes = new_figure(5)  # two columns, three rows: one spare axis hidden
    assert len(axes) == 5 and len(fig.axes) == 6
    assert sum(ax.get_visible() for ax in fig.axes) == 5
    assert [ax.get_xlabel() for ax in axes] == ["", "", "", "time [s]", "time [s]"]


def test_finish_makes_one_legend_of_distinct_labels_outside_the_axes():
    fig, axes = new_figure(2)
    t = np.linspace(0, 1, 50)
    for ax in axes:
        line(ax, t, t, label="f1")
        line(ax, t, -t, label="f2")
        line(ax, t, 0 * t, label="_hidden")
    finish(fig, axes, "title")
    (legend,) = fig.legends
    assert [tx.get_text() for tx in legend.get_texts()] == ["f1", "f2"]
    assert fig._suptitle.get_text() == "title"
    assert max(ax.get_position().x1 for ax in axes) < 0.95  # room right of the axes


def test_log_limits_show_the_steady_state_under_the_transient():
    _fig, (ax,) = new_figure(1)
    ax.set_yscale("log")
    log_limits(ax, [np.array([10.0, 1e-3, 0.0, np.nan]), np.array([1e-9])])
    lo, hi = ax.get_ylim()
    assert hi == 20.0 and lo == pytest.approx(1e-5)  # at most six decades below the top
    before = ax.get_ylim()
    log_limits(ax, [np.array([0.0, -1.0, np.nan])])  # nothing positive: left as it is
    assert ax.get_ylim() == before


@pytest.mark.parametrize(
    ("fmt", "magic", "date"),
    [
        ("png", b"\x89PNG", b"Software"),
        ("svg", b"<?xml", b"<dc:date>"),
        ("pdf", b"%PDF", b"/CreationDate"),
    ],
)
def test_save_writes_the_format_without_a_date_or_software_stamp(fmt, magic, date):
    fig, (ax,) = new_figure(1)
    line(ax, np.arange(10.0), np.arange(10.0) ** 2, label="a")
    finish(fig, [ax], "t")
    data = save(fig, fmt, 60)
    assert data.startswith(magic) and date not in data
    if fmt != "svg":  # (svg ids are salted per process)
        assert save(fig, fmt, 60) == data


def test_save_refuses_another_format():
    fig, _ = new_figure(1)
    with pytest.raises(ValueError, match="'jpg'") as err:
        save(fig, "jpg", 60)
    assert all(f in str(err.value) for f in FORMATS)


@pytest.mark.parametrize("n", [1, 2, 5, 57, 1000])
@pytest.mark.parametrize("size", [1, 3, 7, 99, 2001])
def test_running_max_equals_scipy_maximum_filter(n: int, size: int) -> None:
    from scipy.ndimage import maximum_filter1d

    rng = np.random.default_rng(n * 7919 + size)
    y = rng.normal(size=n)
    y[rng.random(n) < 0.1] = -np.inf
    np.testing.assert_array_equal(running_max(y, size), maximum_filter1d(y, size=size))


def test_running_max_refuses_an_even_window() -> None:
    with pytest.raises(ValueError, match="odd number of samples ≥ 1, not 4"):
        running_max(np.zeros(5), 4)
