"""Tests of toolkit.channel.spec: every edge's channel (ideal or not, its plain form) and the
lookup and description of the whole channel spec."""

from __future__ import annotations

from toolkit.channel.delay import ConstantDelay, UniformDelay
from toolkit.channel.loss import BernoulliLoss
from toolkit.channel.spec import ChannelSpec, EdgeChannel

# ----------------------------------------------------------------------- the specs


def test_edge_channel_ideal_and_plain_form():
    assert EdgeChannel().ideal and EdgeChannel(ConstantDelay(0.5)).ideal
    assert not EdgeChannel(UniformDelay(0.3, 0.7)).ideal
    assert not EdgeChannel(ConstantDelay(0.5), send_every=2).ideal
    assert not EdgeChannel(ConstantDelay(0.5), BernoulliLoss(0.0)).ideal
    assert EdgeChannel(ConstantDelay(0.5)).to_dict() == {"delay": 0.5}
    ch = EdgeChannel(UniformDelay(0.3, 0.7), BernoulliLoss(0.1), 3)
    assert ch.to_dict() == {
        "delay": {"kind": "uniform", "low": 0.3, "high": 0.7},
        "loss": {"kind": "bernoulli", "p": 0.1},
        "send_every": 3,
    }


def test_channel_spec_lookup_and_description():
    lossy = EdgeChannel(ConstantDelay(0.5), BernoulliLoss(0.1))
    spec = ChannelSpec(
        4, ((("leader", "f1"), EdgeChannel(ConstantDelay(0.5))), (("f1", "f2"), lossy))
    )
    assert spec.of("f1", "f2") == lossy and spec.of("f2", "f1") == EdgeChannel()
    assert not spec.ideal and ChannelSpec().ideal
    assert spec.describe() == {
        "seed": 4,
        "ideal": False,
        "edges": [
            {"from": "leader", "to": "f1", "delay": 0.5},
            {"from": "f1", "to": "f2", "delay": 0.5, "loss": {"kind": "bernoulli", "p": 0.1}},
        ],
    }
