"""The argument parser of ``elteam``: one small function per sub-command.

:func:`build_parser` assembles them; :func:`toolkit.cli.make_parser` gives it the
command handlers and the exit-code epilog. The help text of every command is here.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping

from toolkit.viz.plotting import FORMATS

__all__ = ["MAX_FPS", "MAX_SEED", "MIN_FPS", "NEW_GRAPHS", "NEW_LAWS", "build_parser"]

_Command = Callable[[str, str], argparse.ArgumentParser]
"""Makes a sub-command parser from its name and its one-line help."""


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the description's line breaks; appends each option's default to its help."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "%(default)" not in text
            and default is not None
            and default is not False
            and default != argparse.SUPPRESS
            and not (isinstance(default, list) and not default)
            and (action.option_strings or action.nargs in ("?", "*"))
        ):
            text += " (default: %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line: ``elteam run: error: ...``."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _nonneg_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


MIN_FPS = 1.0
"""Lowest accepted replay frame rate [frames/s]."""
MAX_FPS = 240.0
"""Highest accepted replay frame rate [frames/s] (the fastest common displays)."""
MAX_SEED = 2**63 - 1
"""Largest accepted seed (a seed is a whole number in [0, 2**63 - 1], as in a scenario)."""


def _fps(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not MIN_FPS <= value <= MAX_FPS:
        raise argparse.ArgumentTypeError(
            f"must be a frame rate in [{MIN_FPS:g}, {MAX_FPS:g}] frames/s, got {text}"
        )
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be a whole number in [0, 2**63 - 1], got {text}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def build_parser(
    handlers: Mapping[str, Callable[[argparse.Namespace], int]], epilog: str
) -> argparse.ArgumentParser:
    """The argument parser of ``elteam``.

    Args:
        handlers: The function each sub-command runs (``args.func``), by command name:
            ``run``, ``laws``, ``validate``, ``urdf``, ``replay``, ``compare``, ``sweep``,
            ``bench``, ``new``.
        epilog: Text after every command's help (the exit codes).

    Returns:
        The parser; ``parse_args`` sets ``args.command`` and ``args.func``.
    """
    from toolkit import __version__

    p = _Parser(
        prog="elteam",
        description="Distributed adaptive control of robot-arm teams on Pinocchio.",
        epilog=epilog,
        formatter_class=_Formatter,
    )
    p.add_argument("--version", action="version", version=f"elteam {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def command(name: str, help: str) -> argparse.ArgumentParser:
        return sub.add_parser(
            name, help=help, description=help, epilog=epilog, formatter_class=_Formatter
        )

    for name, add in _COMMANDS:
        add(command).set_defaults(func=handlers[name])
    return p


def _add_run(command: _Command) -> argparse.ArgumentParser:
    """The ``run`` sub-command: simulate a scenario."""
    r = command("run", "simulate a scenario (default: the paper scenario)")
    r.add_argument(
        "scenario", nargs="?", help="scenario TOML file (default: the embedded paper scenario)"
    )
    r.add_argument("--out", default="results", help="output folder")
    r.add_argument(
        "--law",
        action="append",
        help="run this registered law (repeatable; default: the scenario's laws; see elteam laws)",
    )
    r.add_argument("--laws", help="comma-separated laws to run and compare, e.g. algorithm2,pd")
    r.add_argument(
        "--plugin",
        action="append",
        metavar="FILE",
        help="load the control laws defined in this Python file (repeatable)",
    )
    r.add_argument(
        "--compensation",
        default="scenario",
        choices=("scenario", "off", "on", "both"),
        help="observer delay compensation: as the scenario says, off, on, or both",
    )
    r.add_argument("--format", default="png", choices=FORMATS, help="file format of the figures")
    r.add_argument("--no-figures", action="store_true", help="skip the matplotlib figures")
    r.add_argument("--no-replay", action="store_true", help="skip the meshcat replay.html")
    r.add_argument(
        "--view", action="store_true", help="show the team live in meshcat, paced to real time"
    )
    r.add_argument(
        "--package-dir",
        action="append",
        default=[],
        help="a package root the scenario may name outside its own folder, also searched "
        "for package:// meshes (repeatable)",
    )
    r.add_argument("--quiet", action="store_true", help="no progress output")
    return r


def _add_laws(command: _Command) -> argparse.ArgumentParser:
    """The ``laws`` sub-command: list the registered control laws."""
    lw = command("laws", "list the registered control laws and their gains")
    lw.add_argument(
        "--plugin", action="append", metavar="FILE", help="also load the laws of this file"
    )
    return lw


def _add_validate(command: _Command) -> argparse.ArgumentParser:
    """The ``validate`` sub-command: check robot models."""
    v = command("validate", "check robot models (default: the four Table-2 followers)")
    v.add_argument(
        "urdf",
        nargs="*",
        help="URDF files, robot names (e.g. ur5) or scenario .toml files (each follower "
        "as the scenario builds it); default: the Table-2 followers",
    )
    v.add_argument("--samples", type=_positive_int, default=1000, help="random states per check")
    v.add_argument(
        "--seed", type=_seed, default=0, help="seed of the random states, in [0, 2**63 - 1]"
    )
    return v


def _add_urdf(command: _Command) -> argparse.ArgumentParser:
    """The ``urdf`` sub-command: regenerate the Table-2 follower URDFs."""
    u = command("urdf", "regenerate the Table-2 follower URDFs")
    u.add_argument("--out", default="urdf", help="folder")
    return u


def _add_replay(command: _Command) -> argparse.ArgumentParser:
    """The ``replay`` sub-command: meshcat replay of a results file."""
    rp = command("replay", "meshcat replay of a results file")
    rp.add_argument("results", help="results file (.npz) written by elteam run")
    rp.add_argument(
        "--html", help="write a self-contained HTML replay to this file (default: RESULTS.html)"
    )
    rp.add_argument("--serve", action="store_true", help="serve it live on 127.0.0.1")
    rp.add_argument(
        "--fps", type=_fps, default=30.0, help="frame rate of the replay [1/s], in [1, 240]"
    )
    rp.add_argument(
        "--package-dir",
        action="append",
        default=[],
        help="root for package:// mesh paths (repeatable)",
    )
    rp.add_argument(
        "--trust-record-paths",
        action="store_true",
        help="also read meshes from the folders the results file names (only for your own "
        "files: a stranger's file could name any folder)",
    )
    return rp


def _add_compare(command: _Command) -> argparse.ArgumentParser:
    """The ``compare`` sub-command: two records of one team, their differences and overlay."""
    from toolkit.viz.plotting import FORMATS

    c = command("compare", "difference table and overlay figure of two results files")
    c.add_argument("a", help="results file A (.npz); its sample times are compared")
    c.add_argument("b", help="results file B (.npz), interpolated onto A's times if they differ")
    c.add_argument("--out", default=".", help="folder of the figure compare.<format>")
    c.add_argument("--format", choices=FORMATS, default="png", help="figure format")
    c.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    return c


def _add_sweep(command: _Command) -> argparse.ArgumentParser:
    """The ``sweep`` sub-command: parameter study or Monte Carlo sweep."""
    sw = command("sweep", "parameter study / Monte Carlo sweep of a scenario")
    sw.add_argument("spec", help="sweep spec TOML file")
    sw.add_argument("--out", help="output folder (default: sweeps/<spec name>/)")
    engine = sw.add_mutually_exclusive_group()
    engine.add_argument(
        "--workers",
        type=_nonneg_int,
        help="local process pool size (default: one per CPU; 0: run in this process)",
    )
    engine.add_argument("--scheduler", help="run on a Dask cluster: scheduler tcp://HOST:PORT")
    engine.add_argument(
        "--dask-local",
        type=_positive_int,
        metavar="N",
        help="start a loopback-only Dask cluster of N workers",
    )
    sw.add_argument("--keep-records", action="store_true", help="save each run's full record")
    sw.add_argument("--no-figures", action="store_true", help="skip the summary plots")
    sw.add_argument("--dry-run", action="store_true", help="print the runs' axes and count only")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    return sw


def _add_bench(command: _Command) -> argparse.ArgumentParser:
    """The ``bench`` sub-command: benchmark the step loop."""
    b = command("bench", "benchmark the step loop (floor, naive loop, MuJoCo)")
    b.add_argument("--quick", action="store_true", help="N = 4 and 16 only, 1 repeat")
    b.add_argument("--json", default="bench.json", help="results file")
    b.add_argument(
        "--figure",
        metavar="FILE",
        help="also draw µs per step against team size, per pairing of equal work "
        "(.png, .svg or .pdf)",
    )
    b.add_argument(
        "--from-json",
        metavar="FILE",
        help="with --figure: draw from these saved results and run nothing",
    )
    b.add_argument("--sizes", help="2-link team sizes, e.g. 4,16 (default: 4,16,64,256)")
    b.add_argument("--ur5-sizes", help="UR5 team sizes, e.g. 4,64 ('' for none; default: 4,64)")
    b.add_argument(
        "--repeats", type=_positive_int, help="timed runs per variant (default: 3; --quick: 1)"
    )
    b.add_argument(
        "--horizon",
        type=_positive_float,
        help="simulated seconds per run [s], in whole 1 ms steps "
        "(default: 2 for 2-link teams, 1 for UR5)",
    )
    b.add_argument(
        "--no-extras", action="store_true", help="skip the end-to-end and peak-memory runs"
    )
    b.add_argument("--law", action="append", help="also time simulate() with this law (repeatable)")
    b.add_argument("--plugin", action="append", metavar="FILE", help="load the laws of this file")
    b.add_argument(
        "--deploy",
        action="store_true",
        help="instead: deploy on loopback at 200, 500 and 1000 Hz with 4 and 8 followers and "
        "print hop latency, tick jitter and deadline misses",
    )
    from toolkit.deploy.timing import REALTIME_TIMING, TIMINGS

    b.add_argument(
        "--timing",
        choices=tuple(TIMINGS),
        default=REALTIME_TIMING,
        help=f"with --deploy: the deployments' timing (default {REALTIME_TIMING}: the "
        "deadlines; see elteam deploy --timing)",
    )
    return b


def _add_deploy(command: _Command) -> argparse.ArgumentParser:
    """The ``deploy`` sub-command: the team as separate processes over Zenoh."""
    from toolkit.deploy.flags import transport_flags
    from toolkit.deploy.timing import DEFAULT_TIMING, TIMINGS

    d = command("deploy", "run one law as separate processes over Zenoh and record the run")
    d.add_argument("scenario", nargs="?", help="scenario TOML (default: the paper scenario)")
    d.add_argument("--out", default="deploy", help="folder of the records (default: deploy/)")
    d.add_argument("--law", help="the law to deploy (default: the scenario's controller.law)")
    d.add_argument(
        "--compensate",
        choices=("false", "true", "age"),
        help="observer compensation (default: the scenario's)",
    )
    d.add_argument(
        "--rate", type=_positive_float, help="control rate [Hz] (default: controller.rate, or 200)"
    )
    d.add_argument(
        "--horizon", type=_positive_float, help="run length [s] (default: the scenario's)"
    )
    d.add_argument("--raw-network", action="store_true", help="no link emulation: send at once")
    d.add_argument(
        "--timing",
        choices=tuple(TIMINGS),
        default=DEFAULT_TIMING,
        help="agreement (default: the plant steps in lockstep with the followers, who wait "
        "for each other's messages, so the run follows its traced twin) or real-time (the "
        "plant steps freely, nobody waits, the processes run at SCHED_FIFO priority where "
        "allowed: the deadlines first)",
    )
    d.add_argument(
        "--no-check", action="store_true", help="skip the traced simulation and the comparison"
    )
    d.add_argument(
        "--keep-logs", action="store_true", help="keep the run folder with every process's log"
    )
    d.add_argument("--plugin", action="append", metavar="FILE", help="load the laws of this file")
    d.add_argument(
        "--role",
        help="run one agent only: hub, recorder, plant, leader or follower:NAME (across machines)",
    )
    d.add_argument("--run-id", help="with --role: the run's id (printed when left out)")
    transport_flags(d)
    return d


NEW_GRAPHS = ("ring", "chain", "star", "tree")
"""The graphs ``elteam new --graph`` writes (``toolkit.sim.generate.GRAPHS``)."""
NEW_LAWS = ("algorithm1", "algorithm2")
"""The laws ``elteam new`` writes when no ``--law`` is given."""


def _nonneg_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (value >= 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def _add_new(command: _Command) -> argparse.ArgumentParser:
    """The ``new`` sub-command: write a scenario for a team of any arm."""
    n = command(
        "new",
        "write a commented scenario TOML for a team of any arm to standard output "
        "(e.g. elteam new --robot panda > team.toml && elteam run team.toml)",
    )
    n.add_argument(
        "--robot",
        required=True,
        metavar="NAME|FILE",
        help="a robot name (built-in or example-robot-data, e.g. ur5) or a URDF file",
    )
    n.add_argument("--followers", type=_positive_int, default=4, help="team size")
    n.add_argument("--graph", choices=NEW_GRAPHS, default="ring", help="communication graph")
    n.add_argument("--delay", type=_nonneg_float, default=0.2, help="delay of every edge [s]")
    n.add_argument(
        "--law",
        action="append",
        help="a law to run, its gains derived from the model (repeatable; default: "
        + ", ".join(NEW_LAWS)
        + ")",
    )
    n.add_argument("--horizon", type=_positive_float, default=10.0, help="simulated time [s]")
    n.add_argument("--step", type=_positive_float, default=0.001, help="integration step [s]")
    return n


_COMMANDS = (
    ("run", _add_run),
    ("laws", _add_laws),
    ("validate", _add_validate),
    ("urdf", _add_urdf),
    ("replay", _add_replay),
    ("compare", _add_compare),
    ("sweep", _add_sweep),
    ("bench", _add_bench),
    ("new", _add_new),
    ("deploy", _add_deploy),
)
"""The sub-commands, in the order ``elteam --help`` lists them."""
