"""The sampled-data driver (toolkit.sim.drive_sampled): zero-order hold of the laws."""

from __future__ import annotations

import dataclasses

import numpy as np
from conftest import shortened

from toolkit.interrupts import Interrupts
from toolkit.sim.assemble import assemble
from toolkit.sim.drive_sampled import run_sampled_loop
from toolkit.sim.stepping import collect_signals, prepare


def test_a_sampled_run_holds_what_the_laws_measured(paper):
    sc = dataclasses.replace(
        shortened(paper, 0.1), controller=dataclasses.replace(paper.controller, rate=100.0)
    )
    st = prepare(assemble(sc), Interrupts())
    out = run_sampled_loop(st)
    assert out.fault is None and out.k_done == 100 and out.rows_done == 101
    q_meas, qd_meas = out.meas
    assert q_meas.shape == (101, 8) and qd_meas.shape == (101, 8)
    signals = collect_signals(st, out)
    # a sample every 10 steps: the measurement is held in between
    held = signals["q_meas"][1:10]
    assert np.array_equal(held, np.repeat(signals["q_meas"][:1], 9, axis=0))
    np.testing.assert_array_equal(signals["q_meas"][0], signals["q"][0])
    assert not np.array_equal(signals["q_meas"][10], signals["q_meas"][0])
    assert "qd_meas" in signals
