"""``elteam run``: simulate a scenario under each of its laws and write every output.

For each law (and, if asked, with and without observer delay compensation)
:func:`run_scenario` writes, into the output folder:

* ``<name>_<law>[_comp].npz``: the results file (see :mod:`toolkit.records.record`);
* ``<name>_<law>[_comp]/``: the figures, and ``replay.html`` (meshcat);

and once for the whole run ``metrics.json`` and ``report.md``, with one metrics
table across every law; when two or more runs are made, the overlay figures
``compare.png``, which compares the runs' tracking errors, torques and observer
errors (:mod:`toolkit.viz.compare`).

Every file is written to a temporary name and renamed into place, so it is
either complete or absent. SIGINT (Ctrl-C) and SIGTERM stop the runs without
tearing anything: while a run steps, :func:`~toolkit.sim.loop.simulate` ends it
with a partial record (``status = "interrupted"``); at any other moment (a run
being built, files being written) the signal is held until the file at hand is
complete, then passed on to the run's stepping loop, or ends the runs. A second
signal stops at once (files still complete or absent).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from toolkit.errors import ScenarioError
from toolkit.files import ensure_folder, write_text
from toolkit.interrupts import Interrupts
from toolkit.outputs import OutputJobs, sendable
from toolkit.records.meta import Fault, RunMeta, Status
from toolkit.records.metrics import Metrics, compute_metrics
from toolkit.records.record import Record
from toolkit.report import RunOutput, render_report
from toolkit.scenario import COMPENSATION_CHOICES, Scenario
from toolkit.scenario.controller import law_named
from toolkit.scenario.values import visible_name
from toolkit.sim.assemble import Team, assemble, assemble_team
from toolkit.sim.loop import simulate
from toolkit.viz.figures import FIGURES
from toolkit.viz.plotting import FORMATS

FIGURE_PARTS = tuple(FIGURES[k : k + 2] for k in range(0, len(FIGURES), 2))
"""A run's figures as jobs of two each: the helper starts on the first run's while
it simulates on, and once the runs are done both processes share the last run's."""


@dataclass(frozen=True)
class RunSummary:
    """Everything :func:`run_scenario` wrote.

    Attributes:
        runs: One entry per (law, compensation).
        metrics_path: ``metrics.json``.
        report_path: ``report.md``.
        interrupted: ``"SIGINT"`` or ``"SIGTERM"`` when a signal stopped the runs
            (the remaining runs were skipped), else ``None``.
        comparison: The overlay figures across runs (empty for a single run).
    """

    runs: tuple[RunOutput, ...]
    metrics_path: Path
    report_path: Path
    interrupted: str | None = None
    comparison: tuple[Path, ...] = ()

    @property
    def ok(self) -> bool:
        """True when every run completed without a fault."""
        return all(r.metrics.status == "complete" for r in self.runs)


def _json_safe(value):
    """``value`` with every non-finite float as ``None`` (strict JSON has no NaN)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def _checked_label(name: str) -> str:
    """The scenario name, refused unless it is a plain file name.

    Output files are named after it, so it must not lead out of the output folder.
    """
    bad = (
        not name
        or len(name) > 100
        or name.startswith(".")
        or any(c in name for c in "/\\\0")
        or any(ord(c) < 32 for c in name)
    )
    if bad:
        raise ScenarioError(
            "name",
            "must be a plain file name (no '/', '\\', leading '.', control characters; "
            "at most 100 characters), since output files are named after it",
            name,
        )
    return visible_name(name, "name")


def _checked_compensation(compensation: str) -> str:
    if compensation not in COMPENSATION_CHOICES:
        raise ScenarioError(
            "compensation", f"must be one of {list(COMPENSATION_CHOICES)}", compensation
        )
    return compensation


def _checked_law(name: str) -> str:
    """``name`` if it is a registered law (``--plugin`` files already loaded)."""
    law_named(name, "controller.law")
    return name


@dataclass(frozen=True)
class RunOptions:
    """What :func:`run_scenario` runs and writes; checked once, when made.

    Attributes:
        out_dir: Output folder, created if missing.
        laws: Laws to run; default the scenario's ``controller.laws``.
        compensation: ``"scenario"`` (as the scenario says), ``"off"``, ``"on"`` or
            ``"both"`` (:data:`COMPENSATION_CHOICES`).
        figures: Write the matplotlib figures.
        replay: Write a self-contained meshcat ``replay.html`` per run.
        progress: Show a progress bar per run, and a line per phase (compiling,
            saving, figures, replay) with its time.
        callback: Passed to :func:`~toolkit.sim.loop.simulate` (live view); it is
            called from ``t = 0`` again at the start of every run.
        log: Called with one line per run and per fault (and the phase lines
            when ``progress``).
        package_dirs: Further package roots for the replay's ``package://`` meshes.
        figure_format: One of :data:`toolkit.viz.plotting.FORMATS` (``"png"``,
            ``"svg"``, ``"pdf"``).
        helper: Draw figures and replays in a helper process while the next run
            simulates (:mod:`toolkit.outputs`); default, on a machine with two or
            more cores unless ``ELTEAM_HELPER=0``. The files are the same either way.
            An :class:`~toolkit.outputs.OutputJobs` started earlier (the CLI starts
            it first thing, so that the helper's imports overlap the main process's)
            is used, and closed by whoever started it.
        team: The scenario's assembled team (:func:`~toolkit.sim.assemble.assemble_team`,
            e.g. the live view's); default assembled by :func:`run_scenario`. Every
            run reuses it.
        build_in_background: When the native shim is not built yet (a first run on
            this machine) and ``ELTEAM_NATIVE`` is unset, build it and the native
            block's kernels in a low-priority background process
            (:mod:`toolkit.sim.prepare`) and take the Python ``aba`` path this time,
            instead of waiting about a minute for the build. ``elteam run`` does.

    Raises:
        ScenarioError: for an unknown law (field ``controller.law``), compensation
            choice (``compensation``) or figure format (``--format``).
    """

    out_dir: str | os.PathLike = "results"
    laws: Sequence[str] | None = None
    compensation: str = "scenario"
    figures: bool = True
    replay: bool = True
    progress: bool = False
    callback: Callable[[float, object], None] | None = None
    log: Callable[[str], None] | None = None
    package_dirs: Sequence[str] = ()
    figure_format: str = "png"
    helper: bool | OutputJobs | None = None
    team: Team | None = None
    build_in_background: bool = False

    def __post_init__(self) -> None:
        _checked_compensation(self.compensation)
        if self.laws is not None:
            object.__setattr__(self, "laws", tuple(_checked_law(law) for law in self.laws))
        if self.figure_format not in FORMATS:
            raise ScenarioError("--format", f"must be one of {list(FORMATS)}", self.figure_format)
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        object.__setattr__(self, "package_dirs", tuple(self.package_dirs or ()))


def variants(
    scenario: Scenario, laws: Sequence[str] | None, compensation: str
) -> list[tuple[str, bool | str]]:
    """The (law, compensate) pairs a run covers (compensate: ``False``, ``True`` or ``"age"``)."""
    _checked_compensation(compensation)
    # "on" keeps the scenario's way of advancing packets (e^{S T}, or "age")
    on = "age" if scenario.observer.advance == "age" else True
    comps = {
        "scenario": [scenario.observer.compensate_value],
        "off": [False],
        "on": [on],
        "both": [False, on],
    }[compensation]
    return [(law, c) for c in comps for law in (laws or scenario.controller.laws)]


def run_scenario(scenario: Scenario, options: RunOptions | None = None) -> RunSummary:
    """Simulate ``scenario`` under each law and write records, figures, metrics, report.

    Args:
        scenario: The experiment.
        options: What to run and write (default :class:`RunOptions()`: every law of
            the scenario, figures and replays, into ``results``).

    Raises:
        MeshPathError: with ``replay``, a mesh of a follower is refused; this is
            checked on the assembled team, before anything is simulated or written.
            A ``package://`` mesh whose package root is missing only skips the
            replay, with one warning naming ``--package-dir``.
        OutputError: if ``out_dir`` is a file or cannot be created.
        ScenarioError: for a scenario name that is no plain file name.
    """
    opts = options if options is not None else RunOptions()
    _checked_label(scenario.name)
    pairs = variants(scenario, opts.laws, opts.compensation)
    planned = [(law, comp, scenario.with_run(law=law, compensate=comp)) for law, comp in pairs]
    from toolkit.claims import PAPER_THRESHOLDS, is_paper

    say = opts.log or (lambda _line: None)
    runs = _Runs(
        opts,
        say,
        say if opts.progress else (lambda _line: None),  # progress lines only with progress
        PAPER_THRESHOLDS if is_paper(scenario) else (),
        many=len(pairs) > 1,
    )
    given = isinstance(opts.helper, OutputJobs)  # then its creator closes it
    drawing = opts.figures or opts.replay
    jobs = opts.helper if given else OutputJobs(opts.helper if drawing else False)
    with Interrupts(second_raises=True) as held, contextlib.nullcontext(jobs) if given else jobs:
        runs.held, runs.jobs = held, jobs
        team = opts.team
        if team is None and planned and not held.requested:
            team = assemble_team(scenario)
            for line in dict.fromkeys(n for robot in team.robots for n in robot.notices):
                say(f"notice: {line}")
        _say_if_compiling(runs.phase, [sc for _, _, sc in planned], team, opts.build_in_background)
        if opts.replay and team is not None:  # a refused mesh skips the replay, not the run
            problem = check_replay_meshes(team, opts.package_dirs)
            if problem:
                say(f"warning: {problem}; the replay is skipped, the simulation runs")
                runs.opts = dataclasses.replace(opts, replay=False)
        out = ensure_folder(opts.out_dir)
        runs.run_all(planned, team)
        outputs, comparison = runs.finish()
        metrics_path, report_path = _write_summary(out, scenario, outputs, comparison)
    return RunSummary(outputs, metrics_path, report_path, held.requested, comparison)


def _write_summary(
    out: Path, scenario: Scenario, runs: Sequence[RunOutput], comparison: Sequence[Path]
) -> tuple[Path, Path]:
    """Write ``metrics.json`` and ``report.md``; their paths."""
    metrics_path = write_text(out / "metrics.json", _metrics_json(runs))
    report = render_report(scenario, list(runs), out, list(comparison))
    return metrics_path, write_text(out / "report.md", report)


@dataclass
class _Runs:
    """The runs of one :func:`run_scenario` call and what each wrote."""

    opts: RunOptions
    say: Callable[[str], None]
    phase: Callable[[str], None]
    thresholds: tuple
    many: bool
    held: Interrupts | None = None
    jobs: OutputJobs | None = None
    done: list[tuple[str, Path, Path, Metrics, Fault | None]] = field(default_factory=list)
    traces: list = field(default_factory=list)  # small summaries for the comparison

    def run_all(self, planned: Sequence[tuple[str, bool | str, Scenario]], team: Team | None):
        """Run each planned (law, compensation, its scenario) in turn, on ``team``."""
        held, callback = self.held, self.opts.callback

        def step_callback(t, q):
            held.forward()  # a signal that came while the run was being built
            if callback is not None:
                callback(t, q)

        for law, comp, sc in planned:
            if held.requested or not self.one(sc, team, law, comp, step_callback):
                break

    def one(self, sc: Scenario, team: Team, law: str, comp: bool | str, step_callback) -> bool:
        """Simulate one (law, compensation), save it and queue its figures and replay.

        Returns:
            False when a signal interrupted the run (the remaining runs are skipped).
        """
        held, say, out = self.held, self.say, Path(self.opts.out_dir)
        label = f"{sc.name}_{law}" + ("_age" if comp == "age" else "_comp" if comp else "")
        held.forwarded = False
        loop = assemble(sc, team)
        _say_design(loop)
        record = simulate(loop, progress=self.opts.progress, callback=step_callback)
        meta = record.meta
        record_path = out / f"{label}.npz"
        threads = meta.extra.get("dynamics_threads", 1)
        took = f"{meta.wall_time:.1f} s ({meta.dynamics}{', 2 threads' if threads == 2 else ''})"
        say(f"{label}: {meta.status} in {took} -> {record_path}")
        folder = ensure_folder(out / label)
        self._save_and_queue(record, record_path, label, folder)
        self.done.append((label, record_path, folder, compute_metrics(record), meta.fault))
        del record  # the queued jobs keep what they need
        _say_faults(say, meta)
        _say_jobs(self.phase, self.jobs)
        if meta.status == Status.INTERRUPTED:
            held.requested = held.requested or meta.interrupted_by
            say(
                f"  interrupted by {meta.interrupted_by}: partial record kept, "
                "remaining runs skipped"
            )
            return False
        return True

    def _save_and_queue(self, record: Record, record_path: Path, label: str, folder: Path) -> None:
        """Save the record; queue its figures and replay (skipped once a signal came)."""
        held, jobs, opts = self.held, self.jobs, self.opts
        draw = opts.figures and not held.requested
        t0 = time.perf_counter()
        record.save(record_path)
        self.phase(f"  saved {record_path.name} in {time.perf_counter() - t0:.1f} s")
        sent = sendable(record, record_path)
        if draw and not held.requested:  # a signal during the save skips the figures
            for k, stems in enumerate(FIGURE_PARTS):  # parts: both processes share the last run's
                jobs.add((label, "figures"), sent, folder, opts.figure_format, self.thresholds,
                         stems, part=(k + 1, len(FIGURE_PARTS)))  # fmt: skip
        if opts.replay and not held.requested:  # here: the helper draws figures meanwhile
            jobs.add((label, "replay"), record, folder / "replay.html", list(opts.package_dirs),
                     here=True)  # fmt: skip
        if draw and self.many:
            from toolkit.viz.compare import trace

            self.traces.append(trace(record, label))

    def finish(self) -> tuple[tuple[RunOutput, ...], tuple[Path, ...]]:
        """Draw the comparison, wait for the output jobs; ``(runs, comparison figures)``."""
        held, jobs, opts = self.held, self.jobs, self.opts
        if opts.figures and not held.requested and len(self.traces) > 1:
            jobs.add(("", "comparison"), self.traces, Path(opts.out_dir), opts.figure_format)
        jobs.work(stopped=lambda: bool(held.requested))
        _say_jobs(self.phase, jobs)
        results = jobs.results()
        runs = [
            RunOutput(label, path, folder, metrics, fault,
                      (path, *results.get((label, "figures"), ()),
                       *results.get((label, "replay"), ())))
            for label, path, folder, metrics, fault in self.done
        ]  # fmt: skip
        comparison = tuple(results.get(("", "comparison"), ()))
        if held.requested and (not runs or runs[-1].metrics.status != "interrupted"):
            self.say(f"interrupted by {held.requested}: written files kept, remaining runs skipped")
        return tuple(runs), comparison


def _metrics_json(runs: Sequence[RunOutput]) -> str:
    """``metrics.json``: each run's metrics and fault, strict JSON."""
    table = {
        r.label: {**r.metrics.to_dict(), "fault": None if r.fault is None else r.fault.to_dict()}
        for r in runs
    }
    return json.dumps(_json_safe(table), indent=2, allow_nan=False)


def _say_if_compiling(
    say: Callable[[str], None],
    runs: Sequence[Scenario] = (),
    team: Team | None = None,
    background: bool = False,
) -> None:
    """Decide the forward-dynamics path (building the native shim first if needed) and
    say it and, once, that the first run compiles the numba kernels.

    With ``background`` (:attr:`RunOptions.build_in_background`), a shim still to be
    built under ``ELTEAM_NATIVE`` unset is built by :func:`_build_in_background` and
    this process takes the Python ``aba`` path.

    When the shim must be built, the native block's kernels for the runs (``runs``, each
    law's scenario, on ``team``) compile meanwhile in a thread of this process
    (:func:`~toolkit.sim.drive_native.compile_ahead`): g++ on one core, numba on the
    other. The build stays in the main thread, where a signal stops the compiler.
    """
    from toolkit.plant.native import NATIVE, build_pending, dynamics_path
    from toolkit.sim.kernels import compiled_cache_ready

    ahead = None
    pending = bool(runs) and team is not None and build_pending()
    if pending and background and _build_in_background(say, runs):
        pending = False
    if pending and not compiled_cache_ready(native=True):
        say("compiling the numba kernels of the native block while the shim builds "
            "(first run only; cached afterwards) ...")  # fmt: skip
        ahead = _compile_ahead(runs, team)
    native = dynamics_path() == NATIVE
    if ahead is not None:
        ahead.join()
    say(
        "forward dynamics: "
        + ("native (Pinocchio's C++ aba in the compiled block)" if native else "python-aba")
    )
    if not compiled_cache_ready(native):
        took = "about a minute" if native else "about 30 s"
        say(f"compiling the numba kernels (first run only, {took}; cached afterwards) ...")


def _build_in_background(say: Callable[[str], None], runs: Sequence[Scenario]) -> bool:
    """Start the background preparation of the native path for ``runs`` and take the
    Python ``aba`` path in this process; False (nothing done) under ``ELTEAM_NATIVE=1``
    or when no preparation can start."""
    from toolkit.plant.native import native_mode, use_python_path
    from toolkit.plant.native.library import BACKGROUND_BUILD
    from toolkit.sim.prepare import start_preparing

    if native_mode() != "auto":
        return False
    prep = start_preparing(runs)
    if prep is None:
        return False
    use_python_path(BACKGROUND_BUILD)
    if prep.pid is None:
        say(f"the native forward dynamics are still being built in the background "
            f"(log: {prep.log}); this run takes the Python aba path")  # fmt: skip
    else:
        say(f"the native forward dynamics are not built yet: building them in the "
            f"background at low priority (process {prep.pid}, once this run has ended, "
            f"about half a minute; log: {prep.log}); this run takes the Python aba "
            "path, later runs the native one")  # fmt: skip
    return True


def _compile_ahead(runs: Sequence[Scenario], team: Team):
    """A started daemon thread compiling the native block's kernels and each law's team
    evaluator for ``runs`` (loops of its own); any error is left to the runs themselves,
    which compile what they lack."""
    import threading

    from toolkit.sim.drive_native import compile_ahead

    def work() -> None:
        for sc in runs:
            with contextlib.suppress(Exception):
                compile_ahead(assemble(sc, team))

    thread = threading.Thread(target=work, name="elteam-compile-ahead", daemon=True)
    thread.start()
    return thread


def _say_jobs(say: Callable[[str], None], jobs: OutputJobs) -> None:
    """A line per output job finished since the last call."""
    for job in jobs.finished():
        label, kind = job.key
        what = {"figures": f"{len(job.result or ())} figures", "replay": "replay.html",
                "comparison": "comparison of the runs"}[kind]  # fmt: skip
        if kind == "figures" and job.result:
            what = f"{len(job.result)} {job.result[0].suffix.lstrip('.')} figures"
        where = {"helper": " (helper process)", "helper and main": " (both processes)"}.get(
            job.where, ""
        )
        say(f"  {label + ': ' if label else ''}{what} in {job.seconds:.1f} s{where}")


_NOTES_SAID: set[str] = set()


def _say_design(loop) -> None:
    """Print the gains ``"auto"`` derived and the warnings of the checks before the run,
    each once per process, on stderr."""
    said = [loop.auto_gains.summary()] if loop.auto_gains is not None else []
    said += [f"warning: {f.message}" for f in loop.checks if f.warn]
    for text in said:
        if text not in _NOTES_SAID:
            _NOTES_SAID.add(text)
            print(f"elteam: {text}", file=sys.stderr, flush=True)


def _say_faults(say: Callable[[str], None], meta: RunMeta) -> None:
    fault = meta.fault
    if fault:
        say(f"  fault: {fault.message} at t = {fault.time:.3f} s")
    for f in meta.faults:
        if f != fault:
            say(f"  fault (continued): {f.message} at t = {f.time:.3f} s")


def check_replay_meshes(team: Team, package_dirs: Sequence[str] = ()) -> str | None:
    """Resolve every follower's visual meshes as the replay will, before any run.

    The roots are those of :func:`toolkit.viz.meshes.replay_roots`, the replay's own rule.

    Args:
        team: The assembled team (:func:`~toolkit.sim.assemble.assemble_team`): its
            robots are the models the runs and their replays use.
        package_dirs: Further package roots for ``package://`` meshes.

    Returns:
        ``None`` when every mesh resolves, else one line for a ``package://`` mesh
        whose package root is missing: the mesh, and the mend (``--package-dir DIR``).
        The caller skips the replay, not the runs.

    Raises:
        MeshPathError: any other refused mesh (a missing file inside a named root,
            a path escaping the roots), before anything is simulated.
    """
    from toolkit.viz.meshes import MeshPathError, check_meshes, replay_roots

    for robot in team.robots:
        if "<mesh" not in robot.urdf_text:
            continue
        urdf_dir, packages = replay_roots(robot.urdf_dir, robot.package_dirs, package_dirs)
        try:
            check_meshes(robot.urdf_text, urdf_dir, packages)
        except MeshPathError as exc:
            if not exc.uri.startswith("package://") or not _no_package_root(exc.reason):
                raise
            return (
                f"{robot.name}: mesh {exc.uri!r}: {exc.reason}; give --package-dir DIR, "
                "the folder that holds the package"
            )
    return None


def _no_package_root(reason: str) -> bool:
    """Whether a mesh refusal says its package root is missing (not a bad file)."""
    return "no package root is named" in reason or "is in none of the package roots" in reason
