"""Drawing a run's figures and replay while the next run simulates: a helper process.

``elteam run`` simulates its runs one after the other in the main process; what
each run draws (its figures, its ``replay.html``, at the end the comparison
figure) is a *job* on an :class:`OutputJobs`. The figures are queued for a helper
process, a fresh Python interpreter started with this module's :func:`serve`,
which draws them one run at a time while the main process goes on simulating and
writes the run's replay; once the runs are done the main process takes the jobs
left in the queue itself, side by side with the helper. On two cores this hides
most of the drawing behind the simulation. Without a helper every job runs at
once, in order, as it always did.

The helper is only an accelerator: the outputs are the same files, written by
the same functions, in or out of it. A job that fails in the helper is run again
in the main process, so its error is raised there as it would be without a
helper; a helper that cannot start or dies leaves its jobs to the main process.
The helper is a new interpreter (not a fork), so it shares no thread or lock with
the main process and never imports a user's ``__main__`` script (nor, started
with ``-P``, a module of the working folder); it ignores
SIGINT (a Ctrl-C reaches the whole process group) and leaves signals to the main
process, which stops handing out jobs. It imports neither numba nor Pinocchio.

Messages on the helper's stdin and stdout are length-prefixed pickles between
two processes of this same code; nothing from outside is unpickled.
"""

from __future__ import annotations

import collections
import contextlib
import os
import pickle
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from toolkit.interpreter import python_command, toolkit_path_code

_HEADER = struct.Struct("<Q")


# ----------------------------------------------------------------------------- the jobs


def figures_job(
    record: Any, folder: Path, fmt: str, thresholds: Sequence, stems: Sequence[str] | None = None
) -> list[Path]:
    """Write the figures of one run, or those named in ``stems``
    (:func:`toolkit.viz.figures.write_figures`)."""
    from toolkit.viz.figures import write_figures

    return write_figures(_record(record), folder, fmt=fmt, thresholds=thresholds, stems=stems)


def replay_job(record: Any, path: Path, package_dirs: Sequence[str]) -> list[Path]:
    """Write the run's ``replay.html``; nothing when replay support is not installed."""
    try:
        from toolkit.viz.replay import write_replay_html
    except ImportError:  # replay support not installed
        return []
    # our own fresh record: the folders it names were checked when the scenario loaded
    rec = _record(record)
    return [write_replay_html(rec, path, package_dirs=package_dirs, trust_record_paths=True)]


def comparison_job(traces: Sequence, out: Path, fmt: str) -> list[Path]:
    """Write the comparison figure of the runs (:mod:`toolkit.viz.compare`)."""
    from toolkit.viz.compare import write_comparison

    return write_comparison(traces, out, fmt)


JOBS: dict[str, Callable[..., list[Path]]] = {
    "figures": figures_job,
    "replay": replay_job,
    "comparison": comparison_job,
}
"""The jobs a helper runs, by name."""


@dataclass(frozen=True)
class _SavedRecord:
    """A saved record, sent to the helper as its results file's path.

    The main process keeps the record itself in ``record`` and uses it; a pickle
    carries the path only, and the helper loads the file (0.05 s for the paper
    scenario's 18.6 MB). Sent whole instead, the record crossed the pipe in 64 kB
    pieces, each waiting for the main process's busy thread to hand over the
    interpreter lock: 0.7-1 s before the helper's first figure.
    """

    path: Path
    record: Any = field(default=None, compare=False, repr=False)

    def __reduce__(self) -> tuple:
        return (_SavedRecord, (self.path,))


_LOADED: dict[str, Any] = {}
"""The helper's last loaded record, keyed by its file's path, size and time: a run's
figures come as several jobs, and each would load the file again."""


def _record(record: Any) -> Any:
    if not isinstance(record, _SavedRecord):
        return record
    if record.record is not None:
        return record.record
    from toolkit.records.record import Record

    st = os.stat(record.path)
    key = f"{record.path}|{st.st_size}|{st.st_mtime_ns}|{st.st_ino}"
    if key not in _LOADED:
        _LOADED.clear()
        _LOADED[key] = Record.load(record.path)
    return _LOADED[key]


def sendable(record: Any, saved_path: Path) -> Any:
    """``record`` as a job's argument: itself here, its results file for the helper."""
    return _SavedRecord(Path(saved_path), record)


@dataclass
class Job:
    """One output to draw.

    Attributes:
        key: ``(run label, kind)``; kind is a name in :data:`JOBS`.
        args: Arguments of the job function.
        result: The paths written, once done.
        seconds: How long it took [s].
        where: ``"main"`` or ``"helper"`` (of a merged report: ``"helper and main"``
            when both drew parts of it).
        local_only: Run it in the main process (it failed in the helper).
        part: ``(k, n)``: part k of the n jobs of one key (a run's figures come as
            several, so that both processes share the last run's).
    """

    key: tuple[str, str]
    args: tuple
    result: list[Path] | None = None
    seconds: float = 0.0
    where: str = ""
    local_only: bool = False
    part: tuple[int, int] = (1, 1)

    def run_here(self) -> None:
        t0 = time.perf_counter()
        self.result = list(JOBS[self.key[1]](*self.args))
        self.seconds, self.where = time.perf_counter() - t0, "main"


# ----------------------------------------------------------------------------- the helper


def _write_frame(fh, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    fh.write(_HEADER.pack(len(data)))
    fh.write(data)
    fh.flush()


def _read_exact(fh, n: int) -> bytes | None:
    chunks, got = [], 0
    while got < n:
        chunk = fh.read(n - got)
        if not chunk:
            return None
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def _read_frame(fh) -> Any:
    """The next message, or ``None`` at the end of the stream."""
    head = _read_exact(fh, _HEADER.size)
    if head is None:
        return None
    data = _read_exact(fh, _HEADER.unpack(head)[0])
    return None if data is None else pickle.loads(data)


def serve() -> None:
    """The helper's main loop: read jobs from stdin, answer on stdout, until end of input."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process decides on signals
    answers = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # anything printed goes to stderr, not into the answers
    jobs = sys.stdin.buffer
    _warm_up()
    import gc

    gc.freeze()  # the modules live as long as the helper: no full collection walks them
    _write_frame(answers, ("ready",))
    while True:
        msg = _read_frame(jobs)
        if msg is None:
            return
        name, args = msg
        t0 = time.perf_counter()
        try:
            result = JOBS[name](*args)
        except BaseException as exc:  # reported; the main process runs the job again
            _write_frame(answers, ("error", f"{type(exc).__name__}: {exc}"))
        else:
            _write_frame(answers, ("ok", list(result), time.perf_counter() - t0))


def _warm_up() -> None:
    """Import what the figure jobs use while the main process is still busy simulating
    (the replays are written by the main process: meshcat is not imported here)."""
    with contextlib.suppress(Exception):
        import matplotlib.backends.backend_agg
        import matplotlib.figure  # noqa: F401

        import toolkit.records.record  # unpickling a job's record
        import toolkit.viz.compare
        import toolkit.viz.figures  # noqa: F401


class _Helper:
    """The helper process, driven from a thread of the main process."""

    def __init__(self) -> None:
        # -P: a struct.py in the working folder is not imported (toolkit.interpreter)
        # os._exit: the helper has nothing to tear down (it would take half a second)
        code = toolkit_path_code() + "import os, toolkit.outputs as o; o.serve(); os._exit(0)"
        self.proc = subprocess.Popen(
            python_command("-c", code), stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0
        )

    def ready(self) -> bool:
        msg = _read_frame(self.proc.stdout)
        return msg == ("ready",)

    def run(self, job: Job) -> bool:
        """Run ``job`` in the helper; False if the helper is gone."""
        try:
            _write_frame(self.proc.stdin, (job.key[1], job.args))
        except (OSError, ValueError):
            return False
        msg = _read_frame(self.proc.stdout)
        if msg is None:
            return False
        if msg[0] == "ok":
            job.result, job.seconds, job.where = msg[1], msg[2], "helper"
        else:  # the main process runs it again, so that its error is raised there
            job.local_only = True
        return True

    def close(self, wait: bool) -> None:
        with contextlib.suppress(OSError):
            self.proc.stdin.close()
        if not wait:
            self.proc.kill()
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()


def merged(parts: Sequence[Job]) -> Job:
    """The parts of one key as one job: their files in part order, their times summed."""
    parts = sorted(parts, key=lambda j: j.part[0])
    wheres = sorted({j.where for j in parts})
    files = [p for j in parts for p in (j.result or ())]
    first = parts[0]
    return Job(
        first.key,
        (),
        result=files if any(j.result is not None for j in parts) else None,
        seconds=sum(j.seconds for j in parts),
        where=" and ".join(wheres),
    )


@dataclass
class OutputJobs:
    """A queue of output jobs, served by a helper process and by the main process.

    Args:
        helper: Start a helper process (default: :func:`helper_wanted`).
    """

    helper: bool | None = None
    done: list[Job] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._queue: collections.deque[Job] = collections.deque()
        self._cond = threading.Condition()
        self._closed = False
        self._busy = False
        self._reported = 0
        self._parts: dict[tuple[str, str], list[Job]] = {}
        self._proc: _Helper | None = None
        self._thread: threading.Thread | None = None
        if self.helper is None:
            self.helper = helper_wanted()
        if self.helper:
            try:
                self._proc = _Helper()
            except OSError:
                self._proc = None
            else:
                self._thread = threading.Thread(
                    target=self._feed, name="elteam-output-helper", daemon=True
                )
                self._thread.start()

    # -- the thread that feeds the helper

    def _feed(self) -> None:
        assert self._proc is not None
        try:
            ok = self._proc.ready()
        except Exception:
            ok = False
        while ok:
            with self._cond:
                while not self._closed and not any(not j.local_only for j in self._queue):
                    self._cond.wait()
                job = next((j for j in self._queue if not j.local_only), None)
                if job is None:  # closed and nothing left for the helper
                    return
                self._queue.remove(job)
                self._busy = True
            try:
                ok = self._proc.run(job)
            except Exception:
                ok = False
            with self._cond:
                self._busy = False
                if not ok or job.local_only:
                    self._queue.appendleft(job)  # the main process takes it
                else:
                    self.done.append(job)
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    # -- the main process

    def add(
        self, key: tuple[str, str], *args: Any, here: bool = False, part: tuple[int, int] = (1, 1)
    ) -> None:
        """Queue a job, ``JOBS[key[1]](*args)``, for the helper.

        With ``here``, or without a helper, the job runs at once in this process
        (as it would without any helper: done before the next run starts).
        ``part`` is ``(k, n)`` for part k of n jobs queued under one key.
        """
        job = Job(key, args, part=part)
        if here or self._proc is None:
            job.run_here()
            with self._cond:
                self.done.append(job)
            return
        with self._cond:
            self._queue.append(job)
            self._cond.notify_all()

    def cancel(self) -> None:
        """Drop the jobs not started yet (a signal came)."""
        with self._cond:
            self._queue.clear()

    def finished(self) -> list[Job]:
        """Jobs done since the last call, in the order they finished; the parts of
        one key are reported once, merged, when the last of them is done."""
        with self._cond:
            new = self.done[self._reported :]
            self._reported = len(self.done)
        out = []
        for job in new:
            if job.part[1] == 1:
                out.append(job)
                continue
            parts = self._parts.setdefault(job.key, [])
            parts.append(job)
            if len(parts) == job.part[1]:
                out.append(merged(self._parts.pop(job.key)))
        return out

    def results(self) -> dict[tuple[str, str], list[Path]]:
        """The files each key's jobs wrote, its parts' in part order (jobs that wrote
        nothing, e.g. failed, are left out)."""
        groups: dict[tuple[str, str], list[Job]] = {}
        with self._cond:
            for job in self.done:
                groups.setdefault(job.key, []).append(job)
        whole = (merged(g) if len(g) > 1 else g[0] for g in groups.values())
        return {job.key: job.result for job in whole if job.result is not None}

    def work(self, stopped: Callable[[], bool] = lambda: False) -> None:
        """Run queued jobs here, side by side with the helper, until none is left.

        Returns when every job is done, or, once ``stopped()``, when the jobs
        already started are done (the others are dropped).
        """
        while True:
            with self._cond:
                if stopped():
                    self._queue.clear()
                job = self._queue.popleft() if self._queue else None
                if job is None:
                    if not self._busy:
                        return
                    self._cond.wait(0.2)
                    continue
            job.run_here()
            with self._cond:
                self.done.append(job)

    def close(self) -> None:
        """Stop the helper: after its current job, or at once if it never got one."""
        if self._closed:
            return
        with self._cond:
            self._closed = True
            self._cond.notify_all()
            started = any(j.where == "helper" for j in self.done) or self._busy
        if self._proc is not None:
            self._proc.close(wait=started)
        if self._thread is not None:
            self._thread.join(timeout=60)

    def __enter__(self) -> OutputJobs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


IDLE_WINDOW = 0.05
"""How long :func:`idle_cores` watches the CPUs [s]."""


def _cpu_times() -> tuple[float, float, int] | None:
    """``(idle, total, cpus)`` jiffies of all CPUs from ``/proc/stat``, or ``None``."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            lines = fh.read(65536).splitlines()
    except OSError:
        return None
    cpus = sum(1 for ln in lines if ln.startswith("cpu") and ln[3:4].isdigit())
    first = lines[0].split() if lines else []
    if not cpus or len(first) < 6 or first[0] != "cpu":
        return None
    values = [float(v) for v in first[1:]]
    return values[3] + values[4], sum(values[:8]), cpus  # idle + iowait; user..steal


def idle_cores(window: float = IDLE_WINDOW) -> float | None:
    """How many cores were idle over the next ``window`` [s] (``/proc/stat``), or
    ``None`` where the system does not say."""
    import time

    before = _cpu_times()
    if before is None:
        return None
    time.sleep(window)
    after = _cpu_times()
    if after is None or after[1] <= before[1]:
        return None
    return after[2] * (after[0] - before[0]) / (after[1] - before[1])


def helper_wanted() -> bool:
    """True when a helper process pays: ``ELTEAM_HELPER=1``, or (unless
    ``ELTEAM_HELPER=0``) two or more cores of which one is free.

    "Free" is judged from what the CPUs do now: at least three quarters of a core
    idle over :data:`IDLE_WINDOW` (:func:`idle_cores`); where the system does not
    say, from the one-minute load average (below ``cores - 1``), which lags: a run
    started right after another would find its own predecessor's load there. On a
    busy machine the helper only costs CPU: its own start-up (about 1 s) and, with
    both processes drawing, slower drawing per figure, with no core to gain.
    """
    choice = os.environ.get("ELTEAM_HELPER", "").strip()
    if choice == "0" or not sys.executable:
        return False
    if choice == "1":
        return True
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cores = cores or 1
    if cores < 2:
        return False
    idle = idle_cores()
    if idle is not None:
        return idle >= 0.75
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # no load average (Windows): assume a free core
        load = 0.0
    return load < cores - 1
