"""The paper's figures of merit, computed from a record alone, over explicit windows.

Each metric is taken over a time window that starts at one of three times
(:class:`~toolkit.scenario.sim.MetricsSpec`, the ``[metrics]`` table of a scenario):

* ``transient`` (default 15 % of the horizon): the largest errors and torques after
  the transient, ``max |Z1|``, ``max |Z2|``, ``max |tau|``;
* ``settled`` (default 25 %): the leader error once the team should track, and the
  torque total variation (the chattering measure);
* ``steady`` (default the last half): RMS of Z1, the steady leader and observer errors.

For the paper's 20 s horizon the defaults are the paper's own 3 s, 5 s and 10 s.
A window that holds fewer than :data:`MIN_WINDOW_SAMPLES` recorded samples (a
short or partial run) gives ``nan``, printed ``n/a``: a handful of samples is not
an RMS or a maximum one should quote. Column headers name the window they use.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from toolkit.records.meta import FaultKind
from toolkit.records.record import Record
from toolkit.scenario import WINDOW_FRACTIONS

MIN_WINDOW_SAMPLES = 100
"""Fewest recorded samples a window needs for its metrics; fewer give ``nan`` (n/a)."""


@dataclass(frozen=True)
class Metrics:
    """Figures of merit of one run. Per-joint lists index joint ``k`` of every follower
    that has it (max or RMS over those followers).

    Attributes:
        law: Control law name.
        compensate: Whether the observer advanced packets by ``e^{S T}``.
        status: ``"complete"``, ``"fault"`` or ``"interrupted"``.
        transient_start: Start of the transient window [s].
        settled_start: Start of the settled window [s].
        steady_start: Start of the steady-state window [s].
        max_z1_transient: ``max |Z1|`` for ``t >= transient_start``, per joint index [rad].
        max_z2_transient: ``max |Z2|`` (``Z2 = q' - r``) for ``t >= transient_start``,
            per joint index [rad/s].
        max_tau_transient: ``max |tau|`` for ``t >= transient_start``, per joint index [N·m].
        leader_error_settled: ``max |q - q_leader|`` for ``t >= settled_start``, per
            joint index [rad].
        torque_tv_settled: Total variation of the applied torque over
            ``t >= settled_start``, summed over joints, mean per follower [N·m].
        rms_z1_steady: RMS of ``Z1`` over ``t >= steady_start``, all joints [rad].
        leader_error_steady: ``max |q - q_leader|`` for ``t >= steady_start``, per
            joint index [rad].
        rms_leader_error_steady: RMS of ``q - q_leader`` for ``t >= steady_start`` [rad].
        observer_error_steady: ``max_i ||eta_i - v||`` for ``t >= steady_start`` [-].
        barrier_violations: Number of barrier crossings: a barrier fault (a law with a
            barrier stops there), plus each time a joint's recorded ``Z1`` left its
            envelope (laws without a barrier run on).
        min_barrier_margin: Smallest ``min(Z1 + ka, kb - Z1)`` over the run [rad].
        min_relative_margin: Smallest margin relative to the half-width, in (0, 1].
        duration: Simulated time [s].
        wall_time: Wall-clock time of the run [s].
        deadline_misses: A deployment's control ticks that finished after the next
            release, over the team; ``None`` for a simulation.
        hop_latency_p99: A deployment's 99th percentile of message hop latency [s]
            (``meta.extra["deploy"]``); ``nan`` for a simulation.
    """

    law: str
    compensate: bool
    status: str
    transient_start: float
    settled_start: float
    steady_start: float
    max_z1_transient: list[float]
    max_z2_transient: list[float]
    max_tau_transient: list[float]
    leader_error_settled: list[float]
    torque_tv_settled: float
    rms_z1_steady: float
    leader_error_steady: list[float]
    rms_leader_error_steady: float
    observer_error_steady: float
    barrier_violations: int
    min_barrier_margin: float
    min_relative_margin: float
    duration: float
    wall_time: float
    deadline_misses: int | None = None
    hop_latency_p99: float = float("nan")

    def to_dict(self) -> dict:
        """Plain-data form (JSON-ready)."""
        return asdict(self)


def window_starts(record: Record) -> dict[str, float]:
    """Start of each metric window [s]: ``transient``, ``settled``, ``steady``.

    Read from the record's scenario (``meta.scenario["metrics"]`` and its
    horizon); a record without a scenario uses its last sample time as the horizon.
    """
    sc = record.meta.scenario or {}
    horizon = (sc.get("sim") or {}).get("horizon")
    if horizon is None:
        horizon = float(record.t[-1]) if record.t.size else 0.0
    given = sc.get("metrics") or {}
    return {
        k: float(given[k]) if given.get(k) is not None else f * float(horizon)
        for k, f in WINDOW_FRACTIONS.items()
    }


def _per_joint_index(record: Record, values: np.ndarray, reduce) -> list[float]:
    """Reduce a (T, nv) array per joint index k over followers that have joint k."""
    out = []
    for k in range(record.max_joints):
        cols = [record.column(i, k) for i in record.followers_with_joint(k)]
        enough = values.shape[0] >= MIN_WINDOW_SAMPLES
        out.append(float(reduce(values[:, cols])) if enough else float("nan"))
    return out


def _window(record: Record, t0: float) -> np.ndarray:
    """Mask of the samples with ``t >= t0``; all false when there are too few of them."""
    w = record.t >= t0 - 1e-12
    if np.count_nonzero(w) < MIN_WINDOW_SAMPLES:
        w[:] = False
    return w


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def _amax(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else float("nan")


def compute_metrics(record: Record) -> Metrics:
    """Figures of merit of a run (see :class:`Metrics`) over its windows.

    Windows with fewer than :data:`MIN_WINDOW_SAMPLES` samples give ``nan``.
    """
    t = record.t
    Z1, q, ql, tau = record["Z1"], record["q"], record["q_leader"], record["tau"]
    ka, kb, tv = record["ka"], record["kb"], record["tau_tv"]
    starts = window_starts(record)
    wt, wm, ws = (_window(record, starts[k]) for k in ("transient", "settled", "steady"))
    err = q - ql
    margin = np.minimum(Z1 + ka, kb - Z1)
    outside = margin <= 0
    exits = int(outside[:1].sum() + (outside[1:] & ~outside[:-1]).sum()) if margin.size else 0
    rel = np.minimum((Z1 + ka) / ka, (kb - Z1) / kb)
    n = len(record.followers)
    tv_after = (tv[-1] - tv[wm][0]).sum() / n if wm.any() else float("nan")
    z2 = record.signals.get("Z2", np.full_like(Z1, np.nan))
    obs_err = float("nan")
    if "eta" in record.signals and "v" in record.signals and ws.any():
        d = record["eta"][ws] - record["v"][ws][:, None, :]
        obs_err = float(np.sqrt((d * d).sum(axis=2)).max())
    meta = record.meta
    deployed = meta.extra.get("deploy") if isinstance(meta.extra.get("deploy"), dict) else None
    misses, hop99 = None, float("nan")
    if deployed is not None:
        misses = int(sum((deployed.get("deadline_misses") or {}).values()))
        p99 = (deployed.get("hop_latency") or {}).get("p99")
        hop99 = float("nan") if p99 is None else float(p99)
    return Metrics(
        law=str(meta.law),
        compensate=bool(meta.compensate),
        status=str(meta.status),
        transient_start=starts["transient"],
        settled_start=starts["settled"],
        steady_start=starts["steady"],
        max_z1_transient=_per_joint_index(record, Z1[wt], _amax),
        max_z2_transient=_per_joint_index(record, z2[wt], _amax),
        max_tau_transient=_per_joint_index(record, tau[wt], _amax),
        leader_error_settled=_per_joint_index(record, err[wm], _amax),
        torque_tv_settled=float(tv_after),
        rms_z1_steady=_rms(Z1[ws]),
        leader_error_steady=_per_joint_index(record, err[ws], _amax),
        rms_leader_error_steady=_rms(err[ws]),
        observer_error_steady=obs_err,
        barrier_violations=int(meta.fault is not None and meta.fault.kind == FaultKind.BARRIER)
        + exits,
        min_barrier_margin=float(margin.min()) if margin.size else float("nan"),
        min_relative_margin=float(rel.min()) if rel.size else float("nan"),
        duration=float(t[-1]) if t.size else 0.0,
        wall_time=float("nan") if meta.wall_time is None else meta.wall_time,
        deadline_misses=misses,
        hop_latency_p99=hop99,
    )


def fmt(x: float | list[float] | bool | int | str, digits: int = 3) -> str:
    """A metric value as printed: 3 significant digits, ``n/a`` for ``nan``, lists with ``/``."""
    if isinstance(x, str):
        return x
    if isinstance(x, list):
        return " / ".join(fmt(v, digits) for v in x)
    if isinstance(x, bool):
        return "on" if x else "off"
    if isinstance(x, int):
        return str(x)
    if x is None or not np.isfinite(x):
        return "n/a"
    return f"{x:.{digits}g}"


COLUMNS = (
    ("law", "law", None),
    ("compensate", "comp.", None),
    ("status", "status", None),
    ("max_z1_transient", "max|Z1| [rad]", "transient"),
    ("rms_z1_steady", "RMS Z1 [rad]", "steady"),
    ("leader_error_steady", "max|q-q_L| [rad]", "steady"),
    ("max_tau_transient", "max|tau| [N·m]", "transient"),
    ("torque_tv_settled", "TV(tau) [N·m]", "settled"),
    ("barrier_violations", "viol.", None),
    ("min_barrier_margin", "min margin [rad]", None),
    ("wall_time", "wall [s]", None),
    ("deadline_misses", "late ticks", None),
    ("hop_latency_p99", "hop p99 [s]", None),
)
"""Columns of the metrics table: (field, header, window or ``None``)."""
DEPLOY_COLUMNS = ("deadline_misses", "hop_latency_p99")
"""Columns only a deployment has: left out of a table without one."""


def _window_label(metrics: Sequence[Metrics], window: str) -> str:
    starts = {round(getattr(m, f"{window}_start"), 9) for m in metrics}
    if len(starts) == 1:
        return f"t≥{fmt(starts.pop(), 4)} s"
    return f"t≥{window} (varies)"


def metrics_rows(metrics: Sequence[Metrics]) -> tuple[list[str], list[list[str]]]:
    """Header and formatted rows of the metrics table.

    Headers of windowed columns say the window, e.g. ``"RMS Z1 [rad] t≥10 s"``;
    per-joint columns list joint 1, joint 2, ... separated by ``/``.
    """
    deployed = any(m.deadline_misses is not None for m in metrics)
    columns = [c for c in COLUMNS if deployed or c[0] not in DEPLOY_COLUMNS]
    header = []
    for key, head, window in columns:
        if window is not None and metrics:
            head = f"{head} {_window_label(metrics, window)}"
        if key in ("max_z1_transient", "leader_error_steady", "max_tau_transient"):
            head += " (j1 / j2 ...)"
        header.append(head)
    rows = []
    for m in metrics:
        d = m.to_dict()
        rows.append(
            [
                "n/a" if d[k] is None else fmt(d[k], 2 if k == "wall_time" else 3)
                for k, _, _ in columns
            ]
        )
    return header, rows


def markdown_cell(text: str) -> str:
    """``text`` safe inside a Markdown table cell: pipes, backslashes, HTML and newlines escaped."""
    out = str(text).replace("\\", "\\\\").replace("|", "\\|")
    out = out.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    for c in "*_`[]":
        out = out.replace(c, "\\" + c)
    return " ".join(out.split())


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table; every cell escaped with :func:`markdown_cell`."""
    lines = ["| " + " | ".join(markdown_cell(h) for h in header) + " |"]
    lines.append("|" + "---|" * len(header))
    lines += ["| " + " | ".join(markdown_cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def format_metrics(metrics: Sequence[Metrics], markdown: bool = False) -> str:
    """The metrics table as aligned plain text, or as a Markdown table."""
    header, rows = metrics_rows(metrics)
    if markdown:
        return markdown_table(header, rows)
    return plain_table(header, rows)


def plain_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """An aligned plain-text table: the header, a rule of dashes, the rows."""
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)
    ]

    def line(cells):
        return "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()

    out = [line(header), line(["-" * w for w in widths])]
    out += [line(r) for r in rows]
    return "\n".join(out)
