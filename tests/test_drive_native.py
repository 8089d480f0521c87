"""The native path's driver (toolkit.sim.drive_native): which runs it takes, and a run."""

from __future__ import annotations

import dataclasses

import conftest
import pytest
from conftest import shortened

from toolkit.interrupts import Interrupts
from toolkit.scenario import parse_scenario
from toolkit.sim.assemble import assemble
from toolkit.sim.drive_native import DRIVER, native_loop, run_native
from toolkit.sim.stepping import prepare

pytestmark = pytest.mark.fallback  # run again on the Python aba path (.ci/run)


def native_or_skip(on_path) -> None:
    """Ask for the native path (conftest's ``on_path``), and skip unless the shim is built."""
    on_path("1")
    conftest.native_or_skip()


def test_the_python_path_when_native_is_off(paper, on_path):
    on_path("0")
    assert DRIVER.supports(assemble(shortened(paper, 0.05))) == (
        "ELTEAM_NATIVE=0 chose the Python aba path"
    )


def test_native_runs_the_plain_loop(paper, on_path):
    native_or_skip(on_path)
    assert DRIVER.supports(assemble(shortened(paper, 0.05))) is None


def test_sampled_and_packet_runs_take_the_other_drivers(paper, on_path, capsys):
    native_or_skip(on_path)
    sampled = dataclasses.replace(
        shortened(paper, 0.05), controller=dataclasses.replace(paper.controller, rate=100.0)
    )
    assert sampled.controller.sampled
    assert "sampled-data" in DRIVER.supports(assemble(sampled))
    data = shortened(paper, 0.05).to_dict()
    data["graph"]["loss"] = {"kind": "bernoulli", "p": 0.1}
    assert "packets" in DRIVER.supports(assemble(parse_scenario(data)))
    model_based = shortened(paper, 0.05).with_run(law="computed_torque")
    assert DRIVER.supports(assemble(model_based)) is None  # its nominal terms are compiled too
    assert capsys.readouterr().err == ""  # the simulator never prints


def test_a_native_run_reaches_its_horizon_with_callbacks_in_time(paper, on_path):
    native_or_skip(on_path)
    seen = []
    st = prepare(
        assemble(shortened(paper, 0.2)), Interrupts(), callback=lambda t, q: seen.append(t)
    )
    out = run_native(st, native_loop(st))
    assert out.fault is None and out.k_done == 200 and out.rows_done == 201
    assert seen == pytest.approx([k * 0.033 for k in range(1, 7)])


def test_a_shim_that_cannot_be_built_is_the_note_or_with_native_required_an_error(
    paper, on_path, monkeypatch, tmp_path
):
    import toolkit.plant.native.library as library
    from toolkit.plant.native import NativePathError

    bad = tmp_path / "elteam_shim_bad.so"
    bad.write_text("not an ELF file")
    monkeypatch.setattr(library, "build_library", lambda say=None, stale=None: (bad, 0.0))
    loop = assemble(shortened(paper, 0.05))
    on_path("auto")
    note = DRIVER.supports(loop)
    assert note.startswith("the native shim could not be built: ") and str(bad) in note
    on_path("1")
    with pytest.raises(NativePathError, match="ELTEAM_NATIVE=1"):
        DRIVER.supports(loop)


def test_compile_ahead_needs_no_shim_and_leaves_the_run_its_kernels(paper, on_path):
    """The kernels compile for a stand-in of the shim's handle; the run that follows (with
    the real shim) finds them compiled for its own argument types."""
    from toolkit.sim.drive_native import compile_ahead
    from toolkit.sim.native_block import run_steps

    sc = shortened(paper, 0.05)
    assert compile_ahead(assemble(sc))
    compiled = dict(run_steps.overloads)
    sampled = dataclasses.replace(sc, controller=dataclasses.replace(paper.controller, rate=100.0))
    assert not compile_ahead(assemble(sampled))  # the Python path's: nothing to compile
    native_or_skip(on_path)
    out = run_native(st := prepare(assemble(sc), Interrupts()), native_loop(st))
    assert out.fault is None and out.k_done == 50
    assert dict(run_steps.overloads) == compiled  # nothing compiled anew
