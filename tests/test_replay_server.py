"""The meshcat server (toolkit.viz.replay.server): bound to loopback only, gone with its parent."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from replay_fixtures import (
    team_record,
)

from toolkit.viz import replay
from toolkit.viz.replay import (
    ReplayError,
    listening_sockets,
    serve_replay,
)


def _non_loopback_ipv4() -> str | None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.255.255.255", 1))  # no packet is sent for UDP connect
            ip = s.getsockname()[0]
        except OSError:
            return None
    return None if ip.startswith("127.") or ip == "0.0.0.0" else ip


def _listening_ports_from_proc(pid: int) -> list[tuple[str, int]]:
    """Independent of the library: psutil when present, else the /proc tables."""
    try:
        import psutil
    except ImportError:
        return listening_sockets(pid)
    conns = psutil.Process(pid).net_connections(kind="inet")
    return [(c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN]


def test_serve_replay_listens_on_loopback_only() -> None:
    if not Path("/proc/self/net/tcp").exists():
        pytest.skip("no /proc/net/tcp to inspect listening sockets")
    try:
        url = serve_replay(team_record(horizon=1.0))
    except ReplayError as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"the meshcat server cannot start here: {exc}")
    try:
        assert url.startswith("http://127.0.0.1:") and url.endswith("/static/")
        srv = replay.running_servers()[-1]
        port = int(url.split(":")[2].split("/")[0])
        for socks in (listening_sockets(srv.pid), _listening_ports_from_proc(srv.pid)):
            assert len(socks) >= 2, socks  # HTTP/websocket and ZeroMQ
            assert {p for _, p in socks} >= {port, int(srv.zmq_url.rsplit(":", 1)[1])}
            assert all(addr in ("127.0.0.1", "::ffff:127.0.0.1") for addr, _ in socks), socks
        with urllib.request.urlopen(url, timeout=10) as resp:
            assert resp.status == 200 and b"<html" in resp.read().lower()
        evil = urllib.request.Request(url, headers={"Host": f"attacker.example:{port}"})
        with pytest.raises(urllib.error.HTTPError, match="403"):
            urllib.request.urlopen(evil, timeout=10)
        ip = _non_loopback_ipv4()
        if ip is not None:
            with pytest.raises(OSError):
                socket.create_connection((ip, port), timeout=2).close()
    finally:
        replay.stop_servers()
    assert replay.running_servers() == []


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_the_server_exits_with_elteam_replay_serve(sig, tmp_path: Path) -> None:
    path = team_record(horizon=0.2).save(tmp_path / "r.npz")
    proc = subprocess.Popen(
        [sys.executable, "-m", "toolkit.cli", "replay", str(path), "--serve"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    child = None
    try:
        for line in proc.stdout:
            if line.startswith("meshcat: "):
                break
        children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
        (child,) = (int(c) for c in children)
        assert Path(f"/proc/{child}").exists()
        proc.send_signal(sig)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 15
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(child), "the meshcat server outlived elteam replay --serve"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if child is not None and _alive(child):
            os.kill(child, signal.SIGKILL)


def _alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie awaiting its reaper counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_the_server_starts_in_a_folder_with_a_planted_struct_py(tmp_path, monkeypatch) -> None:
    """``-P``: the server child imports nothing from the working folder, yet finds toolkit."""
    from test_interpreter import plant

    markers = plant(tmp_path)
    monkeypatch.chdir(tmp_path)
    try:
        server = replay.ReplayServer.start()
    except ReplayError as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"the meshcat server cannot start here: {exc}")
    try:
        cmdline = Path(f"/proc/{server.pid}/cmdline").read_bytes().split(b"\0")
        assert cmdline[1] == b"-P"
    finally:
        server.stop()
    assert not list(markers.iterdir())
