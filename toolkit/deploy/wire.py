"""The wire format of a deployment: one versioned binary layout for every message.

A message is a fixed little-endian header followed by ``count`` little-endian float64
values (no pickle, nothing executable, nothing of variable structure)::

    offset  size  field      type  meaning
    0       4     magic      4s    b"ELT1"
    4       1     version    u8    1 (this layout)
    5       1     kind       u8    :class:`Kind`
    6       2     sender     u16   follower index 0..n-1, or LEADER, PLANT, RECORDER, LAUNCHER
    8       16    run id     16s   the run's 128-bit id (raw bytes of its 32 hex characters)
    24      8     seq        u64   per (kind, sender, key) stream, from 0
    32      8     send_time  f64   run time [s] at which the sender sent it
    40      4     count      u32   number of float64 values that follow
    44      8*n   data       f64[] the payload (its meaning is the key's, see :mod:`keys`)

:func:`encode` writes one; a :class:`Decoder` reads one back and never raises on bad
bytes: a message that is malformed, oversized (its declared ``count`` is checked
against a cap before anything is allocated), of another run, of another version or
of an unexpected kind is dropped (``None``) and counted by reason. :class:`Ordered`
drops the duplicates and the out-of-order messages of a stream by sequence number.

The payloads of the control messages (:class:`Kind.CONTROL`) are built and read by
:func:`start_data` / :func:`read_start` and :class:`Stop`.
"""

from __future__ import annotations

import collections
import enum
import math
import struct
from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np

from toolkit.errors import DeployError

__all__ = [
    "HEADER",
    "HEADER_BYTES",
    "LAUNCHER",
    "LEADER",
    "MAGIC",
    "MAX_FLOATS",
    "PLANT",
    "REASONS",
    "RECORDER",
    "VERSION",
    "Decoder",
    "Kind",
    "Message",
    "Ordered",
    "Stop",
    "encode",
    "read_start",
    "run_bytes",
    "start_data",
]

MAGIC = b"ELT1"
"""The first four bytes of every message."""
VERSION = 1
"""The version of the layout this module writes and reads."""
HEADER = struct.Struct("<4sBBH16sQdI")
"""The header's layout (little-endian, no padding)."""
HEADER_BYTES = HEADER.size
"""Size of the header [bytes] (44)."""
MAX_FLOATS = 65536
"""Largest payload a message may declare [float64 values]; more is refused unallocated."""

LEADER = 0xFFFF
"""Sender id of the leader (exosystem) process."""
PLANT = 0xFFFE
"""Sender id of the plant process."""
RECORDER = 0xFFFD
"""Sender id of the recorder (the run's coordinator)."""
LAUNCHER = 0xFFFC
"""Sender id of the launcher."""

REASONS = ("malformed", "oversized", "other_run", "version", "wrong_kind")
"""The reasons a :class:`Decoder` drops a message for, the keys of its ``dropped`` counter."""

_U64 = 2**64


class Kind(enum.IntEnum):
    """What a message carries (the header's kind byte)."""

    OBSERVER = 1
    LEADER = 2
    STATE = 3
    COMMAND = 4
    TELEMETRY = 5
    LINKS = 6
    CONTROL = 7


_CODES = frozenset(int(k) for k in Kind)


class Stop(enum.IntEnum):
    """Why a run stops: the one value of a ``stop`` control message."""

    DONE = 0
    INTERRUPTED = 1
    PLANT_LOST = 2
    LEADER_LOST = 3
    FAULT = 4


@dataclass(frozen=True)
class Message:
    """One message, decoded (or to encode).

    Attributes:
        kind: What it carries.
        sender: The sender's id, 0..65535 (a follower's index, or :data:`LEADER`, ...).
        seq: Sequence number in its stream, 0..2**64-1.
        send_time: Run time [s] at which it was sent.
        data: The payload, float64 (any shape; sent flattened, decoded 1-D).
    """

    kind: Kind
    sender: int
    seq: int
    send_time: float
    data: np.ndarray


def run_bytes(run_id: str | bytes) -> bytes:
    """The 16 raw bytes of a run id given as 32 lowercase hex characters (or already raw).

    Raises:
        DeployError: ``run_id`` is neither 32 lowercase hex characters nor 16 bytes.
    """
    if isinstance(run_id, (bytes, bytearray)) and len(run_id) == 16:
        return bytes(run_id)
    if isinstance(run_id, str) and len(run_id) == 32 and run_id == run_id.lower():
        try:
            return bytes.fromhex(run_id)
        except ValueError:
            pass
    raise DeployError(
        f"run id {run_id!r} is not 32 lowercase hex characters (e.g. uuid.uuid4().hex)"
    )


def encode(run_id: str | bytes, msg: Message) -> bytes:
    """The bytes of ``msg`` in run ``run_id``.

    Args:
        run_id: The run's id (32 lowercase hex characters, or its 16 raw bytes).
        msg: The message; its ``data`` is sent flattened, as little-endian float64.

    Returns:
        ``HEADER_BYTES + 8 * msg.data.size`` bytes.

    Raises:
        DeployError: a field out of its range (sender, seq, a non-finite send time,
            more than :data:`MAX_FLOATS` values): the sender's bug, named.
    """
    run = run_bytes(run_id)
    if msg.kind not in _CODES:
        raise DeployError(f"message kind {msg.kind!r} is none of {[k.name for k in Kind]}")
    data = np.ascontiguousarray(msg.data, dtype="<f8").reshape(-1)
    if data.size > MAX_FLOATS:
        raise DeployError(
            f"a message carries at most {MAX_FLOATS} float64 values, got {data.size}; "
            "split the payload"
        )
    if not 0 <= int(msg.sender) <= 0xFFFF:
        raise DeployError(f"sender id {msg.sender} is outside 0..65535")
    if not 0 <= int(msg.seq) < _U64:
        raise DeployError(f"sequence number {msg.seq} is outside 0..2**64-1")
    if not math.isfinite(msg.send_time):
        raise DeployError(f"send time {msg.send_time} [s] is not finite")
    head = HEADER.pack(
        MAGIC,
        VERSION,
        int(msg.kind),
        int(msg.sender),
        run,
        int(msg.seq),
        float(msg.send_time),
        data.size,
    )
    return head + data.tobytes()


class Decoder:
    """Reads the messages of one run; drops and counts every bad one, never raises.

    Args:
        run_id: The run's id (32 lowercase hex characters, or its 16 raw bytes).
        max_floats: The largest payload accepted [float64 values]; a message declaring
            more is dropped as ``"oversized"`` before anything is allocated.

    Attributes:
        dropped: How many messages were dropped, by reason (:data:`REASONS`).
        accepted: How many messages were decoded.
    """

    def __init__(self, run_id: str | bytes, max_floats: int = MAX_FLOATS) -> None:
        self.run = run_bytes(run_id)
        self.max_floats = int(max_floats)
        self.dropped: collections.Counter[str] = collections.Counter()
        self.accepted = 0

    def decode(self, buf: object, kind: Kind | None = None) -> Message | None:
        """The message in ``buf``, or ``None`` if it is dropped (counted in ``dropped``).

        Args:
            buf: The received bytes (``bytes``, ``bytearray``, ``memoryview``, or a
                Zenoh payload, ``sample.payload``; anything else is ``"malformed"``).
            kind: The kind expected on this key; another kind is ``"wrong_kind"``.

        Returns:
            The message (its ``data`` a fresh 1-D float64 array), or ``None``.
        """
        reason, msg = self.check(buf, kind)
        if msg is None:
            self.dropped[reason] += 1
        else:
            self.accepted += 1
        return msg

    def check(self, buf: object, kind: Kind | None = None) -> tuple[str, Message | None]:
        """``("", message)`` for a good message, else ``(reason, None)``; counts nothing."""
        if not isinstance(buf, (bytes, bytearray, memoryview, int)) and hasattr(buf, "to_bytes"):
            # a Zenoh payload (ZBytes): its size is checked before it is copied out
            try:
                if len(buf) > HEADER_BYTES + 8 * self.max_floats:  # type: ignore[arg-type]
                    return "oversized", None
                buf = buf.to_bytes()
            except Exception:  # a foreign object: whatever it raises, it is no message
                return "malformed", None
        try:
            view = memoryview(buf).cast("B")  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return "malformed", None
        if len(view) < HEADER_BYTES:
            return "malformed", None
        magic, version, code, sender, run, seq, send_time, count = HEADER.unpack_from(view)
        if magic != MAGIC:
            return "malformed", None
        if version != VERSION:
            return "version", None
        if code not in _CODES:
            return "malformed", None
        if run != self.run:
            return "other_run", None
        if kind is not None and code != kind:
            return "wrong_kind", None
        if count > self.max_floats:
            return "oversized", None
        if len(view) != HEADER_BYTES + 8 * count or not math.isfinite(send_time):
            return "malformed", None
        data = np.frombuffer(view, dtype="<f8", count=count, offset=HEADER_BYTES)
        return "", Message(Kind(code), sender, seq, send_time, data.astype(np.float64))


class Ordered:
    """Sequence check per stream: each stream's messages are taken in increasing ``seq``.

    Attributes:
        dropped: ``"duplicate"`` (the last accepted ``seq`` again) and
            ``"out_of_order"`` (an older ``seq``) counts.
        skipped: Sequence numbers jumped over (messages lost or still to come), summed
            over the streams.
    """

    def __init__(self) -> None:
        self.last: dict[Hashable, int] = {}
        self.dropped: collections.Counter[str] = collections.Counter()
        self.skipped = 0

    def accept(self, stream_key: Hashable, seq: int) -> bool:
        """Whether message ``seq`` of stream ``stream_key`` is new (then it is the last).

        Args:
            stream_key: The stream, e.g. ``(kind, sender, key)``.
            seq: The message's sequence number.
        """
        last = self.last.get(stream_key)
        if last is not None and seq <= last:
            self.dropped["duplicate" if seq == last else "out_of_order"] += 1
            return False
        self.skipped += seq - (last + 1 if last is not None else 0)
        self.last[stream_key] = seq
        return True


def start_data(epoch_ns: int, horizon: float) -> np.ndarray:
    """The payload of a ``start`` control message.

    Args:
        epoch_ns: The run's epoch, ``time.time_ns()`` at run time 0 [ns].
        horizon: The run's length [s].

    Returns:
        ``[epoch_ns // 2**32, epoch_ns % 2**32, horizon]`` (each part exact in float64).
    """
    epoch_ns = int(epoch_ns)
    if not 0 <= epoch_ns < 2**63:
        raise DeployError(f"epoch {epoch_ns} [ns] is outside 0..2**63-1")
    return np.array([epoch_ns // 2**32, epoch_ns % 2**32, float(horizon)])


def read_start(data: np.ndarray) -> tuple[int, float] | None:
    """``(epoch_ns, horizon)`` of a ``start`` payload, or ``None`` if it is not one."""
    if np.shape(data) != (3,) or not np.all(np.isfinite(data)):
        return None
    hi, lo, horizon = (float(x) for x in data)
    if hi != int(hi) or lo != int(lo) or not (0 <= hi < 2**31 and 0 <= lo < 2**32):
        return None
    if horizon < 0:
        return None
    return int(hi) * 2**32 + int(lo), horizon
