"""The Python ``aba`` path (toolkit.sim.drive_python): stages, faults, stops."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shortened

from toolkit.interrupts import Interrupts
from toolkit.plant.native import library
from toolkit.records.meta import FaultKind
from toolkit.sim.assemble import assemble
from toolkit.sim.drive_python import run_python
from toolkit.sim.loop import run_once
from toolkit.sim.stepping import collect_signals, prepare, stages

pytestmark = pytest.mark.fallback  # run again on the Python aba path (.ci/run)


@pytest.fixture
def python_path(monkeypatch):
    monkeypatch.setenv(library.ENV_NATIVE, "0")
    library.reset()
    yield
    library.reset()


def test_a_run_reaches_its_horizon_and_equals_simulate(paper, python_path):
    sc = shortened(paper, 0.1).with_run(law="algorithm2")
    loop = assemble(sc)
    st = prepare(loop, Interrupts())
    out = run_python(st, *stages(st))
    assert out.fault is None and out.k_done == 100 and out.rows_done == 101
    got = collect_signals(st, out)
    rec = run_once(sc)
    assert rec.meta.dynamics == "python-aba"
    for name in ("q", "qd", "tau", "Z1", "eta", "v"):
        assert np.array_equal(got[name], rec[name]), name


def test_a_plant_exception_is_a_plant_fault_at_its_step(paper, monkeypatch):
    loop = assemble(shortened(paper, 0.1))
    aba, model, data, scale = loop.team.plant.forward_dynamics_call()
    calls = []

    def failing(*args):
        calls.append(1)
        if len(calls) > 4 * 10:  # the 11th step's first stage
            raise RuntimeError("no convergence")
        return aba(*args)

    monkeypatch.setattr(
        loop.team.plant, "forward_dynamics_call", lambda: (failing, model, data, scale)
    )
    st = prepare(loop, Interrupts())
    out = run_python(st, *stages(st))
    assert out.fault.kind == FaultKind.PLANT
    assert out.fault.time == pytest.approx(10 * 0.001)
    assert "RuntimeError: no convergence" in out.fault.message
    assert out.k_done == 10 and out.rows_done == 11


def test_a_stop_request_ends_the_run_within_a_step(paper):
    sc = shortened(paper, 1.0)
    stop = Interrupts()
    seen = []

    def callback(t, q):
        seen.append(t)
        stop.requested = "SIGTERM"

    st = prepare(assemble(sc), stop, callback=callback)
    out = run_python(st, *stages(st))
    assert len(seen) == 1 and out.fault is None
    assert out.k_done == round(seen[0] / sc.sim.step)
