"""The loopback Dask cluster a sweep starts itself (``elteam sweep --dask-local N``).

A Dask scheduler runs whatever code a client submits, and loopback is no
boundary between the users of a machine, so the cluster speaks TLS with
credentials made for it alone, and none of the HTTP servers Dask starts by
default (dashboard, Prometheus, health: even without a dashboard the scheduler
listens on 8787) stays open.
"""

from __future__ import annotations

import contextlib
import os
from typing import Any

from toolkit.interpreter import SAFE_PATH_VARIABLE, safe_path_environ

__all__ = ["close_worker_http", "local_dask_cluster"]


def local_dask_cluster(n_workers: int) -> Any:
    """A loopback-only Dask ``LocalCluster`` of N single-threaded worker processes, over TLS.

    The scheduler and the workers listen on 127.0.0.1 only and speak TLS with
    credentials made for this cluster alone (``Security.temporary()``: a fresh
    key and self-signed certificate, kept in memory): a local process without
    them, of any user, can neither submit work nor read results. The HTTP
    servers (dashboard, Prometheus, health) are off: no route is installed and
    the scheduler's listener is closed once the cluster is up.
    """
    import logging

    import dask
    from distributed import LocalCluster
    from distributed.security import Security

    from toolkit.plant.native.library import ENV_THREADS

    no_http = {"distributed.scheduler.http.routes": [], "distributed.worker.http.routes": []}
    # the worker processes are `python -c ...` interpreters: PYTHONSAFEPATH keeps the
    # working folder off their sys.path (set before each spawn, restarts included)
    safe = {f"distributed.nanny.pre-spawn-environ.{SAFE_PATH_VARIABLE}": "1"}
    # one native thread per worker (the workers fill the CPUs), unless the user says
    threads = os.environ.get(ENV_THREADS, "1")
    safe[f"distributed.nanny.pre-spawn-environ.{ENV_THREADS}"] = threads
    with dask.config.set({**no_http, **safe}), safe_path_environ():
        cluster = LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            protocol="tls://",
            security=Security.temporary(),
            dashboard_address=None,
            worker_dashboard_address=None,
            silence_logs=logging.ERROR,
        )
    _close_http(cluster.scheduler)
    return cluster


def _close_http(node: Any) -> None:
    """Stop a Dask node's HTTP listener (Dask starts one even without a dashboard)."""
    server = getattr(node, "http_server", None)
    if server is not None:
        server.stop()
        getattr(node, "services", {}).pop("dashboard", None)


def _close_worker_http(dask_worker: Any = None) -> None:  # runs on each worker
    _close_http(dask_worker)


def close_worker_http(client: Any) -> None:
    """Close the HTTP listener of every worker of ``client``'s cluster."""
    with contextlib.suppress(Exception):
        client.run(_close_worker_http)
