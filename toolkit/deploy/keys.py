"""The key expressions of a deployed run: one key per stream, all under ``elteam/<run_id>/``.

=====================  ==============================  ==========================================
method                 key                             published by
=====================  ==============================  ==========================================
``observer(src, dst)`` ``elteam/<run>/obs/<src>/<dst>`` follower ``src``, after link emulation
``leader(dst)``        ``elteam/<run>/leader/<dst>``   the leader, after link emulation
``state(name)``        ``elteam/<run>/state/<name>``   the plant
``command(name)``      ``elteam/<run>/cmd/<name>``     follower ``name``, each tick
``telemetry(name)``    ``elteam/<run>/tele/<name>``    follower ``name``, every 20 ms
``plant_log()``        ``elteam/<run>/log/plant``      the plant, every 20 ms (for the recorder)
``link_log(name)``     ``elteam/<run>/links/<name>``   each sender (a follower or ``leader``)
``control(what)``      ``elteam/<run>/ctl/<what>``     ``ready/<role>``, ``start``, ``stop``,
                                                       ``done/<role>``
``everything()``       ``elteam/<run>/**``             (what the recorder subscribes to)
=====================  ==============================  ==========================================

A name is one chunk of a key: no ``/``, none of Zenoh's wildcard or reserved
characters (``*``, ``$``, ``?``, ``#``), not empty. ``control(what)`` takes one or
more chunks joined by ``/`` (``ready/follower:f1``).
"""

from __future__ import annotations

import re
import uuid

from toolkit.deploy.wire import run_bytes
from toolkit.errors import DeployError

__all__ = ["PREFIX", "STREAMS", "Keys", "check_chunk", "new_run_id"]

PREFIX = "elteam"
"""The first chunk of every key of the toolkit."""
STREAMS = ("obs", "leader", "state", "cmd", "tele", "log", "links", "ctl")
"""The stream chunk (the third) of each kind of key."""

_RUN = re.compile(r"[0-9a-f]{32}")
_BAD = re.compile(r"[/*$?#\s]")


def new_run_id() -> str:
    """A fresh run id: 32 lowercase hex characters (a random UUID)."""
    return uuid.uuid4().hex


def check_chunk(name: object, what: str = "name") -> str:
    """``name`` as one chunk of a key expression.

    Args:
        name: A follower or role name (an int is taken as its decimal string).
        what: What the name is, for the error message.

    Raises:
        DeployError: it is empty, or holds ``/``, ``*``, ``$``, ``?``, ``#`` or white space.
    """
    text = str(name)
    if not text or _BAD.search(text) or len(text) > 200:
        raise DeployError(
            f"{what} {text!r} cannot be a key chunk: use 1 to 200 characters without "
            "'/', '*', '$', '?', '#' or spaces"
        )
    return text


class Keys:
    """The keys of run ``run_id``.

    Args:
        run_id: 32 lowercase hex characters.

    Attributes:
        run_id: The run id.
        run: Its 16 raw bytes (the wire header's run id).
        root: ``elteam/<run_id>``.

    Raises:
        DeployError: ``run_id`` is not 32 lowercase hex characters.
    """

    def __init__(self, run_id: str) -> None:
        if not isinstance(run_id, str) or not _RUN.fullmatch(run_id):
            raise DeployError(
                f"run id {run_id!r} is not 32 lowercase hex characters (e.g. uuid.uuid4().hex)"
            )
        self.run_id = run_id
        self.run = run_bytes(run_id)
        self.root = f"{PREFIX}/{run_id}"

    def __repr__(self) -> str:
        return f"Keys({self.run_id!r})"

    def observer(self, src: object, dst: object) -> str:
        """The key of the observer packets follower ``src`` sends to follower ``dst``."""
        return f"{self.root}/obs/{check_chunk(src, 'sender')}/{check_chunk(dst, 'receiver')}"

    def leader(self, dst: object) -> str:
        """The key of the leader's state sent to follower ``dst``."""
        return f"{self.root}/leader/{check_chunk(dst, 'receiver')}"

    def state(self, name: object) -> str:
        """The key of the plant's measured state of follower ``name``."""
        return f"{self.root}/state/{check_chunk(name)}"

    def command(self, name: object) -> str:
        """The key of the torque commands of follower ``name``."""
        return f"{self.root}/cmd/{check_chunk(name)}"

    def telemetry(self, name: object) -> str:
        """The key of the per-tick telemetry of follower ``name``."""
        return f"{self.root}/tele/{check_chunk(name)}"

    def plant_log(self) -> str:
        """The key of the plant log: the plant's states, a batch at a time."""
        return f"{self.root}/log/plant"

    def link_log(self, name: object) -> str:
        """The key of what sender ``name`` (a follower or ``leader``) dropped."""
        return f"{self.root}/links/{check_chunk(name)}"

    def control(self, what: str) -> str:
        """The key of a control message: ``ready/<role>``, ``start``, ``stop``, ``done/<role>``."""
        chunks = str(what).split("/")
        return f"{self.root}/ctl/" + "/".join(check_chunk(c, "control chunk") for c in chunks)

    def everything(self) -> str:
        """The key expression matching every key of the run."""
        return f"{self.root}/**"

    def parse(self, key: object) -> tuple[str, ...] | None:
        """The chunks of ``key`` after ``elteam/<run_id>/`` (``("obs", "f1", "f2")``), or
        ``None`` if it is not a key of this run or of no known stream."""
        parts = str(key).split("/")
        if len(parts) < 3 or parts[0] != PREFIX or parts[1] != self.run_id:
            return None
        if parts[2] not in STREAMS or not all(parts[3:]):
            return None
        return tuple(parts[2:])
