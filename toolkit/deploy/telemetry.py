"""What a follower reports to the recorder of each tick, as float64 arrays.

A follower packs one :class:`TickRecord` per control tick (:func:`pack_tick`)
and publishes them on ``tele/<name>`` a few at a time, packed back to back
(:func:`pack_ticks`; every :data:`TELEMETRY_SPAN` of ticks, and at once on a
fault or at the end). The recorder reads them back with :func:`unpack_ticks`,
knowing the follower's joint count ``p``, the leader's state size ``m`` and the
law's signal count ``n_extra``. A message per tick would cost every process of
the run a message per tick more (the follower, the router, the recorder) for a
report nobody reads until the run ends. A sender's link
emulation reports the packets it dropped on ``links/<name>`` (:func:`pack_sent`).

Layout of a tick (float64, in this order)::

    k, release, start, finish, state_time, sent, w_norm, R  8 values
    q_meas, qd_meas, q_r, dq_r, Z1, Z2, r, tau_cmd, tau     9 p values
    eta                                                     m values
    extra                                                   n_extra p values (row-major)
    received                                                3 R values: edge, send, receive

so a tick is ``8 + 9 p + m + n_extra p + 3 R`` floats long. Layout of a
sender's drops: ``edge_index, count, send_time_1, ..., send_time_count``.

Every length is checked: a wrong one is a :class:`ValueError` naming the
expected and the actual length. This module imports only NumPy (a follower
process uses it and never imports the plant or the simulator).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TELEMETRY_SPAN = 0.02
"""How much run time of ticks a follower gathers into one telemetry message [s]."""

TICK_HEADER = 8
"""Scalars at the start of a packed tick: k, release, start, finish, state_time, sent,
w_norm, R."""

JOINT_FIELDS = ("q_meas", "qd_meas", "q_r", "dq_r", "Z1", "Z2", "r", "tau_cmd", "tau")
"""The per-joint fields of a tick, in packed order (each ``p`` values)."""


@dataclass
class TickRecord:
    """One control tick of one follower.

    Attributes:
        k: Tick index (tick ``k`` is released at ``k / rate``).
        release: Its release time (deadline of the previous tick) [s, run time].
        start: When its work started [s].
        finish: When its command was sent [s].
        state_time: Plant time of the state it used [s].
        q_meas, qd_meas: The measurement the law used. Shape (p,).
        q_r, dq_r: Reference and its rate from the observer. Shape (p,).
        Z1, Z2, r: The law's errors and virtual control. Shape (p,).
        tau_cmd: Commanded torque before saturation [N·m]. Shape (p,).
        tau: Sent (saturated) torque [N·m]. Shape (p,).
        eta: The observer's estimate of the leader state. Shape (m,).
        w_norm: Norm of the law's adaptive state.
        extra: The law's own signals. Shape (n_extra, p).
        sent: When its observer packets were handed to their links [s] (``nan``: it
            sent none); a packet's transit is its receipt minus this instant.
        received: Observer/leader packets taken in since the last tick, one row each:
            edge index (into the record's ``packet_edges``), send time, receive time [s].
            Shape (R, 3).
    """

    k: int
    release: float
    start: float
    finish: float
    state_time: float
    q_meas: np.ndarray
    qd_meas: np.ndarray
    q_r: np.ndarray
    dq_r: np.ndarray
    Z1: np.ndarray
    Z2: np.ndarray
    r: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    eta: np.ndarray
    w_norm: float = 0.0
    sent: float = float("nan")
    extra: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    received: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def p(self) -> int:
        """Joints of the follower."""
        return int(np.asarray(self.q_meas).shape[0])


def tick_length(p: int, m: int, n_extra: int, received: int = 0) -> int:
    """Floats of a packed tick with ``received`` packet rows."""
    return TICK_HEADER + 9 * p + m + n_extra * p + 3 * received


def _shaped(value, shape: tuple[int, ...], what: str) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"tick field {what} has shape {a.shape}, expected {shape}")
    return a


def pack_tick(tick: TickRecord) -> np.ndarray:
    """The tick as one float64 array (layout in the module docstring).

    Raises:
        ValueError: a field's shape disagrees with ``p = len(q_meas)``, ``extra``
            is not (n_extra, p) or ``received`` not (R, 3).
    """
    p = tick.p
    eta = np.asarray(tick.eta, dtype=np.float64).reshape(-1)
    extra = np.asarray(tick.extra, dtype=np.float64)
    if extra.size == 0:
        extra = np.zeros((0, p))
    if extra.ndim != 2 or extra.shape[1] != p:
        raise ValueError(f"tick field extra has shape {extra.shape}, expected (n_extra, {p})")
    received = np.asarray(tick.received, dtype=np.float64)
    if received.size == 0:
        received = np.zeros((0, 3))
    if received.ndim != 2 or received.shape[1] != 3:
        raise ValueError(f"tick field received has shape {received.shape}, expected (R, 3)")
    head = [tick.k, tick.release, tick.start, tick.finish, tick.state_time, tick.sent]
    head.append(tick.w_norm)
    parts = [np.array([*head, received.shape[0]], dtype=np.float64)]
    parts += [_shaped(getattr(tick, name), (p,), name) for name in JOINT_FIELDS]
    parts += [eta, extra.reshape(-1), received.reshape(-1)]
    return np.concatenate(parts)


def unpack_tick(data: np.ndarray, p: int, m: int, n_extra: int) -> TickRecord:
    """The tick packed by :func:`pack_tick`, for a follower of ``p`` joints.

    Args:
        data: The packed floats.
        p: The follower's joints.
        m: The leader's state size.
        n_extra: The law's own signal count.

    Raises:
        ValueError: the length is not ``8 + 9 p + m + n_extra p + 3 R`` for the ``R``
            its header states (the message names both lengths).
    """
    data = np.asarray(data, dtype=np.float64).reshape(-1)
    fixed = tick_length(p, m, n_extra)
    if data.size < fixed:
        raise ValueError(
            f"a tick for p={p}, m={m}, n_extra={n_extra} needs at least {fixed} floats, "
            f"got {data.size}"
        )
    R = data[TICK_HEADER - 1]
    if not (np.isfinite(R) and R >= 0 and int(R) == R):
        raise ValueError(f"a tick's packet count must be a count, got {R}")
    R = int(R)
    want = tick_length(p, m, n_extra, R)
    if data.size != want:
        raise ValueError(
            f"a tick for p={p}, m={m}, n_extra={n_extra} with {R} packets needs {want} "
            f"floats, got {data.size}"
        )
    k, release, start, finish, state_time, sent, w_norm = data[: TICK_HEADER - 1]
    at = TICK_HEADER
    joints = {}
    for name in JOINT_FIELDS:
        joints[name] = data[at : at + p].copy()
        at += p
    eta = data[at : at + m].copy()
    at += m
    extra = data[at : at + n_extra * p].reshape(n_extra, p).copy()
    at += n_extra * p
    received = data[at:].reshape(R, 3).copy()
    return TickRecord(
        int(k),
        float(release),
        float(start),
        float(finish),
        float(state_time),
        eta=eta,
        w_norm=float(w_norm),
        sent=float(sent),
        extra=extra,
        received=received,
        **joints,
    )


def pack_ticks(packed) -> np.ndarray:
    """Packed ticks (each from :func:`pack_tick`) back to back, as one message."""
    return np.concatenate(list(packed)) if packed else np.zeros(0)


def unpack_ticks(data: np.ndarray, p: int, m: int, n_extra: int) -> list[TickRecord]:
    """The ticks of a :func:`pack_ticks` message, in order (a single :func:`pack_tick`
    array is a message of one).

    Raises:
        ValueError: a tick in it is cut short, or its packet count is not a count
            (the message names where and what lengths).
    """
    data = np.asarray(data, dtype=np.float64).reshape(-1)
    out, at = [], 0
    fixed = tick_length(p, m, n_extra)
    while at < data.size:
        if data.size - at < fixed:
            raise ValueError(
                f"a tick for p={p}, m={m}, n_extra={n_extra} needs at least {fixed} floats, "
                f"got {data.size - at} at float {at} of the message"
            )
        R = data[at + TICK_HEADER - 1]
        if not (np.isfinite(R) and 0 <= R <= data.size and int(R) == R):
            raise ValueError(f"a tick's packet count must be a count, got {R} at float {at}")
        n = tick_length(p, m, n_extra, int(R))
        if n > data.size - at:
            raise ValueError(
                f"a tick with {int(R)} packets needs {n} floats, got {data.size - at} "
                f"at float {at} of the message"
            )
        out.append(unpack_tick(data[at : at + n], p, m, n_extra))
        at += n
    if not out:
        raise ValueError("a telemetry message holds no tick")
    return out


def pack_sent(edge_index: int, dropped_send_times) -> np.ndarray:
    """A sender's dropped packets of one edge: ``[edge_index, count, send times...]``."""
    times = np.asarray(dropped_send_times, dtype=np.float64).reshape(-1)
    return np.concatenate([[float(edge_index), float(times.size)], times])


def unpack_sent(data: np.ndarray) -> tuple[int, np.ndarray]:
    """``(edge_index, dropped send times)`` of :func:`pack_sent`.

    Raises:
        ValueError: the length is not ``2 + count`` (both named), or the edge index or
            count is not a non-negative integer.
    """
    data = np.asarray(data, dtype=np.float64).reshape(-1)
    if data.size < 2:
        raise ValueError(f"a drop report needs at least 2 floats, got {data.size}")
    edge, count = data[0], data[1]
    for what, x in (("edge index", edge), ("count", count)):
        if not (np.isfinite(x) and x >= 0 and x == int(x)):
            raise ValueError(f"a drop report's {what} must be a non-negative integer, got {x}")
    if data.size != 2 + int(count):
        raise ValueError(
            f"a drop report of {int(count)} packets needs {2 + int(count)} floats, got {data.size}"
        )
    return int(edge), data[2:].copy()


__all__ = [
    "JOINT_FIELDS",
    "TELEMETRY_SPAN",
    "TICK_HEADER",
    "TickRecord",
    "pack_sent",
    "pack_tick",
    "pack_ticks",
    "tick_length",
    "unpack_sent",
    "unpack_tick",
    "unpack_ticks",
]
