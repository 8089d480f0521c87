"""Preparing the native path in the background, while a run takes the Python one.

The native path needs two things compiled once per machine: the C++ shim (g++,
about a minute on two cores) and the numba kernels of the native block (about as
long). A first ``elteam run`` that waited for both would take over a minute. Instead,
when the shim is not built yet, :func:`start_preparing` starts one detached process
at the lowest CPU priority (``python -P -m toolkit.sim.prepare``), and the run goes on
at once on the Python ``aba`` path, which it would otherwise only have taken as a
fallback. That process waits until the run has ended (its standard input, held open
by the run, closes when the run's process exits: on two cores a compiler beside the
run slowed it by a third even at the lowest priority), then

1. builds the shim into its cache (:func:`toolkit.plant.native.build.build_library`,
   under the cache's build lock, so a run that needs it meanwhile waits for it);
2. compiles the native block's kernels for the run's scenarios, one per law, into
   numba's cache (:func:`toolkit.sim.drive_native.compile_ahead`);

so the next run starts on the native path with warm caches. It reads the scenarios
as one line of JSON on its standard input (at most :data:`MAX_INPUT_BYTES`), holds
``prepare.lock`` in the private cache folder while it works (a second run does not
start another one) and writes what it does to ``prepare.log`` there. It is in a
session of its own: Ctrl-C in the terminal of the run that started it does not stop it.

``ELTEAM_NATIVE=1`` (native or an error) builds in the foreground instead, and
``ELTEAM_NATIVE=0`` builds nothing.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from toolkit.files import private_cache
from toolkit.scenario import MAX_SCENARIO_BYTES, Scenario, parse_scenario

__all__ = ["LOCK_NAME", "LOG_NAME", "MAX_INPUT_BYTES", "Preparing", "main", "start_preparing"]

_KEEP_OPEN: list = []  # the write ends of the preparations' standard input, open till exit

LOCK_NAME = "prepare.lock"
"""The lock the preparing process holds, in the native cache folder."""
LOG_NAME = "prepare.log"
"""Its log, in the native cache folder (emptied by each preparation as it takes the lock;
one that finds the lock taken adds its line)."""
MAX_INPUT_BYTES = 8 * MAX_SCENARIO_BYTES
"""Largest standard input the preparing process reads [bytes]."""


@dataclass(frozen=True)
class Preparing:
    """A preparation in the background.

    Attributes:
        pid: Its process id; ``None`` when one started earlier is still at work.
        log: Its log file.
    """

    pid: int | None
    log: Path


def _held(lock: Path) -> bool:
    """Whether another process holds ``lock`` now."""
    import fcntl

    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # closing releases a lock taken here
    return False


def start_preparing(runs: Sequence[Scenario]) -> Preparing | None:
    """Start the background preparation for ``runs`` (each law's scenario).

    Returns:
        The preparation (``pid`` ``None`` if one is at work already), or ``None`` when
        the cache folder is not private (a preparation would build into a temporary
        folder and lose it) or the process cannot be started.
    """
    folder, bypassed = private_cache("native")
    if bypassed:
        return None
    log = folder / LOG_NAME
    if _held(folder / LOCK_NAME):
        return Preparing(None, log)
    payload = json.dumps(
        [{"data": sc.to_dict(), "base_dir": str(Path(sc.base_dir).resolve())} for sc in runs]
    ).encode()
    env = dict(os.environ, ELTEAM_NATIVE="1")  # a failed build is an error in the log
    try:
        # appended to, never truncated here: a run started while another's preparation
        # has not yet taken the lock must not cut that one's log (the lock holder
        # empties it, :func:`main`)
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_NOFOLLOW, 0o600)
        with os.fdopen(fd, "wb") as out:
            proc = subprocess.Popen(
                [sys.executable, "-P", "-m", "toolkit.sim.prepare"],
                stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT, env=env,
                start_new_session=True, close_fds=True,
            )  # fmt: skip
        assert proc.stdin is not None
        with contextlib.suppress(BrokenPipeError):
            proc.stdin.write(payload + b"\n")
            proc.stdin.flush()
        _KEEP_OPEN.append(proc.stdin)  # closed when this process exits: the go signal
    except OSError:
        return None
    return Preparing(proc.pid, log)


def _say(line: str) -> None:
    print(f"{time.strftime('%H:%M:%S')} {line}", flush=True)


def _scenarios(raw: bytes) -> list[Scenario]:
    """The scenarios of the input; one that does not parse here (a plug-in law) is left
    out, with a line in the log."""
    out = []
    for item in json.loads(raw):
        try:
            out.append(parse_scenario(item["data"], base_dir=item["base_dir"]))
        except Exception as exc:  # left to the run that needs it
            _say(f"skipped a scenario: {exc}")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """The preparing process: lock, build the shim, compile the kernels; exit status 0
    when everything is ready, 1 when something failed (said in the log)."""
    import fcntl

    with contextlib.suppress(OSError):
        os.nice(19)
    folder, bypassed = private_cache("native")
    if bypassed:
        _say(f"not preparing: {bypassed}")
        return 1
    fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        _say("another process prepares the native path; nothing to do")
        return 0
    with contextlib.suppress(OSError, ValueError):  # the log from the last one (not a pipe)
        os.ftruncate(sys.stdout.fileno(), 0)
    raw = sys.stdin.buffer.readline(MAX_INPUT_BYTES + 1)
    if len(raw) > MAX_INPUT_BYTES:
        _say(f"input over {MAX_INPUT_BYTES} bytes; only the shim is built")
        raw = b"[]"
    _say("waiting for the run that started this to end ...")
    while sys.stdin.buffer.read(65536):  # until the end of input: the run has exited
        pass
    from toolkit.plant.native import NATIVE, dynamics_path
    from toolkit.sim.assemble import assemble, assemble_team
    from toolkit.sim.drive_native import compile_ahead

    start = time.monotonic()
    scenarios = _scenarios(raw or b"[]")
    outcome: dict[str, str] = {}

    def compile_all() -> None:  # numba in this thread, g++ in its own process
        for sc in scenarios:
            label = f"{sc.name}:{sc.controller.law}"
            try:
                done = compile_ahead(assemble(sc, assemble_team(sc)))
            except Exception as exc:  # the run compiles what is missing
                outcome[label] = f"not compiled ahead: {exc}"
                continue
            outcome[label] = "kernels compiled" if done else "not on the native block"
            _say(f"{label}: {outcome[label]} ({time.monotonic() - start:.1f} s)")

    worker = threading.Thread(target=compile_all, name="elteam-compile-ahead", daemon=True)
    _say(f"building the native shim and compiling {len(scenarios)} scenarios' kernels ...")
    worker.start()
    try:
        path = dynamics_path(_say)
    except Exception as exc:  # the log is its only reader
        _say(f"the shim could not be built: {exc}")
        return 1
    _say(f"forward dynamics: {path} ({time.monotonic() - start:.1f} s)")
    worker.join()
    failed = path != NATIVE or any(v.startswith("not compiled") for v in outcome.values())
    for label, what in outcome.items():
        if what.startswith("not compiled"):
            _say(f"{label}: {what}")
    _say(f"done in {time.monotonic() - start:.1f} s" + (", with failures above" if failed else ""))
    return int(failed)


if __name__ == "__main__":
    sys.exit(main())
