"""The figure of ``elteam compare``: two records of one team overlaid, joint by joint.

One row per joint index: on the left ``q`` of every follower that has the joint,
record A solid and record B dashed in the follower's colour; on the right their
difference ``q_a - q_b`` [rad] on the common span, B read at A's times (linearly
interpolated where the grids differ, :mod:`toolkit.records.compare`). Written as
``compare.<fmt>``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from toolkit.files import write_bytes
from toolkit.records.compare import check_same_team, common_span, on_times, same_grid
from toolkit.viz import plotting
from toolkit.viz.plotting import finish, joint_panel, line, new_figure

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from toolkit.records.record import Record

OVERLAY_FIGURE = "compare"
"""File stem of the overlay figure."""


def plot_overlay(a: Record, b: Record, labels: tuple[str, str] = ("A", "B")) -> Figure:
    """``q`` of records ``a`` and ``b`` per joint, and their difference.

    Raises:
        RecordError: for records of different teams or without a common span.
    """
    check_same_team(a, b)
    rows = common_span(a, b)
    t = a.t[rows]
    qa, qb = a["q"][rows], on_times(b, "q", t, same_grid(a, b, rows))
    joints = a.max_joints
    fig, axes = new_figure(2 * joints, columns=2)
    for k in range(joints):
        left, right = axes[2 * k], axes[2 * k + 1]
        for i in a.followers_with_joint(k):
            col, c = plotting.color(i), a.column(i, k)
            name = a.followers[i]
            line(left, a.t, a["q"][:, c], color=col, label=f"{name} ({labels[0]})")
            line(left, b.t, b["q"][:, c], color=col, linestyle="--", label=f"{name} ({labels[1]})")
            line(right, t, qa[:, c] - qb[:, c], color=col)
        joint_panel(left, k, "q [rad]")
        joint_panel(right, k, "q_A − q_B [rad]")
    return finish(fig, axes, f"{labels[0]} (solid) vs {labels[1]} (dashed): joint positions")


def write_overlay(
    a: Record,
    b: Record,
    out_dir: str | Path,
    fmt: str = "png",
    dpi: int = 130,
    labels: tuple[str, str] = ("A", "B"),
) -> Path:
    """Write :func:`plot_overlay` as ``compare.<fmt>`` (atomically) into ``out_dir``.

    Args:
        a, b: The records.
        out_dir: Folder of the figure (created if missing).
        fmt: One of :data:`~toolkit.viz.plotting.FORMATS`.
        dpi: Resolution of raster output.
        labels: Legend names of the two records.
    """
    data = plotting.save(plot_overlay(a, b, labels), fmt, dpi)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return write_bytes(out / f"{OVERLAY_FIGURE}.{fmt}", data)
