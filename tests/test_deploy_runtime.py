"""toolkit.deploy.runtime: start and stop of a run, and packets published at their delivery time."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from toolkit.channel.delay import ConstantDelay
from toolkit.channel.loss import BernoulliLoss
from toolkit.channel.spec import EdgeChannel
from toolkit.deploy.clock import RunClock
from toolkit.deploy.keys import new_run_id
from toolkit.deploy.links import EdgeSender
from toolkit.deploy.runtime import Outbox, Runtime
from toolkit.deploy.session import Transport, free_port, open_session
from toolkit.deploy.telemetry import unpack_sent
from toolkit.deploy.wire import Kind, Stop
from toolkit.errors import DeployError

pytest.importorskip("zenoh")


@pytest.fixture
def pair():
    """Two runtimes of one run on loopback: a coordinator and an agent."""
    run_id = new_run_id()
    hub = f"tcp/127.0.0.1:{free_port()}"
    a = Runtime(run_id, Transport(listen=(hub,)), 0xFFFD)
    b = Runtime(run_id, Transport(connect=(hub,)), 0)
    a.hub = hub
    yield a, b
    b.close()
    a.close()


def test_start_reaches_an_agent_and_sets_its_clock(pair):
    coord, agent = pair
    epoch = time.time_ns() + 200_000_000
    stop = threading.Event()

    def keep_starting():
        while not stop.is_set():
            coord.send_start(epoch, 3.5)
            stop.wait(0.05)

    t = threading.Thread(target=keep_starting)
    t.start()
    try:
        clock = agent.wait_start("follower:f1", timeout=10.0)
    finally:
        stop.set()
        t.join()
    assert agent.epoch_ns == epoch and agent.horizon == 3.5
    assert -0.3 < clock.now() < 5.0  # run time 0 is 0.2 s after the epoch was chosen


def test_no_start_is_a_clear_error(pair):
    _, agent = pair
    with pytest.raises(DeployError, match="no start from the recorder"):
        agent.wait_start("leader", timeout=0.3)


def test_stop_carries_its_reason(pair):
    coord, agent = pair
    deadline = time.monotonic() + 10
    while not agent.stopped.is_set() and time.monotonic() < deadline:
        coord.send_stop(Stop.PLANT_LOST)
        agent.stopped.wait(0.05)
    assert agent.stop_reason == Stop.PLANT_LOST


def test_outbox_publishes_in_delivery_order(pair):
    coord, agent = pair
    got = []
    key = coord.keys.observer("f1", "f3")
    agent.subscribe(key, lambda msg, recv: got.append(msg.send_time), Kind.OBSERVER)
    coord.started.set()
    clock = RunClock(time.time_ns())
    slow = EdgeSender(EdgeChannel(ConstantDelay(0.2)), "f1->f3", 0, 0.001)
    fast = EdgeSender(None, "f1->f3", 0, 0.001)
    box = Outbox(coord, clock, [(slow, key, 0), (fast, key, 0)], coord.keys.link_log("f1"))
    try:
        time.sleep(0.3)  # let the sessions find each other
        t0 = clock.now()
        box.send(slow, t0, coord.encode(key, Kind.OBSERVER, t0, np.zeros(12)))
        box.send(fast, t0 + 0.001, coord.encode(key, Kind.OBSERVER, t0 + 0.001, np.zeros(12)))
        deadline = time.monotonic() + 10
        while len(got) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        box.close()
    assert got == [pytest.approx(t0 + 0.001), pytest.approx(t0)]  # the held one comes last


def test_outbox_reports_each_links_dropped_packets_once(pair):
    coord, agent = pair
    reports = []
    log = coord.keys.link_log("f1")
    agent.subscribe(log, lambda msg, recv: reports.append(unpack_sent(msg.data)), Kind.LINKS)
    coord.started.set()
    clock = RunClock(time.time_ns())
    lossy = EdgeChannel(ConstantDelay(0.0), BernoulliLoss(0.5))
    links = [(EdgeSender(lossy, "f1->f2", 3, 0.01), coord.keys.observer("f1", "f2"), 4)]
    links.append((EdgeSender(None, "f1->f3", 3, 0.01), coord.keys.observer("f1", "f3"), 7))
    box = Outbox(coord, clock, links, log)
    try:
        time.sleep(0.3)  # let the sessions find each other
        for k in range(40):
            for sender, key, _ in links:
                box.send(sender, k * 0.01, coord.encode(key, Kind.OBSERVER, k * 0.01, [0.0]))
        dropped = list(links[0][0].dropped)
        box.report_dropped(0.4)
        box.report_dropped(0.5)  # nothing new: nothing published
        deadline = time.monotonic() + 10
        while not reports and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.2)
    finally:
        box.close()
    assert 0 < len(dropped) < 40  # the seeded draws drop some, not all
    assert len(reports) == 1
    edge, times = reports[0]
    assert edge == 4 and times.tolist() == dropped


def test_a_bad_message_is_counted_not_raised(pair):
    coord, agent = pair
    key = coord.keys.state("f1")
    agent.subscribe(key, lambda msg, recv: None, Kind.STATE)
    raw = open_session(Transport(connect=(coord.hub,)))
    try:
        deadline = time.monotonic() + 10
        while agent.dropped["malformed"] == 0 and time.monotonic() < deadline:
            raw.put(key, b"not a message")
            time.sleep(0.05)
    finally:
        raw.close()
    assert agent.dropped["malformed"] > 0
