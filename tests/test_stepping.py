"""What the stepping drivers share (toolkit.sim.stepping): buffers, outcome, faults."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shortened

from toolkit.control.laws.layout import record_width
from toolkit.interrupts import Interrupts
from toolkit.records.meta import FaultKind
from toolkit.sim import kernels, stepping
from toolkit.sim.assemble import assemble
from toolkit.sim.stepping import Outcome, collect_signals, joint_fault, prepare, record_buffer


def test_small_record_buffers_are_in_memory_large_ones_streamed(monkeypatch):
    small = record_buffer((10, 4))
    assert not isinstance(small, np.memmap) and small.shape == (10, 4) and not small.any()
    monkeypatch.setattr(stepping, "STREAM_BYTES", 8 * 10)
    big = record_buffer((10, 4))
    assert isinstance(big, np.memmap) and big.shape == (10, 4) and not big.any()


def test_prepare_sets_the_initial_state_and_sizes_the_record(paper):
    sc = shortened(paper, 0.1, record_every=10)
    loop = assemble(sc)
    st = prepare(loop, Interrupts(), callback=lambda t, q: None)
    np.testing.assert_array_equal(st.buf.q, np.concatenate([f.q0 for f in sc.followers]))
    np.testing.assert_array_equal(st.buf.qd, 0.0)
    rows = sc.sim.n_steps // 10 + 1
    assert st.rec.shape == (rows, record_width(8, 4, len(loop.law.signals)))
    assert st.rec_eta.shape == (rows, 4, 3) and st.rec_v.shape == (rows, 3)
    assert st.cb_every == 3  # about 30 samples per simulated second of 10 ms rows
    assert st.bar is None and st.faults == []
    assert (st.h, st.n_steps, st.every, st.nv) == (0.001, 100, 10, 8)


def test_no_callback_means_no_callback_rows(paper):
    st = prepare(assemble(shortened(paper, 0.1)), Interrupts())
    assert st.cb_every == 0
    st.on_row(0)  # nothing to call: no error


def test_a_joint_fault_names_the_follower_and_its_joint(paper):
    loop = assemble(shortened(paper, 0.1))
    fault = joint_fault(loop, FaultKind.BARRIER, 0.25, 5, "Z1 reached its barrier")
    assert (fault.follower, fault.joint, fault.time) == ("f3", 1, 0.25)
    assert fault.message == "f3 joint 2: Z1 reached its barrier"


def test_collected_signals_are_the_rows_done(paper):
    loop = assemble(shortened(paper, 0.1))
    st = prepare(loop, Interrupts())
    st.rec[:] = np.arange(st.rec.size).reshape(st.rec.shape)
    signals = collect_signals(st, Outcome(None, 30, 31, 0.0))
    assert signals["q"].shape == (31, 8)
    np.testing.assert_array_equal(signals["q"], st.rec[:31, :8])
    np.testing.assert_allclose(signals["t"], np.arange(31) * 0.001)
    assert "q_meas" not in signals
    np.testing.assert_array_equal(signals["q_leader"], signals["v"] @ st.stream.F_flat.T)
    with pytest.raises(KeyError):
        signals["nothing"]


def test_the_compiled_stages_unless_the_law_is_model_based(paper):
    sc = shortened(paper, 0.05)
    st = prepare(assemble(sc.with_run(law="algorithm2")), Interrupts())
    assert stepping.stages(st) == (kernels.stage, kernels.stage_mid)
    st = prepare(assemble(sc.with_run(law="computed_torque")), Interrupts())
    stage, stage_mid = stepping.stages(st)
    assert stage is not kernels.stage and stage_mid is not kernels.stage_mid
    _, _, RE, _, _ = st.stream.next_block(st.n_steps)
    buf = st.buf
    assert stage(kernels.START, buf.work, buf.iparams, buf.tau_aba, RE, 0, st.rec, 0) == kernels.OK
    M, h = st.loop.nominal.terms(buf.qs.copy(), buf.qds.copy())  # at the stage state
    start, p = buf.nominal[0]
    np.testing.assert_array_equal(buf.work[start : start + p * p].reshape(p, p), M[:p, :p])
    np.testing.assert_array_equal(buf.work[start + p * p : start + p * p + p], h[:p])
