"""The transport's own hop latency: one wire message between two processes on loopback.

:func:`measure_hop` starts an echo process, opens a session beside it as a
deployment's agents do (peer mode on ``tcp/127.0.0.1``, a fresh per-run usrpwd token,
no multicast scouting), and sends it ``count`` messages of the wire format, one at a
time, each answered at once from the echo's subscriber callback. Each message is
an observer-sized payload (``floats`` float64, 12 for the paper's 3-state leader:
four derivative levels), encoded and decoded by :mod:`toolkit.deploy.wire` on both
sides, so the figures include the codec. Both processes read the same system-wide
monotonic clock, so besides the round trip each direction's one-way time is
measured directly:

* ``hop``: from just before encoding to the other process's subscriber callback,
  both directions pooled;
* ``round_trip``: from ``put`` to the answer's callback.

No figure is asserted: this is a benchmark (``elteam bench --deploy``), and a loaded
machine shows it in the tail.
"""

from __future__ import annotations

import json
import select
import subprocess
import tempfile
import threading
import time

import numpy as np

from toolkit.interpreter import python_command, safe_env, toolkit_path_code

__all__ = ["HOP_COUNT", "HOP_FLOATS", "format_hop", "hop_percentiles", "measure_hop"]

HOP_COUNT = 2000
"""Messages timed by :func:`measure_hop` (after the warm-up)."""
HOP_FLOATS = 12
"""Payload of each message [float64 values]: an observer packet of the paper's team."""

# The echo process: answers every ping on <root>/bench/ping with a pong on
# <root>/bench/pong, carrying the ping's stamp and the receipt time; exits at stdin's end.
_ECHO = """
import json, sys, threading, time
import numpy as np
from toolkit.deploy.keys import Keys
from toolkit.deploy.session import Transport, open_session
from toolkit.deploy.wire import PLANT, Decoder, Kind, Message, encode

args = json.loads(sys.argv[1])
keys = Keys(args["run"])
decoder = Decoder(keys.run)
session = open_session(Transport(listen=(args["listen"],), auth_file=args["auth"]))
pong = session.declare_publisher(keys.root + "/bench/pong")

def on_ping(sample):
    recv = time.monotonic()
    msg = decoder.decode(sample.payload, Kind.OBSERVER)
    if msg is None:
        return
    data = np.concatenate([[recv], msg.data[1:]])
    stamp = time.monotonic()
    pong.put(encode(keys.run, Message(Kind.OBSERVER, PLANT, msg.seq, stamp, data)))

session.declare_subscriber(keys.root + "/bench/ping", on_ping)
print("ready", flush=True)
sys.stdin.read()
session.close()
"""


def hop_percentiles(values) -> dict:
    """``{"p50", "p99", "max", "count"}`` of ``values`` [s] (NaN for none)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"), "count": 0}
    p50, p99 = np.percentile(v, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(v.max()), "count": int(v.size)}


def _start_echo(run_id: str, listen: str, auth: str, timeout: float) -> subprocess.Popen:
    args = json.dumps({"run": run_id, "listen": listen, "auth": auth})
    proc = subprocess.Popen(
        python_command("-c", toolkit_path_code() + _ECHO, args),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=safe_env(),
    )
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    if not ready or proc.stdout.readline().strip() != "ready":
        proc.kill()
        err = proc.communicate(timeout=timeout)[1].strip()
        from toolkit.errors import DeployError

        raise DeployError(f"the echo process did not start within {timeout:g} s: {err[-400:]}")
    return proc


def _ping_pong(session, keys, count: int, warmup: int, floats: int, timeout: float) -> dict:
    """Send pings one at a time until one is answered, then ``warmup + count`` more; the
    timings of the last ``count``."""
    from toolkit.deploy.wire import LAUNCHER, Decoder, Kind, Message, encode
    from toolkit.errors import DeployError

    decoder = Decoder(keys.run)
    answered = threading.Condition()
    got: dict[int, tuple[float, float, float]] = {}

    def on_pong(sample) -> None:
        now = time.monotonic()
        msg = decoder.decode(sample.payload, Kind.OBSERVER)
        if msg is not None:
            with answered:
                got[msg.seq] = (now, float(msg.data[0]), msg.send_time)
                answered.notify_all()

    session.declare_subscriber(keys.root + "/bench/pong", on_pong)
    ping = session.declare_publisher(keys.root + "/bench/ping")
    payload = np.zeros(max(int(floats), 1))

    def send(seq: int, wait: float) -> float | None:
        sent = time.monotonic()
        ping.put(encode(keys.run, Message(Kind.OBSERVER, LAUNCHER, seq, sent, payload)))
        with answered:
            return sent if answered.wait_for(lambda: seq in got, wait) else None

    seq, end = 0, time.monotonic() + timeout
    while send(seq, 0.05) is None:  # until the route is up
        seq += 1
        if time.monotonic() > end:
            raise DeployError(f"the echo process answered nothing within {timeout:g} s")
    out, back, rtt, lost = [], [], [], 0
    for i in range(warmup + count):
        seq += 1
        sent = send(seq, timeout)
        if sent is None:
            lost += 1
        elif i >= warmup:
            recv_back, recv_echo, sent_echo = got[seq]
            out.append(recv_echo - sent)
            back.append(recv_back - sent_echo)
            rtt.append(recv_back - sent)
    return {"out": out, "back": back, "rtt": rtt, "lost": lost, "dropped": dict(decoder.dropped)}


def measure_hop(
    count: int = HOP_COUNT, floats: int = HOP_FLOATS, warmup: int = 50, timeout: float = 10.0
) -> dict:
    """Time ``count`` wire messages between two processes on loopback (see the module).

    Args:
        count: Messages timed.
        floats: Payload of each [float64 values].
        warmup: Answered messages left out first (connection set-up, first allocations).
        timeout: Longest wait for the echo process to start, for the first answer,
            and for each later one [s].

    Returns:
        ``{"hop": {...}, "round_trip": {...}, "out": {...}, "back": {...}, "count",
        "floats", "lost", "dropped"}``: each timing ``{"p50", "p99", "max", "count"}``
        [s] (:func:`hop_percentiles`); ``lost`` counts pings left unanswered within
        ``timeout``, ``dropped`` the answers the decoder refused, by reason.

    Raises:
        DeployError: Zenoh is missing, or the echo process cannot start.
    """
    from toolkit.deploy.keys import Keys, new_run_id
    from toolkit.deploy.session import Transport, free_port, open_session, write_auth_file

    keys = Keys(new_run_id())
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with tempfile.TemporaryDirectory(prefix="elteam-hop-") as folder:
        auth, _, _ = write_auth_file(folder)
        echo = _start_echo(keys.run_id, endpoint, auth, timeout)
        try:
            session = open_session(Transport(connect=(endpoint,), auth_file=auth))
            try:
                t = _ping_pong(session, keys, int(count), int(warmup), floats, timeout)
            finally:
                session.close()
        finally:
            echo.stdin.close()
            try:
                echo.wait(timeout)
            except subprocess.TimeoutExpired:
                echo.kill()
                echo.wait()
    return {
        "hop": hop_percentiles(t["out"] + t["back"]),
        "round_trip": hop_percentiles(t["rtt"]),
        "out": hop_percentiles(t["out"]),
        "back": hop_percentiles(t["back"]),
        "count": len(t["rtt"]),
        "floats": int(floats),
        "lost": int(t["lost"]),
        "dropped": t["dropped"],
    }


def format_hop(result: dict) -> str:
    """One line per timing of a :func:`measure_hop` result, in µs."""
    lines = [
        f"session hop on loopback: {result['count']} messages of {result['floats']} float64, "
        f"{result['lost']} unanswered"
    ]
    for name in ("hop", "round_trip"):
        r = result[name]
        lines.append(
            f"  {name:<10} p50 {r['p50'] * 1e6:8.1f} µs   p99 {r['p99'] * 1e6:8.1f} µs   "
            f"max {r['max'] * 1e6:8.1f} µs"
        )
    return "\n".join(lines)
