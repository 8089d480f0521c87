"""toolkit.deploy.timing: the table of timing choices, and the agents' defaults from it."""

from __future__ import annotations

import inspect

from toolkit.deploy.agent import pacing_spin
from toolkit.deploy.clock import SPIN
from toolkit.deploy.follower import FollowerAgent
from toolkit.deploy.leader import LeaderAgent
from toolkit.deploy.plant import PlantAgent
from toolkit.deploy.timing import DEFAULT_TIMING, REALTIME_ROLES, TIMINGS


def test_agreement_waits_in_lockstep_real_time_never_waits():
    slow, fast = TIMINGS["agreement"], TIMINGS["real-time"]
    assert slow.lockstep and not slow.realtime
    assert slow.command >= 1.0 and slow.state >= 1.0  # a whole period: a late message waits
    assert not fast.lockstep and fast.realtime
    assert fast.state == 0.0  # a follower samples the newest state at its release


def test_the_agents_default_to_the_default_timing():
    waits = TIMINGS[DEFAULT_TIMING]
    assert PlantAgent.command_wait == waits.command and PlantAgent.first_wait == waits.first
    assert PlantAgent.lockstep == waits.lockstep
    state = inspect.signature(FollowerAgent).parameters["state_wait"].default
    assert state == waits.state
    for agent in (FollowerAgent, LeaderAgent):
        assert inspect.signature(agent).parameters["spin"].default == pacing_spin(waits)


def test_real_time_paces_without_spinning():
    assert pacing_spin(TIMINGS["real-time"]) == 0.0
    assert pacing_spin(TIMINGS["agreement"]) == SPIN > 0


def test_the_loop_comes_first_and_the_recorder_last_below_the_kernels_threads():
    prio = REALTIME_ROLES
    assert set(prio) == {"hub", "follower", "leader", "plant", "recorder"}
    assert all(1 <= p < 50 for p in prio.values())
    assert prio["follower"] == prio["hub"] == max(prio.values())
    assert prio["recorder"] == min(prio.values()) < prio["plant"] < prio["follower"]
