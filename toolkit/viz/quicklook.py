"""Quick looks at any recorded signal (:meth:`toolkit.records.record.Record.plot`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from toolkit.viz.figures import _column, _followers_with_joint, _max_joints, _panel, _title
from toolkit.viz.plotting import color, finish, line, linestyle, new_figure

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from toolkit.records.record import Record


def plot_signal(record: Record, name: str) -> Figure:
    """A quick look at any recorded signal: one panel per joint index, or one panel.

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
    nv = record.meta["joint_offsets"][-1]
    if y.ndim == 2 and y.shape[1] == nv:
        fig, axes = new_figure(_max_joints(record))
        for j, ax in enumerate(axes):
            for i in _followers_with_joint(record, j):
                line(ax, t, y[:, _column(record, i, j)], color=color(i), ls=linestyle(i),
                     label=record.followers[i])  # fmt: skip
            _panel(ax, j, f"{name} [{unit}]")
        return finish(fig, axes, _title(record, desc))
    fig, (ax,) = new_figure(1, panel_height=2.8)
    flat = y.reshape(y.shape[0], -1)
    for k in range(flat.shape[1]):
        label = record.followers[k] if flat.shape[1] == len(record.followers) else f"{name}[{k}]"
        line(ax, t, flat[:, k], color=color(k), ls=linestyle(k), label=label)
    ax.set_ylabel(f"{name} [{unit}]")
    return finish(fig, [ax], _title(record, desc))
