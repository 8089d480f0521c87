"""Drawing helpers shared by the figures: decimation, bucket envelopes, styles, labels.

Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas, not
through :mod:`matplotlib.pyplot`: no global figure registry, no interactive
backend, nothing to leak. Matplotlib is imported inside the functions, so
importing this module stays cheap.

Long signals are thinned for drawing. Lines use min/max decimation
(:func:`minmax_indices`): each bucket of samples keeps its smallest and largest
value, so peaks survive. Bands (:func:`bucket_stats`) draw the min-to-max range
of each bucket as a shaded envelope with the bucket mean as a line, which is how a
chattering torque stays readable: its band, not a solid block of colour.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from toolkit.records.meta import RunMeta

MAX_POINTS = 4000
"""Most points drawn per line."""

BUCKETS = 1500
"""Buckets of a band or an upper envelope (:func:`bucket_stats`)."""

FORMATS = ("png", "svg", "pdf")
"""File formats figures can be written in."""

LINESTYLES = ("-", (0, (5, 1.5)), (0, (5, 1.5, 1, 1.5)), (0, (1.5, 1)))
"""Line styles cycled over followers (solid, dashed, dash-dot, dotted), so that
overlapping curves stay distinguishable, also in black and white."""

LAW_NAMES = {
    "algorithm1": "Algorithm 1",
    "algorithm2": "Algorithm 2",
    "sign": "sign-function law",
}
"""Display names of the built-in laws."""


# --------------------------------------------------------------------------- decimation


def minmax_indices(y: np.ndarray, max_points: int = MAX_POINTS) -> np.ndarray:
    """Sample indices that keep each bucket's extremes, at most ``max_points`` of them.

    The samples are cut into equal buckets; the first and last sample and, per
    bucket, the index of the smallest and of the largest value are kept, in time
    order. So the global minimum and maximum always survive, and a fast
    oscillation keeps its envelope. NaNs are ignored when picking extremes.

    Args:
        y: Samples, shape (T,).
        max_points: Upper bound on the number of indices returned (>= 4).

    Returns:
        Sorted unique indices into ``y``; ``arange(T)`` when ``T <= max_points``.

    Raises:
        ValueError: if ``y`` is not one-dimensional or ``max_points < 4``.
    """
    y = np.asarray(y, dtype=float)
    if y.ndim != 1:
        raise ValueError(f"minmax_indices: y must be 1-D, got shape {y.shape}")
    if max_points < 4:
        raise ValueError(f"minmax_indices: max_points must be >= 4, got {max_points}")
    n = y.shape[0]
    if n <= max_points:
        return np.arange(n)
    size = -(-n // ((max_points - 2) // 2))  # bucket length, ceil
    buckets = -(-n // size)  # every bucket holds at least one real sample
    pad = buckets * size - n
    nan = np.isnan(y)
    lo = np.concatenate([np.where(nan, np.inf, y), np.full(pad, np.inf)])
    hi = np.concatenate([np.where(nan, -np.inf, y), np.full(pad, -np.inf)])
    # Ties go to the first index, so a padded slot is never picked.
    base = np.arange(buckets) * size
    imin = base + lo.reshape(buckets, size).argmin(axis=1)
    imax = base + hi.reshape(buckets, size).argmax(axis=1)
    return np.unique(np.concatenate([[0, n - 1], imin, imax]))


def decimate_minmax(
    t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS
) -> tuple[np.ndarray, np.ndarray]:
    """Thin a line to at most ``max_points`` points, keeping bucket extremes.

    Args:
        t: Sample times [s], shape (T,).
        y: Samples, shape (T,).
        max_points: Most points kept.

    Returns:
        ``(t[idx], y[idx])`` with ``idx`` from :func:`minmax_indices`.
    """
    idx = minmax_indices(y, max_points)
    return np.asarray(t)[idx], np.asarray(y)[idx]


def bucket_stats(
    t: np.ndarray, y: np.ndarray, buckets: int = BUCKETS
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-bucket time, minimum, mean and maximum of a signal.

    Args:
        t: Sample times [s], shape (T,).
        y: Samples, shape (T,).
        buckets: Most buckets; a short signal gives one bucket per sample.

    Returns:
        ``(tc, lo, mean, hi)``, each of shape (B,): the bucket's first sample time
        and its min, mean and max (NaNs ignored; an all-NaN bucket gives NaN).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = y.shape[0]
    if n <= buckets:
        return t, y, y, y
    size = -(-n // buckets)
    b = -(-n // size)
    pad = b * size - n
    yy = np.concatenate([y, np.full(pad, np.nan)]).reshape(b, size)
    with warnings.catch_warnings():  # an all-NaN bucket is NaN, quietly
        warnings.simplefilter("ignore", RuntimeWarning)
        lo, mean, hi = np.nanmin(yy, axis=1), np.nanmean(yy, axis=1), np.nanmax(yy, axis=1)
    return t[::size], lo, mean, hi


# --------------------------------------------------------------------------- figures


def color(i: int) -> str:
    """Colour of follower ``i`` (its arm's colour in every figure)."""
    return f"C{i % 10}"


def linestyle(i: int) -> str:
    """Line style of follower ``i`` (cycles over :data:`LINESTYLES`)."""
    return LINESTYLES[i % len(LINESTYLES)]


def new_figure(
    panels: int, *, width: float = 8.0, panel_height: float = 2.3, columns: int | None = None
) -> tuple[Figure, list[Axes]]:
    """A figure of ``panels`` stacked (or gridded) axes sharing the time axis.

    Args:
        panels: Number of axes.
        width: Figure width [in].
        panel_height: Height of one row of panels [in].
        columns: Columns of the grid; default 1 up to 3 panels, else 2.

    Returns:
        The figure (Agg canvas attached) and its axes, in reading order. Margins
        are fixed by :func:`finish` (a layout engine would cost another draw).
    """
    from matplotlib import rc_context
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    cols = columns or (1 if panels <= 3 else 2)
    rows = -(-panels // cols)
    fig = Figure(figsize=(width if cols == 1 else width * 1.5, 0.9 + panel_height * rows))
    FigureCanvasAgg(fig)
    # Titles sit at the top of their axes (no top ticks, no offset text to clear):
    # placing them by hand saves matplotlib measuring every axis once more per draw.
    with rc_context({"axes.titley": 1.0}):
        grid = fig.subplots(rows, cols, sharex="col", squeeze=False)
    axes = [ax for row in grid for ax in row]
    for ax in axes[panels:]:
        ax.set_visible(False)
    for k, ax in enumerate(axes[:panels]):
        ax.ticklabel_format(axis="y", style="plain", useOffset=False)  # no offset text
        # about five time ticks (0, 5, ... 20 s): each tick is five artists to make and draw
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]))
        ax.grid(True, which="major", alpha=0.3)
        if k + cols >= panels:  # nothing visible below: this panel carries the time axis
            ax.xaxis.set_tick_params(labelbottom=True)
            ax.set_xlabel("time [s]")
    return fig, axes[:panels]


def finish(fig: Figure, axes: Sequence[Axes], title: str, legend: bool = True) -> Figure:
    """Title, one legend for the whole figure right of the axes (never over the data),
    and fixed margins sized from the labels."""
    fig.suptitle(title, fontsize=10)
    labels: list[str] = []
    if legend:
        handles = []
        for ax in axes:
            for h, lb in zip(*ax.get_legend_handles_labels(), strict=True):
                if lb not in labels and not lb.startswith("_"):
                    handles.append(h)
                    labels.append(lb)
        if handles:
            fig.legend(handles, labels, loc="center right", fontsize=8, frameon=False)
    w, h = fig.get_size_inches()
    longest = max((len(line) for lb in labels for line in lb.splitlines()), default=0)
    legend_w = 0.15 + 0.6 + 0.052 * longest if labels else 0.15  # handle + text at 8 pt [in]
    cols = max(1, round(len(axes) / max(1, len({ax.get_position().y0 for ax in axes}))))
    fig.subplots_adjust(
        left=0.85 / w,
        right=1 - legend_w / w,
        bottom=0.55 / h,
        top=1 - 0.7 / h,
        hspace=0.45 * len(axes) / cols / max(h - 1.05, 1.0),
        wspace=0.95 / max(w - 0.85 - legend_w, 1.0) * cols,
    )
    return fig


def line(ax: Axes, t: np.ndarray, y: np.ndarray, **kw: Any) -> None:
    """Plot ``y(t)`` thinned by :func:`decimate_minmax`."""
    tt, yy = decimate_minmax(t, y)
    ax.plot(tt, yy, linewidth=kw.pop("linewidth", 1.0), **kw)


def band(
    ax: Axes,
    t: np.ndarray,
    y: np.ndarray,
    *,
    color: str,
    label: str,
    buckets: int = BUCKETS,
    alpha: float = 0.22,
    **kw: Any,
) -> None:
    """The bucket min-max range of ``y`` shaded, and the bucket mean as a line."""
    tc, lo, mean, hi = bucket_stats(t, y, buckets)
    if np.any(hi > lo):
        ax.fill_between(tc, lo, hi, color=color, alpha=alpha, linewidth=0)
    ax.plot(tc, mean, color=color, linewidth=1.0, label=label, **kw)


ENVELOPE_FRACTION = 0.005
"""Window of :func:`upper_envelope`, as a fraction of the record (0.1 s of 20 s)."""


def running_max(y: np.ndarray, size: int) -> np.ndarray:
    """The maximum over a centred window of ``size`` samples, at every sample.

    The ends are mirrored (``d c b a | a b c d | d c b a``), as
    ``scipy.ndimage.maximum_filter1d`` does by default. Computed with van Herk's
    and Gil-Werman's block scheme, three passes whatever the window: a prefix
    maximum and a suffix maximum inside blocks of ``size`` samples, and one
    comparison per sample.

    Args:
        y: Samples. Shape (n,).
        size: Window length [samples], odd and ≥ 1.

    Returns:
        Shape (n,).
    """
    if size < 1 or size % 2 == 0:
        raise ValueError(f"the window must be an odd number of samples ≥ 1, not {size}")
    y = np.asarray(y, dtype=float)
    half = size // 2
    padded = np.pad(y, (half, half), mode="symmetric") if y.size else y
    blocks = -(-padded.size // size)
    buf = np.full(blocks * size, -np.inf)
    buf[: padded.size] = padded
    grid = buf.reshape(blocks, size)
    prefix = np.maximum.accumulate(grid, axis=1).ravel()
    suffix = np.maximum.accumulate(grid[:, ::-1], axis=1)[:, ::-1].ravel()
    return np.maximum(suffix[: y.size], prefix[size - 1 : size - 1 + y.size])


def upper_envelope(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Running maximum of ``y`` over a centred window of :data:`ENVELOPE_FRACTION` of the
    record, thinned to :data:`BUCKETS` points by bucket maxima.

    On a log scale a magnitude such as ``|Z1|`` dives at every zero crossing; its
    envelope reads as "the error stays below this curve", which is what a bound
    claims. Every sample lies below the curve.
    """
    y = np.asarray(y, dtype=float)
    if y.size == 0:
        return np.asarray(t, float), y
    width = max(1, round(ENVELOPE_FRACTION * y.size))
    env = running_max(np.where(np.isnan(y), -np.inf, y), 2 * (width // 2) + 1)
    env = np.where(np.isinf(env), np.nan, env)
    tc, _, _, hi = bucket_stats(t, env)
    return tc, hi


def envelope_window(t: np.ndarray) -> float:
    """Length of the running-max window of :func:`upper_envelope` on samples ``t`` [s]."""
    if t.size < 2:
        return 0.0
    width = 2 * (max(1, round(ENVELOPE_FRACTION * t.size)) // 2) + 1
    return float(width * (t[-1] - t[0]) / (t.size - 1))


def log_limits(ax: Axes, curves: Sequence[np.ndarray]) -> None:
    """Log-axis limits that show the steady-state error, not only the transient."""
    vals = np.concatenate([np.asarray(c, float).ravel() for c in curves]) if curves else []
    vals = vals[np.isfinite(vals) & (vals > 0)] if len(vals) else vals
    if len(vals) == 0:
        return
    lo = max(float(np.min(vals)) * 0.5, float(np.max(vals)) * 1e-6)
    ax.set_ylim(lo, float(np.max(vals)) * 2.0)


def log_axis(ax: Axes) -> None:
    """Log scale with plain tick labels ("0.01"), one per decade (at most 8)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(numticks=8))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    ax.yaxis.set_minor_locator(NullLocator())  # minor log ticks cost most of a draw


def law_label(meta: RunMeta) -> str:
    """E.g. ``"Algorithm 1, delay-compensated (partial: fault)"``."""
    law = meta.law
    text = LAW_NAMES.get(law, str(law) if law is not None else "unknown law")
    comp = meta.compensate
    if comp is not None:
        text += ", delay-compensated" if comp else ", uncompensated"
    status = meta.status
    if status != "complete":
        text += " (partial)" if status is None else f" (partial: {status})"
    return text


def figure_title(meta: RunMeta, what: str) -> str:
    """A figure's title: ``what`` and the run's :func:`law_label`."""
    return f"{what}: {law_label(meta)}"


def joint_panel(ax: Axes, joint: int, ylabel: str) -> None:
    """Name the panel of joint ``joint`` (0-based, shown from 1) and its y axis."""
    ax.set_title(f"joint {joint + 1}", fontsize=9, loc="left")
    ax.set_ylabel(ylabel)


def save(fig: Figure, fmt: str, dpi: int) -> bytes:
    """Render ``fig`` to bytes in ``fmt`` (see :data:`FORMATS`).

    The figure is left as it is (clearing it costs a sixth of a figure); it is
    freed with its last reference. PNGs are deflated at level 3.
    """
    import io

    if fmt not in FORMATS:
        raise ValueError(f"figure format must be one of {FORMATS}, got {fmt!r}")
    buf = io.BytesIO()
    meta = {"Software": None} if fmt == "png" else {}
    if fmt == "svg":
        meta = {"Date": None}
    elif fmt == "pdf":
        meta = {"CreationDate": None}
    extra = {"pil_kwargs": {"compress_level": 3}} if fmt == "png" else {}
    fig.savefig(buf, format=fmt, dpi=dpi, metadata=meta, **extra)
    return buf.getvalue()
