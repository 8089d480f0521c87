"""Loading the shim and choosing the path: the shim's ``aba`` equal to Pinocchio's, the
fallback and its notice, a library that cannot be loaded (toolkit.plant.native.library).

Tests that need the shim skip on the Python path (``ELTEAM_NATIVE=0``, or no compiler).
"""

from __future__ import annotations

import numpy as np
import pinocchio
import pytest
from conftest import native_or_skip

import toolkit.plant.native.library as library
from toolkit.bench import arm_team
from toolkit.plant import TeamPlant, resolve_robot
from toolkit.plant.native import (
    NATIVE,
    PYTHON_ABA,
    NativeBuildError,
    NativePathError,
    dynamics_path,
)
from toolkit.sim.loop import run_once


def random_states(model, count: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = pinocchio.randomConfiguration(model)
        yield q, rng.normal(size=model.nv) * 2.0, rng.normal(size=model.nv) * 20.0


@pytest.mark.parametrize(
    "robots",
    [
        ("follower_1", "follower_2", "follower_3", "follower_4"),
        ("ur5",),
        ("panda",),
        ("ur5", "panda", "follower_2"),
    ],
)
def test_shim_aba_equals_pinocchio_aba_bit_for_bit(robots):
    native_or_skip()
    team = TeamPlant([resolve_robot(r, name=f"{r}_{k}") for k, r in enumerate(robots)])
    dyn = team.native_dynamics()
    assert dyn is not None and dyn.models.nv == team.nv
    data = team.model.createData()
    out = np.empty(team.nv)
    for q, v, tau in random_states(team.model, 100, seed=len(robots)):
        want = pinocchio.aba(team.model, data, q, v, tau)
        assert dyn.models.aba(q, v, tau, out) == 0
        np.testing.assert_array_equal(out, want)


def test_forcing_the_fallback_skips_the_build(on_path, monkeypatch):
    monkeypatch.setenv("CXX", "no-such-compiler-anywhere")
    on_path("0")
    assert dynamics_path() == PYTHON_ABA
    assert library.shim() is None
    rec = run_once(arm_team(2, 0.01))
    assert rec.meta["dynamics"] == PYTHON_ABA


def test_no_compiler_falls_back_with_one_notice(on_path, monkeypatch, capsys):
    monkeypatch.setenv("CXX", "no-such-compiler-anywhere")
    on_path("auto")
    assert dynamics_path() == PYTHON_ABA
    assert dynamics_path() == PYTHON_ABA
    err = capsys.readouterr().err
    assert err.count("native forward dynamics unavailable") == 1
    assert "no-such-compiler-anywhere" in err and "ELTEAM_NATIVE=0" in err


def test_requiring_the_native_path_without_a_compiler_is_an_error(on_path, monkeypatch):
    monkeypatch.setenv("CXX", "no-such-compiler-anywhere")
    on_path("1")
    with pytest.raises(NativePathError, match="no-such-compiler-anywhere"):
        dynamics_path()


@pytest.fixture
def unloadable(tmp_path, monkeypatch):
    """The build "succeeds" with a file that is no shared library."""
    bad = tmp_path / "elteam_shim_bad.so"
    bad.write_text("not an ELF file")
    monkeypatch.setattr(library, "build_library", lambda say=None: (bad, 0.0))
    return bad


def test_a_library_that_cannot_be_loaded_falls_back_with_a_notice(on_path, unloadable, capsys):
    on_path("auto")
    assert dynamics_path() == PYTHON_ABA and library.shim() is None
    err = capsys.readouterr().err
    assert err.count("native forward dynamics unavailable") == 1 and str(unloadable) in err
    assert str(unloadable) in library.path_reason()


def test_a_library_that_cannot_be_loaded_is_an_error_when_native_is_required(on_path, unloadable):
    on_path("1")
    with pytest.raises(NativePathError, match="ELTEAM_NATIVE=1") as err:
        dynamics_path()
    assert str(unloadable) in str(err.value)


@pytest.mark.parametrize("mode", ["0", "off", "No", "false"])
def test_every_spelling_of_off_chooses_the_python_path_and_says_why(on_path, mode):
    on_path(mode)
    assert dynamics_path() == PYTHON_ABA
    assert library.path_reason() == f"ELTEAM_NATIVE={mode.lower()}"


def test_the_path_is_decided_once_per_process(on_path, monkeypatch):
    on_path("0")
    assert dynamics_path() == PYTHON_ABA
    monkeypatch.setenv(library.ENV_NATIVE, "1")  # not looked at again until reset()
    assert dynamics_path() == PYTHON_ABA


def test_a_model_text_the_shim_cannot_read_is_refused_naming_its_chunk():
    native_or_skip()
    good = pinocchio.buildSampleModelManipulator().saveToString().encode()
    with pytest.raises(NativeBuildError, match="model chunk 1"):
        library.shim().models([good, b"22 serialization::archive garbage"])


def test_a_handle_counts_its_joints_and_closes_once():
    native_or_skip()
    model = pinocchio.buildSampleModelManipulator()
    handle = library.shim().models([model.saveToString().encode()] * 2)
    assert handle.nv == 2 * model.nv and handle.address != 0
    handle.close()
    assert handle.address == 0
    handle.close()  # idempotent


def test_the_shim_is_loaded_on_the_native_path():
    native_or_skip()
    shim = library.shim()
    assert dynamics_path() == NATIVE and library.path_reason() == ""
    assert shim.path.is_file() and shim.aba_address != 0
    assert shim.build_seconds >= 0 and shim.load_seconds >= 0
