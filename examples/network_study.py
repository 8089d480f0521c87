"""Figure and table of the network study (``examples/network_study.toml``).

    elteam sweep examples/network_study.toml --workers 2 --out sweeps/network_study
    python examples/network_study.py sweeps/network_study            # writes network_study.png

Reads the sweep's ``runs.csv`` and, per cell (delay jitter x loss x
compensation), takes the median over the replicates of the steady leader error
(``leader_error_tail``: ``max |q - q_leader|`` over t >= 10 s and every joint)
and of the RMS of Z1 (``rms_z1_tail``). Prints them as a Markdown table and
plots the leader error against the loss rate, one panel per jitter width.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
COMP = {"false": "none", "true": "e^{S T}", "age": "e^{S age}"}
STYLE = {"none": ("tab:red", "o"), "e^{S T}": ("tab:blue", "s"), "e^{S age}": ("tab:green", "^")}
LABEL = {
    "none": "none (the paper)",
    "e^{S T}": r"$e^{S T}$, T = 0.5 s",
    "e^{S age}": r"$e^{S\,age}$",
}


def jitter(cell: str) -> float:
    """Width of the delay's jitter interval [s] (0 for a constant delay)."""
    d = json.loads(cell)
    return 0.0 if not isinstance(d, dict) else round(d["high"] - d["low"], 6)


def loss(cell: str) -> float:
    """Bernoulli loss probability (0 without loss)."""
    d = json.loads(cell)
    return float(d.get("p", 0.0))


def cells(runs_csv: Path) -> dict[tuple[float, float, str], dict[str, float]]:
    """``(jitter [s], loss, compensation) -> medians`` over the replicates."""
    groups: dict[tuple[float, float, str], list[dict]] = defaultdict(list)
    with runs_csv.open(newline="") as fh:
        for row in csv.DictReader(fh):
            if row["status"] != "complete":
                continue
            comp = COMP[row["observer.compensate"].strip('"')]
            groups[(jitter(row["graph.delay"]), loss(row["graph.loss"]), comp)].append(row)
    out = {}
    for key, rows in groups.items():
        out[key] = {
            "leader": statistics.median(float(r["leader_error_tail"]) for r in rows),
            "rms_z1": statistics.median(float(r["rms_z1_tail"]) for r in rows),
            "runs": len(rows),
        }
    return dict(sorted(out.items()))


def table(results: dict) -> str:
    """Markdown table of the medians per cell."""
    lines = [
        "| jitter width [s] | loss | compensation | median leader error [rad] "
        "| median RMS Z1 [rad] |",
        "|---|---|---|---|---|",
    ]
    for (w, p, comp), r in results.items():
        lines.append(f"| {w:g} | {p:.0%} | {comp} | {r['leader']:.3g} | {r['rms_z1']:.3g} |")
    return "\n".join(lines)


def figure(results: dict, path: Path) -> None:
    """Leader error against loss, one panel per jitter width, one line per compensation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    widths = sorted({w for w, _, _ in results})
    fig, axes = plt.subplots(1, len(widths), figsize=(4.2 * len(widths), 3.6), sharey=True)
    for ax, w in zip(axes, widths, strict=True):
        for comp, (colour, marker) in STYLE.items():
            pts = sorted(
                (p, r["leader"]) for (ww, p, c), r in results.items() if ww == w and c == comp
            )
            if pts:
                ax.plot(*zip(*pts, strict=True), color=colour, marker=marker, label=LABEL[comp])
        title = "constant 0.5 s delay" if w == 0 else f"delay uniform in 0.5 ± {w / 2:g} s"
        ax.set(title=title, xlabel="packet loss", yscale="log")
        ax.xaxis.set_major_formatter(matplotlib.ticker.PercentFormatter(1.0))
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("steady leader error [rad]\n(max over t ≥ 10 s, median of runs)")
    axes[-1].legend(title="compensation")
    fig.suptitle("Algorithm 2, paper team: leader tracking under jitter and loss")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path, help="the sweep's output folder (holds runs.csv)")
    ap.add_argument("--png", type=Path, default=HERE / "network_study.png")
    args = ap.parse_args()
    results = cells(args.sweep / "runs.csv")
    print(table(results))
    figure(results, args.png)
    print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
