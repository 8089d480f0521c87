"""The trace delay model (toolkit.channel.trace): snapping to the step grid, bounds, and
the packet stores reading traced packets."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.channel.packets import LazyEdgeStore, edge_store
from toolkit.channel.spec import EdgeChannel
from toolkit.channel.trace import TraceDelay


def test_send_times_snap_to_the_nearest_step_and_delivery_is_kept():
    tr = TraceDelay.from_times("t.csv", 0.01, [0.0203, 0.0096, 0.05], [0.0731, 0.04, np.nan])
    assert tr.sent.tolist() == [1, 2, 5]
    np.testing.assert_allclose(tr.arrival[:2], [4.0, 7.31])
    assert tr.lost.tolist() == [False, False, True] and tr.arrival[2] == np.inf
    np.testing.assert_allclose(tr.bounds, (0.03, 0.0531))
    assert tr.nominal == pytest.approx(0.5 * (0.03 + 0.0531)) and tr.nbytes == 51
    assert tr.to_dict() == {"kind": "trace", "file": "t.csv"}
    with pytest.raises(TypeError):
        tr.sample(np.zeros(2))


def test_the_lazy_store_holds_what_the_whole_trace_holds():
    rng = np.random.default_rng(3)
    send = np.arange(-60, 2000) * 1e-3
    delivery = send + rng.uniform(0.02, 0.06, send.size)
    delivery[rng.random(send.size) < 0.2] = np.nan
    ch = EdgeChannel(TraceDelay.from_times("t", 1e-3, send, delivery))
    ref = edge_store(ch, "a->b", 0, 1e-3, 2000)
    lazy = LazyEdgeStore(ch, "a->b", 0, 1e-3, 2000, chunk=64)
    for k0 in range(0, 2000, 50):
        u = k0 + np.arange(0, 101) * 0.5
        assert np.array_equal(lazy.held(u), ref.held(u))
