"""One figure comparing a set of runs: laws, and delay compensation off and on.

``elteam run`` with two or more runs (several laws, ``--compensation both``, or
both) writes ``compare.<fmt>``, three panels sharing the time axis:

* the largest ``|Z1|`` over every joint of the team [rad], log scale;
* the largest applied ``|tau|`` over every joint of the team [N·m];
* the largest observer error ``||eta_i - v||`` over the followers [-], log scale
  (what delay compensation changes).

Each law keeps one colour; a delay-compensated run is drawn dashed, an
uncompensated one solid, so "law" and "compensation" read off independently.
Only a small summary of each run (:class:`RunTrace`, a running maximum thinned to
:data:`~toolkit.viz.plotting.BUCKETS` points) is kept, so that comparing long runs
of large teams does not hold their records in memory.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from toolkit.files import write_bytes
from toolkit.viz import plotting
from toolkit.viz.plotting import finish, log_axis, log_limits, new_figure, upper_envelope

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from toolkit.records.record import Record

COMPARISON_FIGURE = "compare"
"""File stem of the comparison figure."""
COMPENSATED_STYLE = (0, (5, 1.5))
"""Line style of a delay-compensated run (uncompensated runs are solid)."""


class RunTrace(NamedTuple):
    """What the comparison figure needs of one run.

    Attributes:
        label: Run label, e.g. ``"paper_pd_comp"``.
        law: Law name.
        compensate: Whether the observer advanced the packets.
        t: Bucket times [s]. Shape (T,), T at most ``plotting.BUCKETS``.
        z1_max: Running maximum of ``max_j |Z1_j|`` over the team [rad]. Shape (T,).
        tau_max: Running maximum of ``max_j |tau_j|`` over the team [N·m]. Shape (T,).
        obs_max: Running maximum of ``max_i ||eta_i - v||`` over the followers [-], or
            ``None`` when the record has no observer signals. Shape (T,).
    """

    label: str
    law: str
    compensate: bool
    t: np.ndarray
    z1_max: np.ndarray
    tau_max: np.ndarray
    obs_max: np.ndarray | None


def _team_max(a: np.ndarray) -> np.ndarray:
    """Row maximum of ``|a|``; a row with no column is 0. Shape (T,)."""
    a = np.abs(np.asarray(a, dtype=float))
    return a.max(axis=1) if a.ndim == 2 and a.shape[1] else np.zeros(len(a))


def trace(record: Record, label: str) -> RunTrace:
    """The summary of ``record`` that :func:`plot_comparison` draws.

    Each curve is the running maximum of the team maximum
    (:func:`~toolkit.viz.plotting.upper_envelope`), so a magnitude does not dive
    to zero at every sign change and every sample lies below it.
    """
    t = np.asarray(record.t, dtype=float)
    sig = record.signals
    tc, z1 = upper_envelope(t, _team_max(record["Z1"]))
    _, tau = upper_envelope(t, _team_max(record["tau"]))
    obs = None
    if "eta" in sig and "v" in sig:
        d = np.asarray(sig["eta"]) - np.asarray(sig["v"])[:, None, :]
        _, obs = upper_envelope(t, _team_max(np.sqrt((d * d).sum(axis=2))))
    meta = record.meta
    return RunTrace(label, str(meta.law), bool(meta.compensate), tc, z1, tau, obs)


def _law_colors(traces: Sequence[RunTrace]) -> dict[str, str]:
    """One colour per law, in order of first appearance."""
    laws = list(dict.fromkeys(tr.law for tr in traces))
    return {law: f"C{k % 10}" for k, law in enumerate(laws)}


def plot_comparison(traces: Sequence[RunTrace]) -> Figure:
    """The three-panel comparison of a run set (see the module docstring).

    Args:
        traces: One summary per run, from :func:`trace`; at least one.

    Returns:
        The figure.
    """
    if not traces:
        raise ValueError("plot_comparison needs at least one run")
    with_obs = any(tr.obs_max is not None for tr in traces)
    fig, axes = new_figure(3 if with_obs else 2, width=8.0, panel_height=2.4)
    colors = _law_colors(traces)
    z1_curves, obs_curves = [], []
    for tr in traces:
        style = {
            "color": colors[tr.law],
            "ls": COMPENSATED_STYLE if tr.compensate else "-",
            "lw": 1.0,
            "label": tr.label,
        }
        z1 = np.maximum(tr.z1_max, 1e-12)
        axes[0].plot(tr.t, z1, **style)
        z1_curves.append(z1)
        axes[1].plot(tr.t, tr.tau_max, **style)
        if with_obs and tr.obs_max is not None:
            obs = np.maximum(tr.obs_max, 1e-12)
            axes[2].plot(tr.t, obs, **style)
            obs_curves.append(obs)
    axes[0].set_ylabel("max |Z1| [rad]")
    axes[0].set_title("tracking error, largest over the team's joints", fontsize=9, loc="left")
    log_axis(axes[0])
    log_limits(axes[0], z1_curves)
    axes[1].set_ylabel("max |τ| [N·m]")
    axes[1].set_title("applied torque, largest over the team's joints", fontsize=9, loc="left")
    if with_obs:
        axes[2].set_ylabel("max ‖η_i − v‖ [-]")
        axes[2].set_title("observer error, largest over the followers", fontsize=9, loc="left")
        log_axis(axes[2])
        log_limits(axes[2], obs_curves)
    laws = ", ".join(plotting.LAW_NAMES.get(law, law) for law in colors)
    both = len({tr.compensate for tr in traces}) > 1
    note = " (dashed: delay-compensated)" if both or any(tr.compensate for tr in traces) else ""
    return finish(fig, axes, f"Runs compared: {laws}{note}")


def write_comparison(
    traces: Sequence[RunTrace], out_dir: str | Path, fmt: str = "png", dpi: int = 130
) -> list[Path]:
    """Write :func:`plot_comparison` as ``compare.<fmt>`` (atomically) into ``out_dir``.

    Args:
        traces: One summary per run; nothing is written for fewer than two.
        out_dir: Folder of the figure.
        fmt: ``"png"``, ``"svg"`` or ``"pdf"``.
        dpi: Resolution of raster output.

    Returns:
        The path written, or nothing.
    """
    traces = [tr for tr in traces if tr.t.size > 1]
    if len(traces) < 2:
        return []
    data = plotting.save(plot_comparison(traces), fmt, dpi)
    return [write_bytes(Path(out_dir) / f"{COMPARISON_FIGURE}.{fmt}", data)]


__all__ = ["COMPARISON_FIGURE", "RunTrace", "plot_comparison", "trace", "write_comparison"]
