"""toolkit.deploy.leader: the exosystem's state on every leader edge, at the control rate."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from toolkit.deploy.keys import new_run_id
from toolkit.deploy.leader import LeaderAgent
from toolkit.deploy.plan import DeployedRun, deploy_scenario
from toolkit.deploy.runtime import Runtime
from toolkit.deploy.session import Transport, free_port
from toolkit.deploy.wire import Kind, Stop

pytest.importorskip("zenoh")


def test_state_is_the_paper_leader_in_closed_form():
    sc = deploy_scenario(DeployedRun(horizon=1.0))
    leader = LeaderAgent(sc, runtime=None)
    w = 0.1 * np.pi
    for t in (0.0, 0.7, 3.1):
        np.testing.assert_allclose(leader.state(t), [np.sin(w * t), np.cos(w * t), 1.0], atol=1e-12)


def test_it_sends_v_of_each_tick_on_every_leader_edge():
    sc = deploy_scenario(DeployedRun(horizon=0.2))
    run_id = new_run_id()
    hub = f"tcp/127.0.0.1:{free_port()}"
    coord = Runtime(run_id, Transport(listen=(hub,)), 0xFFFD)
    rt = Runtime(run_id, Transport(connect=(hub,)), 0xFFFF)
    got: dict[str, list] = {"f1": [], "f2": []}
    for name, box in got.items():
        coord.subscribe(
            coord.keys.leader(name),
            lambda m, r, box=box: box.append((m.send_time, m.data)),
            Kind.LEADER,
        )
    agent = LeaderAgent(sc, rt, raw_network=True, start_timeout=20)
    th = threading.Thread(target=agent.run)
    th.start()
    try:
        epoch = time.time_ns() + 300_000_000
        deadline = time.monotonic() + 20
        while not rt.started.is_set() and time.monotonic() < deadline:
            coord.send_start(epoch, 0.2)
            time.sleep(0.05)
        while min(len(v) for v in got.values()) < 20 and time.monotonic() < deadline:
            time.sleep(0.02)
        coord.send_stop(Stop.DONE)
        th.join(timeout=10)
    finally:
        rt.close()
        coord.close()
    assert not th.is_alive()
    for box in got.values():
        assert len(box) >= 20
        for t, v in box:
            assert abs(t / 0.005 - round(t / 0.005)) < 1e-9  # a tick of 200 Hz
            np.testing.assert_allclose(v, agent.state(t), atol=1e-12)
