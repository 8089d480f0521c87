"""``report.md``: the run report, valid Markdown that renders on any CommonMark viewer.

The report holds the metrics table (with the window of each column), the paper's
claims table when the scenario is the paper's (:mod:`toolkit.claims`, from the same
numbers), the key figures of every run embedded as images, and the files written.
Every text that comes from a scenario (its name, description, follower names,
fault messages) is escaped: a name like ``<img src=x onerror=...>`` lands as text,
never as HTML.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import quote

from toolkit.records.meta import Fault
from toolkit.records.metrics import Metrics, fmt, format_metrics, markdown_cell, markdown_table

if TYPE_CHECKING:
    from toolkit.scenario import Scenario

KEY_FIGURES = ("z1", "torques")
"""Figures embedded in the report for every run (the others are linked)."""


@dataclass(frozen=True)
class RunOutput:
    """What one run wrote: one section of the report (:func:`toolkit.run.run_scenario`
    returns one per run in its :class:`~toolkit.run.RunSummary`).

    Attributes:
        label: ``<name>_<law>`` plus ``_comp`` with delay compensation (``_age`` by age).
        record_path: The results file.
        folder: Folder of the figures and the replay.
        metrics: Figures of merit.
        fault: The fault that stopped the run, or ``None``.
        files: Every file written for this run.
    """

    label: str
    record_path: Path
    folder: Path
    metrics: Metrics
    fault: Fault | None
    files: tuple[Path, ...]


def md_text(text: object) -> str:
    """Scenario text made inert in Markdown: HTML and Markdown punctuation escaped."""
    return markdown_cell(str(text))


def _link(path: Path, root: Path) -> str:
    """A URL of ``path`` relative to the report's folder, percent-encoded."""
    try:
        rel = path.relative_to(root)
    except ValueError:
        rel = Path(path.name)
    return quote(rel.as_posix())


def _windows(scenario: Scenario) -> str:
    w = scenario.metrics.resolve(scenario.sim.horizon)
    return (
        f"Windows: transient t ≥ {fmt(w['transient'], 4)} s (max |Z1|, max |Z2|, max |τ|), "
        f"settled t ≥ {fmt(w['settled'], 4)} s (leader error, torque total variation), "
        f"steady t ≥ {fmt(w['steady'], 4)} s (RMS of Z1, steady errors). A window with "
        "fewer than 100 samples gives n/a. Set them in the scenario's `[metrics]` table."
    )


def network_lines(scenario: Scenario) -> list[str]:
    """The report's lines on the network and the topology: what they were, and which form
    of Assumption 1 held (empty for an ideal, fixed network)."""
    out = []
    if not scenario.channel.ideal or scenario.observer.mode == "age":
        advance = {"none": "nothing", "nominal": "e^{S T}", "age": "e^{S age}"}
        out.append(
            "Network: timestamped packets (delay models, loss or send rates; see "
            f"docs/network.md), channel seed {scenario.channel.seed}, packets advanced by "
            f"{advance[scenario.observer.mode]}."
        )
    sw = scenario.switching
    if sw is not None:
        held = sw.assumption()
        kind = f"periodic, every {sw.period:g} s" if sw.period is not None else "one-off"
        if held["every_interval"]:
            verdict = "Assumption 1 held in every interval"
        else:
            over = "over each period" if held["periodic"] else "over the schedule"
            bad = "; ".join(
                f"t = {p['at']:g} s: {', '.join(p['unreachable'])} unreached"
                for p in held["per_interval"]
                if p["unreachable"]
            )
            verdict = f"Assumption 1 failed in some intervals ({bad}) but held jointly {over}"
        out.append(f"Switching topology ({kind}, {len(sw.times)} edge sets): {md_text(verdict)}.")
    return [*out, ""] if out else []


def render_report(
    scenario: Scenario,
    runs: Sequence[RunOutput],
    root: Path,
    comparison: Sequence[Path] = (),
) -> str:
    """The report as Markdown.

    Args:
        scenario: The scenario that was run.
        runs: What each run wrote.
        root: The output folder (the report's folder): figure links are relative to it.
        comparison: Figures comparing the runs, embedded first.

    Returns:
        The Markdown text, ending with a newline.
    """
    from toolkit.claims import is_paper, paper_claims

    lines = [
        f"# Run report: {md_text(scenario.name)}",
        "",
        f"{len(scenario.followers)} followers "
        f"({md_text(', '.join(f.name for f in scenario.followers))}), "
        f"{len(scenario.edges)} edges, horizon {scenario.sim.horizon:g} s, step "
        f"{scenario.sim.step:g} s, disturbance {scenario.sim.disturbance:.0%}.",
        "",
        "## Metrics",
        "",
        format_metrics([r.metrics for r in runs], markdown=True),
        "",
        _windows(scenario),
        "",
    ]
    lines += network_lines(scenario)
    if is_paper(scenario) and runs:
        claims = paper_claims([r.metrics for r in runs])
        lines += [
            "## The paper's claims (Section 4), measured",
            "",
            markdown_table(
                ["claim", "measured", "met?"], [[c.claim, c.measured, c.met] for c in claims]
            ),
            "",
        ]
    if comparison:
        lines += ["## Comparison", ""]
        lines += [f"![{md_text(p.stem)}]({_link(p, root)})" for p in comparison]
        lines.append("")
    lines += ["## Runs", ""]
    for r in runs:
        lines += _run_section(r, root)
    return "\n".join(lines).rstrip("\n") + "\n"


def _run_section(r: RunOutput, root: Path) -> list[str]:
    out = [f"### {md_text(r.label)}", ""]
    out.append(f"Status: {md_text(r.metrics.status)}; results file [{md_text(r.record_path.name)}]"
               f"({_link(r.record_path, root)}).")  # fmt: skip
    if r.fault:
        out.append("")
        out.append(f"Fault: {md_text(r.fault.message)} at t = {r.fault.time:.3f} s.")
    shown = [p for p in r.files if p.stem in KEY_FIGURES and p.suffix in (".png", ".svg")]
    out.append("")
    for p in shown:
        out += [f"![{md_text(r.label)}: {p.stem}]({_link(p, root)})", ""]
    others = [p for p in r.files if p != r.record_path and p not in shown]
    if others:
        out.append("Other files: " + ", ".join(
            f"[{md_text(p.name)}]({_link(p, root)})" for p in others) + ".")  # fmt: skip
        out.append("")
    return out
