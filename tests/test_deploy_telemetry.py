"""Telemetry layout: a tick and a drop report survive the round trip; wrong lengths are refused."""

from __future__ import annotations

import numpy as np
import pytest
from isolation import loaded_by

from toolkit.deploy.telemetry import (
    TICK_HEADER,
    TickRecord,
    pack_sent,
    pack_tick,
    pack_ticks,
    tick_length,
    unpack_sent,
    unpack_tick,
    unpack_ticks,
)


def _tick(p=2, m=3, n_extra=2, R=3, seed=0) -> TickRecord:
    rng = np.random.default_rng(seed)
    joints = {
        n: rng.normal(size=p)
        for n in ("q_meas", "qd_meas", "q_r", "dq_r", "Z1", "Z2", "r", "tau_cmd", "tau")
    }
    received = np.column_stack([rng.integers(0, 4, R), rng.random(R), rng.random(R) + 1])
    return TickRecord(
        k=17,
        release=0.085,
        start=0.0851,
        finish=0.0853,
        state_time=0.084,
        sent=0.0852,
        eta=rng.normal(size=m),
        w_norm=1.5,
        extra=rng.normal(size=(n_extra, p)),
        received=received,
        **joints,
    )


@pytest.mark.parametrize(("p", "m", "n_extra", "R"), [(2, 3, 2, 3), (6, 2, 0, 0), (1, 1, 1, 1)])
def test_a_tick_round_trips(p, m, n_extra, R):
    tick = _tick(p, m, n_extra, R)
    data = pack_tick(tick)
    assert data.dtype == np.float64 and data.shape == (tick_length(p, m, n_extra, R),)
    back = unpack_tick(data, p, m, n_extra)
    for name in ("k", "release", "start", "finish", "state_time", "sent", "w_norm"):
        assert getattr(back, name) == getattr(tick, name)
    for name in ("q_meas", "qd_meas", "q_r", "dq_r", "Z1", "Z2", "r", "tau_cmd", "tau", "eta"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tick, name))
    np.testing.assert_array_equal(back.extra, np.asarray(tick.extra).reshape(n_extra, p))
    np.testing.assert_array_equal(back.received, tick.received.reshape(R, 3))
    assert isinstance(back.k, int)


def test_a_message_of_ticks_round_trips_each_with_its_own_packet_count():
    ticks = [_tick(2, 3, 1, R, seed=R) for R in (0, 4, 1)]
    data = pack_ticks([pack_tick(t) for t in ticks])
    assert data.size == sum(tick_length(2, 3, 1, R) for R in (0, 4, 1))
    back = unpack_ticks(data, 2, 3, 1)
    assert [b.received.shape[0] for b in back] == [0, 4, 1]
    for b, t in zip(back, ticks, strict=True):
        np.testing.assert_array_equal(b.tau, t.tau)
        np.testing.assert_array_equal(b.received, t.received)
    # a lone packed tick is a message of one
    assert len(unpack_ticks(pack_tick(ticks[1]), 2, 3, 1)) == 1


def test_a_message_of_ticks_cut_short_or_empty_is_refused():
    data = pack_ticks([pack_tick(_tick(2, 3, 1, R, seed=R)) for R in (2, 2)])
    with pytest.raises(ValueError, match="at float"):
        unpack_ticks(data[:-1], 2, 3, 1)
    with pytest.raises(ValueError, match="at float"):
        unpack_ticks(data[: -tick_length(2, 3, 1, 2) + 3], 2, 3, 1)
    bad = data.copy()
    bad[tick_length(2, 3, 1, 2) + TICK_HEADER - 1] = 1e300  # the second tick's packet count
    with pytest.raises(ValueError, match="count"):
        unpack_ticks(bad, 2, 3, 1)
    with pytest.raises(ValueError, match="no tick"):
        unpack_ticks(np.zeros(0), 2, 3, 1)


def test_a_tick_of_the_wrong_length_names_both_lengths():
    data = pack_tick(_tick(2, 3, 2, 3))
    with pytest.raises(ValueError, match=f"needs {data.size} floats, got {data.size - 1}"):
        unpack_tick(data[:-1], 2, 3, 2)
    with pytest.raises(ValueError, match=f"needs {data.size} floats, got {data.size + 3}"):
        unpack_tick(np.concatenate([data, [1.0, 2.0, 3.0]]), 2, 3, 2)
    with pytest.raises(ValueError, match=f"needs at least {tick_length(2, 3, 2)} floats, got 5"):
        unpack_tick(data[:5], 2, 3, 2)
    with pytest.raises(ValueError, match="a tick for p=3"):
        unpack_tick(data, 3, 3, 2)  # another joint count
    bad = data.copy()
    bad[TICK_HEADER - 1] = 0.5
    with pytest.raises(ValueError, match="packet count"):
        unpack_tick(bad, 2, 3, 2)


def test_packing_refuses_inconsistent_fields():
    tick = _tick()
    tick.tau = np.zeros(3)
    with pytest.raises(ValueError, match=r"tau has shape \(3,\), expected \(2,\)"):
        pack_tick(tick)
    tick = _tick()
    tick.received = np.zeros((2, 2))
    with pytest.raises(ValueError, match="received"):
        pack_tick(tick)
    tick = _tick()
    tick.extra = np.zeros((2, 3))
    with pytest.raises(ValueError, match="extra"):
        pack_tick(tick)


def test_a_drop_report_round_trips_and_checks_its_length():
    data = pack_sent(3, [0.1, 0.25, 0.5])
    edge, times = unpack_sent(data)
    assert edge == 3
    np.testing.assert_array_equal(times, [0.1, 0.25, 0.5])
    assert unpack_sent(pack_sent(0, []))[1].size == 0
    with pytest.raises(ValueError, match="needs 5 floats, got 4"):
        unpack_sent(data[:-1])
    with pytest.raises(ValueError, match="at least 2 floats, got 1"):
        unpack_sent(data[:1])
    with pytest.raises(ValueError, match="edge index"):
        unpack_sent(np.array([-1.0, 0.0]))
    with pytest.raises(ValueError, match="count"):
        unpack_sent(np.array([1.0, 0.5]))


def test_telemetry_imports_only_numpy():
    import ast
    from pathlib import Path

    import toolkit.deploy.telemetry as mod

    tree = ast.parse(Path(mod.__file__).read_text(encoding="utf-8"))
    names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert names <= {"__future__", "dataclasses", "numpy"}


def test_importing_it_loads_no_plant():
    assert loaded_by("toolkit.deploy.telemetry") == []
