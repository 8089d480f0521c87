"""The native path's driver (toolkit.sim.drive_native): which path a run takes, and a run."""

from __future__ import annotations

import dataclasses

import conftest
import pytest
from conftest import shortened

from toolkit.interrupts import Interrupts
from toolkit.plant.native import NATIVE, PYTHON_ABA
from toolkit.scenario import parse_scenario
from toolkit.sim import drive_native
from toolkit.sim.assemble import assemble
from toolkit.sim.drive_native import choose_path, run_native
from toolkit.sim.stepping import prepare


def native_or_skip(on_path) -> None:
    """Ask for the native path (conftest's ``on_path``), and skip unless the shim is built."""
    on_path("1")
    conftest.native_or_skip()


def _prepared(sc):
    return prepare(assemble(sc), Interrupts())


def test_the_python_path_when_native_is_off(paper, on_path):
    on_path("0")
    assert choose_path(_prepared(shortened(paper, 0.05))) == (PYTHON_ABA, None)


def test_native_runs_the_plain_loop(paper, on_path):
    native_or_skip(on_path)
    path, native = choose_path(_prepared(shortened(paper, 0.05)))
    assert path == NATIVE and native is not None


def test_sampled_packets_and_model_based_runs_take_the_python_path(
    paper, on_path, monkeypatch, capsys
):
    native_or_skip(on_path)
    sampled = dataclasses.replace(
        shortened(paper, 0.05), controller=dataclasses.replace(paper.controller, rate=100.0)
    )
    assert sampled.controller.sampled
    assert choose_path(_prepared(sampled)) == (PYTHON_ABA, None)
    data = shortened(paper, 0.05).to_dict()
    data["graph"]["loss"] = {"kind": "bernoulli", "p": 0.1}
    assert choose_path(_prepared(parse_scenario(data))) == (PYTHON_ABA, None)
    monkeypatch.setattr(drive_native, "_NOTICES", set())
    model_based = shortened(paper, 0.05).with_run(law="computed_torque")
    assert choose_path(_prepared(model_based)) == (PYTHON_ABA, None)
    assert choose_path(_prepared(model_based)) == (PYTHON_ABA, None)
    err = capsys.readouterr().err
    assert err.count("computed_torque is model-based") == 1  # said once


def test_a_native_run_reaches_its_horizon_with_callbacks_in_time(paper, on_path):
    native_or_skip(on_path)
    seen = []
    st = prepare(
        assemble(shortened(paper, 0.2)), Interrupts(), callback=lambda t, q: seen.append(t)
    )
    _, native = choose_path(st)
    out = run_native(st, native)
    assert out.fault is None and out.k_done == 200 and out.rows_done == 201
    assert seen == pytest.approx([k * 0.033 for k in range(1, 7)])
