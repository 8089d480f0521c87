"""The live meshcat server's child process, and the client window that talks to it.

:class:`toolkit.viz.replay.ReplayServer` starts :func:`main` in a child process.
Against meshcat's own server, the child

* binds its web and ZeroMQ sockets to 127.0.0.1 only, and refuses an HTTP
  ``Host`` other than ``127.0.0.1:PORT``;
* requires a random **token** (read from its stdin, never on a command line):
  the viewer is served only under ``/TOKEN/static/`` and its WebSocket only at
  ``/TOKEN/ws``, and every ZeroMQ request must carry the token as its first
  frame (:class:`TokenWindow` adds it), so another local process can neither
  open the page nor fetch the scene;
* accepts a WebSocket only from the exact origin ``http://127.0.0.1:PORT``;
* **exits with its parent**: ``prctl(PR_SET_PDEATHSIG)`` on Linux (the child is
  sent SIGTERM when the parent dies, also by SIGKILL), and a watchdog that
  polls the parent pid twice a second elsewhere (or if the parent died first).
"""

from __future__ import annotations

import contextlib
import hmac
import os
import re
import signal
import sys
from typing import Any

__all__ = ["LOOPBACK", "TokenWindow", "main", "viewer_index"]

LOOPBACK = "127.0.0.1"
WATCHDOG_MS = 500
"""Period of the parent-pid watchdog [ms]."""
_PR_SET_PDEATHSIG = 1


def viewer_index(token: str) -> str:
    """meshcat's viewer page, connecting its WebSocket to ``/TOKEN/ws``."""
    from toolkit.viz.meshes import import_meshcat

    zs = import_meshcat().servers.zmqserver
    with open(os.path.join(zs.VIEWER_ROOT, zs.VIEWER_HTML), encoding="utf-8") as fh:
        page = fh.read()
    connect = f'viewer.connect("ws://" + location.host + "/{token}/ws");'
    if "viewer.connect();" not in page:  # pragma: no cover - another meshcat version
        raise RuntimeError("meshcat's index.html has no viewer.connect(); cannot add the token")
    return page.replace("viewer.connect();", connect)


def _die_with_parent(parent: int) -> None:
    """Ask the kernel to SIGTERM this process when its parent dies (Linux)."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(0)


def main() -> None:  # pragma: no cover - runs in the server child process
    """Entry point of the server child: reads ``TOKEN PARENT_PID`` from stdin."""
    token, parent = _read_handshake()
    _die_with_parent(parent)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    bridge = _bridge_class(token)(host=LOOPBACK)
    bridge.web_url = f"http://{LOOPBACK}:{bridge.fileserver_port}/{token}/static/"
    _run(bridge, parent)


def _read_handshake() -> tuple[str, int]:  # pragma: no cover - server child
    """The token and the parent's pid, from the first line of stdin."""
    line = sys.stdin.readline().split()
    return line[0], int(line[1])


def _web_handlers(zs: Any, page: str, state: dict[str, Any]) -> tuple[type, ...]:
    """The web app and its handlers: loopback ``Host`` only, the exact origin for the socket.

    Returns:
        ``(App, Index, Static, Socket)``; ``App.listen`` records the port in ``state``.
    """
    import tornado.web

    def host_ok(host: str) -> bool:
        return host == f"{LOOPBACK}:{state.get('port')}"

    class App(tornado.web.Application):
        def listen(self, port: int, address: str | None = None, **kwargs: Any):
            server = super().listen(port, address=LOOPBACK, **kwargs)
            state["port"] = port
            return server

    class Static(zs.StaticFileHandlerNoCache):
        def prepare(self) -> None:
            if not host_ok(self.request.host):
                raise tornado.web.HTTPError(403)

    class Index(tornado.web.RequestHandler):
        def prepare(self) -> None:
            if not host_ok(self.request.host):
                raise tornado.web.HTTPError(403)

        def get(self) -> None:
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.set_header("Cache-Control", "no-store")
            self.finish(page)

    class Socket(zs.WebSocketHandler):
        def check_origin(self, origin: str) -> bool:
            return host_ok(self.request.host) and origin == f"http://{LOOPBACK}:{state['port']}"

        def on_close(self) -> None:
            self.bridge.websocket_pool.discard(self)

    return App, Index, Static, Socket


def _bridge_class(token: str) -> type:
    """meshcat's ZeroMQ-WebSocket bridge, serving under ``/TOKEN/`` and checking the token."""
    import tornado.websocket

    from toolkit.viz.meshes import import_meshcat

    zs = import_meshcat().servers.zmqserver
    App, Index, Static, Socket = _web_handlers(zs, viewer_index(token), {})

    class Bridge(zs.ZMQWebSocketBridge):
        def make_app(self):
            static = {"path": zs.VIEWER_ROOT, "default_filename": zs.VIEWER_HTML}
            return App(
                [
                    (rf"/{token}/static/(?:{re.escape(zs.VIEWER_HTML)})?", Index),
                    (rf"/{token}/static/(.*)", Static, static),
                    (rf"/{token}/ws", Socket, {"bridge": self}),
                ]
            )

        def setup_zmq(self, url):
            sock, stream, url = super().setup_zmq(url)
            stream.on_recv(self.checked)
            return sock, stream, url

        def forward_to_websockets(self, frames):
            _cmd, _path, data = frames
            for ws in list(self.websocket_pool):
                self._write(ws, data)

        def send_scene(self, websocket):
            with contextlib.suppress(tornado.websocket.WebSocketClosedError):
                super().send_scene(websocket)

        def _write(self, ws, data) -> None:
            """Write to one browser; a closed one is dropped instead of wedging the bridge."""
            try:
                ws.write_message(data, binary=True)
            except tornado.websocket.WebSocketClosedError:
                self.websocket_pool.discard(ws)

        def checked(self, frames):
            if len(frames) < 2 or not hmac.compare_digest(frames[0], token.encode()):
                self.zmq_socket.send(b"error: unauthorized")
                return
            self.handle_zmq(frames[1:])

    return Bridge


def _run(bridge: Any, parent: int) -> None:  # pragma: no cover - server child
    """Print the URLs for the parent, then serve until told to stop or the parent is gone."""
    import tornado.ioloop

    def watchdog() -> None:
        if os.getppid() != parent:
            os._exit(0)

    tornado.ioloop.PeriodicCallback(watchdog, WATCHDOG_MS).start()
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - nobody reads the pipe any more
    with contextlib.suppress(KeyboardInterrupt):
        bridge.run()


class TokenWindow:
    """A meshcat window whose every ZeroMQ request starts with the server's token.

    Used as ``meshcat.Visualizer(window=TokenWindow(zmq_url, web_url, token))``.
    """

    def __init__(self, zmq_url: str, web_url: str, token: str, timeout_ms: int = 30_000):
        import zmq

        self.zmq_url = zmq_url
        self.web_url = web_url
        self.server_proc = None
        self._token = token.encode()
        self.zmq_socket = zmq.Context.instance().socket(zmq.REQ)
        self.zmq_socket.setsockopt(zmq.RCVTIMEO, timeout_ms)
        self.zmq_socket.setsockopt(zmq.LINGER, 0)
        self.zmq_socket.connect(zmq_url)

    def _request(self, *frames: bytes) -> bytes:
        self.zmq_socket.send_multipart([self._token, *frames])
        return self.zmq_socket.recv()

    def send(self, command: Any) -> None:
        """Send a meshcat command (``set_object``, ``set_transform``, ...)."""
        import umsgpack

        data = command.lower()
        self._request(
            data["type"].encode("utf-8"), data["path"].encode("utf-8"), umsgpack.packb(data)
        )

    def wait(self) -> str:
        """Block until a browser is connected."""
        return self._request(b"wait").decode("utf-8")

    def get_scene(self) -> str:
        """The scene as meshcat's static HTML."""
        return self._request(b"get_scene").decode("utf-8")

    def open(self) -> TokenWindow:
        import webbrowser

        webbrowser.open(self.web_url, new=2)
        return self

    def close(self) -> None:
        self.zmq_socket.close(linger=0)
