"""toolkit.deploy.session: loopback by default, endpoints and files checked, auth and TLS work."""

from __future__ import annotations

import os
import threading

import pytest
from tls_fixtures import make_pem, tls_files

import toolkit.deploy.session as session_module
from toolkit.deploy.session import (
    AUTH_FILE,
    DEFAULT_LISTEN,
    TlsFiles,
    Transport,
    free_port,
    is_loopback,
    open_session,
    parse_endpoint,
    read_auth_file,
    require_zenoh,
    write_auth_file,
)
from toolkit.errors import DeployError

zenoh = pytest.importorskip("zenoh")

KEY = "elteam/test/session"
ARRIVE = 10.0  # [s] bounded wait for a message that must arrive
SILENCE = 2.0  # [s] how long a message that must not arrive is waited for (a good pair: < 0.6 s)


def _exchange(hub: Transport, peer: Transport, wait: float) -> list[bytes]:
    """What ``peer`` receives of the messages ``hub`` puts while ``wait`` lasts at most."""
    got: list[bytes] = []
    arrived = threading.Event()

    def on_sample(sample):
        got.append(sample.payload.to_bytes())
        arrived.set()

    a = open_session(hub)
    try:
        b = open_session(peer)
        try:
            b.declare_subscriber(KEY, on_sample)
            pub = a.declare_publisher(KEY)
            for _ in range(int(wait / 0.05)):
                pub.put(b"hello")
                if arrived.wait(0.05):
                    break
        finally:
            b.close()
    finally:
        a.close()
    return got


def _refused(hub: Transport, peer: Transport, monkeypatch) -> None:
    """``peer``'s session cannot open: its handshake with ``hub`` fails until its connect
    wait (shortened to ``SILENCE``) ends, so it receives nothing."""
    monkeypatch.setattr(session_module, "CONNECT_TIMEOUT", SILENCE)
    with pytest.raises(DeployError, match=f"connecting to {peer.connect[0]}"):
        _exchange(hub, peer, SILENCE)


def _pair(**extra) -> tuple[Transport, Transport]:
    port = free_port()
    hub = Transport(listen=(f"tcp/127.0.0.1:{port}",), **extra)
    peer = Transport(connect=(f"tcp/127.0.0.1:{port}",), **extra)
    return hub, peer


def test_two_sessions_exchange_a_message_on_loopback():
    hub, peer = _pair()
    assert peer.listen == DEFAULT_LISTEN
    assert _exchange(hub, peer, ARRIVE)[:1] == [b"hello"]


def test_peers_with_the_same_auth_file_talk(tmp_path):
    path, user, password = write_auth_file(tmp_path)
    assert os.path.basename(path) == AUTH_FILE
    assert (os.stat(path).st_mode & 0o777) == 0o600
    assert read_auth_file(path) == (user, password) and len(password) == 32
    hub, peer = _pair(auth_file=path)
    assert _exchange(hub, peer, ARRIVE)[:1] == [b"hello"]


def test_a_peer_with_the_wrong_password_receives_nothing(tmp_path, monkeypatch):
    good, _, _ = write_auth_file(tmp_path / "a")
    bad, _, _ = write_auth_file(tmp_path / "b")  # same user, another password
    port = free_port()
    hub = Transport(listen=(f"tcp/127.0.0.1:{port}",), auth_file=good)
    peer = Transport(connect=(f"tcp/127.0.0.1:{port}",), auth_file=bad)
    _refused(hub, peer, monkeypatch)


def test_fresh_auth_files_differ(tmp_path):
    assert write_auth_file(tmp_path)[2] != write_auth_file(tmp_path)[2]
    with pytest.raises(DeployError):
        write_auth_file(tmp_path, user="a:b")


@pytest.mark.parametrize("host", ["0.0.0.0", "[::]", "192.168.1.4", "example.org", "[2001:db8::1]"])
def test_a_remote_listen_address_needs_allow_remote(host):
    endpoint = f"tcp/{host}:7447"
    with pytest.raises(DeployError, match="--listen-any") as info:
        Transport(listen=(endpoint,))
    assert endpoint in str(info.value)
    assert Transport(listen=(endpoint,), allow_remote=True).listen == (endpoint,)


def test_connecting_to_a_remote_host_needs_no_flag():
    assert Transport(connect=("tcp/192.168.1.4:7447",)).connect == ("tcp/192.168.1.4:7447",)


@pytest.mark.parametrize(
    "endpoint",
    [
        "127.0.0.1:7447",
        "udp/127.0.0.1:7447",
        "tcp/127.0.0.1",
        "tcp/127.0.0.1:70000",
        "tcp/:7447",
        "tcp/127.0.0.1:7447#iface=lo",
        "tcp/[nothex]:1",
        "",
        7447,
    ],
)
def test_bad_endpoint_syntax_is_refused(endpoint):
    with pytest.raises(DeployError, match=r"tcp/HOST:PORT|IPv6"):
        Transport(connect=(endpoint,))


def test_endpoints_are_parsed():
    assert parse_endpoint("tcp/127.0.0.1:7447") == ("tcp", "127.0.0.1", 7447)
    assert parse_endpoint("tls/[::1]:0") == ("tls", "::1", 0)
    assert parse_endpoint("tcp/host-a.lab:1") == ("tcp", "host-a.lab", 1)
    assert is_loopback("127.0.0.2") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("10.0.0.1") and not is_loopback("lab-host")
    assert Transport(listen="tcp/127.0.0.1:0").listen == ("tcp/127.0.0.1:0",)


def test_a_tls_endpoint_needs_tls_files():
    with pytest.raises(DeployError, match="TLS"):
        Transport(listen=("tls/127.0.0.1:0",))


def test_an_auth_file_must_be_private_and_well_formed(tmp_path):
    path, _, _ = write_auth_file(tmp_path)
    os.chmod(path, 0o644)
    with pytest.raises(DeployError, match="chmod 600"):
        Transport(auth_file=path)
    os.chmod(path, 0o600)
    link = tmp_path / "link"
    link.symlink_to(path)
    with pytest.raises(DeployError, match="symbolic link"):
        Transport(auth_file=str(link))
    with pytest.raises(DeployError, match="does not exist"):
        Transport(auth_file=str(tmp_path / "missing"))
    with pytest.raises(DeployError, match="cannot be used"):
        Transport(auth_file=str(tmp_path))
    bad = tmp_path / "bad"
    bad.write_text("no colon here\n")
    bad.chmod(0o600)
    with pytest.raises(DeployError, match="user:password"):
        Transport(auth_file=str(bad))


def test_a_config_file_is_applied_and_its_listen_checked(tmp_path):
    conf = tmp_path / "zenoh.json5"
    conf.write_text('{ listen: { endpoints: ["tcp/0.0.0.0:7447"] } }')
    with pytest.raises(DeployError, match="--listen-any"):
        Transport(config_file=str(conf))
    plain = tmp_path / "plain.json5"
    plain.write_text("{ }")
    assert Transport(config_file=str(plain)).listen == DEFAULT_LISTEN
    with pytest.raises(DeployError, match="does not exist"):
        Transport(config_file=str(tmp_path / "none.json5"))
    broken = tmp_path / "broken.json5"
    broken.write_text("{ listen: ")
    with pytest.raises(DeployError, match="cannot be read"):
        Transport(config_file=str(broken))


def test_require_zenoh_says_how_to_install(monkeypatch):
    import builtins

    assert require_zenoh() is zenoh
    real = builtins.__import__

    def no_zenoh(name, *args, **kwargs):
        if name == "zenoh":
            raise ImportError("No module named 'zenoh'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_zenoh)
    with pytest.raises(DeployError, match=r"pip install -e '\.\[deploy\]'"):
        require_zenoh()


def test_free_ports_are_ports():
    assert 0 < free_port() < 65536


# ----------------------------------------------------------------------------------- TLS


def test_mutual_tls_on_loopback_with_a_throwaway_authority(tmp_path):
    pytest.importorskip("cryptography")
    ca = make_pem(tmp_path, "team-ca")
    port = free_port()
    hub = Transport(listen=(f"tls/127.0.0.1:{port}",), tls=tls_files(tmp_path, ca, "hub"))
    peer = Transport(
        listen=("tls/127.0.0.1:0",),
        connect=(f"tls/127.0.0.1:{port}",),
        tls=tls_files(tmp_path, ca, "peer"),
    )
    assert _exchange(hub, peer, ARRIVE)[:1] == [b"hello"]


def test_a_tls_peer_of_another_authority_receives_nothing(tmp_path, monkeypatch):
    pytest.importorskip("cryptography")
    ca, other = make_pem(tmp_path, "team-ca"), make_pem(tmp_path, "other-ca")
    port = free_port()
    hub = Transport(listen=(f"tls/127.0.0.1:{port}",), tls=tls_files(tmp_path, ca, "hub"))
    stranger = Transport(
        listen=("tls/127.0.0.1:0",),
        connect=(f"tls/127.0.0.1:{port}",),
        tls=tls_files(tmp_path, other, "stranger"),
    )
    _refused(hub, stranger, monkeypatch)


def test_tls_files_must_exist_and_the_key_be_private(tmp_path):
    ca = make_pem(tmp_path, "team-ca")
    files = tls_files(tmp_path, ca, "peer")
    os.chmod(files.private_key, 0o644)
    with pytest.raises(DeployError, match="chmod 600"):
        TlsFiles(files.root_ca, files.certificate, files.private_key)
    with pytest.raises(DeployError, match="does not exist"):
        TlsFiles(str(tmp_path / "none.pem"), files.certificate, files.private_key)


def test_zenoh_reassembles_the_largest_wire_message():
    from toolkit.deploy.session import MAX_MESSAGE_BYTES
    from toolkit.deploy.wire import HEADER_BYTES, MAX_FLOATS

    assert HEADER_BYTES + 8 * MAX_FLOATS < MAX_MESSAGE_BYTES <= 2**21
