"""Sweep summary plots: error against delay, violations against disturbance."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.sweep.spec import SweepSpec
from toolkit.sweep.summary import axis_value, run_stats, tail_start

FIGURES = ("error_vs_delay.png", "violations_vs_disturbance.png")
"""Figure files a sweep may write."""


def write_sweep_figures(
    spec: SweepSpec, rows: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike
) -> list[Path]:
    """Summary plots, each only when its axis is swept (on the grid).

    * ``error_vs_delay.png``: median (markers) and p95 (dotted) of the tail leader
      error and of the tail RMS of Z1 against ``graph.delay``, one curve per law
      and compensation setting (successful runs);
    * ``violations_vs_disturbance.png``: barrier-violation rate and failure rate
      against ``sim.disturbance`` (grid values, or 8 bins of random draws).
    """
    out = Path(out_dir)
    files = []
    grid = {a.path: a for a in spec.grid}
    numeric = "graph.delay" in grid and not any(
        isinstance(d, Mapping) for d in grid["graph.delay"].values
    )  # delay models (jitter) have their own study figure: examples/network_study.py
    if numeric and rows:
        files.append(_error_vs_delay(spec, rows, list(grid["graph.delay"].values), out))
    rand = {a.path: a for a in spec.random}
    if ("sim.disturbance" in grid or "sim.disturbance" in rand) and rows:
        files.append(_violations_vs_disturbance(spec, rows, out))
    return files


def _error_vs_delay(
    spec: SweepSpec, rows: Sequence[Mapping[str, Any]], delays: list[Any], out: Path
) -> Path:
    """``error_vs_delay.png``: median and p95 errors per law and compensation, against delay."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2), layout="constrained")
    axes = fig.subplots(1, 2)
    groups = sorted(
        {
            (
                str(axis_value(spec, r, "controller.law")),
                bool(axis_value(spec, r, "observer.compensate")),
            )
            for r in rows
        }
    )
    colors = {law: f"C{k}" for k, law in enumerate(sorted({g[0] for g in groups}))}
    for law, comp in groups:
        sel = [
            r
            for r in rows
            if str(axis_value(spec, r, "controller.law")) == law
            and bool(axis_value(spec, r, "observer.compensate")) == comp
        ]
        stats = [run_stats([r for r in sel if r.get("graph.delay") == d]) for d in delays]
        label = f"{law}, {'compensated' if comp else 'uncompensated'}"
        style = {"marker": "s", "ls": "-"} if comp else {"marker": "o", "ls": "-.", "mfc": "none"}
        for ax, key in zip(axes, ("leader_error", "rms_z1"), strict=True):
            y = [s[f"{key}_median"] for s in stats]
            ax.plot(delays, y, color=colors[law], label=label, **style)
            y95 = [s[f"{key}_p95"] for s in stats]
            ax.plot(delays, y95, color=colors[law], ls=":", lw=1, alpha=0.7)
    tail = tail_start(spec)
    for ax, title in zip(
        axes,
        (f"max |q - q_leader|, t >= {tail:g} s [rad]", f"RMS of Z1, t >= {tail:g} s [rad]"),
        strict=True,
    ):
        ax.set_yscale("log")
        ax.set_xlabel("delay T on every edge [s]")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(
        f"{spec.name}: median (markers) and p95 (dotted) over successful runs; "
        "compensated: squares, uncompensated: circles"
    )
    path = out / "error_vs_delay.png"
    fig.savefig(path, dpi=120)
    return path


def _violations_vs_disturbance(
    spec: SweepSpec, rows: Sequence[Mapping[str, Any]], out: Path
) -> Path:
    """``violations_vs_disturbance.png``: violation and failure rates per law."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4.2), layout="constrained")
    ax = fig.subplots()
    laws = sorted({str(axis_value(spec, r, "controller.law")) for r in rows})
    for law in laws:
        sel = [r for r in rows if str(axis_value(spec, r, "controller.law")) == law]
        xs, bins = _disturbance_bins(spec, sel)
        stats = [run_stats(b) for b in bins]
        (line,) = ax.plot(
            xs, [s["violation_rate"] for s in stats], "o-", label=f"{law}: barrier violations"
        )
        ax.plot(
            xs,
            [1 - s["success_rate"] for s in stats],
            "--",
            color=line.get_color(),
            label=f"{law}: any failure",
        )
    ax.set_xlabel("disturbance fraction f")
    ax.set_ylabel("rate")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{spec.name}: constraint violations")
    path = out / "violations_vs_disturbance.png"
    fig.savefig(path, dpi=120)
    return path


def _disturbance_bins(
    spec: SweepSpec, rows: Sequence[Mapping[str, Any]]
) -> tuple[list[float], list[list[Mapping[str, Any]]]]:
    grid = {a.path: a for a in spec.grid}
    if "sim.disturbance" in grid:
        xs = [float(v) for v in grid["sim.disturbance"].values]
        return xs, [[r for r in rows if r.get("sim.disturbance") == x] for x in xs]
    vals = np.array([float(r["sim.disturbance"]) for r in rows])
    edges = np.linspace(vals.min(), vals.max(), 9) if vals.size else np.zeros(2)
    idx = np.clip(np.searchsorted(edges, vals, side="right") - 1, 0, len(edges) - 2)
    xs = list((edges[:-1] + edges[1:]) / 2)
    return xs, [[r for r, k in zip(rows, idx, strict=True) if k == b] for b in range(len(xs))]
