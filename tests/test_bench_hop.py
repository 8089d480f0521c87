"""toolkit.bench.hop: the session-level hop between two processes returns sane figures."""

from __future__ import annotations

import math

import pytest

from toolkit.bench.hop import format_hop, hop_percentiles, measure_hop

TIMINGS = ("hop", "round_trip", "out", "back")


def test_a_few_messages_come_back_with_every_figure():
    pytest.importorskip("zenoh")
    r = measure_hop(count=5, floats=12, warmup=2)
    assert set(TIMINGS) <= r.keys() and r["count"] == 5 and r["floats"] == 12
    assert r["lost"] == 0 and r["dropped"] == {}
    for name in TIMINGS:
        t = r[name]
        assert set(t) == {"p50", "p99", "max", "count"}
        assert 0 < t["p50"] <= t["p99"] <= t["max"] and math.isfinite(t["max"])
    assert r["hop"]["count"] == 10 and r["round_trip"]["count"] == 5
    assert r["round_trip"]["max"] >= r["out"]["max"]  # a round trip holds its way out
    text = format_hop(r)
    assert "5 messages of 12 float64" in text and "round_trip" in text and "µs" in text


def test_percentiles_of_nothing_are_nan():
    empty = hop_percentiles([])
    assert empty["count"] == 0 and all(math.isnan(empty[k]) for k in ("p50", "p99", "max"))
    some = hop_percentiles([1.0, 2.0, 3.0])
    assert some["p50"] == 2.0 and some["max"] == 3.0 and some["count"] == 3
