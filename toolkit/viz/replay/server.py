"""The live meshcat server: a loopback-only child process, started, checked and stopped here."""

from __future__ import annotations

import atexit
import contextlib
import os
import secrets
import select
import subprocess
import time
import webbrowser
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from toolkit.errors import ReplayError
from toolkit.interpreter import python_command, toolkit_path_code
from toolkit.viz.meshes import import_meshcat
from toolkit.viz.replay.animation import DEFAULT_FPS, build_animation
from toolkit.viz.replay.scene import build_scene

LOOPBACK = "127.0.0.1"


def listening_sockets(pid: int) -> list[tuple[str, int]]:
    """TCP sockets a process listens on, read from ``/proc`` (Linux).

    Args:
        pid: Process id.

    Returns:
        ``(address, port)`` pairs; IPv6 addresses in compressed form. Empty when
        ``/proc`` is unavailable.
    """
    import ipaddress

    inodes = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            with contextlib.suppress(OSError):
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
    except OSError:
        return []
    out = []
    for table, v6 in (("tcp", False), ("tcp6", True)):
        try:
            lines = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            if len(cols) < 10 or cols[3] != "0A" or cols[9] not in inodes:  # 0A: LISTEN
                continue
            hex_addr, hex_port = cols[1].split(":")
            raw = bytes.fromhex(hex_addr)
            # /proc prints each 32-bit word in host (little-endian) order
            raw = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
            addr = ipaddress.IPv6Address(raw) if v6 else ipaddress.IPv4Address(raw)
            out.append((str(addr), int(hex_port, 16)))
    return out


def _is_loopback(address: str) -> bool:
    import ipaddress

    ip = ipaddress.ip_address(address)
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


class ReplayServer:
    """A meshcat server bound to 127.0.0.1 only, in a child process.

    Meshcat's own server binds its ZeroMQ socket to 127.0.0.1 but lets tornado
    listen for HTTP and websockets on every interface, and answers anyone. This
    one (:mod:`toolkit.viz.replay.live_server`) binds both to the loopback address,
    refuses a ``Host`` other than ``127.0.0.1:PORT``, serves the viewer and its
    WebSocket only under a random token, requires the token on every ZeroMQ
    request, accepts a WebSocket only from its own exact origin, and exits when
    this process dies (also by SIGKILL).

    Attributes:
        zmq_url: ``tcp://127.0.0.1:PORT`` for commands (with the token).
        web_url: ``http://127.0.0.1:PORT/TOKEN/static/`` to open in a browser.
    """

    def __init__(self, proc: subprocess.Popen, zmq_url: str, web_url: str, token: str = "") -> None:
        self._proc = proc
        self.zmq_url = zmq_url
        self.web_url = web_url
        self._token = token

    @property
    def pid(self) -> int:
        """Process id of the server."""
        return self._proc.pid

    @classmethod
    def start(cls, timeout: float = 30.0) -> ReplayServer:
        """Start a server and wait until it reports its URLs.

        Args:
            timeout: Time to wait for the server [s].

        Raises:
            ReplayError: The server did not start, or listens beyond 127.0.0.1.
        """
        proc = subprocess.Popen(  # -P: nothing in the working folder is imported
            python_command("-u", "-c", toolkit_path_code() + _SERVE_CODE),
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.PIPE,
        )
        token = secrets.token_urlsafe(24)  # through a pipe: never on a command line
        proc.stdin.write(f"{token} {os.getpid()}\n".encode())
        proc.stdin.close()
        urls: dict[str, str] = {}
        deadline = time.monotonic() + timeout
        buf = b""
        while len(urls) < 2:
            left = deadline - time.monotonic()
            if left <= 0 or proc.poll() is not None:
                proc.kill()
                proc.wait()
                raise ReplayError(
                    "the meshcat server did not start"
                    + (f" (exit code {proc.returncode})" if proc.returncode else " in time")
                )
            ready, _, _ = select.select([proc.stdout], [], [], min(left, 0.5))
            if not ready:
                continue
            chunk = os.read(proc.stdout.fileno(), 4096)
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for line in lines:
                key, _, value = line.decode("utf-8", "replace").strip().partition("=")
                if key in ("zmq_url", "web_url"):
                    urls[key] = value
        server = cls(proc, urls["zmq_url"], urls["web_url"], token)
        bad = [a for a in server.listening() if not _is_loopback(a[0])]
        if bad:
            server.stop()
            raise ReplayError(f"the meshcat server listened beyond loopback: {bad}; stopped it")
        _SERVERS.append(server)
        return server

    def listening(self) -> list[tuple[str, int]]:
        """``(address, port)`` of every TCP socket the server listens on."""
        return listening_sockets(self.pid)

    def visualizer(self) -> Any:
        """A ``meshcat.Visualizer`` talking to this server (its requests carry the token)."""
        from toolkit.viz.replay.live_server import TokenWindow

        window = TokenWindow(self.zmq_url, self.web_url, self._token)
        return import_meshcat().Visualizer(window=window)

    @property
    def running(self) -> bool:
        """True while the server process is alive."""
        return self._proc.poll() is None

    def stop(self) -> None:
        """Stop the server process (idempotent)."""
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        if self._proc.stdout is not None:
            self._proc.stdout.close()
        if self in _SERVERS:
            _SERVERS.remove(self)

    def __enter__(self) -> ReplayServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


_SERVERS: list[ReplayServer] = []
_SERVE_CODE = "from toolkit.viz.replay.live_server import main; main()"


def running_servers() -> list[ReplayServer]:
    """Servers started by this process and not stopped yet."""
    return [s for s in _SERVERS if s.running]


def stop_servers() -> None:
    """Stop every server this process started."""
    for server in list(_SERVERS):
        server.stop()


def _atexit_stop() -> None:
    with contextlib.suppress(Exception):
        stop_servers()


atexit.register(_atexit_stop)


def serve_replay(
    record: Any,
    fps: float = DEFAULT_FPS,
    package_dirs: Sequence[str] = (),
    open_browser: bool = False,
    block: bool = False,
    trust_record_paths: bool = False,
) -> str:
    """Play a record on a live meshcat server bound to 127.0.0.1.

    The server keeps running after the call (until :func:`stop_servers`, the
    end of this process, or, with ``block``, Ctrl-C); a browser that connects
    gets the whole scene and the animation.

    Args:
        record: The run's record.
        fps: Frame rate of the animation [frames/s].
        package_dirs: Package roots for ``package://`` meshes.
        open_browser: Open the URL in the default browser.
        block: Wait until Ctrl-C, then stop the server.

    Returns:
        The viewer URL, ``http://127.0.0.1:PORT/static/``.
    """
    server = ReplayServer.start()
    try:
        vis = server.visualizer()
        scene = build_scene(vis, record, package_dirs, trust_record_paths=trust_record_paths)
        vis.set_animation(build_animation(scene, record, fps), play=True, repetitions=1)
    except BaseException:
        server.stop()
        raise
    if open_browser:
        webbrowser.open(server.web_url, new=2)
    if block:
        try:
            while server.running:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        finally:
            server.stop()
    return server.web_url
