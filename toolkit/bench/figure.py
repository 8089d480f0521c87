"""The figure that explains the step loop's speed: µs per step against team size.

Drawn from the bench's own results (the dict :func:`~toolkit.bench.report.save_json`
writes, or that file read back by :func:`read_results`), one panel per pairing of
equal work (:data:`PAIRINGS`): the toolkit and its MuJoCo peer, each team kind (the
2-link arm, the UR5) a line style, with the native ``aba`` floor for reference. Both
axes are logarithmic; the title gives the date, the cores and the load average of the
run, so a figure never stands without the machine it was measured on.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from toolkit.bench.rows import MJ_COMPILED, MJ_STAGES, NATIVE_FLOOR, TOOLKIT, TOOLKIT_ONCE
from toolkit.errors import OutputError, RecordError

__all__ = ["MAX_RESULTS_BYTES", "PAIRINGS", "pairing_figure", "read_results", "write_figure"]

PAIRINGS: tuple[tuple[str, tuple[str, str]], ...] = (
    ("law at every RK4 stage", (TOOLKIT, MJ_STAGES)),
    ("law once per step, held", (TOOLKIT_ONCE, MJ_COMPILED)),
)
"""Panel title, and the (toolkit, MuJoCo) variants of equal work it compares."""

MAX_RESULTS_BYTES = 16 * 2**20
"""Largest results file :func:`read_results` reads [bytes]."""

_STYLES = {"2-link": "-", "ur5": "--"}  # the bench's team names
_COLORS = {0: "C0", 1: "C3"}  # the toolkit, its MuJoCo peer
_SHORT = {0: "toolkit", 1: "MuJoCo"}  # their legend names (the panel's title names the variants)


def read_results(path: str | Path) -> dict[str, Any]:
    """The bench results saved at ``path`` (``elteam bench --json``).

    Raises:
        RecordError: the file is missing, too large, not JSON, or has no ``rows``;
            the message names the file and how to make one.
    """
    import json

    from toolkit.files import InputFileError, read_regular_file

    try:
        data = json.loads(read_regular_file(path, MAX_RESULTS_BYTES))
    except FileNotFoundError:
        raise RecordError(f"{path}: no such bench results file; make one with elteam bench "
                          "--json FILE") from None  # fmt: skip
    except (OSError, InputFileError, ValueError) as exc:
        raise RecordError(f"{path}: not a bench results file ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("rows"), list):
        raise RecordError(f"{path}: no 'rows' list: not what elteam bench --json writes")
    return data


def _series(rows: Sequence[Mapping[str, Any]], team: str, variant: str):
    points = sorted(
        (int(r["n"]), float(r["us_per_step"]))
        for r in rows
        if r.get("team") == team and r.get("variant") == variant and r.get("us_per_step")
    )
    return [n for n, _ in points], [us for _, us in points]


def pairing_figure(results: Mapping[str, Any]):
    """µs per step against the number of arms, a panel per pairing of equal work.

    Args:
        results: The bench's results (``rows`` of ``team``, ``n``, ``variant``,
            ``us_per_step``; ``meta`` for the title).

    Returns:
        A matplotlib ``Figure`` (Agg canvas attached).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = results.get("rows", [])
    teams = [t for t in _STYLES if any(r.get("team") == t for r in rows)]
    sizes = sorted({int(r["n"]) for r in rows if r.get("team") in _STYLES})
    fig = Figure(figsize=(10.0, 5.0))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(PAIRINGS), sharey=True, squeeze=False)[0]
    for ax, (title, pair) in zip(axes, PAIRINGS, strict=True):
        drawn = False
        for team in teams:
            style = _STYLES[team]
            for k, variant in enumerate(pair):
                n, us = _series(rows, team, variant)
                if n:
                    ax.plot(n, us, style, marker="o", ms=4, color=_COLORS[k],
                            label=f"{_SHORT[k]}, {team}")  # fmt: skip
                    drawn = True
            n, us = _series(rows, team, NATIVE_FLOOR)
            if n:
                ax.plot(n, us, style, color="0.55", lw=1, label=f"{NATIVE_FLOOR}, {team}")
        if not drawn:
            ax.text(0.5, 0.5, "not in these results", ha="center", va="center",
                    transform=ax.transAxes)  # fmt: skip
        ax.set_xscale("log", base=2)
        if sizes:
            ax.set_xticks(sizes, [str(n) for n in sizes])
            ax.minorticks_off()
        ax.set_yscale("log")
        ax.set_title(f"{title}\n{pair[0]}  vs  {pair[1]}", fontsize=9)
        ax.set_xlabel("arms in the team")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3,
                  frameon=False)  # below the axes, never over a line  # fmt: skip
    axes[0].set_ylabel("µs per simulated step (1 ms)")
    meta = results.get("meta", {})
    load = meta.get("load_average") or []
    where = f"{meta.get('cpus', '?')} cores, load {load[0]:.2f}" if load else ""
    fig.suptitle(
        f"elteam bench {meta.get('date', '')}: {meta.get('dynamics', '')} path, {where}".strip(),
        fontsize=10,
    )
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.25, top=0.84, wspace=0.08)
    return fig


def write_figure(results: Mapping[str, Any], path: str | Path, dpi: int = 150) -> Path:
    """Draw :func:`pairing_figure` into ``path`` (its suffix: ``.png``, ``.svg``, ``.pdf``).

    Raises:
        OutputError: an unknown suffix, or the file cannot be written.
    """
    from toolkit.files import write_bytes
    from toolkit.viz.plotting import FORMATS, save

    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if fmt not in FORMATS:
        raise OutputError(path, f"give a figure file ending in one of .{', .'.join(FORMATS)}")
    return write_bytes(path, save(pairing_figure(results), fmt, dpi))
