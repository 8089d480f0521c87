"""Tests of toolkit.scenario.channel: the ``[graph]`` channel fields (delay model, loss model,
send schedule, seed), parsed and validated; every refusal is one line naming the field."""

from __future__ import annotations

import copy
import math

import pytest

from toolkit.channel.delay import ConstantDelay, NormalDelay, SineDelay, TableDelay, UniformDelay
from toolkit.channel.loss import BernoulliLoss, GilbertElliott, NoLoss
from toolkit.channel.spec import DEFAULT_SEED, EdgeChannel
from toolkit.errors import ScenarioError
from toolkit.scenario import parse_scenario
from toolkit.scenario.channel import (
    EDGE_KEYS,
    parse_delay,
    parse_edge_channel,
    parse_loss,
    parse_seed,
    parse_send,
)

LOSS = {"kind": "bernoulli", "p": 0.2}
H = 1e-3

# ----------------------------------------------------------- moved from test_channel_packets


NET_BAD = [
    # (graph fields, expected field)
    ({"delay": {"kind": "uniform", "low": -0.1, "high": 0.5}}, "graph.delay"),
    ({"delay": {"kind": "uniform", "low": 0.6, "high": 0.4}}, "graph.delay"),
    ({"delay": {"kind": "uniform", "low": 0.0004, "high": 0.4}}, "graph.delay"),
    (
        {"delay": {"kind": "normal", "mean": 0.5, "std": 0.1, "low": 0.7, "high": 0.3}},
        "graph.delay",
    ),
    ({"delay": {"kind": "sine", "mean": 0.5, "amplitude": 0.6, "period": 4.0}}, "graph.delay"),
    ({"delay": {"kind": "sine", "mean": 0.5, "amplitude": 0.3, "period": 1.0}}, "graph.delay"),
    ({"delay": {"kind": "table", "times": [0, 1], "delays": [0.2, 1.5]}}, "graph.delay"),
    ({"delay": {"kind": "table", "times": [1, 0], "delays": [0.2, 0.3]}}, "graph.delay.times"),
    ({"delay": {"kind": "gamma"}}, "graph.delay.kind"),
    ({"delay": {"kind": "uniform", "low": 0.3}}, "graph.delay.high"),
    ({"loss": {"kind": "bernoulli", "p": 1.0}}, "graph.loss.p"),
    ({"loss": {"kind": "bernoulli", "p": -0.1}}, "graph.loss.p"),
    ({"loss": {"kind": "gilbert", "p_gb": 0.1, "p_bg": 0.0}}, "graph.loss.p_bg"),
    ({"loss": {"kind": "gilbert", "p_gb": 1.5, "p_bg": 0.5}}, "graph.loss.p_gb"),
    ({"loss": 0.2}, "graph.loss"),
    ({"send_rate": 2000.0}, "graph.send_rate"),
    ({"send_rate": 300.0}, "graph.send_rate"),
    ({"send_every": 0}, "graph.send_every"),
    ({"send_every": 2, "send_rate": 100.0}, "graph.send_rate"),
    ({"seed": -1}, "graph.seed"),
]


@pytest.mark.parametrize(("fields", "field"), NET_BAD, ids=[str(f)[:60] for f, _ in NET_BAD])
def test_bad_channel_input_is_a_one_line_error_naming_the_field(paper_data, fields, field):
    d = copy.deepcopy(paper_data)
    d["graph"].update(fields)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert info.value.field == field, str(info.value)
    assert "\n" not in str(info.value) and str(info.value).startswith(field)


def test_a_lossy_zero_delay_edge_is_refused(paper_data):
    d = copy.deepcopy(paper_data)
    d["graph"]["edges"][2] = {"from": "f1", "to": "f3", "delay": 0.0, "loss": LOSS}
    with pytest.raises(ScenarioError, match="zero-delay") as info:
        parse_scenario(d)
    assert info.value.field == "graph.edges[2].delay"


# ----------------------------------------------------------------------- delays


@pytest.mark.parametrize(
    ("value", "model"),
    [
        (0.5, ConstantDelay(0.5)),
        (0, ConstantDelay(0.0)),  # an ideal link
        ("pi/10", ConstantDelay(math.pi / 10)),
        ({"kind": "constant", "value": 0.25}, ConstantDelay(0.25)),
        ({"kind": "uniform", "low": 0.3, "high": 0.7}, UniformDelay(0.3, 0.7)),
        (
            {"kind": "normal", "mean": 0.5, "std": 0.1, "low": 0.3, "high": 0.7, "nominal": 0.4},
            NormalDelay(0.5, 0.1, 0.3, 0.7, 0.4),
        ),
        (
            {"kind": "sine", "mean": 0.5, "amplitude": 0.1, "period": 4.0},
            SineDelay(0.5, 0.1, 4.0, 0.0),
        ),
        (
            {"kind": "table", "times": [0, 2], "delays": [0.2, 0.3]},
            TableDelay((0.0, 2.0), (0.2, 0.3)),
        ),
    ],
)
def test_parse_delay(value, model):
    got = parse_delay(value, "graph.delay", H)
    assert got == model
    assert type(got) is type(model)


def test_the_rate_limit_is_a_strict_bound():
    # |dT/dt| = 2 pi A / period
    ok = parse_delay({"kind": "sine", "mean": 1, "amplitude": 0.99 / 6.283185307179586,
                      "period": 1.0}, "graph.delay", H)  # fmt: skip
    assert ok.max_rate == pytest.approx(0.99)
    with pytest.raises(ScenarioError, match=r"\|dT/dt\| reaches 1.01") as info:
        parse_delay({"kind": "sine", "mean": 1, "amplitude": 1.01 / 6.283185307179586,
                     "period": 1.0}, "graph.edges[3].delay", H)  # fmt: skip
    assert info.value.field == "graph.edges[3].delay"
    with pytest.raises(ScenarioError, match="dT/dt"):
        parse_delay({"kind": "table", "times": [0, 0.1], "delays": [0.2, 0.31]}, "d", H)


@pytest.mark.parametrize(
    ("value", "field", "words"),
    [
        (0.0005, "d", "at least one step"),
        (-0.1, "d", ">= 0"),
        ({"kind": "uniform", "low": 0.0, "high": 0.3}, "d", "at least one step"),
        ({"kind": "sine", "mean": 0.05, "amplitude": 0.1, "period": 10.0}, "d", "negative"),
        ({"kind": "table", "times": [], "delays": []}, "d.times", "at least one"),
        ({"kind": "table", "times": [0, 1], "delays": [0.2]}, "d.delays", "2 entries"),
        ({"kind": "sine", "mean": 0.5, "amplitude": 0.1, "period": 0}, "d.period", "> 0"),
        ({"kind": "normal", "mean": 0.5, "std": 0, "low": 0.3, "high": 0.7}, "d.std", "> 0"),
        ({"kind": "uniform", "low": 0.3, "high": 0.7, "mean": 1}, "d.mean", "unknown"),
        ({"kind": "uniform", "low": 0.3, "high": 0.7, "nominal": -1}, "d.nominal", ">= 0"),
        ({"value": 0.5}, "d.kind", "must be one of"),
    ],
)
def test_bad_delays(value, field, words):
    with pytest.raises(ScenarioError) as info:
        parse_delay(value, "d", H)
    assert info.value.field == field and words in str(info.value)


# ----------------------------------------------------------------------- losses and schedules


def test_parse_loss():
    assert parse_loss({"kind": "none"}, "l") == NoLoss()
    assert parse_loss({"kind": "bernoulli", "p": 0}, "l") == BernoulliLoss(0.0)
    assert parse_loss({"kind": "gilbert", "p_gb": 1, "p_bg": 1}, "l") == GilbertElliott(1, 1)
    ge = parse_loss({"kind": "gilbert", "p_gb": 0.1, "p_bg": 0.5, "loss_good": 0.01}, "l")
    assert ge == GilbertElliott(0.1, 0.5, 0.01, 1.0)
    for bad, field in [
        ({"kind": "gilbert", "p_gb": 0.1, "p_bg": 0.5, "loss_good": 1.0}, "l.loss_good"),
        ({"kind": "gilbert", "p_gb": 0.1}, "l.p_bg"),
        ({"kind": "none", "p": 0.1}, "l.p"),
        ({"kind": "burst"}, "l.kind"),
    ]:
        with pytest.raises(ScenarioError) as info:
            parse_loss(bad, "l")
        assert info.value.field == field


@pytest.mark.parametrize(
    ("table", "every"),
    [({}, 1), ({"send_every": 4}, 4), ({"send_rate": 100.0}, 10), ({"send_rate": 1000}, 1),
     ({"send_rate": 250.0}, 4), ({"send_rate": "1000/3"}, 3)],
)  # fmt: skip
def test_parse_send(table, every):
    assert parse_send(table, "graph", H) == every


def test_parse_send_default_and_refusals():
    assert parse_send({}, "graph", H, default=7) == 7
    with pytest.raises(ScenarioError, match="at most 1000 Hz"):
        parse_send({"send_rate": 1500.0}, "graph", H)
    with pytest.raises(ScenarioError, match="whole number of steps"):
        parse_send({"send_rate": 400.0}, "graph", H)  # 2.5 steps


def test_edge_fields_override_the_graph_defaults():
    default = EdgeChannel(UniformDelay(0.3, 0.7), BernoulliLoss(0.2), 5)
    ch = parse_edge_channel({"loss": {"kind": "none"}}, "graph.edges[0]", H, default)
    assert ch == EdgeChannel(UniformDelay(0.3, 0.7), NoLoss(), 5)
    ch = parse_edge_channel({"delay": 0.2, "send_every": 1}, "e", H, default)
    assert ch == EdgeChannel(ConstantDelay(0.2), BernoulliLoss(0.2), 1)
    assert set(EDGE_KEYS) == {"delay", "loss", "send_every", "send_rate"}


def test_a_zero_delay_is_fine_only_for_an_ideal_edge_or_the_defaults():
    zero_lossy = EdgeChannel(ConstantDelay(0.0), BernoulliLoss(0.1))
    assert parse_edge_channel({}, "graph", H, zero_lossy, edge=False) == zero_lossy
    with pytest.raises(ScenarioError, match="algebraic loop") as info:
        parse_edge_channel({}, "graph.edges[1]", H, zero_lossy)
    assert info.value.field == "graph.edges[1].delay"
    assert parse_edge_channel({}, "e", H, EdgeChannel()).ideal


def test_seed():
    assert parse_seed({}, "graph.seed") == DEFAULT_SEED == 0
    assert parse_seed({"seed": 2**63 - 1}, "graph.seed") == 2**63 - 1
    for bad in (2**63, -1, 1.5, True):
        with pytest.raises(ScenarioError):
            parse_seed({"seed": bad}, "graph.seed")


def test_the_scenario_hands_its_graph_table_to_the_spec(paper_data):
    d = copy.deepcopy(paper_data)
    d["graph"].update({"delay": {"kind": "uniform", "low": 0.3, "high": 0.7}, "seed": 9})
    d["graph"]["edges"][1] = {"from": "leader", "to": "f2", "delay": 0.4, "send_rate": 50.0}
    ch = parse_scenario(d).channel
    assert ch.seed == 9
    assert ch.of("leader", "f1").delay == UniformDelay(0.3, 0.7)
    assert ch.of("leader", "f2") == EdgeChannel(ConstantDelay(0.4), NoLoss(), 20)


# ------------------------------------------------- extreme values: one-line errors (issue 25)

BIG = 2**63


@pytest.mark.parametrize(
    ("graph", "field", "words"),
    [
        ({"delay": 1e308}, "graph.delay", "[0, 1e+06] s"),
        ({"delay": 1e16}, "graph.delay", "[0, 1e+06] s"),
        ({"delay": BIG}, "graph.delay", "[0, 1e+06] s"),
        ({"delay": {"kind": "constant", "value": 1e16}}, "graph.delay.value", "1e+06"),
        ({"delay": {"kind": "uniform", "low": 0.3, "high": 1e308}}, "graph.delay.high", "1e+06"),
        (
            {"delay": {"kind": "normal", "mean": 1e300, "std": 1.0, "low": 0.3, "high": 0.7}},
            "graph.delay.mean",
            "1e+06",
        ),
        (
            {"delay": {"kind": "normal", "mean": 0.5, "std": 1e308, "low": 0.3, "high": 0.7}},
            "graph.delay.std",
            "1e+06",
        ),
        (
            {"delay": {"kind": "sine", "mean": 1e16, "amplitude": 0.1, "period": 1.0}},
            "graph.delay.mean",
            "1e+06",
        ),
        (
            {"delay": {"kind": "sine", "mean": 0.5, "amplitude": 0.1, "period": 1e308}},
            "graph.delay.period",
            "1e+09",
        ),
        (
            {"delay": {"kind": "table", "times": [0.0, 1e308], "delays": [0.5, 0.5]}},
            "graph.delay.times[1]",
            "1e+09",
        ),
        (
            {"delay": {"kind": "table", "times": [-1e16, 0.0], "delays": [0.5, 0.5]}},
            "graph.delay.times[0]",
            "1e+09",
        ),
        (
            {"delay": {"kind": "table", "times": [0.0, 1e8], "delays": [0.5, 2e6]}},
            "graph.delay",
            "[0, 1e+06] s",
        ),
        (
            {"delay": {"kind": "uniform", "low": 0.3, "high": 0.7, "nominal": 1e308}},
            "graph.delay.nominal",
            "1e+06",
        ),
        ({"send_rate": 1e-300}, "graph.send_rate", "1e+09 steps"),
        ({"send_rate": 5e-324}, "graph.send_rate", "1e+09 steps"),
        ({"send_rate": 1e308}, "graph.send_rate", "shorter than the step"),
        ({"send_every": BIG}, "graph.send_every", "[1, 1000000000]"),
        # a time-varying delay's packets are drawn up front over its spread
        ({"delay": {"kind": "uniform", "low": 0.3, "high": 1e6}}, "graph.delay", "1e+06"),
    ],
)
def test_extreme_channel_values_are_one_line_errors(paper_data, graph, field, words):
    d = copy.deepcopy(paper_data)
    d["graph"].update(graph)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert info.value.field == field, info.value
    assert words in str(info.value) and "\n" not in str(info.value)


def test_the_longest_delay_is_accepted_and_its_line_is_bounded(paper_data):
    from toolkit.scenario.budget import estimate_memory
    from toolkit.scenario.channel import MAX_DELAY

    d = copy.deepcopy(paper_data)
    d["graph"]["delay"] = MAX_DELAY
    sc = parse_scenario(d)  # an ideal line longer than the horizon holds the horizon
    assert sc.edges[0].delay == MAX_DELAY
    assert estimate_memory(sc).delay_lines < 2**30
    d["graph"].update(loss={"kind": "bernoulli", "p": 0.1})  # packets: only the horizon's
    assert parse_scenario(d).channel.of("leader", "f1").delay.value == MAX_DELAY
