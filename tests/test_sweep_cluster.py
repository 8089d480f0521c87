"""The loopback Dask cluster of ``--dask-local``: TLS only, no HTTP, no foothold for
another local process (toolkit.sweep.cluster)."""

from __future__ import annotations

import contextlib
import json
import os
import re
import socket
import subprocess
import sys

from test_sweep import small

from toolkit.sweep import SweepOptions, local_dask_cluster, parse_sweep, run_sweep


def test_local_dask_cluster_binds_loopback_only_with_tls_and_no_http():
    from toolkit.viz.replay import listening_sockets

    cluster = local_dask_cluster(1)
    try:
        assert cluster.scheduler_address.startswith("tls://127.0.0.1:")
        workers = cluster.scheduler_info["workers"]
        assert workers and all(w.startswith("tls://127.0.0.1:") for w in workers)
        assert cluster.security.require_encryption
        assert "dashboard" not in cluster.scheduler.services
        sockets = listening_sockets(os.getpid())  # scheduler and nannies live here
        assert sockets and all(a == "127.0.0.1" for a, _ in sockets)
        assert 8787 not in {port for _, port in sockets}
        for _, port in sockets:  # none of them speaks plain HTTP
            with socket.create_connection(("127.0.0.1", port), timeout=2) as conn:
                conn.settimeout(2)
                conn.sendall(b"GET /json/identity.json HTTP/1.0\r\n\r\n")
                with contextlib.suppress(OSError):
                    assert not conn.recv(64).startswith(b"HTTP/")
    finally:
        cluster.close()


def _safe_path() -> int:
    return sys.flags.safe_path


def _threads() -> str | None:
    return os.environ.get("ELTEAM_THREADS")


def test_dask_local_workers_start_without_the_working_folder_on_their_path(monkeypatch):
    """``PYTHONSAFEPATH=1`` when the worker processes are spawned (``python -c ...``), and
    one native thread each (the workers fill the CPUs)."""
    from distributed import Client

    monkeypatch.delenv("ELTEAM_THREADS", raising=False)
    cluster = local_dask_cluster(1)
    try:
        with Client(cluster) as client:
            assert set(client.run(_safe_path).values()) == {1}
            assert set(client.run(_threads).values()) == {"1"}
    finally:
        cluster.close()


ATTACK = """
import json, sys
from pathlib import Path
from distributed import Client
from distributed.security import Security

address, marker = sys.argv[1], sys.argv[2]
port = address.rsplit(":", 1)[1]
out = {}
for label, addr, security in [
    ("plain tcp", f"tcp://127.0.0.1:{port}", None),
    ("tls without credentials", address, Security(require_encryption=True)),
    ("tls with credentials of its own", address, Security.temporary()),
]:
    try:
        client = Client(addr, security=security, timeout="4s")
    except Exception as exc:
        out[label] = "refused: " + type(exc).__name__
        continue
    try:
        client.submit(Path(marker).touch, pure=False).result(timeout=10)
        out[label] = "RAN CODE"
    except Exception as exc:
        out[label] = "failed: " + type(exc).__name__
    finally:
        client.close()
print(json.dumps(out))
"""


def test_a_client_without_the_credentials_cannot_submit_work_to_a_dask_local_sweep(tmp_path):
    """Another local process connects while the sweep runs: it gets no foothold."""
    spec = parse_sweep(small(horizon=0.05, replicates=1))
    lines: list[str] = []
    attempts: list[dict] = []
    marker = tmp_path / "pwned"

    def attack(_row):
        if attempts:
            return
        address = re.search(r"on dask (\S+)", "\n".join(lines)).group(1)
        proc = subprocess.run(
            [sys.executable, "-c", ATTACK, address, str(marker)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        attempts.append(json.loads(proc.stdout.strip().splitlines()[-1]))

    res = run_sweep(
        spec,
        tmp_path / "out",
        SweepOptions(dask_local=1, figures=False, log=lines.append, on_row=attack),
    )
    assert len(attempts[0]) == 3
    assert all(v.startswith("refused") for v in attempts[0].values()), attempts
    assert not marker.exists()
    assert res.engine.startswith("dask tls://127.0.0.1:") and res.done == 4
