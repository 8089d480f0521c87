"""Figures of one run, drawn from its record alone (Section 4 of the paper, made readable).

Every figure is made from a :class:`toolkit.records.record.Record`, never from the
simulator, so a saved results file can be plotted again at any time. One file
per figure, one panel per joint index; followers keep one colour in every figure
(their leader curve too), and labels name them plainly: "f4, joint 1".

=================  =====================================================================
file               what it shows
=================  =====================================================================
``tracking``       q of every follower against its leader output ``q_leader``
``z1``             ``|Z1|`` on a log scale, with the nearest barrier ``min(ka, kb)`` and
                   any thresholds (the paper's: 0.1 rad and 0.05 rad after 3 s)
``z2``             ``|Z2| = |q' - r|`` on a log scale, with its thresholds
``torques``        applied torque: per follower the min-max band and the mean; with a
                   zoom column when a law chatters; dotted saturation limits
``weights``        the network weight norms ``||W_hat_i||``
``observer``       the observer error ``||eta_i - v||`` on a log scale
=================  =====================================================================

Joint indices passed to the functions are 0-based; titles, labels and file names
count joints from 1, as the paper does.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from toolkit.files import write_bytes
from toolkit.viz import plotting
from toolkit.viz.plotting import (
    band,
    color,
    decimate_minmax,
    figure_title,
    finish,
    joint_panel,
    line,
    linestyle,
    log_axis,
    log_limits,
    minmax_indices,
    new_figure,
    upper_envelope,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from toolkit.claims import Threshold
    from toolkit.records.record import Record

__all__ = [
    "DPI",
    "FIGURES",
    "decimate_minmax",
    "follower_file_names",
    "minmax_indices",
    "plot_observer_error",
    "plot_torques",
    "plot_tracking",
    "plot_weights",
    "plot_z1",
    "plot_z2",
    "write_figures",
]

DPI = 130
"""Resolution of written PNGs [dots per inch]."""

ZOOM_SPAN = 0.05
"""Length of the zoom window of a chattering torque [s]."""

CHATTER_BUCKETS = 250
"""Time buckets of a chattering torque's band: its mean line is then the torque
averaged over about ``horizon / 250`` (80 ms on 20 s), the torque the arm feels."""


# --------------------------------------------------------------------------- helpers


def _thresholds(ax: Axes, ths: Sequence[Threshold], signal: str, joint: int, t_end: float) -> list:
    drawn = []
    styles = ((0, (1, 1.2)), (0, (4, 1, 1, 1, 1, 1)), (0, (2, 2)))
    for k, th in enumerate(ths):
        if th.signal == signal and th.joint in (None, joint) and th.start < t_end:
            ax.hlines(th.value, th.start, t_end, colors="black", lw=1.4,
                      linestyles=styles[k % len(styles)], label=th.label)  # fmt: skip
            drawn.append(np.array([th.value]))
    return drawn


# --------------------------------------------------------------------------- figures


def plot_tracking(record: Record) -> Figure:
    """Joint positions of every follower against its leader output (Figs 3-4, 15-16).

    Each follower's ``q`` is solid in its colour; its leader output ``q_leader``
    dashed in the same colour. When every follower tracks the same curve it is
    drawn once, dashed black.

    Returns:
        The figure: one panel per joint index, positions [rad] against time [s].
    """
    p = record.max_joints
    fig, axes = new_figure(p)
    t = record.t
    for j, ax in enumerate(axes):
        have = record.followers_with_joint(j)
        leaders = [record["q_leader"][:, record.column(i, j)] for i in have]
        shared = all(np.array_equal(leaders[0], y, equal_nan=True) for y in leaders)
        for i, y_l in zip(have, leaders, strict=True):
            c = record.column(i, j)
            name = record.followers[i]
            line(ax, t, record["q"][:, c], color=color(i), ls=linestyle(i), label=name)
            if not shared:
                line(ax, t, y_l, color=color(i), ls=(0, (8, 4)), linewidth=2.2, alpha=0.35,
                     label=f"leader of {record.followers[i]}")  # fmt: skip
        if shared:
            line(ax, t, leaders[0], color="black", ls=(0, (4, 2)), label="leader")
        joint_panel(ax, j, "q [rad]")
    return finish(fig, axes, figure_title(record.meta, "Joint positions and leader"))


def _magnitude_figure(
    record: Record, signal: str, unit: str, ths: Sequence[Threshold], barrier: bool
) -> Figure:
    p = record.max_joints
    fig, axes = new_figure(p)
    t = record.t
    t_end = float(t[-1]) if t.size else 0.0
    for j, ax in enumerate(axes):
        curves = []
        have = record.followers_with_joint(j)
        for i in have:
            c = record.column(i, j)
            tc, hi = upper_envelope(t, np.abs(record[signal][:, c]))
            ax.plot(tc, hi, color=color(i), ls=linestyle(i), lw=1.0, label=record.followers[i])
            curves.append(hi)
        if barrier:
            curves += _barriers(ax, record, have, j)
        curves += _thresholds(ax, ths, signal, j, t_end)
        log_axis(ax)
        log_limits(ax, curves)
        joint_panel(ax, j, f"|{signal}| [{unit}]")
    what = {"Z1": "Tracking error |Z1| = |q - q_r|", "Z2": "Velocity error |Z2| = |q' - r|"}
    window = plotting.envelope_window(t)
    title = figure_title(record.meta, what[signal]) + f" (running max over {window:.2g} s)"
    return finish(fig, axes, title)


def _barriers(ax: Axes, record: Record, have: Sequence[int], joint: int) -> list[np.ndarray]:
    """The nearest barrier ``min(ka, kb)`` of each follower; once, in black, when shared."""
    t = record.t
    bounds = [np.minimum(record["ka"][:, c], record["kb"][:, c])
              for c in (record.column(i, joint) for i in have)]  # fmt: skip
    shared = all(np.allclose(bounds[0], b, rtol=1e-12, atol=0) for b in bounds)
    out = []
    for k, (i, b) in enumerate(zip(have, bounds, strict=True)):
        if shared and k > 0:
            break
        tb, kb = plotting.bucket_stats(t, b)[0], plotting.bucket_stats(t, b)[1]
        label = "barrier min(ka, kb)" if shared else f"barrier of {record.followers[i]}"
        ax.plot(tb, kb, color="black" if shared else color(i), lw=0.9, alpha=0.6 if shared
                else 0.5, ls=(0, (8, 4)), label=label)  # fmt: skip
        out.append(kb)
    return out


def plot_z1(record: Record, thresholds: Sequence[Threshold] = ()) -> Figure:
    """``|Z1|`` per joint on a log scale with the barrier and thresholds (Figs 5-6, 9-12).

    Each follower's ``|Z1|`` is drawn as its upper envelope (the largest value in
    each of :data:`~toolkit.viz.plotting.BUCKETS` time buckets), so the figure
    reads as "below this curve"; the dashed curve of its colour is the nearest
    barrier ``min(ka, kb)``.

    Args:
        record: Recorded run.
        thresholds: Bounds to draw (dotted black), e.g. the paper's.

    Returns:
        The figure, ``|Z1|`` [rad] against time [s].
    """
    return _magnitude_figure(record, "Z1", "rad", thresholds, barrier=True)


def plot_z2(record: Record, thresholds: Sequence[Threshold] = ()) -> Figure:
    """``|Z2| = |q' - r|`` per joint on a log scale, with thresholds (Figs 17-18).

    Returns:
        The figure, ``|Z2|`` [rad/s] against time [s].
    """
    return _magnitude_figure(record, "Z2", "rad/s", thresholds, barrier=False)


def chatters(record: Record, start: float | None = None) -> bool:
    """True when some applied torque flips direction at more than a third of its moves.

    Args:
        record: Recorded run.
        start: Look at ``t >= start`` [s]; default the last half of the record.
    """
    t = record.t
    if t.size < 10:
        return False
    start = float(t[-1]) / 2 if start is None else start
    d = np.sign(np.diff(record["tau"][t >= start], axis=0))
    if d.shape[0] < 3:
        return False
    moving = (d[1:] != 0) & (d[:-1] != 0)  # a saturated torque does not move
    flips = (d[1:] * d[:-1] < 0).sum(axis=0) / np.maximum(moving.sum(axis=0), 1)
    return bool(np.any((flips > 1 / 3) & (moving.mean(axis=0) >= 0.05)))


def _saturation(ax: Axes, record: Record, have: Sequence[int], joint: int) -> None:
    """Dotted effort limits; named in a corner instead when far outside the data."""
    limits = record.meta.effort_limit
    if limits is None:
        return
    peak = max(float(np.nanmax(np.abs(record["tau"][:, record.column(i, joint)]), initial=0))
               for i in have)  # fmt: skip
    seen: list[float] = []
    for i in have:
        c = record.column(i, joint)
        lim = limits[c] if c < len(limits) else None
        if lim is None or not np.isfinite(lim) or any(np.isclose(lim, s) for s in seen):
            continue
        seen.append(float(lim))
    near = [lim for lim in seen if lim <= 1.5 * peak]
    for lim in near:
        for sgn in (1.0, -1.0):
            ax.axhline(sgn * lim, color="0.35", ls=":", lw=1.0, label="saturation limit")
    far = [lim for lim in seen if lim > 1.5 * peak]
    if far:
        text = "limit " + ", ".join(f"±{lim:g}" for lim in sorted(far)) + " N·m (off scale)"
        ax.text(0.99, 0.96, text, transform=ax.transAxes, ha="right", va="top", fontsize=7,
                color="0.35")  # fmt: skip


def plot_torques(record: Record) -> Figure:
    """Applied (saturated) torque per joint (Figs 7-8, 13-14, 19-20).

    Each follower is a shaded band (the min-max range of every time bucket) and a
    line (the bucket mean), so a chattering torque reads as its band, and
    overlapping followers stay visible. When some torque chatters (see
    :func:`chatters`) a second column zooms on :data:`ZOOM_SPAN` seconds of raw
    samples at the start of the record's last half.

    Returns:
        The figure, ``tau`` [N·m] against time [s].
    """
    p = record.max_joints
    t = record.t
    zoom = chatters(record)
    fig, axes = new_figure(2 * p if zoom else p, columns=2 if zoom else None)
    mains = axes[::2] if zoom else axes
    for j, ax in enumerate(mains):
        have = record.followers_with_joint(j)
        for i in have:
            band(ax, t, record["tau"][:, record.column(i, j)], color=color(i),
                 label=record.followers[i], ls=linestyle(i), buckets=CHATTER_BUCKETS if zoom
                 else plotting.BUCKETS, alpha=0.05 if zoom else 0.22)  # fmt: skip
        _saturation(ax, record, have, j)
        joint_panel(ax, j, "τ [N·m]")
        if zoom:
            zax = axes[2 * j + 1]
            t0 = float(t[-1]) / 2
            sel = (t >= t0) & (t <= t0 + ZOOM_SPAN)
            for i in have:
                zax.plot(t[sel], record["tau"][sel, record.column(i, j)], color=color(i),
                         lw=0.7, ls=linestyle(i), marker=".", ms=2)  # fmt: skip
            zax.set_title(f"joint {j + 1}, zoom on {t0:g}-{t0 + ZOOM_SPAN:g} s (raw samples)",
                          fontsize=9, loc="left")  # fmt: skip
            zax.set_ylabel("τ [N·m]")
            zax.set_xlim(t0, t0 + ZOOM_SPAN)  # the zoom column shares only its own time axis
    what = "Applied torque (band: min-max per time bucket, line: bucket mean)"
    if zoom:
        what = "Chattering torque (band: min-max per time bucket, line: bucket mean; right: zoom)"
    title = figure_title(record.meta, what)
    return finish(fig, axes, title)


def plot_weights(record: Record) -> Figure:
    """Norms of the network weights ``||W_hat_i||_F`` of every follower (learning).

    Returns:
        The figure, the Frobenius norm [-] against time [s].
    """
    fig, (ax,) = new_figure(1, panel_height=2.8)
    t = record.t
    for i, name in enumerate(record.followers):
        line(ax, t, record["W_norm"][:, i], color=color(i), ls=linestyle(i), label=name)
    ax.set_ylabel("‖Ŵ_i‖_F [-]")
    return finish(fig, [ax], figure_title(record.meta, "Network weight norms"))


def observer_error(record: Record) -> np.ndarray:
    """``||eta_i - v||`` per follower. Shape (T, n)."""
    d = record["eta"] - record["v"][:, None, :]
    return np.sqrt((d * d).sum(axis=2))


def plot_observer_error(record: Record) -> Figure:
    """The observer's estimation error ``||eta_i - v||`` per follower, log scale.

    Without delay compensation a follower k hops from the leader lags by about
    ``k T``, so its error stays large; with compensation it decays.

    Returns:
        The figure, the error [-] (units of the leader state) against time [s].
    """
    fig, (ax,) = new_figure(1, panel_height=2.8)
    t = record.t
    err = observer_error(record)
    curves = []
    for i, name in enumerate(record.followers):
        tc, hi = upper_envelope(t, err[:, i])
        ax.plot(tc, hi, color=color(i), ls=linestyle(i), lw=1.0, label=name)
        curves.append(hi)
    log_axis(ax)
    log_limits(ax, curves)
    ax.set_ylabel("‖η_i − v‖ [-]")
    window = plotting.envelope_window(t)
    title = figure_title(record.meta, f"Observer error (running max over {window:.2g} s)")
    return finish(fig, [ax], title)


# --------------------------------------------------------------------------- batch

FIGURES = ("tracking", "z1", "z2", "torques", "weights", "observer")
"""Figures :func:`write_figures` writes, in order (file stems)."""

_NEEDS = {
    "tracking": {"q", "q_leader"},
    "z1": {"Z1", "ka", "kb"},
    "z2": {"Z2"},
    "torques": {"tau"},
    "weights": {"W_norm"},
    "observer": {"eta", "v"},
}


def _safe_name(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._-")
    return s or "follower"


def follower_file_names(record: Record) -> list[str]:
    """Filename-safe, unique follower names, in team order.

    Characters other than letters, digits, ``_``, ``.`` and ``-`` become ``_``;
    a name that collides with an earlier one gets ``_{index}`` (1-based) appended.
    """
    out: list[str] = []
    for i, name in enumerate(record.followers):
        s = _safe_name(str(name))
        if s in out:
            s = f"{s}_{i + 1}"
        out.append(s)
    return out


def render(record: Record, stem: str, thresholds: Sequence[Threshold] = ()) -> Figure:
    """The figure named ``stem`` (one of :data:`FIGURES`)."""
    if stem == "z1":
        return plot_z1(record, thresholds)
    if stem == "z2":
        return plot_z2(record, thresholds)
    return {
        "tracking": plot_tracking,
        "torques": plot_torques,
        "weights": plot_weights,
        "observer": plot_observer_error,
    }[stem](record)


def write_figures(
    record: Record,
    out_dir: str | Path,
    prefix: str = "",
    dpi: int = DPI,
    fmt: str = "png",
    thresholds: Sequence[Threshold] = (),
    progress=None,
    stems: Sequence[str] | None = None,
) -> list[Path]:
    """Write the figures of a run (see :data:`FIGURES`), one file each.

    Figures whose signals the record lacks are skipped (a record with no sample
    gives none). Each figure is written atomically and released.

    Args:
        record: Recorded run, complete or partial.
        out_dir: Folder, created if missing.
        prefix: Prepended to every file name.
        dpi: Resolution of raster output [dots per inch].
        fmt: ``"png"``, ``"svg"`` or ``"pdf"``.
        thresholds: Bounds drawn on the ``z1`` and ``z2`` figures.
        progress: Called with each written path, e.g. for a progress line.
        stems: Write only these of :data:`FIGURES` (default: all of them).

    Returns:
        Paths written, in the order of :data:`FIGURES`.

    Raises:
        ValueError: for an unknown ``fmt`` or stem.
    """
    if fmt not in plotting.FORMATS:
        raise ValueError(f"figure format must be one of {plotting.FORMATS}, got {fmt!r}")
    unknown = sorted(set(stems or ()) - set(FIGURES))
    if unknown:
        raise ValueError(f"unknown figures {unknown}; the figures are {list(FIGURES)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    have = set(record.signals)
    written: list[Path] = []
    if record.t.size < 2:
        return written
    for stem in FIGURES:
        if (stems is not None and stem not in stems) or not _NEEDS[stem] <= have:
            continue
        data = plotting.save(render(record, stem, thresholds), fmt, dpi)
        path = write_bytes(out / f"{prefix}{stem}.{fmt}", data)
        written.append(path)
        if progress is not None:
            progress(path)
    return written
