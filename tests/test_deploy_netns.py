"""The multi-host path on one machine: a peer in its own network namespace, over mutual TLS.

A network namespace with a veth pair stands for a second host: its own interfaces,
its own loopback, reached only at ``10.213.X.2`` across the pair. A child interpreter
in it listens on ``tls/10.213.X.2:PORT`` (off loopback, so ``allow_remote``), a session
outside connects to it with a certificate of the same throwaway authority, and wire
messages go both ways; a peer whose certificate comes from another authority cannot
open its session (the handshake fails until its connect wait ends) and gets nothing
through. Then (slow) a real team runs a short horizon with its first
follower's agent process in the namespace: the hub (the run's router) listens on
loopback and on TLS at the host's end of the pair, every agent is its client, the
far follower connects to it over TLS, and observer packets cross the pair both
ways. Needs root and ``ip netns``; skipped otherwise.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import subprocess
import threading
import time

import numpy as np
import pytest
from tls_fixtures import make_pem, tls_files

import toolkit.deploy.session as session_module
from toolkit.deploy.keys import Keys, new_run_id
from toolkit.deploy.planning import make_plans, write_plan
from toolkit.deploy.session import Transport, free_port, open_session
from toolkit.deploy.wire import PLANT, Decoder, Kind, Message, encode
from toolkit.errors import DeployError
from toolkit.interpreter import python_command, safe_env, toolkit_path_code

zenoh = pytest.importorskip("zenoh")
pytest.importorskip("cryptography")

PORT = 7447  # the namespace is fresh: every port in it is free
ARRIVE = 15.0  # [s] bounded wait for what must arrive
SILENCE = 2.0  # [s] how long what must not arrive is waited for (a good pair: well under 1 s)
LIFE = 60.0  # [s] the child exits by itself after this, whatever happens to the test

# The peer in the namespace: echoes each command it decodes as a state message
# ([sender, seq, 2 * data...]), sends a beacon every 50 ms, and on stdin's end prints
# what it received, by sender, and what its decoder dropped.
CHILD = """
import json, sys, threading, time
import numpy as np
from toolkit.deploy.keys import Keys
from toolkit.deploy.session import TlsFiles, Transport, open_session
from toolkit.deploy.wire import PLANT, Decoder, Kind, Message, encode

args = json.loads(sys.argv[1])
keys = Keys(args["run"])
decoder = Decoder(keys.run)
session = open_session(
    Transport(listen=(args["listen"],), tls=TlsFiles(*args["tls"]), allow_remote=True)
)
reply = session.declare_publisher(keys.state("ns"))
beacon = session.declare_publisher(keys.telemetry("ns"))
got, lock, seq = {}, threading.Lock(), [0]

def on_command(sample):
    msg = decoder.decode(sample.payload, Kind.COMMAND)
    if msg is None:
        return
    with lock:
        got[msg.sender] = got.get(msg.sender, 0) + 1
        s, seq[0] = seq[0], seq[0] + 1
    data = np.concatenate([[msg.sender, msg.seq], 2.0 * msg.data])
    reply.put(encode(keys.run, Message(Kind.STATE, PLANT, s, msg.send_time, data)))

session.declare_subscriber(keys.command("ns"), on_command)
print("ready", flush=True)
done = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
end, k = time.monotonic() + args["life"], 0
while not done.wait(0.05) and time.monotonic() < end:
    beacon.put(encode(keys.run, Message(Kind.TELEMETRY, PLANT, k, 0.0, np.array([k]))))
    k += 1
session.close()
print(json.dumps({"got": got, "dropped": dict(decoder.dropped)}), flush=True)
"""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=30)


def _free_subnet() -> int:
    """An X such that no interface here has an address in 10.213.X.0/24."""
    used = _ip("-4", "-o", "addr", check=False).stdout
    for i in range(254):
        x = 1 + (os.getpid() + i) % 254
        if f"10.213.{x}." not in used:
            return x
    pytest.skip("no free 10.213.X.0/24 subnet for the veth pair")


@pytest.fixture
def netns():
    """``(namespace, outside address, inside address)``: a namespace joined by a veth pair."""
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (ip netns add)")
    if shutil.which("ip") is None:
        pytest.skip("the ip command (iproute2) is not installed")
    tag = f"el{os.getpid()}"
    ns, outer, inner = f"{tag}ns", f"{tag}a", f"{tag}b"
    made = _ip("netns", "add", ns, check=False)
    if made.returncode != 0:
        pytest.skip(f"ip netns add is not available here: {made.stderr.strip()}")
    try:
        x = _free_subnet()
        outside, inside = f"10.213.{x}.1", f"10.213.{x}.2"
        _ip("link", "add", outer, "type", "veth", "peer", "name", inner)
        _ip("link", "set", inner, "netns", ns)
        _ip("addr", "add", f"{outside}/30", "dev", outer)
        _ip("link", "set", outer, "up")
        for cmd in (("addr", "add", f"{inside}/30", "dev", inner), ("link", "set", inner, "up")):
            _ip("netns", "exec", ns, "ip", *cmd)
        _ip("netns", "exec", ns, "ip", "link", "set", "lo", "up")
        yield ns, outside, inside
    finally:
        _ip("link", "del", outer, check=False)  # takes its peer with it
        _ip("netns", "del", ns, check=False)


def _read_line(proc: subprocess.Popen, timeout: float) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    return proc.stdout.readline().strip() if ready else ""


def _start_child(ns: str, run_id: str, listen: str, tls) -> subprocess.Popen:
    args = {
        "run": run_id,
        "listen": listen,
        "tls": [tls.root_ca, tls.certificate, tls.private_key],
        "life": LIFE,
    }
    cmd = python_command("-c", toolkit_path_code() + CHILD, json.dumps(args))
    return subprocess.Popen(
        ["ip", "netns", "exec", ns, *cmd],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=safe_env(),
    )


def _talk(transport: Transport, keys: Keys, sender: int, wait: float) -> tuple[list, list]:
    """Commands sent as ``sender`` every 50 ms while ``wait`` lasts at most (until three
    replies and a beacon came): ``(replies, beacons)`` decoded."""
    decoder = Decoder(keys.run)
    replies, beacons = [], []
    enough = threading.Event()

    def keep(into, kind):
        def on_sample(sample):
            msg = decoder.decode(sample.payload, kind)
            if msg is not None:
                into.append(msg)
            if len(replies) >= 3 and beacons:
                enough.set()

        return on_sample

    session = open_session(transport)
    try:
        session.declare_subscriber(keys.state("ns"), keep(replies, Kind.STATE))
        session.declare_subscriber(keys.telemetry("ns"), keep(beacons, Kind.TELEMETRY))
        pub = session.declare_publisher(keys.command("ns"))
        end, seq = time.monotonic() + wait, 0
        while time.monotonic() < end and not enough.is_set():
            data = np.array([seq, 0.25])
            pub.put(encode(keys.run, Message(Kind.COMMAND, sender, seq, float(seq), data)))
            seq += 1
            enough.wait(0.05)
    finally:
        session.close()
    assert not decoder.dropped, decoder.dropped
    return replies, beacons


def test_a_peer_in_another_namespace_talks_over_mutual_tls(netns, tmp_path, monkeypatch):
    ns, _, inside = netns
    ca, other = make_pem(tmp_path, "team-ca"), make_pem(tmp_path, "other-ca")
    keys = Keys(new_run_id())
    endpoint = f"tls/{inside}:{PORT}"
    child = _start_child(ns, keys.run_id, endpoint, tls_files(tmp_path, ca, "far", (inside,)))
    try:
        assert _read_line(child, ARRIVE) == "ready", child.stderr.read() if child.poll() else ""
        stranger = Transport(connect=(endpoint,), tls=tls_files(tmp_path, other, "stranger"))
        with monkeypatch.context() as patch:  # its handshake fails: it waits SILENCE, not a minute
            patch.setattr(session_module, "CONNECT_TIMEOUT", SILENCE)
            with pytest.raises(DeployError, match=f"connecting to {endpoint}"):
                _talk(stranger, keys, 1, SILENCE)
        near = Transport(connect=(endpoint,), tls=tls_files(tmp_path, ca, "near"))
        replies, beacons = _talk(near, keys, 0, ARRIVE)
        child.stdin.close()
        report = json.loads(_read_line(child, ARRIVE) or "{}")
    finally:
        if child.poll() is None:
            child.kill()
        child.wait(10)
        stderr = child.stderr.read()
    assert beacons and beacons[0].kind is Kind.TELEMETRY and beacons[0].sender == PLANT
    assert len(replies) >= 3, stderr
    for msg in replies:  # each reply names the command it answers and doubles its data
        sender, seq, first, second = msg.data
        assert (sender, msg.send_time, first, second) == (0, seq, 2.0 * seq, 0.5)
    assert report.get("got", {}).keys() == {"0"}, (report, stderr)  # nothing from the stranger
    assert report["got"]["0"] >= len(replies) and not report["dropped"]


def _tls_flags(files) -> list[str]:
    return [
        "--tls-ca",
        files.root_ca,
        "--tls-cert",
        files.certificate,
        "--tls-key",
        files.private_key,
    ]


def _start_team(launch, ns: str, outside: str, inside: str, folder, record) -> str:
    """The team's processes, its first follower in the namespace; that follower's role.

    The hub (the run's router) listens on loopback for the agents here and on TLS at
    ``outside`` for the far one; every other agent is a client of the hub and listens
    on nothing, so the far follower needs only its TLS link to the hub, and the hub's
    certificate and the far follower's come from one authority.
    """
    ca = make_pem(folder, "team-ca")
    hub_tls = f"tls/{outside}:{free_port(outside)}"
    near = _tls_flags(tls_files(folder, ca, "near", (outside, "127.0.0.1")))
    far = _tls_flags(tls_files(folder, ca, "far", (inside,)))
    launch.start("hub", ["--listen", launch.hub, "--listen", hub_tls, "--listen-any", *near])
    launch.wait_for_hub()
    connect = ["--connect", launch.hub]
    launch.start("recorder", [*connect, "--out", str(record)])
    for role in ("plant", "leader"):
        launch.start(role, connect)
    first, *rest = make_plans(launch.scenario)
    for plan in rest:
        path = write_plan(plan, launch.folder)
        launch.start(f"follower:{plan.name}", [*connect, "--plan", str(path)])
    role = f"follower:{first.name}"
    path = write_plan(first, launch.folder)
    extra = ["--connect", hub_tls, *far, "--plan", str(path)]
    log = launch.folder / "far.log"
    launch.logs[role] = log
    with open(log, "wb") as fh:
        launch.procs[role] = subprocess.Popen(
            ["ip", "netns", "exec", ns, *launch.command(role, extra)],
            stdout=fh,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=safe_env(),
        )
    return role


@pytest.mark.slow
@pytest.mark.skipif(
    os.environ.get("ELTEAM_NATIVE") == "0",
    reason="a deployment does not depend on the dynamics path; the native pass runs it",
)
def test_a_follower_agent_in_another_namespace_joins_the_team_over_tls(netns, tmp_path):
    """A real follower process in the namespace runs the whole short run with the team."""
    from toolkit.deploy.launch import DeployOptions, Launch
    from toolkit.deploy.plan import DeployedRun
    from toolkit.records import Record

    ns, outside, inside = netns
    launch = Launch(DeployedRun(horizon=1.0), DeployOptions(ready_timeout=90.0))
    record = tmp_path / "team.npz"
    try:
        role = _start_team(launch, ns, outside, inside, tmp_path, record)
        launch.supervise()
    finally:
        launch.stop_all()
    codes = launch.codes()
    logs = {r: launch.log_tail(r, 8) for r in launch.procs}
    launch.cleanup(keep=False)
    assert record.is_file() and codes["recorder"] == 0, (codes, logs)
    assert codes[role] == 0, (codes, logs[role])
    rec = Record.load(record)
    deploy, name = rec.meta.extra["deploy"], role.split(":", 1)[1]
    assert deploy["stop_reason"] == "done", deploy["stop_message"]
    assert deploy["ticks"][name] > 0 and all(deploy["ticks"].values()), deploy["ticks"]
    # packets crossed the pair both ways: to the far follower, and from it to a near one
    received = rec.signals["packet_edge"][np.isfinite(rec.signals["packet_recv"])]
    edges = [tuple(e) for e in rec.meta.extra["packet_edges"]]
    into = {i for i, (_, dst) in enumerate(edges) if dst == name}
    out_of = {i for i, (src, _) in enumerate(edges) if src == name}
    assert into and out_of, edges
    assert into & set(received.tolist()) and out_of & set(received.tolist()), (edges, received)


def test_the_namespace_is_removed_afterwards():
    """The fixture's teardown left no namespace or veth end of this process behind."""
    if shutil.which("ip") is None:
        pytest.skip("the ip command (iproute2) is not installed")
    tag = f"el{os.getpid()}"
    assert tag not in _ip("netns", "list", check=False).stdout
    assert tag not in _ip("-o", "link", check=False).stdout
