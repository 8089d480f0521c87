"""toolkit.deploy.links: packets held and dropped as the edge's models say, with the
simulator's own draws; the raw network sends at once."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit.channel.delay import ConstantDelay, NormalDelay, SineDelay, UniformDelay
from toolkit.channel.loss import BernoulliLoss, GilbertElliott
from toolkit.channel.packets import edge_store, packet_range
from toolkit.channel.spec import EdgeChannel
from toolkit.channel.streams import DELAY, LOSS, stream
from toolkit.channel.trace import TraceDelay
from toolkit.deploy.links import EdgeSender
from toolkit.errors import DeployError

STEP = 0.001  # [s]


def test_a_constant_delay_holds_each_packet_exactly_that_long():
    link = EdgeSender(EdgeChannel(delay=ConstantDelay(0.5)), "f1->f2", 0, STEP)
    for k in range(100):
        assert link.submit(k * 0.005, b"%d" % k) == k * 0.005 + 0.5
    assert link.due(0.4999) == [] and link.pending == 100
    assert link.next_due == 0.5
    assert link.due(0.5) == [b"0"]
    assert link.due(0.5 + 0.0049) == []
    assert link.due(0.5 + 0.005) == [b"1"]
    assert link.due(10.0) == [b"%d" % k for k in range(2, 100)]
    assert link.next_due is None and link.dropped == [] and link.sent == 100


def test_the_raw_network_sends_at_once_and_drops_nothing():
    link = EdgeSender(None, "leader->f1", 0, STEP)
    assert link.submit(1.0, b"a") == 1.0 and link.submit(1.0, b"b") == 1.0
    assert link.due(1.0) == [b"a", b"b"]
    assert link.dropped == [] and link.skipped == 0 and link.sent == 2


def test_bernoulli_loss_drops_at_its_rate():
    p, n = 0.2, 20000
    link = EdgeSender(EdgeChannel(loss=BernoulliLoss(p)), "f1->f2", 7, STEP)
    for k in range(n):
        link.submit(k * STEP, b"x")
    lost = len(link.dropped)
    sd = math.sqrt(n * p * (1 - p))
    assert abs(lost - n * p) < 5 * sd  # binomial bound: 5 standard deviations
    assert lost + link.sent == n and link.pending == link.sent
    assert link.take_dropped() == link.dropped and link.take_dropped() == []


@pytest.mark.parametrize(
    "channel",
    [
        EdgeChannel(delay=UniformDelay(0.01, 0.05), loss=BernoulliLoss(0.3)),
        EdgeChannel(delay=NormalDelay(0.02, 0.01, 0.0, 0.06), send_every=2),
        EdgeChannel(delay=SineDelay(0.1, 0.02, 2.0), loss=GilbertElliott(0.05, 0.3)),
    ],
)
def test_every_slot_sees_the_simulators_draws(channel):
    """Sending on every slot reproduces the simulator's receiver packet for packet."""
    seed, n_steps, name = 11, 9000, "f2->f3"
    link = EdgeSender(channel, name, seed, STEP, n_steps=n_steps, chunk=1000)
    first, last = packet_range(channel, STEP, n_steps)
    every = channel.send_every
    deliveries = [link.submit(k * every * STEP, b"") for k in range(first, last + 1)]
    arrived = np.sort([d for d in deliveries if d is not None]) / STEP
    store = edge_store(channel, name, seed, STEP, n_steps)
    np.testing.assert_allclose(arrived, store.arrival, rtol=0, atol=1e-6)
    assert len(link.dropped) == (last - first + 1) - arrived.size


def test_sending_on_some_slots_takes_those_slots_draws():
    channel = EdgeChannel(delay=UniformDelay(0.0, 0.5), loss=BernoulliLoss(0.1))
    seed, name = 3, "leader->f1"
    link = EdgeSender(channel, name, seed, STEP, chunk=64)
    first, _ = packet_range(channel, STEP, 0)
    slots = np.arange(0, 5000, 5)  # a 200 Hz sender over a 1 kHz slot grid
    got = [link.submit(k * STEP, b"") for k in slots]
    every = np.arange(first, 5000)
    delay = channel.delay.sample(every * STEP, stream(seed, name, DELAY))
    lost = channel.loss.lost(every.size, stream(seed, name, LOSS))
    want = [None if lost[k - first] else k * STEP + delay[k - first] for k in slots]
    assert [g is None for g in got] == [w is None for w in want]
    np.testing.assert_allclose(
        [g for g in got if g is not None], [w for w in want if w is not None], atol=1e-12
    )
    assert link.dropped == [k * STEP for k, w in zip(slots, want, strict=True) if w is None]


def test_a_second_packet_in_one_slot_is_not_sent():
    link = EdgeSender(EdgeChannel(send_every=10), "f1->f2", 0, STEP)
    assert link.submit(0.0, b"a") == 0.0
    assert link.submit(0.005, b"b") is None  # same 10 ms slot
    assert link.submit(0.01, b"c") == 0.01
    assert link.submit(0.03 - 1e-12, b"d") == pytest.approx(0.03)  # rounding onto the slot
    assert link.skipped == 1 and link.sent == 3


def test_jitter_may_reorder_deliveries():
    link = EdgeSender(EdgeChannel(delay=UniformDelay(0.0, 0.1)), "f1->f2", 1, STEP)
    times = [link.submit(k * STEP, k.to_bytes(2, "little")) for k in range(200)]
    out = [int.from_bytes(b, "little") for b in link.due(1.0)]
    assert sorted(out) == list(range(200))
    assert out == list(np.argsort(times, kind="stable"))
    assert out != list(range(200))


def test_a_run_outliving_its_horizon_keeps_drawing():
    channel = EdgeChannel(loss=BernoulliLoss(0.5))
    link = EdgeSender(channel, "f1->f2", 0, STEP, n_steps=10, chunk=4)
    for k in range(100):
        link.submit(k * STEP, b"")
    assert len(link.dropped) + link.sent == 100
    assert 20 < len(link.dropped) < 80


def test_a_trace_delay_is_refused():
    trace = TraceDelay.__new__(TraceDelay)
    with pytest.raises(DeployError, match="trace"):
        EdgeSender(EdgeChannel(delay=trace), "f1->f2", 0, STEP)


def test_a_send_time_before_the_first_slot_is_refused():
    link = EdgeSender(EdgeChannel(delay=ConstantDelay(0.01)), "f1->f2", 0, STEP)
    with pytest.raises(DeployError, match="run times"):
        link.submit(-100.0, b"")
    with pytest.raises(DeployError, match="step"):
        EdgeSender(None, "f1->f2", 0, 0.0)
