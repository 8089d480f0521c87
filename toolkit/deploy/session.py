"""Opening a Zenoh session for one agent, safe by default.

A :class:`Transport` says where an agent listens and whom it connects to, and with
which credentials; it is validated once, when it is made. :func:`open_session`
opens the Zenoh session it describes:

* peer mode, multicast scouting off (nothing is announced on the network), gossip
  scouting on (peers connected to one hub find each other through it);
* listening on loopback only (``tcp/127.0.0.1:0``, a free port) unless told
  otherwise; a listen address off loopback is refused without ``allow_remote``
  (the command line's ``--listen-any``);
* with ``auth_file``: Zenoh's user-password authentication, the user and password
  taken from the file's first ``user:password`` line and the file itself the
  dictionary of accepted peers; it must be a regular file of mode 0600 (no access
  for group or others) owned by the user. :func:`write_auth_file` makes one;
* with ``tls``: mutual TLS on the ``tls/`` endpoints (a root CA and the agent's own
  certificate and private key, used both to listen and to connect);
* a received message of more than :data:`MAX_MESSAGE_BYTES` is refused by Zenoh
  before it is reassembled (the wire format's own cap is below it).

Zenoh itself is the optional extra ``pip install -e ".[deploy]"``; :func:`require_zenoh`
says so when it is missing.
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import os
import re
import secrets
import socket
import stat
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

from toolkit.errors import DeployError
from toolkit.files import InputFileError, check_regular_file, read_regular_file

if TYPE_CHECKING:
    import zenoh

__all__ = [
    "AUTH_FILE",
    "DEFAULT_LISTEN",
    "MAX_MESSAGE_BYTES",
    "TlsFiles",
    "Transport",
    "free_port",
    "is_loopback",
    "open_session",
    "parse_endpoint",
    "read_auth_file",
    "require_zenoh",
    "write_auth_file",
]

DEFAULT_LISTEN = ("tcp/127.0.0.1:0",)
CONNECT_TIMEOUT = 60.0
"""Longest an agent waits at start for the endpoints it connects to [s]."""
MODES = ("peer", "client", "router")
"""Zenoh session modes an agent runs in (:attr:`Transport.mode`)."""
"""Where an agent listens when nothing else is said: loopback, a port the system picks."""
MAX_MESSAGE_BYTES = 2**20
"""Largest message Zenoh reassembles [bytes] (1 MiB; a wire message is at most ~512 KiB)."""
AUTH_FILE = "zenoh_auth"
"""Name of the credentials file :func:`write_auth_file` writes."""

_ENDPOINT = re.compile(r"(tcp|tls)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9][A-Za-z0-9.\-]*):([0-9]{1,5})")
_AUTH_CAP = 65536  # [bytes] an auth dictionary is a few lines


def require_zenoh() -> ModuleType:
    """The ``zenoh`` module.

    Raises:
        DeployError: it is not installed, saying how to install it.
    """
    try:
        import zenoh
    except ImportError as exc:
        raise DeployError(
            f"deployment needs Eclipse Zenoh, which is not installed ({exc}); "
            "install it with: pip install -e '.[deploy]'"
        ) from exc
    return zenoh


def parse_endpoint(endpoint: str) -> tuple[str, str, int]:
    """``(protocol, host, port)`` of ``tcp/HOST:PORT`` or ``tls/HOST:PORT``.

    ``HOST`` is an IPv4 address, a host name or a bracketed IPv6 address
    (``tcp/[::1]:7447``); it is returned without brackets.

    Raises:
        DeployError: any other syntax, or a port outside 0..65535.
    """
    match = _ENDPOINT.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if match is None or int(match[3]) > 65535:
        raise DeployError(
            f"endpoint {endpoint!r} is not tcp/HOST:PORT or tls/HOST:PORT "
            "(e.g. tcp/127.0.0.1:7447, tls/[::1]:7447; port 0..65535)"
        )
    host = match[2].strip("[]")
    if match[2].startswith("["):
        try:
            ipaddress.IPv6Address(host)
        except ValueError as exc:
            raise DeployError(f"endpoint {endpoint!r}: {host!r} is no IPv6 address") from exc
    return match[1], host, int(match[3])


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (``127.0.0.0/8``, ``::1``) or ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _check_private(path: str, what: str) -> str:
    """``path`` as a string, checked to be a regular file the user owns, closed to others."""
    try:
        st = check_regular_file(path)
        lst = os.lstat(path)
    except FileNotFoundError as exc:
        raise DeployError(f"{what} {path} does not exist; give an existing file") from exc
    except (InputFileError, OSError) as exc:
        raise DeployError(f"{what} {path} cannot be used: {exc}") from exc
    if stat.S_ISLNK(lst.st_mode):
        raise DeployError(f"{what} {path} is a symbolic link; give the file itself")
    if st.st_uid != os.geteuid():
        raise DeployError(
            f"{what} {path} belongs to uid {st.st_uid}, not to this user (uid {os.geteuid()}); "
            "use a file of your own"
        )
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise DeployError(
            f"{what} {path} has mode {mode:o}: others may read it; make it private "
            f"with: chmod 600 {path}"
        )
    return str(path)


def _check_file(path: str, what: str) -> str:
    try:
        check_regular_file(path)
    except FileNotFoundError as exc:
        raise DeployError(f"{what} {path} does not exist; give an existing file") from exc
    except (InputFileError, OSError) as exc:
        raise DeployError(f"{what} {path} cannot be used: {exc}") from exc
    return str(path)


@dataclass(frozen=True)
class TlsFiles:
    """The files of mutual TLS: the authority every peer trusts, and this peer's own pair.

    Attributes:
        root_ca: The root CA certificate (PEM) that signed every peer's certificate.
        certificate: This peer's certificate (PEM), shown when listening and connecting.
        private_key: This peer's private key (PEM); a file of mode 0600 owned by the user.
        verify_name: Check that a peer's certificate names the host connected to.
    """

    root_ca: str
    certificate: str
    private_key: str
    verify_name: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "root_ca", _check_file(self.root_ca, "TLS root CA"))
        object.__setattr__(self, "certificate", _check_file(self.certificate, "TLS certificate"))
        object.__setattr__(self, "private_key", _check_private(self.private_key, "TLS private key"))


@dataclass(frozen=True)
class Transport:
    """Where an agent listens, whom it connects to and with which credentials.

    Validated when made; a refused field is a :class:`~toolkit.errors.DeployError`
    that names it and says how to mend it.

    Attributes:
        listen: Endpoints to listen on (``tcp/HOST:PORT``, ``tls/HOST:PORT``); empty:
            the config file's, else :data:`DEFAULT_LISTEN` (filled in when made).
        connect: Endpoints to connect to (another agent, the hub); empty: the config
            file's, else none.
        config_file: A Zenoh JSON5 config file, applied first; the fields above and
            the safety settings of :func:`open_session` are applied over it.
        auth_file: A user-password dictionary, ``user:password`` lines (mode 0600); this
            agent presents the first line's pair.
        tls: Mutual TLS files, needed by any ``tls/`` endpoint.
        allow_remote: Allow listening off loopback (``--listen-any``).
        mode: The Zenoh session's mode: ``"router"`` (forwards between the sessions
            connected to it: the recorder, the run's hub, is one), ``"client"`` (talks
            only through the router it connects to: every other agent of a launched run)
            or ``"peer"`` (opens links to the peers gossip finds; peers do not forward for
            each other, so two that never open a link never hear each other). A client
            listens on nothing.
    """

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: str | None = None
    auth_file: str | None = None
    tls: TlsFiles | None = None
    allow_remote: bool = False
    mode: str = "peer"

    def __post_init__(self) -> None:
        for name in ("listen", "connect"):
            value = getattr(self, name)
            if isinstance(value, str):
                value = (value,)
            object.__setattr__(self, name, tuple(value))
        if self.config_file is not None:
            object.__setattr__(self, "config_file", _check_file(self.config_file, "config file"))
            if not self.listen:
                object.__setattr__(self, "listen", _config_listen(self.config_file))
        if self.mode not in MODES:
            raise DeployError(f"transport mode {self.mode!r}: give one of {', '.join(MODES)}")
        if self.mode == "client":
            if self.listen:
                raise DeployError(
                    f"a client listens on nothing; drop --listen {' '.join(self.listen)} "
                    "or run it as a peer"
                )
            if not self.connect and self.config_file is None:
                raise DeployError("a client needs a router to connect to: give --connect")
        elif not self.listen:
            object.__setattr__(self, "listen", DEFAULT_LISTEN)
        if self.auth_file is not None:
            object.__setattr__(self, "auth_file", _check_private(self.auth_file, "auth file"))
            read_auth_file(self.auth_file)
        self.check_endpoints()

    def check_endpoints(self) -> None:
        """Check every endpoint's syntax, the listen addresses, and TLS files for ``tls/``.

        Raises:
            DeployError: a bad endpoint, a listen address off loopback without
                ``allow_remote``, or a ``tls/`` endpoint without :attr:`tls`.
        """
        for endpoint in self.listen + self.connect:
            protocol, host, _ = parse_endpoint(endpoint)
            if protocol == "tls" and self.tls is None:
                raise DeployError(
                    f"endpoint {endpoint} is TLS but no TLS files are given; give the root CA, "
                    "the certificate and the private key (or use a tcp/ endpoint on loopback)"
                )
        for endpoint in self.listen:
            _, host, _ = parse_endpoint(endpoint)
            if not self.allow_remote and not is_loopback(host):
                raise DeployError(
                    f"listen address {endpoint} is not on loopback: other machines could reach "
                    "this agent; pass --listen-any (allow_remote=True) to allow it, with TLS "
                    "and an auth file"
                )


def _config_listen(path: str) -> tuple[str, ...]:
    """The listen endpoints a Zenoh config file sets for a peer (empty: none of its own)."""
    zenoh = require_zenoh()
    try:
        endpoints = json.loads(zenoh.Config.from_file(path).get_json("listen/endpoints"))
    except Exception as exc:  # zenoh raises its own ZError on a bad file
        raise DeployError(f"config file {path} cannot be read by Zenoh: {exc}") from exc
    if isinstance(endpoints, dict):  # per-mode form {"peer": [...], "router": [...]}
        if endpoints == json.loads(zenoh.Config().get_json("listen/endpoints")):
            return ()
        endpoints = endpoints.get("peer") or []
    return tuple(str(e) for e in endpoints)


def read_auth_file(path: str) -> tuple[str, str]:
    """``(user, password)`` of the first line of a usrpwd dictionary file.

    Raises:
        DeployError: the file cannot be read or its first line is not ``user:password``.
    """
    try:
        text = read_regular_file(path, _AUTH_CAP).decode("utf-8")
    except (OSError, InputFileError, UnicodeDecodeError) as exc:
        raise DeployError(f"auth file {path} cannot be read: {exc}") from exc
    first = text.splitlines()[0].strip() if text.strip() else ""
    user, sep, password = first.partition(":")
    if not sep or not user or not password:
        raise DeployError(
            f"auth file {path}: the first line must be user:password "
            "(write_auth_file makes such a file)"
        )
    return user, password


def _set(config: zenoh.Config, key: str, value: object) -> None:
    config.insert_json5(key, json.dumps(value))


def _configure(t: Transport, zenoh: ModuleType) -> zenoh.Config:
    config = zenoh.Config.from_file(t.config_file) if t.config_file else zenoh.Config()
    _set(config, "mode", t.mode)
    if t.mode != "client":
        _set(config, "listen/endpoints", list(t.listen))
    if t.connect:
        _set(config, "connect/endpoints", list(t.connect))
        # wait for the endpoint (the recorder may still be starting), retrying every
        # 0.1 s to 1 s, and fail plainly when it never comes
        _set(config, "connect/timeout_ms", int(CONNECT_TIMEOUT * 1000))
        _set(config, "connect/exit_on_failure", True)
        retry = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
        _set(config, "connect/retry", retry)
    _set(config, "scouting/multicast/enabled", False)
    _set(config, "scouting/gossip/enabled", True)
    _set(config, "transport/link/rx/max_message_size", MAX_MESSAGE_BYTES)
    if t.auth_file:
        user, password = read_auth_file(t.auth_file)
        _set(config, "transport/auth/usrpwd/user", user)
        _set(config, "transport/auth/usrpwd/password", password)
        _set(config, "transport/auth/usrpwd/dictionary_file", t.auth_file)
    if t.tls:
        tls = "transport/link/tls/"
        _set(config, tls + "root_ca_certificate", t.tls.root_ca)
        for side in ("listen", "connect"):
            _set(config, f"{tls}{side}_certificate", t.tls.certificate)
            _set(config, f"{tls}{side}_private_key", t.tls.private_key)
        _set(config, tls + "enable_mtls", True)
        _set(config, tls + "verify_name_on_connect", t.tls.verify_name)
    return config


def open_session(t: Transport) -> zenoh.Session:
    """Open the Zenoh session ``t`` describes (see the module's text for what is set).

    Args:
        t: The transport, already validated.

    Returns:
        The open session; the caller closes it (``session.close()``).

    Raises:
        DeployError: Zenoh is missing, or refuses the configuration or the endpoints
            (a port in use, an unreadable certificate).
    """
    zenoh = require_zenoh()
    try:
        config = _configure(t, zenoh)
        return zenoh.open(config)
    except DeployError:
        raise
    except Exception as exc:  # zenoh raises its own ZError
        raise DeployError(
            f"cannot open a Zenoh session listening on {', '.join(t.listen)}"
            f"{' and connecting to ' + ', '.join(t.connect) if t.connect else ''}: {exc}; "
            "check that the ports are free and the files are what they say"
        ) from exc


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now (the system's pick; another process may take it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def write_auth_file(folder: str | os.PathLike[str], user: str = "elteam") -> tuple[str, str, str]:
    """Write a fresh usrpwd dictionary ``folder/zenoh_auth``: one ``user:password`` line,
    a random 128-bit password, mode 0600 (replaced atomically if it exists).

    Returns:
        ``(path, user, password)``.
    """
    if not user or ":" in user or any(c.isspace() for c in user):
        raise DeployError(f"auth user {user!r} must be a non-empty word without ':'")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    password = secrets.token_hex(16)
    path = folder / AUTH_FILE
    fd, tmp = tempfile.mkstemp(prefix=f".{AUTH_FILE}.", suffix=".tmp", dir=folder)
    try:
        os.fchmod(fd, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(f"{user}:{password}\n")
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return str(path), user, password
