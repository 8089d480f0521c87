"""How far two records of the same team are apart: the numbers of ``elteam compare``.

:func:`compare_records` takes two records of one team (the same followers, each
with the same number of joints; e.g. a simulated run and a deployment, or one
scenario under two laws) and gives, per follower, the largest and the RMS joint
position difference ``q_a - q_b`` [rad], the largest tracking error difference
``Z1_a - Z1_b`` [rad] and, when both hold ``eta``, the largest leader-estimate
difference ``|eta_a - eta_b|`` (largest component) [-].

The time grids may differ (a deployment's samples are not the simulator's): the
records are compared on their common span, at A's sample times inside it, with
B's signals linearly interpolated onto those times (per column,
:func:`numpy.interp`); where B's samples are A's, B is read as is, with no
interpolation. The figure of the same comparison is :mod:`toolkit.viz.overlay`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolkit.errors import RecordError
from toolkit.records.metrics import fmt, markdown_table, plain_table
from toolkit.records.record import Record


@dataclass(frozen=True)
class Comparison:
    """Two records' differences, per follower (``nan`` where a record lacks the signal).

    Attributes:
        followers: Follower names, in team order.
        joints: Joints of each follower.
        t_start: Start of the compared span [s].
        t_end: End of the compared span [s].
        samples: A's samples in the span (the times compared).
        interpolated: Whether B was interpolated onto A's times (their grids differ).
        max_q: ``max |q_a - q_b|`` over the follower's joints and the span [rad].
        rms_q: RMS of ``q_a - q_b`` over the follower's joints and the span [rad].
        max_z1: ``max |Z1_a - Z1_b|`` [rad].
        max_eta: ``max |eta_a - eta_b|`` over the leader state's components [-], or
            ``None`` when a record has no ``eta``.
    """

    followers: tuple[str, ...]
    joints: tuple[int, ...]
    t_start: float
    t_end: float
    samples: int
    interpolated: bool
    max_q: tuple[float, ...]
    rms_q: tuple[float, ...]
    max_z1: tuple[float, ...]
    max_eta: tuple[float, ...] | None


def check_same_team(a: Record, b: Record) -> None:
    """Refuse two records of different teams.

    Raises:
        RecordError: naming the followers or the follower whose joints differ.
    """
    if a.followers != b.followers:
        raise RecordError(f"the records have different followers: {a.followers} and {b.followers}")
    for i, name in enumerate(a.followers):
        if a.n_joints(i) != b.n_joints(i):
            raise RecordError(
                f"follower {name} has {a.n_joints(i)} joints in one record and "
                f"{b.n_joints(i)} in the other"
            )


def common_span(a: Record, b: Record) -> np.ndarray:
    """Indices of A's samples inside B's time span (the times compared).

    Raises:
        RecordError: if the spans do not overlap in at least one sample.
    """
    ta, tb = a.t, b.t
    if ta.size == 0 or tb.size == 0:
        raise RecordError("a record holds no samples")
    tol = 1e-9 * max(1.0, abs(float(tb[-1])))
    rows = np.flatnonzero((ta >= tb[0] - tol) & (ta <= tb[-1] + tol))
    if rows.size == 0:
        raise RecordError(
            f"the records' times do not overlap: [{ta[0]:g}, {ta[-1]:g}] s and "
            f"[{tb[0]:g}, {tb[-1]:g}] s"
        )
    return rows


def same_grid(a: Record, b: Record, rows: np.ndarray) -> np.ndarray | None:
    """B's row of each of A's ``rows`` when B has exactly those sample times, else ``None``."""
    tb = b.t
    k = np.searchsorted(tb, a.t[rows])
    if np.all(k < tb.size) and np.array_equal(tb[np.minimum(k, tb.size - 1)], a.t[rows]):
        return k
    return None


def on_times(b: Record, name: str, t: np.ndarray, rows_b: np.ndarray | None) -> np.ndarray:
    """B's signal ``name`` at times ``t``: its rows ``rows_b`` if given, else linearly
    interpolated per column. Shape ``(len(t), ...)`` as the signal's trailing shape."""
    x = b[name]
    if rows_b is not None:
        return x[rows_b]
    flat = x.reshape(x.shape[0], -1)
    out = np.column_stack([np.interp(t, b.t, flat[:, c]) for c in range(flat.shape[1])])
    return out.reshape((t.size, *x.shape[1:]))


def _per_follower(a: Record, diff: np.ndarray, reduce) -> tuple[float, ...]:
    """``reduce`` of the per-joint difference ``diff`` over each follower's joints."""
    return tuple(float(reduce(diff[:, a.joints(i)])) for i in range(len(a.followers)))


def compare_records(a: Record, b: Record) -> Comparison:
    """The differences of records ``a`` and ``b`` on their common span (module docstring).

    Raises:
        RecordError: for different teams (naming the mismatch), a record without ``q``,
            or records whose times do not overlap.
    """
    check_same_team(a, b)
    for rec, label in ((a, "A"), (b, "B")):
        if "q" not in rec.signals:
            raise RecordError(f"record {label} holds no joint positions q")
    rows = common_span(a, b)
    rows_b = same_grid(a, b, rows)
    t = a.t[rows]

    def diff(name: str) -> np.ndarray | None:
        if name not in a.signals or name not in b.signals:
            return None
        return a[name][rows] - on_times(b, name, t, rows_b)

    dq = diff("q")
    dz = diff("Z1")
    de = diff("eta")
    n = len(a.followers)
    nan = tuple(math.nan for _ in range(n))
    return Comparison(
        followers=tuple(a.followers),
        joints=tuple(a.n_joints(i) for i in range(n)),
        t_start=float(t[0]),
        t_end=float(t[-1]),
        samples=int(t.size),
        interpolated=rows_b is None,
        max_q=_per_follower(a, np.abs(dq), np.max),
        rms_q=_per_follower(a, dq, lambda x: np.sqrt(np.mean(x * x))),
        max_z1=nan if dz is None else _per_follower(a, np.abs(dz), np.max),
        max_eta=None if de is None else tuple(float(np.abs(de[:, i]).max()) for i in range(n)),
    )


def comparison_rows(c: Comparison) -> tuple[list[str], list[list[str]]]:
    """Header and formatted rows of the comparison table, one row per follower."""
    span = f"t∈[{fmt(c.t_start, 4)}, {fmt(c.t_end, 4)}] s"
    header = ["follower", "joints", f"max|Δq| [rad] {span}", "RMS Δq [rad]", "max|ΔZ1| [rad]"]
    if c.max_eta is not None:
        header.append("max|Δη| [-]")
    rows = []
    for i, name in enumerate(c.followers):
        row = [name, str(c.joints[i]), fmt(c.max_q[i]), fmt(c.rms_q[i]), fmt(c.max_z1[i])]
        if c.max_eta is not None:
            row.append(fmt(c.max_eta[i]))
        rows.append(row)
    return header, rows


def format_comparison(c: Comparison, markdown: bool = False) -> str:
    """The comparison table as aligned plain text (with a line saying how B was read),
    or as a Markdown table."""
    header, rows = comparison_rows(c)
    if markdown:
        return markdown_table(header, rows)
    how = "interpolated onto A's times" if c.interpolated else "at A's times (same samples)"
    return plain_table(header, rows) + f"\n{c.samples} samples compared; B {how}"


__all__ = [
    "Comparison",
    "check_same_team",
    "common_span",
    "compare_records",
    "comparison_rows",
    "format_comparison",
    "on_times",
    "same_grid",
]
