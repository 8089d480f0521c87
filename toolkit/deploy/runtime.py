"""An agent's connection to its run: session, keys, codec, the start and stop of the run.

Every agent process (follower, leader, plant, recorder) opens one
:class:`Runtime`. It announces the agent ``ready``, waits for the
coordinator's ``start`` (the run's epoch and horizon, re-published during the
run, so an agent that joins late or restarts finds it), and watches for ``stop``.
Every message in and out goes through the versioned codec of
:mod:`toolkit.deploy.wire`: a bad message is counted and dropped
(:attr:`Runtime.dropped`), never raised.

:class:`Outbox` publishes each link's packets when the sender-side link
emulation (:mod:`toolkit.deploy.links`) delivers them: it holds each packet until
its drawn delivery time.

This module imports no plant code.
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
from collections.abc import Callable

import numpy as np

from toolkit.deploy.clock import RunClock
from toolkit.deploy.keys import Keys
from toolkit.deploy.session import Transport, open_session
from toolkit.deploy.telemetry import pack_sent
from toolkit.deploy.wire import Decoder, Kind, Message, Stop, encode, read_start, start_data
from toolkit.errors import DeployError

Handler = Callable[[Message, float], None]
"""A subscriber's callback: the decoded message and its receive time, ``time.monotonic()`` [s]."""


class Runtime:
    """One agent's session on the run ``run_id``.

    Args:
        run_id: The run's id (32 hex characters).
        transport: Where to listen and connect, and the credentials.
        sender: This agent's sender id in message headers.
        session: An open Zenoh session to use instead of opening one (tests).

    Attributes:
        keys: The run's key expressions.
        dropped: Bad messages dropped, by reason (the decoder's counter).
        clock: The run clock, once ``start`` has come.
        horizon: The run's horizon [s], once ``start`` has come.
        stop_reason: Why the run stops (:class:`~toolkit.deploy.wire.Stop`), once it does.
    """

    def __init__(self, run_id: str, transport: Transport, sender: int, session=None) -> None:
        self.run_id = run_id
        self.keys = Keys(run_id)
        self.sender = int(sender)
        self.decoder = Decoder(run_id)
        self.dropped = self.decoder.dropped
        self._own_session = session is None
        self.session = open_session(transport) if session is None else session
        self._pubs: dict[str, object] = {}
        self._subs: list = []
        self._seq: collections.Counter = collections.Counter()
        self._lock = threading.Lock()
        self.clock: RunClock | None = None
        self.horizon: float | None = None
        self.epoch_ns: int | None = None
        self.started = threading.Event()
        self.stopped = threading.Event()
        self.stop_reason: Stop | None = None
        self.subscribe(self.keys.control("start"), self._on_start, Kind.CONTROL)
        self.subscribe(self.keys.control("stop"), self._on_stop, Kind.CONTROL)

    # ------------------------------------------------------------------ messages
    def publish(self, key: str, kind: Kind, send_time: float, data) -> None:
        """Encode and publish one message on ``key`` (its own sequence number)."""
        self.put(key, self.encode(key, kind, send_time, data))

    def encode(self, key: str, kind: Kind, send_time: float, data) -> bytes:
        """One message for ``key``, with the next sequence number of that stream."""
        with self._lock:
            seq = self._seq[key]
            self._seq[key] = seq + 1
        arr = np.ascontiguousarray(data, dtype=float).ravel()
        return encode(self.run_id, Message(kind, self.sender, seq, float(send_time), arr))

    def declare(self, *keys: str) -> None:
        """Declare the publishers of ``keys`` now: a first put would declare its
        publisher then, which costs milliseconds in the middle of a run."""
        for key in keys:
            if key not in self._pubs:
                self._pubs[key] = self.session.declare_publisher(key)

    def put(self, key: str, payload: bytes) -> None:
        """Publish encoded bytes on ``key``."""
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(key)
        pub.put(payload)

    def subscribe(self, key: str, handler: Handler, kind: Kind | None = None) -> None:
        """Call ``handler(message, receive_time)`` for every good message on ``key``."""
        decoder = self.decoder

        def on_sample(sample) -> None:
            recv = time.monotonic()
            try:
                buf = sample.payload.to_bytes()
            except Exception:  # a transport-level oddity: count it like a bad message
                decoder.dropped["malformed"] += 1
                return
            msg = decoder.decode(buf, kind)
            if msg is not None:
                handler(msg, recv)

        self._subs.append(self.session.declare_subscriber(key, on_sample))

    # ------------------------------------------------------------------ the run
    def announce(self, role: str) -> None:
        """Publish ``ready/<role>``."""
        self.publish(self.keys.control(f"ready/{role}"), Kind.CONTROL, 0.0, [])

    def _on_start(self, msg: Message, recv: float) -> None:
        got = read_start(msg.data)
        if got is None or self.started.is_set():
            return
        self.epoch_ns, self.horizon = got
        self.clock = RunClock(self.epoch_ns)
        self.started.set()

    def _on_stop(self, msg: Message, recv: float) -> None:
        code = int(msg.data[0]) if msg.data.size else int(Stop.INTERRUPTED)
        try:
            self.stop_reason = Stop(code)
        except ValueError:
            self.stop_reason = Stop.INTERRUPTED
        self.stopped.set()

    def wait_start(self, role: str, timeout: float, every: float = 0.25) -> RunClock:
        """Announce ``role`` ready (again every ``every`` [s]) until ``start`` comes.

        Raises:
            DeployError: no start within ``timeout`` [s] (no coordinator reachable), or a
                stop came first.
        """
        end = time.monotonic() + timeout
        while not self.started.is_set():
            if self.stopped.is_set():
                raise DeployError(f"{role}: the run was stopped before it started")
            if time.monotonic() > end:
                raise DeployError(
                    f"{role}: no start from the recorder within {timeout:g} s; check that the "
                    "recorder runs and that --connect names its endpoint (and the auth file)"
                )
            self.announce(role)
            self.started.wait(every)
        assert self.clock is not None
        return self.clock

    def send_start(self, epoch_ns: int, horizon: float) -> None:
        """Publish ``start`` (the coordinator)."""
        self.publish(self.keys.control("start"), Kind.CONTROL, 0.0, start_data(epoch_ns, horizon))

    def send_stop(self, reason: Stop, t: float = 0.0) -> None:
        """Publish ``stop`` with ``reason``."""
        self.publish(self.keys.control("stop"), Kind.CONTROL, t, [float(int(reason))])

    def close(self) -> None:
        """Undeclare everything and close the session (if this runtime opened it)."""
        for sub in self._subs:
            with contextlib.suppress(Exception):  # closing: the session may be gone
                sub.undeclare()
        self._subs.clear()
        if self._own_session:
            with contextlib.suppress(Exception):  # already closed
                self.session.close()


class Outbox:
    """Publishes each link's packets at their delivery times, from a thread of its own.

    Each link is an :class:`~toolkit.deploy.links.EdgeSender` (it draws each packet's
    delay and loss and holds it) and the key its packets go out on. After
    :meth:`send` the thread wakes at the earliest delivery time held and publishes
    every packet due.

    The packets a link's loss model dropped are reported on ``log_key`` by
    :meth:`report_dropped` (for the recorder's packet table).

    Args:
        runtime: Where to publish.
        clock: The run clock the times are on.
        links: ``(sender, key, edge_index)`` of every outgoing link: ``edge_index`` is
            the edge's index in the scenario's edges.
        log_key: Where :meth:`report_dropped` publishes (``keys.link_log(name)``).
    """

    def __init__(self, runtime: Runtime, clock: RunClock, links, log_key: str) -> None:
        self.runtime, self.clock = runtime, clock
        self.links = [(sender, key) for sender, key, _ in links]
        self.indices = [index for _, _, index in links]
        self.log_key = log_key
        self._key_of = {id(sender): key for sender, key in self.links}
        self._put_lock = threading.Lock()  # one link's packets go out in delivery order
        self._cond = threading.Condition()
        self._closed = False
        self.sent = 0
        self._thread = threading.Thread(target=self._loop, name="outbox", daemon=True)
        self._thread.start()

    def send(self, sender, send_time: float, payload: bytes) -> float | None:
        """Hand one packet to ``sender``'s link; its delivery time [s] or ``None`` if lost.

        A packet already due (the raw network, a zero delay) goes out at once, from the
        caller's thread: waking the outbox's thread for it would cost a thread switch
        per packet."""
        deliver = sender.submit(send_time, payload)
        if deliver is None:
            return None
        if deliver <= self.clock.now():
            key = self._key_of[id(sender)]
            with self._put_lock:
                for due in sender.due(self.clock.now()):
                    self.runtime.put(key, due)
                    self.sent += 1
        else:
            with self._cond:
                self._cond.notify()
        return deliver

    def _next_due(self) -> float | None:
        times = [t for t in (s.next_due for s, _ in self.links) if t is not None]
        return min(times) if times else None

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._closed:
                    due = self._next_due()
                    now = self.clock.now()
                    if due is not None and due <= now:
                        break
                    self._cond.wait(None if due is None else min(due - now, 0.05))
                if self._closed:
                    return
            now = self.clock.now()
            with self._put_lock:
                for sender, key in self.links:
                    for payload in sender.due(now):
                        try:
                            self.runtime.put(key, payload)
                            self.sent += 1
                        except Exception:  # the session closed under us: stop quietly
                            return

    def report_dropped(self, t: float) -> None:
        """Publish, stamped ``t`` [s], the packets each link dropped since the last report."""
        for (sender, _), index in zip(self.links, self.indices, strict=True):
            lost = sender.take_dropped()
            if lost:
                self.runtime.publish(self.log_key, Kind.LINKS, t, pack_sent(index, lost))

    def close(self) -> None:
        """Stop publishing; what is still held is dropped."""
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout=1.0)


__all__ = ["Handler", "Outbox", "Runtime"]
