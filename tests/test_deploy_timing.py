"""toolkit.deploy.timing: the table of timing choices, and the agents' defaults from it."""

from __future__ import annotations

import inspect

from toolkit.deploy.follower import FollowerAgent
from toolkit.deploy.plant import PlantAgent
from toolkit.deploy.timing import DEFAULT_TIMING, TIMINGS


def test_real_time_waits_less_than_agreement_for_every_message():
    slow, fast = TIMINGS["agreement"], TIMINGS["real-time"]
    assert fast.command < slow.command and fast.first < slow.first and fast.state < slow.state
    assert slow.command >= 1.0 and slow.state >= 1.0  # a whole period: a late message waits
    assert fast.command < 1.0 and fast.state < 1.0  # within its own period: deadlines first


def test_the_agents_default_to_the_default_timing():
    waits = TIMINGS[DEFAULT_TIMING]
    assert PlantAgent.command_wait == waits.command and PlantAgent.first_wait == waits.first
    state = inspect.signature(FollowerAgent).parameters["state_wait"].default
    assert state == waits.state
