"""``elteam`` command line: a thin layer over the Python API.

Commands:
    run       simulate a scenario (default: the embedded paper scenario)
    laws      list the registered control laws, their gains and where they come from
    validate  check robot models against closed forms and Properties 1-2
    urdf      regenerate the Table-2 follower URDFs
    replay    turn a results file into a meshcat HTML replay, or serve it live
    compare   the differences of two results files of one team, and their overlay figure
    sweep     run a parameter study or Monte Carlo sweep (process pool or Dask)
    bench     time the step loop against its floor, a naive loop and MuJoCo
    new       write a commented scenario for a team of any arm (auto gains) to stdout

Errors are one line on stderr, never a traceback; the exit codes are in
:data:`EXIT_CODES` and in ``elteam --help``.
"""

from __future__ import annotations

import argparse
import dataclasses
import errno
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from toolkit.errors import ToolkitError

EXIT_CODES = {
    0: "success",
    1: "a run faulted, a check failed, or the outputs could not be written (e.g. disk full)",
    2: "bad input: arguments, scenario, spec, robot or results file",
    130: "interrupted (Ctrl-C or SIGTERM); files written so far are complete",
}
"""Exit codes of every ``elteam`` command."""


def _load_plugins(paths: Sequence[str] | None) -> None:
    """Load law plug-in files, before anything imports the plant side."""
    from toolkit.control.laws import load_plugin

    for path in paths or ():
        for law in load_plugin(path):
            print(f"plug-in {path}: law {law.name}", file=sys.stderr)


def _run_laws(args: argparse.Namespace) -> list[str] | None:
    """The laws ``--law`` (repeatable) and ``--laws a,b,c`` name, or ``None``."""
    names = list(args.law or [])
    for part in (args.laws or "").split(","):
        if part.strip() and part.strip() not in names:
            names.append(part.strip())
    return names or None


def _cmd_laws(args: argparse.Namespace) -> int:
    _load_plugins(args.plugin)
    from toolkit.control.laws import describe_laws

    print(describe_laws())
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from toolkit.outputs import OutputJobs

    # started first, so that the helper imports matplotlib while this process imports
    # numba and Pinocchio
    with OutputJobs(None if not (args.no_figures and args.no_replay) else False) as jobs:
        _start_native_build()
        return _run(args, jobs)


def _start_native_build() -> None:
    """When this run will have to build the native shim first (``ELTEAM_NATIVE=1``: else
    a missing shim is built in the background, :mod:`toolkit.sim.prepare`), start g++ on
    it now (:func:`toolkit.plant.native.build.start_build`), so that the build overlaps
    the imports and the numba compilation; the run then waits for it where it decides
    its path. Any problem is left to that decision, which reports it as always."""
    import contextlib

    from toolkit.plant.native import build_pending, native_mode

    if native_mode() == "on" and build_pending():
        from toolkit.plant.native.build import start_build

        with contextlib.suppress(Exception):
            start_build()


def _run(args: argparse.Namespace, jobs) -> int:
    _load_plugins(args.plugin)
    from toolkit.records.metrics import format_metrics
    from toolkit.run import RunOptions, run_scenario
    from toolkit.scenario import load_scenario

    scenario = load_scenario(args.scenario, trusted_dirs=args.package_dir)
    import gc

    gc.freeze()  # the modules imported so far live as long as the command (_say_and_settle)
    options = RunOptions(  # checked here: an unknown law is an error before anything runs
        args.out,
        laws=_run_laws(args),
        compensation=args.compensation,
        figures=not args.no_figures,
        replay=not args.no_replay,
        progress=not args.quiet,
        log=_say_and_settle,
        package_dirs=args.package_dir or (),
        figure_format=args.format,
        helper=jobs,
        build_in_background=True,
    )
    if args.view:  # the team is assembled once: for the view, then for every run
        from toolkit.sim.assemble import assemble_team
        from toolkit.sim.run_meta import team_meta
        from toolkit.viz.pacing import RealTimePacer
        from toolkit.viz.replay import LiveView

        team = assemble_team(scenario)
        view = LiveView(team_meta(team), package_dirs=args.package_dir)
        print(f"live view: {view.url} (every run is paced to real time)")
        pace = RealTimePacer()

        def callback(t, q):
            pace(t)
            view.update(t, q, force=True)

        options = dataclasses.replace(options, callback=callback, team=team)
    summary = run_scenario(scenario, options)
    print()
    print(format_metrics([r.metrics for r in summary.runs]))
    print()
    print(f"metrics: {summary.metrics_path}")
    print(f"report:  {summary.report_path}")
    faults = [r for r in summary.runs if r.fault]
    for r in faults:
        f = r.fault
        print(f"FAULT in {r.label}: {f.kind} at t = {f.time:.3f} s: {f.message}", file=sys.stderr)
    interrupted = [r for r in summary.runs if r.metrics.status == "interrupted"]
    if interrupted or summary.interrupted:
        print(
            f"interrupted by {summary.interrupted or 'a signal'}: "
            + (
                f"{', '.join(r.label for r in interrupted)} (partial records kept)"
                if interrupted
                else "written files kept, remaining runs skipped"
            ),
            file=sys.stderr,
        )
        return 130
    return 1 if faults else 0


def _validate_targets(sources: list[str]) -> list[tuple[str, object, object]]:
    """``(label, Robot or URDF text, Table-2 parameters or None)`` per robot to validate.

    A ``.toml`` is a scenario: each follower as the scenario builds it (its
    ``joints``, ``lock``, limit overrides and armature applied). Files, text and
    names go through ``resolve_robot``, so continuous joints convert as in a run.
    """
    from toolkit.plant.robot import BUILTIN_ROBOTS
    from toolkit.plant.sources import resolve_robot
    from toolkit.urdf_gen import TABLE2, arm_urdf_text

    if not sources:
        return [(f"follower_{k + 1}", arm_urdf_text(p), p) for k, p in enumerate(TABLE2)]
    targets: list[tuple[str, object, object]] = []
    for src in sources:
        if src in BUILTIN_ROBOTS and not Path(src).is_file():
            params = BUILTIN_ROBOTS[src]
            targets.append((src, arm_urdf_text(params), params))
        elif src.lower().endswith(".toml") and os.path.lexists(src):
            from toolkit.scenario import load_scenario
            from toolkit.sim.assemble import load_follower

            scenario = load_scenario(src)
            for i, spec in enumerate(scenario.followers):  # each as the scenario builds it
                targets.append((f"{src}: {spec.name}", load_follower(scenario, i, False), None))
        elif src.lstrip().startswith("<"):
            targets.append((src, resolve_robot(src, "urdf_text", validate=False), None))
        elif os.path.lexists(src):  # any kind of file: checked
            targets.append((src, resolve_robot(src, "urdf", validate=False), None))
        else:  # a robot name (example-robot-data)
            targets.append((src, resolve_robot(src, "robot", validate=False), None))
    return targets


def _cmd_validate(args: argparse.Namespace) -> int:
    from toolkit.plant.robot import Robot, load_robot
    from toolkit.plant.validate import format_report, validate_robot

    ok = True
    for label, source, params in _validate_targets(list(args.urdf)):
        if isinstance(source, Robot):
            robot = source
        else:
            robot = load_robot(source, name=label if params is not None else None)
        report = validate_robot(robot, params=params, n_samples=args.samples, seed=args.seed)
        print(f"== {label}")
        for line in robot.notices:
            print(f"notice: {line}")
        print(format_report(report))
        print()
        ok &= report.passed
    print("all checks passed" if ok else "SOME CHECKS FAILED")
    return 0 if ok else 1


def _cmd_urdf(args: argparse.Namespace) -> int:
    from toolkit.urdf_gen import write_followers

    for path in write_followers(args.out):
        print(f"wrote {path}")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from toolkit.files import check_file_target
    from toolkit.records.record import Record
    from toolkit.viz import replay

    record = Record.load(args.results, signals=replay.REPLAY_SIGNALS)
    if args.html is None and not args.serve:
        args.html = str(Path(args.results).with_suffix(".html"))
    if args.html is not None:
        check_file_target(args.html)
        path = replay.write_replay_html(
            record,
            args.html,
            fps=args.fps,
            package_dirs=args.package_dir,
            trust_record_paths=args.trust_record_paths,
        )
        print(f"wrote {path} ({Path(path).stat().st_size / 1e6:.2f} MB)")
    if args.serve:
        print("starting meshcat on 127.0.0.1 ...", flush=True)
        url = replay.serve_replay(
            record,
            fps=args.fps,
            package_dirs=args.package_dir,
            trust_record_paths=args.trust_record_paths,
        )
        print(f"meshcat: {url}  (Ctrl-C to stop)", flush=True)
        try:
            import time

            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            replay.stop_servers()
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from toolkit.records.compare import compare_records, format_comparison
    from toolkit.records.record import Record
    from toolkit.viz.overlay import write_overlay

    signals = ("t", "q", "Z1", "eta")
    a, b = Record.load(args.a, signals=signals), Record.load(args.b, signals=signals)
    print(format_comparison(compare_records(a, b), markdown=args.markdown))
    path = write_overlay(a, b, args.out, args.format, labels=(Path(args.a).stem, Path(args.b).stem))
    print(f"wrote {path}")
    return 0


def _cmd_deploy(args: argparse.Namespace) -> int:
    from toolkit.deploy.launch import DeployOptions, deploy, run_role
    from toolkit.deploy.plan import DeployedRun
    from toolkit.records.compare import format_comparison

    comp = {"false": False, "true": True, "age": "age"}.get(args.compensate)
    run = DeployedRun(args.scenario, args.law, comp, args.rate, args.horizon, args.timing)
    if args.role:
        from toolkit.deploy.keys import new_run_id

        run_id = args.run_id or new_run_id()
        if not args.run_id:
            _say(f"run id {run_id} (give it to every agent with --run-id)")
        flags = []
        for name in ("listen", "connect"):
            for ep in getattr(args, name):
                flags += [f"--{name}", ep]
        for name in ("zenoh_config", "auth_file", "tls_ca", "tls_cert", "tls_key", "mode"):
            if getattr(args, name):
                flags += ["--" + name.replace("_", "-"), getattr(args, name)]
        if args.listen_any:
            flags.append("--listen-any")
        return run_role(
            run, args.role, run_id, flags, args.out, args.raw_network, tuple(args.plugin or ())
        )
    options = DeployOptions(
        out=args.out,
        raw_network=args.raw_network,
        check=not args.no_check,
        plugins=tuple(args.plugin or ()),
        keep_logs=args.keep_logs,
        log=_say,
    )
    result = deploy(run, options)
    if result.comparison is not None:
        print(format_comparison(result.comparison))
    if result.status == "fault":
        print(f"FAULT in the deployment: {result.fault}", file=sys.stderr)
        return 1
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from toolkit.sweep import SweepOptions, describe, load_sweep, run_sweep

    spec = load_sweep(args.spec)
    if args.dry_run:
        print(describe(spec))
        return 0
    out = args.out or str(Path("sweeps") / spec.name)
    result = run_sweep(
        spec,
        out,
        SweepOptions(
            workers=args.workers,
            scheduler=args.scheduler,
            dask_local=args.dask_local,
            keep_records=args.keep_records,
            progress=not args.quiet,
            figures=not args.no_figures,
            log=print,
        ),
    )
    print()
    if result.summary is not None:
        print(result.summary.text)
    print()
    print(
        f"{result.done} runs written ({result.failed} failed), {result.skipped} resumed, "
        f"{result.lost} without a row, in {result.elapsed:.1f} s"
    )
    print(f"table:   {result.table}")
    for path in result.files:
        print(f"wrote    {path}")
    if result.interrupted:
        print("elteam: sweep interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    return 1 if result.lost else 0


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.from_json is not None:
        from toolkit.bench.figure import read_results, write_figure

        if args.figure is None:
            raise ToolkitError("--from-json draws a figure: give --figure FILE as well")
        print(f"wrote {write_figure(read_results(args.from_json), args.figure)}")
        return 0
    if args.deploy:
        import json

        from toolkit.bench import deployment
        from toolkit.files import write_text

        quick = args.quick
        rows = deployment.run_deploy_bench(
            rates=(200.0, 500.0) if quick else deployment.DEPLOY_RATES,
            teams=(4,) if quick else deployment.DEPLOY_TEAMS,
            horizon=args.horizon or deployment.DEPLOY_HORIZON,
            say=_say,
            timing=args.timing,
        )
        print(deployment.format_deploy_rows(rows))
        write_text(args.json, json.dumps({"deploy": rows}, indent=1))
        print(f"wrote {args.json}")
        return 0
    _load_plugins(args.plugin)
    from toolkit import bench

    if args.quick:
        sizes, ur5, repeats, extras = bench.QUICK_SIZES, (), 1, False
    else:
        sizes, ur5, repeats, extras = bench.ARM_SIZES, bench.UR5_SIZES, 3, True
    if args.sizes is not None:
        sizes = bench.parse_sizes(args.sizes, "--sizes")
    if args.ur5_sizes is not None:
        ur5 = bench.parse_sizes(args.ur5_sizes, "--ur5-sizes")
    options = bench.BenchOptions(
        sizes,
        ur5,
        repeats=args.repeats or repeats,
        horizon=args.horizon,
        e2e=extras and not args.no_extras,
        memory=extras and not args.no_extras,
        extra_laws=tuple(args.law or ()),
    )
    result = bench.run_bench(options, say=lambda line: print(line, file=sys.stderr, flush=True))
    print(bench.format_report(result))
    print(f"\nwrote {bench.save_json(result, args.json)}")
    if args.figure is not None:
        from toolkit.bench.figure import write_figure

        print(f"wrote {write_figure(result, args.figure)}")
    return 0 if all(c["ok"] for c in result["checks"]) else 1


def _say(line: str) -> None:
    print(line, flush=True)


def _cmd_new(args: argparse.Namespace) -> int:
    from toolkit.cli_parser import NEW_LAWS
    from toolkit.sim.generate import new_scenario

    text = new_scenario(
        args.robot,
        followers=args.followers,
        graph=args.graph,
        delay=args.delay,
        laws=tuple(dict.fromkeys(args.law or NEW_LAWS)),
        horizon=args.horizon,
        step=args.step,
    )
    sys.stdout.write(text)
    return 0


def _say_and_settle(line: str) -> None:
    """:func:`_say`, then settle the heap: collect what became cyclic garbage since the
    last line and move every object alive now out of the cyclic collector's reach
    (:func:`gc.freeze`).

    The lines come between the phases of a run (path decided, run simulated, saved,
    drawn), so what is alive then is the command's own long-lived state: modules,
    compiled kernels, the team. Left in the collector, each of its full collections
    walks all of it, about 0.1-0.5 s apiece, seven times in a paper run. Frozen
    objects are still freed by reference counting; only a cycle among them would wait
    for the process to end, which ``elteam run`` does right after its runs. Not for
    the library: :func:`toolkit.run.run_scenario` leaves the collector alone.
    """
    import gc

    _say(line)
    gc.collect()
    gc.freeze()


def _epilog() -> str:
    return "exit codes:\n" + "\n".join(f"  {k:<4} {v}" for k, v in EXIT_CODES.items())


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of ``elteam`` (built by :func:`toolkit.cli_parser.build_parser`)."""
    from toolkit.cli_parser import build_parser

    handlers = {
        "run": _cmd_run,
        "laws": _cmd_laws,
        "validate": _cmd_validate,
        "urdf": _cmd_urdf,
        "replay": _cmd_replay,
        "compare": _cmd_compare,
        "sweep": _cmd_sweep,
        "bench": _cmd_bench,
        "deploy": _cmd_deploy,
        "new": _cmd_new,
    }
    return build_parser(handlers, _epilog())


def _os_error(exc: OSError) -> str:
    where = f" ({exc.filename})" if exc.filename else ""
    if exc.errno == errno.ENOSPC:
        return f"no space left on the device{where}; free some space, or write elsewhere (--out)"
    return f"{exc.strerror or exc}{where}"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``elteam`` console command.

    Run as the console command (``argv`` ``None``), ``elteam run`` ends the process
    itself once its files are written and its output is flushed
    (:func:`exit_without_teardown`), unless a profiler or tracer (coverage) is on;
    called with ``argv`` it returns.

    Returns:
        The exit code (see :data:`EXIT_CODES`). Errors are printed as one line on
        stderr; set ``ELTEAM_DEBUG=1`` to see the traceback of an internal error.
    """
    one_blas_thread()
    args = make_parser().parse_args(argv)
    code = _main(args)
    profiled = sys.getprofile() is not None or sys.gettrace() is not None  # they write at exit
    if argv is None and args.func is _cmd_run and not profiled:
        exit_without_teardown(code)
    return code


BLAS_THREADS = "OPENBLAS_NUM_THREADS"
"""The variable that sets the number of OpenBLAS threads (numpy's and scipy's)."""


def one_blas_thread() -> None:
    """Give OpenBLAS one thread in this command and its child processes, unless
    :data:`BLAS_THREADS` is already set.

    The toolkit's matrix products are small (one arm, one camera), so more BLAS
    threads never pay; but OpenBLAS's pool threads, once woken, wait for work by
    spinning. On two cores they took the core the figure helper draws on: a warm
    ``elteam run`` spent 0.6 s more CPU and 0.15-0.25 s more time with them. The
    variable is read when numpy and scipy load OpenBLAS, so this runs before
    anything imports numpy (importing :mod:`toolkit.cli` does not).
    """
    os.environ.setdefault(BLAS_THREADS, "1")


def exit_without_teardown(code: int) -> None:
    """End the process with ``code`` as :func:`sys.exit` would, minus the interpreter's
    teardown.

    Freeing every module (numba's, Pinocchio's, matplotlib's, trimesh's) at exit takes
    about 0.7 s after a run whose files are already complete. Here the process first
    waits for its non-daemon threads, runs the :mod:`atexit` handlers (temporary
    folders removed, servers stopped, logs flushed) and flushes stdout and stderr, then
    ends with :func:`os._exit`.
    """
    import atexit
    import threading

    for thread in threading.enumerate():
        if thread is not threading.current_thread() and not thread.daemon:
            thread.join()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more to say
            code = code or 1
    os._exit(code)


def _main(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args) or 0)
    except ToolkitError as exc:
        print(f"elteam: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("elteam: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"elteam: error: {_os_error(exc)}", file=sys.stderr)
        return 1
    except Exception as exc:
        if os.environ.get("ELTEAM_DEBUG"):
            raise
        print(
            f"elteam: internal error: {type(exc).__name__}: {_one_line(exc)} "
            "(please report it; ELTEAM_DEBUG=1 shows the traceback)",
            file=sys.stderr,
        )
        return 1


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


if __name__ == "__main__":
    sys.exit(main())
