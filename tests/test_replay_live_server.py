"""The server child (toolkit.viz.replay.live_server): token, exact origin, ZeroMQ token."""

from __future__ import annotations

import base64
import os
import socket
import urllib.error
import urllib.request

import pytest

from toolkit.viz.meshes import import_meshcat
from toolkit.viz.replay import (
    ReplayServer,
)


def _port_and_token(srv: ReplayServer) -> tuple[int, str]:
    rest = srv.web_url.removeprefix("http://127.0.0.1:")
    port, token = rest.split("/")[:2]
    return int(port), token


def _upgrade(port: int, path: str, origin: str) -> bytes:
    """The status line the server answers a WebSocket handshake with."""
    key = base64.b64encode(os.urandom(16)).decode()
    request = (
        f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
        f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
        f"Origin: {origin}\r\n\r\n"
    )
    with socket.create_connection(("127.0.0.1", port), timeout=10) as conn:
        conn.sendall(request.encode())
        return conn.recv(256).split(b"\r\n", 1)[0]


def test_the_viewer_and_its_websocket_need_the_token(server: ReplayServer) -> None:
    port, token = _port_and_token(server)
    assert len(token) >= 32 and server.web_url.endswith(f"/{token}/static/")
    with urllib.request.urlopen(server.web_url, timeout=10) as resp:
        page = resp.read().decode()
    assert f'"/{token}/ws"' in page  # the page connects to the token's socket
    for path in ("/static/", "/static/index.html", "/static/main.min.js", "/x/static/"):
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=10)
    origin = f"http://127.0.0.1:{port}"
    assert b" 101 " in _upgrade(port, f"/{token}/ws", origin)
    assert b" 404 " in _upgrade(port, "/", origin)  # meshcat's own socket path is gone


@pytest.mark.parametrize(
    "origin",
    [
        "http://localhost:{port}",
        "http://127.0.0.1:1",
        "http://localhost:8888",
        "null",
        "http://127.0.0.1:{port}.evil.example",
    ],
)
def test_the_websocket_accepts_only_its_exact_origin(server: ReplayServer, origin: str) -> None:
    port, token = _port_and_token(server)
    assert b" 403 " in _upgrade(port, f"/{token}/ws", origin.format(port=port))


def test_zmq_requests_without_the_token_get_nothing(server: ReplayServer) -> None:
    import zmq

    vis = server.visualizer()
    vis["probe"].set_object(import_meshcat().geometry.Box([0.1, 0.2, 0.3]))
    sock = zmq.Context.instance().socket(zmq.REQ)
    sock.setsockopt(zmq.RCVTIMEO, 10_000)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(server.zmq_url)
    try:
        for frames in ([b"get_scene"], [b"url"], [b"wrong-token", b"get_scene"]):
            sock.send_multipart(frames)
            assert sock.recv() == b"error: unauthorized"
    finally:
        sock.close()
    assert "MeshCat" in vis.window.get_scene()  # with the token it works
