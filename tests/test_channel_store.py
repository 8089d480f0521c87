"""Tests of toolkit.channel.store: the receiver holds, among the packets arrived, the one
sent last; before any, its initial packet; and the oldest age it reaches."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.channel.store import ARRIVAL_TOL, ReceiverStore

# ----------------------------------------------------------- moved from test_channel_packets


def test_out_of_order_packets_never_replace_newer_ones():
    # packet 2 overtakes packet 1; packet 1 arrives later and must be dropped
    sent = np.array([0, 1, 2, 3])
    arrival = np.array([10.0, 30.0, 20.0, 40.0])
    store = ReceiverStore(sent, arrival, np.zeros(4, bool), initial=-1)
    u = np.array([5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0])
    assert store.held(u).tolist() == [-1, 0, 0, 2, 2, 2, 2, 3]


def test_receiver_holds_the_newest_arrived_by_send_time_under_random_draws():
    rng = np.random.default_rng(3)
    sent = np.arange(400)
    arrival = sent + rng.uniform(5, 60, sent.size)  # heavy reordering
    lost = rng.random(sent.size) < 0.3
    store = ReceiverStore(sent, arrival, lost, initial=-1)
    u = np.linspace(0, 470, 3001)
    held = store.held(u)
    assert np.all(np.diff(held) >= 0)  # never goes back to an older packet
    for t, k in zip(u[::37], held[::37], strict=True):  # brute force
        arrived = sent[(arrival <= t + 1e-9) & ~lost]
        assert k == (arrived.max() if arrived.size else -1)
    ages = u - held
    assert store.max_age(470.0) >= ages.max() - 1e-6


# ----------------------------------------------------------------------- by hand


def regular(delay: float, count: int = 50, lost=None) -> ReceiverStore:
    """A packet every step from step 0, each ``delay`` steps late."""
    sent = np.arange(count)
    lost = np.zeros(count, bool) if lost is None else lost
    return ReceiverStore(sent, sent + delay, lost, initial=-1)


def test_a_constant_delay_holds_the_packet_sent_delay_steps_ago():
    store = regular(3.0)
    u = np.array([0.0, 2.9, 3.0, 3.5, 10.0, 20.2])
    assert store.held(u).tolist() == [-1, -1, 0, 0, 7, 17]
    # the age grows from 3 to just under 4 between arrivals; at t = 0 the initial is 1 old
    assert store.max_age(40.0) == pytest.approx(4.0, abs=1e-8)


def test_an_arrival_within_the_tolerance_counts_as_arrived():
    store = regular(3.0)
    assert store.held(np.array([3.0 - 0.5 * ARRIVAL_TOL]))[0] == 0
    assert store.held(np.array([3.0 - 2 * ARRIVAL_TOL]))[0] == -1


def test_lost_packets_leave_the_last_received_held():
    lost = np.zeros(50, bool)
    lost[5:9] = True  # packets 5..8 never arrive
    store = regular(2.0, lost=lost)
    assert store.held(np.array([6.5, 7.0, 10.0, 11.0])).tolist() == [4, 4, 4, 9]
    # packet 4 is held from step 6 until packet 9 arrives at 11: 7 steps old just before
    assert store.max_age(40.0) == pytest.approx(7.0, abs=1e-8)


def test_everything_lost_holds_the_initial_packet():
    store = regular(2.0, lost=np.ones(50, bool))
    assert (store.held(np.linspace(0, 100, 11)) == -1).all()
    assert store.max_age(30.0) == pytest.approx(31.0)


def test_held_keeps_the_shape_of_its_argument():
    store = regular(1.5)
    u = np.arange(12.0).reshape(3, 4)
    held = store.held(u)
    assert held.shape == (3, 4) and held.dtype == np.int64
    np.testing.assert_array_equal(held, np.where(u >= 1.5, np.floor(u - 1.5), -1))
