"""``elteam run``: simulate a scenario under each of its laws and write every output.

For each law (and, if asked, with and without observer delay compensation)
:func:`run_scenario` writes, into the output folder:

* ``<name>_<law>[_comp].npz``: the results file (see :mod:`toolkit.sim.record`);
* ``<name>_<law>[_comp]/``: the figures, and ``replay.html`` (meshcat);

and once for the whole run ``metrics.json`` and ``report.md``.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from toolkit.scenario import Scenario
from toolkit.sim.loop import simulate
from toolkit.sim.metrics import Metrics, compute_metrics, format_metrics
from toolkit.sim.record import Record

COMPENSATION_CHOICES = ("scenario", "off", "on", "both")


@dataclass(frozen=True)
class RunOutput:
    """What one run wrote.

    Attributes:
        label: ``<name>_<law>`` plus ``_comp`` with delay compensation.
        record_path: The results file.
        folder: Folder of the figures and the replay.
        metrics: Figures of merit.
        fault: The fault entry, or ``None``.
        files: Every file written for this run.
    """

    label: str
    record_path: Path
    folder: Path
    metrics: Metrics
    fault: dict | None
    files: tuple[Path, ...]


@dataclass(frozen=True)
class RunSummary:
    """Everything :func:`run_scenario` wrote.

    Attributes:
        runs: One entry per (law, compensation).
        metrics_path: ``metrics.json``.
        report_path: ``report.md``.
    """

    runs: tuple[RunOutput, ...]
    metrics_path: Path
    report_path: Path

    @property
    def ok(self) -> bool:
        """True when every run completed without a fault."""
        return all(r.metrics.status == "complete" for r in self.runs)


def _write_text(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(tmp, path)


def variants(
    scenario: Scenario, laws: Sequence[str] | None, compensation: str
) -> list[tuple[str, bool]]:
    """The (law, compensate) pairs a run covers."""
    if compensation not in COMPENSATION_CHOICES:
        raise ValueError(
            f"compensation must be one of {COMPENSATION_CHOICES}, got {compensation!r}"
        )
    comps = {
        "scenario": [scenario.observer.compensate],
        "off": [False],
        "on": [True],
        "both": [False, True],
    }[compensation]
    return [(law, c) for c in comps for law in (laws or scenario.controller.laws)]


def run_scenario(
    scenario: Scenario,
    out_dir: str | os.PathLike = "results",
    *,
    laws: Sequence[str] | None = None,
    compensation: str = "scenario",
    figures: bool = True,
    replay: bool = True,
    progress: bool = False,
    callback: Callable[[float, object], None] | None = None,
    log: Callable[[str], None] | None = None,
) -> RunSummary:
    """Simulate ``scenario`` under each law and write records, figures, metrics, report.

    Args:
        scenario: The experiment.
        out_dir: Output folder, created if missing.
        laws: Laws to run; default the scenario's ``controller.laws``.
        compensation: ``"scenario"`` (as the scenario says), ``"off"``, ``"on"`` or
            ``"both"``.
        figures: Write the matplotlib figures.
        replay: Write a self-contained meshcat ``replay.html`` per run.
        progress: Show a progress bar per run.
        callback: Passed to :func:`~toolkit.sim.loop.simulate` (live view).
        log: Called with one line per written output.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = log or (lambda _line: None)
    runs = []
    for law, comp in variants(scenario, laws, compensation):
        sc = scenario.with_run(law=law, compensate=comp)
        label = f"{sc.name}_{law}" + ("_comp" if comp else "")
        record = simulate(sc, progress=progress, callback=callback)
        record_path = record.save(out / f"{label}.npz")
        folder = out / label
        folder.mkdir(exist_ok=True)
        files = [record_path]
        if figures:
            from toolkit.viz.figures import write_figures

            files += write_figures(record, folder)
        if replay:
            files += _write_replay(record, folder / "replay.html")
        metrics = compute_metrics(record)
        runs.append(
            RunOutput(label, record_path, folder, metrics, record.meta["fault"], tuple(files))
        )
        status = record.meta["status"]
        say(f"{label}: {status} in {record.meta['wall_time']:.1f} s -> {record_path}")
        fault = record.meta["fault"]
        if fault:
            say(f"  fault: {fault['message']} at t = {fault['time']:.3f} s")
        for f in record.meta.get("faults", []):
            if f is not fault and f != fault:
                say(f"  fault (continued): {f['message']} at t = {f['time']:.3f} s")
        if status == "interrupted":
            say(
                f"  interrupted by {record.meta['interrupted_by']}: partial record kept, "
                "remaining runs skipped"
            )
            break
    metrics_path = out / "metrics.json"
    _write_text(
        metrics_path,
        json.dumps(
            {r.label: {**r.metrics.to_dict(), "fault": r.fault} for r in runs},
            indent=2,
            allow_nan=True,
        ),
    )
    report_path = out / "report.md"
    _write_text(report_path, _report(scenario, runs))
    return RunSummary(tuple(runs), metrics_path, report_path)


def _write_replay(record: Record, path: Path) -> list[Path]:
    try:
        from toolkit.viz.replay import write_replay_html
    except ImportError:  # replay support not installed
        return []
    return [write_replay_html(record, path)]


def _report(scenario: Scenario, runs: Sequence[RunOutput]) -> str:
    lines = [
        f"# Run report: {scenario.name}",
        "",
        f"{len(scenario.followers)} followers, {len(scenario.edges)} edges, horizon "
        f"{scenario.sim.horizon} s, step {scenario.sim.step} s, disturbance "
        f"{scenario.sim.disturbance:.0%}.",
        "",
        "## Metrics",
        "",
        format_metrics([r.metrics for r in runs], markdown=True),
        "",
        "## Outputs",
        "",
    ]
    for r in runs:
        lines.append(
            f"- **{r.label}**: `{r.record_path.name}`, folder `{r.folder.name}/` "
            f"({len(r.files) - 1} files)"
        )
        if r.fault:
            lines.append(f"  - fault: {r.fault['message']} at t = {r.fault['time']:.3f} s")
    return "\n".join(lines) + "\n"
