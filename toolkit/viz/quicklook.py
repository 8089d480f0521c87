"""Quick looks at any recorded signal: :func:`plot_signal` (also ``toolkit.viz.plot_signal``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from toolkit.viz.plotting import (
    color,
    figure_title,
    finish,
    joint_panel,
    line,
    linestyle,
    new_figure,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from toolkit.records.record import Record


def plot_signal(record: Record, name: str) -> Figure:
    """A quick look at any recorded signal: one panel per joint index, or one panel.

    Example: ``plot_signal(record, "qd").savefig("qd.png")``.

    Args:
        record: Recorded run.
        name: A signal of :data:`toolkit.records.record.SIGNALS`, e.g. ``"qd"`` or ``"W_norm"``.

    Returns:
        The figure.

    Raises:
        KeyError: if the record has no such signal (the message lists those it has).
    """
    from toolkit.records.record import SIGNALS

    if name not in record.signals or name == "t":
        raise KeyError(f"no signal {name!r}; the record has {sorted(set(record.signals) - {'t'})}")
    y = record[name]
    desc, unit = SIGNALS.get(name, (name, "-"))
    desc = desc.split(", shape")[0]
    t = record.t
    if y.ndim == 2 and y.shape[1] == record.nv:
        fig, axes = new_figure(record.max_joints)
        for j, ax in enumerate(axes):
            for i in record.followers_with_joint(j):
                line(ax, t, y[:, record.column(i, j)], color=color(i), ls=linestyle(i),
                     label=record.followers[i])  # fmt: skip
            joint_panel(ax, j, f"{name} [{unit}]")
        return finish(fig, axes, figure_title(record.meta, desc))
    fig, (ax,) = new_figure(1, panel_height=2.8)
    flat = y.reshape(y.shape[0], -1)
    for k in range(flat.shape[1]):
        label = record.followers[k] if flat.shape[1] == len(record.followers) else f"{name}[{k}]"
        line(ax, t, flat[:, k], color=color(k), ls=linestyle(k), label=label)
    ax.set_ylabel(f"{name} [{unit}]")
    return finish(fig, [ax], figure_title(record.meta, desc))
