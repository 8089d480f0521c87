"""Sweep summary: success rates and error percentiles, per axis value and per factor."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.files import write_text
from toolkit.sweep.spec import SweepSpec
from toolkit.sweep.table import format_cell

SUMMARY = "summary.md"


@dataclass(frozen=True)
class AxisSummary:
    """Marginal statistics over one swept axis.

    Attributes:
        path: Axis path.
        rows: One dict per value: ``value``, ``runs``, ``success_rate``,
            ``violation_rate``, ``rms_z1_median``, ``rms_z1_p95``,
            ``leader_error_median``, ``leader_error_p95`` (errors over successful runs [rad]).
    """

    path: str
    rows: tuple[dict[str, Any], ...]


@dataclass(frozen=True)
class SweepSummary:
    """The summary of a sweep.

    Attributes:
        runs: Rows summarised.
        success_rate: Fraction of runs that completed (no barrier violation, no fault).
        tail_start: Start of the tail window of the error metrics [s].
        axes: One entry per grid axis.
        text: The summary as aligned plain text.
        factors: Per-factor tables (law x compensation x delay), see :func:`factor_table`.
    """

    runs: int
    success_rate: float
    tail_start: float
    axes: tuple[AxisSummary, ...]
    text: str
    factors: tuple[FactorTable, ...] = ()


@dataclass(frozen=True)
class FactorTable:
    """Median of one metric per law and compensation setting (rows) and delay (columns).

    Attributes:
        metric: The metric, e.g. ``"leader_error_tail"``.
        title: What the cells are, with the window.
        header: Column headers: ``"law, compensation"``, then one per delay value.
        rows: Formatted cells, one list per (law, compensation).
    """

    metric: str
    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]

    def text(self) -> str:
        """The table as aligned plain text."""
        lines = [list(self.header), *map(list, self.rows)]
        widths = [max(len(r[i]) for r in lines) for i in range(len(self.header))]
        out = [self.title]
        for k, r in enumerate(lines):
            out.append("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
            if k == 0:
                out.append("  ".join("-" * w for w in widths))
        return "\n".join(out)


FACTOR_METRICS = {
    "leader_error_tail": "Median of max |q - q_leader|",
    "rms_z1_tail": "Median of the RMS of Z1",
}
"""Metrics of the per-factor tables, and what their cells are."""


def factor_table(spec: SweepSpec, rows: Sequence[Mapping[str, Any]], metric: str) -> FactorTable:
    """Median of ``metric`` over successful runs, per law x compensation (rows) and delay.

    Each factor is taken from the run when it is swept, else from the base
    scenario; without a swept ``graph.delay`` there is one column.
    """
    delays = next((list(a.values) for a in spec.grid if a.path == "graph.delay"), [None])
    keys = sorted(
        {
            (
                str(axis_value(spec, r, "controller.law")),
                _comp_label(axis_value(spec, r, "observer.compensate")),
            )
            for r in rows
        }
    )
    body = []
    for law, comp in keys:
        sel = [
            r
            for r in rows
            if str(axis_value(spec, r, "controller.law")) == law
            and _comp_label(axis_value(spec, r, "observer.compensate")) == comp
        ]
        cells = [f"{law}, {comp}"]
        for d in delays:
            cell = [r for r in sel if d is None or r.get("graph.delay") == d]
            vals = [r.get(metric) for r in cell if succeeded(r)]
            vals = [v for v in vals if isinstance(v, (int, float)) and math.isfinite(v)]
            cells.append(_g(float(np.median(vals))) if vals else "n/a")
        body.append(tuple(cells))
    head = (
        "law, compensation",
        *(("all runs",) if delays == [None] else (_delay_label(d) for d in delays)),
    )
    title = f"{FACTOR_METRICS[metric]}, t >= {tail_start(spec):g} s [rad], over successful runs"
    return FactorTable(metric, title, head, tuple(body))


def _comp_label(value: Any) -> str:
    """``observer.compensate`` as a table label: ``off``, ``on`` (``e^{S T}``) or ``age``."""
    return "age" if value == "age" else ("on" if value is True or value == "nominal" else "off")


def _delay_label(d: Any) -> str:
    """A ``graph.delay`` grid value as a column head: a number, or a delay model table."""
    if isinstance(d, Mapping):
        args = ", ".join(f"{k}={v}" for k, v in d.items() if k != "kind")
        return f"T {d.get('kind')}({args}) s"
    return f"T = {d:g} s"


def tail_start(spec: SweepSpec) -> float:
    """Start of the base scenario's steady window [s] (the tail metrics' window)."""
    from toolkit.scenario import WINDOW_FRACTIONS

    given = (spec.base.get("metrics") or {}).get("steady")
    horizon = float(spec.base["sim"]["horizon"])
    return float(given) if given is not None else WINDOW_FRACTIONS["steady"] * horizon


def succeeded(row: Mapping[str, Any]) -> bool:
    """Whether a run's row is a success: completed, and no fault recorded (no barrier
    violation, saturation, ...)."""
    return row.get("status") == "complete" and not row.get("fault_kind")


def run_stats(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Counts and rates of a set of rows, and error percentiles over the successful ones.

    Returns:
        ``runs``, ``success_rate``, ``violation_rate`` (barrier faults), and the
        median and 95th percentile of ``rms_z1_tail`` and ``leader_error_tail``
        [rad] (``rms_z1_median``, ``rms_z1_p95``, ``leader_error_median``,
        ``leader_error_p95``); NaN when there is nothing to take them over.
    """
    ok = [r for r in rows if succeeded(r)]

    def pct(key: str, q: float) -> float:
        vals = [r[key] for r in ok if isinstance(r.get(key), (int, float))]
        vals = [v for v in vals if math.isfinite(v)]
        return float(np.percentile(vals, q)) if vals else float("nan")

    n = len(rows)
    return {
        "runs": n,
        "success_rate": len(ok) / n if n else float("nan"),
        "violation_rate": sum(r.get("fault_kind") == "barrier" for r in rows) / n
        if n
        else float("nan"),
        "rms_z1_median": pct("rms_z1_tail", 50),
        "rms_z1_p95": pct("rms_z1_tail", 95),
        "leader_error_median": pct("leader_error_tail", 50),
        "leader_error_p95": pct("leader_error_tail", 95),
    }


def summarize(spec: SweepSpec, rows: Sequence[Mapping[str, Any]]) -> SweepSummary:
    """Success rate and error percentiles, overall and per value of each grid axis."""
    tail = tail_start(spec)
    axes = []
    for a in spec.grid:
        out = []
        for v in a.values:
            key = format_cell(v)
            sel = [r for r in rows if format_cell(r.get(a.path)) == key]
            out.append({"value": v, **run_stats(sel)})
        axes.append(AxisSummary(a.path, tuple(out)))
    overall = run_stats(rows)
    factors = tuple(factor_table(spec, rows, m) for m in FACTOR_METRICS) if rows else ()
    text = "\n\n".join([_format_summary(spec, overall, axes, tail), *(f.text() for f in factors)])
    return SweepSummary(len(rows), overall["success_rate"], tail, tuple(axes), text, factors)


def _g(x: Any) -> str:
    if isinstance(x, float):
        return "n/a" if not math.isfinite(x) else f"{x:.3g}"
    return str(x)


def _format_summary(
    spec: SweepSpec, overall: Mapping[str, Any], axes: Sequence[AxisSummary], tail: float
) -> str:
    header = [
        "axis",
        "value",
        "runs",
        "success",
        "viol.",
        "RMS Z1 med",
        "RMS Z1 p95",
        "lead.err med",
        "lead.err p95",
    ]
    lines = [["(all)", "", *_cells(overall)]]
    for a in axes:
        for r in a.rows:
            lines.append([a.path, format_cell(r["value"]), *_cells(r)])
    widths = [max(len(h), *(len(r[i]) for r in lines)) for i, h in enumerate(header)]

    def fmt(cells: Sequence[str]) -> str:
        return "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()

    head = (
        f"{spec.name}: {overall['runs']} of {spec.n_runs} runs. Errors over successful runs, "
        f"t >= {tail:g} s [rad]: RMS of Z1, and max |q - q_leader| (leader error)."
    )
    return "\n".join([head, fmt(header), fmt(["-" * w for w in widths]), *map(fmt, lines)])


def _cells(s: Mapping[str, Any]) -> list[str]:
    def pct(x):
        return "n/a" if not math.isfinite(x) else f"{100 * x:.0f} %"

    return [
        str(s["runs"]),
        pct(s["success_rate"]),
        pct(s["violation_rate"]),
        *(
            _g(s[k])
            for k in ("rms_z1_median", "rms_z1_p95", "leader_error_median", "leader_error_p95")
        ),
    ]


def write_summary(out: Path, spec: SweepSpec, summary: SweepSummary) -> Path:
    """Write ``summary.md`` (the summary text and the factor tables) into ``out``; its path."""
    from toolkit.records.metrics import markdown_table
    from toolkit.report import md_text

    path = out / SUMMARY
    text = f"# Sweep summary: {md_text(spec.name)}\n\n```\n{summary.text}\n```\n"
    for f in summary.factors:
        text += f"\n## {md_text(f.title)}\n\n{markdown_table(f.header, f.rows)}\n"
    return write_text(path, text)


def axis_value(spec: SweepSpec, row: Mapping[str, Any], path: str) -> Any:
    """A run's value at ``path``: the row's when the path is swept, else the base scenario's."""
    swept = path in (a.path for a in spec.grid) or path in (a.path for a in spec.random)
    return row.get(path) if swept else spec.base_value(path)
