"""The native block (toolkit.sim.native_block): observers and steps in compiled code."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shortened

from toolkit.interrupts import Interrupts
from toolkit.plant.native import NATIVE, dynamics_path, library
from toolkit.sim import kernels
from toolkit.sim.assemble import assemble
from toolkit.sim.drive_native import native_loop
from toolkit.sim.native_block import PLANT, NativeLoop
from toolkit.sim.stepping import prepare


@pytest.fixture
def native(monkeypatch):
    monkeypatch.setenv(library.ENV_NATIVE, "1")
    library.reset()
    if dynamics_path() != NATIVE:
        pytest.skip(f"the native path is off here ({library.path_reason()})")
    yield
    library.reset()


def _pair(paper, horizon=0.2):
    """The same run prepared twice: one for the native block, one for the Python stream."""
    sc = shortened(paper, horizon)
    a = prepare(assemble(sc), Interrupts())
    b = prepare(assemble(sc), Interrupts())
    block = native_loop(a)
    assert isinstance(block, NativeLoop)
    return sc, a, block, b


def test_observe_records_the_python_streams_estimates(paper, native):
    sc, a, block, b = _pair(paper)
    k0, B = block.observe(sc.sim.n_steps, a.rec_eta, a.rec_v)
    k0_py, B_py, _, eta, v = b.stream.next_block(sc.sim.n_steps)
    assert (k0, B) == (k0_py, B_py) == (0, 200)
    np.testing.assert_array_equal(a.rec_eta[: B + 1], eta)
    np.testing.assert_array_equal(a.rec_v[: B + 1], v)


def test_start_then_run_steps_a_whole_block(paper, native):
    sc, a, block, _ = _pair(paper)
    _, B = block.observe(sc.sim.n_steps, a.rec_eta, a.rec_v)
    code, _, which = block.start(a.rec)
    assert code == kernels.OK and which != PLANT
    np.testing.assert_array_equal(a.rec[0, :8], np.concatenate([f.q0 for f in sc.followers]))
    code, j, which = block.run(0, B, a.rec)
    assert code == kernels.OK and which != PLANT and j == B
    assert np.isfinite(a.rec[: B + 1]).all()
    assert not np.array_equal(a.rec[B, :8], a.rec[0, :8])  # the arms moved


def test_finish_block_advances_the_stream_past_the_block(paper, native):
    sc, a, block, _ = _pair(paper, horizon=1.2)
    k0, B = block.observe(sc.sim.n_steps, a.rec_eta, a.rec_v)
    block.start(a.rec)
    block.run(0, B, a.rec)
    block.finish_block()
    assert block.stream.k0 == k0 + B
    k1, B1 = block.observe(sc.sim.n_steps, a.rec_eta, a.rec_v)
    assert k1 == B and 0 < B1 <= block.stream.block
