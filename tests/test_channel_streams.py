"""Tests of toolkit.channel.streams: one seeded stream per edge (or follower) and purpose,
stable across processes and independent of which other streams exist."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from toolkit.channel.delay import UniformDelay
from toolkit.channel.loss import BernoulliLoss
from toolkit.channel.packets import edge_store
from toolkit.channel.spec import EdgeChannel
from toolkit.channel.streams import DELAY, LOSS, SENSOR, edge_name, name_key, stream

# ----------------------------------------------------------- moved from test_channel_packets


def test_streams_are_per_edge_and_seed():
    ch = EdgeChannel(UniformDelay(0.3, 0.7), BernoulliLoss(0.2))
    a = edge_store(ch, "f1->f2", 7, 1e-3, 2000)
    b = edge_store(ch, "f1->f2", 7, 1e-3, 2000)
    c = edge_store(ch, "f1->f3", 7, 1e-3, 2000)
    assert np.array_equal(a.arrival, b.arrival) and np.array_equal(a.newest, b.newest)
    assert not np.array_equal(a.arrival[:100], c.arrival[:100])


# ----------------------------------------------------------------------- keys and streams


def test_purposes_and_names():
    assert (DELAY, LOSS, SENSOR) == (0, 1, 2)
    assert edge_name("f1", "f2") == "f1->f2" and edge_name("leader", "f1") == "leader->f1"


def test_name_keys_are_fixed_32_bit_values():
    # pinned: a change here changes every random draw of every networked scenario
    assert name_key("f1->f2") == 1179688710
    assert name_key("leader->f1") == 2497680803
    assert all(0 <= name_key(s) < 2**32 for s in ("", "f1", "é->ü", "x" * 1000))


def test_a_stream_is_pinned_by_seed_name_and_purpose():
    np.testing.assert_allclose(stream(7, "f1->f2", DELAY).random(2), [0.13857568, 0.38899107])
    draws = {
        key: stream(*key).random(8).tobytes()
        for key in [(7, "f1->f2", 0), (7, "f1->f2", 1), (8, "f1->f2", 0), (7, "f2->f1", 0)]
    }
    assert len(set(draws.values())) == 4  # any change of the three gives other draws


def test_streams_do_not_depend_on_order_or_on_other_streams():
    a = stream(3, "f1->f2", LOSS)
    first = a.random(5)
    for name in ("f2->f3", "f3->f4"):  # other streams created and drawn in between
        stream(3, name, LOSS).random(1000)
    b = stream(3, "f1->f2", LOSS)
    np.testing.assert_array_equal(b.random(5), first)


def test_streams_are_the_same_in_another_process():
    code = (
        "import json; from toolkit.channel.streams import stream; "
        "print(json.dumps(stream(7, 'f1->f2', 0).random(3).tolist()))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == stream(7, "f1->f2", 0).random(3).tolist()


def test_an_edge_store_is_the_same_whatever_other_edges_exist():
    ch = EdgeChannel(UniformDelay(0.3, 0.7), BernoulliLoss(0.2))
    alone = edge_store(ch, "f2->f4", 11, 1e-3, 3000)
    for other in ("f1->f3", "leader->f1"):
        edge_store(ch, other, 11, 1e-3, 3000)
    again = edge_store(ch, "f2->f4", 11, 1e-3, 3000)
    np.testing.assert_array_equal(alone.arrival, again.arrival)
    np.testing.assert_array_equal(alone.newest, again.newest)
