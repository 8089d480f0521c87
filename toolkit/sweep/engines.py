"""Execution engines of a sweep: in this process, a local process pool, or Dask."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from typing import Any

from toolkit.errors import ScenarioError
from toolkit.interpreter import SAFE_PATH_VARIABLE, safe_path_environ
from toolkit.sweep.cluster import close_worker_http, local_dask_cluster
from toolkit.sweep.worker import RunTask, run_task, worker_init


class Engine:
    """Runs a sweep's tasks: ``submit``, ``wait_any``, ``capacity`` (tasks kept in flight).

    Attributes:
        name: What it is, for the log and :attr:`~toolkit.sweep.runner.SweepResult.engine`.
        workers: How many runs it does at once.
    """

    name = "engine"
    workers = 1

    def submit(self, task: RunTask) -> Any:
        """Start :func:`~toolkit.sweep.worker.run_task` on ``task``; its future."""
        raise NotImplementedError

    def wait_any(self, futures: Sequence[Any]) -> list[Any]:
        """Block until at least one of ``futures`` is done; the done ones."""
        raise NotImplementedError

    def capacity(self) -> int:
        """How many tasks to keep in flight (twice the workers, plus two)."""
        return 2 * self.workers + 2

    def cancel(self, futures: Sequence[Any]) -> None:
        """Cancel the runs of ``futures`` (those not started yet, at least)."""
        for f in futures:
            f.cancel()

    def close(self) -> None:
        """Release what the engine started (nothing here)."""


class InlineEngine(Engine):
    """Runs each task in this process as it is submitted (``workers=0``)."""

    name = "inline"

    def submit(self, task: RunTask) -> Future:
        fut: Future = Future()
        fut.set_result(run_task(task))
        return fut

    def wait_any(self, futures):
        return list(futures)

    def capacity(self) -> int:
        return 1


class _PoolEngine(Engine):
    def __init__(self, executor: Executor, workers: int, own: bool) -> None:
        self.executor, self.workers, self.own = executor, workers, own
        self.name = f"process pool ({workers} workers)"

    def submit(self, task):
        return self.executor.submit(run_task, task)

    def wait_any(self, futures):
        return list(futures_wait(futures, return_when=FIRST_COMPLETED).done)

    def close(self):
        if self.own:
            self.executor.shutdown(wait=True, cancel_futures=True)


class _DaskEngine(Engine):
    def __init__(self, client: Any, cluster: Any = None, own: bool = False) -> None:
        self.client, self.cluster, self.own = client, cluster, own
        self._checked = 0.0
        self.workers = 1
        self.token = os.urandom(4).hex()
        self.capacity()
        self.name = f"dask {client.scheduler.address} ({self.workers} threads)"

    def capacity(self) -> int:
        now = time.monotonic()
        if now - self._checked > 5.0:  # the cluster may scale
            self.workers = max(1, sum(self.client.nthreads().values()))
            self._checked = now
        return 2 * self.workers + 2

    def submit(self, task):
        key = f"elteam-run-{task.run_id}-{self.token}"  # unique even if a client is reused
        return self.client.submit(run_task, task, key=key, pure=False)

    def wait_any(self, futures):
        from distributed import wait

        return list(wait(list(futures), return_when="FIRST_COMPLETED").done)

    def cancel(self, futures):
        with contextlib.suppress(Exception):
            self.client.cancel(list(futures))

    def close(self):
        if self.own:
            self.client.close()
            if self.cluster is not None:
                self.cluster.close()


def default_workers() -> int:
    """Worker count of the default pool: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def process_pool(workers: int | None = None) -> ProcessPoolExecutor:
    """A process pool for sweeps: forkserver (Linux) or spawn, Ctrl-C ignored in workers.

    The interpreters ``multiprocessing`` starts (``python -c ...``) would put the
    working folder ahead of the standard library on their ``sys.path``; they are
    started with ``PYTHONSAFEPATH=1`` (:mod:`toolkit.interpreter`). The forkserver
    and the resource tracker are started here, inside that environment, and the
    workers are forked from the forkserver; with spawn (no forkserver on this
    system) workers start as the pool needs them, so the variable stays set in
    this process.
    """
    methods = multiprocessing.get_all_start_methods()
    method = "forkserver" if "forkserver" in methods else "spawn"
    ctx = multiprocessing.get_context(method)
    if method == "spawn":
        os.environ[SAFE_PATH_VARIABLE] = "1"
    with safe_path_environ():
        pool = ProcessPoolExecutor(
            max_workers=workers or default_workers(), mp_context=ctx, initializer=worker_init
        )
        if method == "forkserver":
            from multiprocessing import forkserver

            forkserver.ensure_running()  # and the resource tracker
    return pool


CONNECT_TIMEOUT = 20.0
"""How long ``--scheduler`` waits for the Dask scheduler to answer [s]."""


def _connect(address: str) -> Any:
    """A Dask client of the scheduler at ``address``.

    Raises:
        ScenarioError: on ``--scheduler`` when the address is malformed or nothing
            answers there within :data:`CONNECT_TIMEOUT`.
    """
    from distributed import Client

    try:
        return Client(address, timeout=f"{CONNECT_TIMEOUT:g}s")
    except (OSError, ValueError, TypeError, TimeoutError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ScenarioError(
            "--scheduler",
            f"cannot connect to a Dask scheduler there ({reason[:200]}); give its address as "
            "tcp://HOST:PORT and check that it runs",
            address,
        ) from exc


def make_engine(
    workers: int | None,
    scheduler: str | None,
    dask_local: int | None,
    executor: Any,
    say: Callable[[str], None] = lambda _line: None,
) -> Engine:
    """The engine chosen by at most one of the four (:class:`~toolkit.sweep.runner.SweepOptions`).

    Args:
        workers: Local process pool size (``0``: :class:`InlineEngine`).
        scheduler: Address of a running Dask scheduler (a warning unless ``tls://``).
        dask_local: Workers of a loopback Dask cluster started here.
        executor: An existing ``concurrent.futures`` executor or Dask client (not
            closed by the engine).
        say: Called with warnings.

    Returns:
        The engine; with none chosen, a pool of :func:`default_workers` workers.

    Raises:
        ScenarioError: More than one chosen (field ``engine``), ``workers < 0``
            (``--workers``), ``dask_local < 1`` (``--dask-local``), or an
            unreachable scheduler (``--scheduler``).
    """
    chosen = [x is not None for x in (workers, scheduler, dask_local, executor)]
    if sum(chosen) > 1:
        raise ScenarioError(
            "engine", "give at most one of workers, scheduler, dask_local, executor", None
        )
    if executor is not None:
        if isinstance(executor, Executor):
            n = getattr(executor, "_max_workers", None) or default_workers()
            return _PoolEngine(executor, n, own=False)
        return _DaskEngine(executor, own=False)
    if scheduler is not None:
        if not scheduler.startswith("tls://"):
            say(
                f"warning: {scheduler} is not a tls:// address; whoever can reach that "
                "scheduler can run code on its workers (see docs/sweeps.md)"
            )
        return _DaskEngine(_connect(scheduler), own=True)
    if dask_local is not None:
        if dask_local < 1:
            raise ScenarioError("--dask-local", "must be >= 1 worker", dask_local)
        from distributed import Client

        cluster = local_dask_cluster(dask_local)
        client = Client(cluster)
        close_worker_http(client)
        return _DaskEngine(client, cluster, own=True)
    if workers == 0:
        return InlineEngine()
    if workers is not None and workers < 0:
        raise ScenarioError("--workers", "must be >= 0 (0: run in this process)", workers)
    n = workers or default_workers()
    return _PoolEngine(process_pool(n), n, own=True)
