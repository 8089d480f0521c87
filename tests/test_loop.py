"""The closed loop on short horizons: shapes, faults, interruption, determinism."""

from __future__ import annotations

import dataclasses
import os
import signal

import numpy as np
import pytest
from conftest import ZERO_AND_FRACTIONAL_EDGES, shortened

import toolkit.sim.loop
from toolkit.errors import ScenarioError
from toolkit.records.record import SIGNALS
from toolkit.scenario import ConstraintSpec, CurveSpec, parse_scenario
from toolkit.sim import drive_python, drive_sampled
from toolkit.sim.assemble import assemble
from toolkit.sim.loop import DRIVERS, choose_driver, run_once, simulate

pytestmark = pytest.mark.fallback  # run again on the Python aba path (.ci/run)


def test_short_run_records_every_signal(paper):
    sc = shortened(paper, 0.2)
    rec = run_once(sc)
    assert rec.meta.status == "complete"
    T = 201
    assert rec.t.shape == (T,)
    assert np.isclose(rec.t[-1], 0.2)
    for name in SIGNALS:
        assert rec[name].shape[0] == T, name
        assert np.isfinite(rec[name]).all(), name
    assert rec["q"].shape == (T, 8)
    assert rec["eta"].shape == (T, 4, 3)
    np.testing.assert_allclose(rec["q"][0], np.concatenate([f.q0 for f in sc.followers]))
    # applied torque never exceeds the effort limit; commanded may
    assert np.abs(rec["tau"]).max() <= 50.0 + 1e-12
    assert np.all(np.abs(rec["tau"]) <= np.abs(rec["tau_cmd"]) + 1e-12)
    # the leader output is F v(t) of the paper: [pi/6 cos wt + pi/2, 2pi/3 cos wt]
    w = 0.1 * np.pi
    np.testing.assert_allclose(
        rec["q_leader"][:, 0], np.pi / 6 * np.cos(w * rec.t) + np.pi / 2, atol=1e-12
    )
    assert rec.meta.urdf[0].lstrip().startswith("<")


def test_record_decimation(paper):
    rec = run_once(shortened(paper, 0.2, record_every=10))
    np.testing.assert_allclose(rec.t, np.arange(21) * 0.01, atol=1e-12)


def test_same_scenario_gives_bit_identical_record(paper):
    sc = shortened(paper, 0.1).with_run(law="algorithm2")
    a, b = run_once(sc), run_once(sc)
    for name in SIGNALS:
        assert np.array_equal(a[name], b[name]), name


def test_barrier_reached_is_a_recorded_fault_not_nan(paper):
    c = ConstraintSpec("envelope", CurveSpec(0.05, 0.0, 0.0), CurveSpec(0.05, 0.0, 0.0))
    followers = tuple(dataclasses.replace(f, q0=(0.0, 0.0)) for f in paper.followers)
    sc = dataclasses.replace(shortened(paper, 2.0), constraint=c, followers=followers)
    rec = run_once(sc)
    assert rec.meta.status == "fault"
    fault = rec.meta.fault
    assert fault.kind == "barrier"
    assert fault.follower in {"f1", "f2", "f3", "f4"}
    assert fault.joint in (0, 1)
    assert 0 < fault.time < 2.0
    assert rec.t[-1] <= fault.time + 1e-12
    for name in SIGNALS:
        assert np.isfinite(rec[name]).all(), name
    # every recorded sample is strictly inside the envelope
    Z1 = rec["Z1"]
    assert np.all(-rec["ka"] < Z1) and np.all(rec["kb"] > Z1)


def test_sigint_leaves_a_valid_partial_record(paper):
    sc = shortened(paper, 5.0)

    seen = []

    def interrupt(t, q):  # called about 30 times per simulated second
        seen.append(t)
        if t >= 0.05 and len(seen) < 100:
            os.kill(os.getpid(), signal.SIGINT)

    rec = run_once(sc, callback=interrupt)
    assert rec.meta.status == "interrupted"
    assert rec.meta.interrupted_by == "SIGINT"
    # the run stops within one step of the signal
    t_signal = next(t for t in seen if t >= 0.05)
    assert t_signal <= rec.t[-1] <= t_signal + 2 * sc.sim.step
    assert np.isfinite(rec["q"]).all()
    # the handler was restored
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_fractional_and_zero_delays_run(paper):
    edges = ZERO_AND_FRACTIONAL_EDGES
    rec = run_once(dataclasses.replace(shortened(paper, 0.3), edges=edges))
    assert rec.meta.status == "complete"
    assert np.isfinite(rec["eta"]).all()


def test_delay_shorter_than_a_step_is_refused(paper):
    data = paper.to_dict()
    data["graph"]["edges"][0]["delay"] = 0.0004
    with pytest.raises(ScenarioError, match="at least one step"):
        parse_scenario(data)


def test_simulate_takes_the_assembled_loop_only(paper):
    sc = shortened(paper, 0.05)
    rec = simulate(assemble(sc))
    assert rec.meta.status == "complete" and rec.meta.scenario == sc.to_dict()
    with pytest.raises(TypeError, match="run_once"):
        simulate(sc)


def test_the_first_driver_that_supports_the_loop_runs_and_the_fallback_is_noted(paper, on_path):
    on_path("0")
    loop = assemble(shortened(paper, 0.05))
    driver, note = choose_driver(loop)
    assert driver is drive_python.DRIVER and note == "ELTEAM_NATIVE=0 chose the Python aba path"
    sampled = dataclasses.replace(
        shortened(paper, 0.05), controller=dataclasses.replace(paper.controller, rate=100.0)
    )
    driver, _ = choose_driver(assemble(sampled))
    assert driver is drive_sampled.DRIVER
    rec = simulate(loop)
    assert rec.meta.dynamics == "python-aba"
    assert rec.meta.dynamics_note == "ELTEAM_NATIVE=0 chose the Python aba path"
    assert [d.path for d in DRIVERS] == ["native", "native", "python-aba", "python-aba"]


def test_no_driver_for_the_loop_is_an_error_naming_every_refusal(paper, monkeypatch):
    loop = assemble(shortened(paper, 0.05))

    class Never:
        name, path = "never", "python-aba"

        def supports(self, loop):
            return "it never does"

    monkeypatch.setattr(toolkit.sim.loop, "DRIVERS", (Never(),))
    with pytest.raises(ValueError, match="never: it never does"):
        choose_driver(loop)
