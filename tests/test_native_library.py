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


@pytest.mark.parametrize("robots", [("follower_1",) * 3, ("ur5", "panda", "follower_2", "ur5")])
def test_two_threads_give_pinocchios_bits(robots, monkeypatch):
    native_or_skip()
    monkeypatch.setenv(library.ENV_THREADS, "2")
    team = TeamPlant([resolve_robot(r, name=f"{r}_{k}") for k, r in enumerate(robots)])
    dyn = team.native_dynamics()
    assert dyn.threads == 2 and dyn.models.threads == 2
    data = team.model.createData()
    out = np.empty(team.nv)
    for q, v, tau in random_states(team.model, 100, seed=7):
        assert dyn.models.aba(q, v, tau, out) == 0
        np.testing.assert_array_equal(out, pinocchio.aba(team.model, data, q, v, tau))


def test_a_paced_loop_asks_for_one_thread_and_each_count_is_made_once(monkeypatch):
    native_or_skip()
    monkeypatch.setenv(library.ENV_THREADS, "2")
    team = TeamPlant([resolve_robot("ur5", name=f"u{k}") for k in range(4)])
    two = team.native_dynamics()
    assert two.threads == 2 and team.native_dynamics() is two
    one = team.native_dynamics(threads=1)
    assert one.threads == 1 and one.models.threads == 1
    assert team.native_dynamics(threads=1) is one
    out, data = np.empty(team.nv), team.model.createData()
    for q, v, tau in random_states(team.model, 20, seed=3):
        assert one.models.aba(q, v, tau, out) == 0
        np.testing.assert_array_equal(out, pinocchio.aba(team.model, data, q, v, tau))


def test_callers_on_several_threads_and_a_forked_child_share_the_helper_safely(monkeypatch):
    """The helper takes one caller's half at a time (the others run on their own thread),
    and a forked child, which has no helper thread, starts its own. (One handle is
    never called from two threads at once: its models' Data are its own.)"""
    import os
    from concurrent.futures import ThreadPoolExecutor

    native_or_skip()
    monkeypatch.setenv(library.ENV_THREADS, "2")
    teams = [
        TeamPlant([resolve_robot("ur5", name=f"u{k}") for k in range(n)]) for n in (2, 3, 4, 5)
    ]
    states = [list(random_states(t.model, 200, seed=n)) for n, t in enumerate(teams)]
    want = [
        [pinocchio.aba(t.model, t.model.createData(), *x) for x in xs]
        for t, xs in zip(teams, states, strict=True)
    ]

    def run(k: int) -> bool:
        team, out = teams[k], np.empty(teams[k].nv)
        dyn = team.native_dynamics()
        ok = True
        for x, w in zip(states[k], want[k], strict=True):
            ok &= dyn.models.aba(*x, out) == 0 and np.array_equal(out, w)
        return bool(ok)

    with ThreadPoolExecutor(4) as pool:
        assert all(pool.map(run, range(4)))
    pid = os.fork()
    if pid == 0:  # the child: no pytest machinery, only the exit code
        os._exit(0 if run(2) and run(0) else 1)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


@pytest.mark.parametrize(
    ("value", "nv", "cpus", "threads"),
    [("", 23, 2, 1), ("", 24, 2, 2), ("", 512, 1, 1), ("1", 512, 4, 1), ("2", 2, 1, 2)],
)
def test_the_native_threads_follow_the_environment_the_team_and_the_cpus(
    monkeypatch, value, nv, cpus, threads
):
    monkeypatch.setenv(library.ENV_THREADS, value)
    monkeypatch.setattr(library.os, "sched_getaffinity", lambda _pid: set(range(cpus)))
    assert library.native_threads(nv) == threads


def test_an_unknown_thread_count_is_an_error_that_says_what_to_give(monkeypatch):
    monkeypatch.setenv(library.ENV_THREADS, "4")
    with pytest.raises(NativePathError, match=r"ELTEAM_THREADS='4': use 1 or 2"):
        library.native_threads(64)


def test_forcing_the_fallback_skips_the_build(on_path, monkeypatch):
    monkeypatch.setenv("CXX", "no-such-compiler-anywhere")
    on_path("0")
    assert dynamics_path() == PYTHON_ABA
    assert library.shim() is None
    rec = run_once(arm_team(2, 0.01))
    assert rec.meta.dynamics == PYTHON_ABA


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
    monkeypatch.setattr(library, "build_library", lambda say=None, **_: (bad, 0.0))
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


def test_two_threads_need_two_chunks():
    native_or_skip()
    good = pinocchio.buildSampleModelManipulator().saveToString().encode()
    with pytest.raises(NativeBuildError, match="a handle of 1 chunks cannot run on 2 threads"):
        library.shim().models([good], threads=2)
    with pytest.raises(NativeBuildError, match="cannot run on 3 threads"):
        library.shim().models([good, good], threads=3)
    assert library.shim().models([good, good], threads=2).threads == 2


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


# ------------------------------------------ what the cache holds is checked before dlopen


@pytest.fixture(scope="module")
def real_shim():
    """The shim, built once for these tests (in the user's cache, as any run would)."""
    from toolkit.plant.native.build import build_library

    try:
        return build_library(say=lambda _line: None)[0]
    except NativeBuildError as exc:
        pytest.skip(str(exc))


ELVES = {
    # a shared library that is not the shim; its constructor leaves a mark when loaded
    "not_shim": "#include <cstdio>\n#include <cstdlib>\n"
    "__attribute__((constructor)) static void mark() {\n"
    '  if (const char *p = std::getenv("ELTEAM_TEST_MARK")) std::fclose(std::fopen(p, "w"));\n}\n'
    'extern "C" int not_the_shim() { return 0; }\n',
    "old_shim": 'extern "C" int elteam_shim_version() { return 99; }\n',
}


@pytest.fixture(scope="module")
def elves(tmp_path_factory):
    """Tiny shared objects built with g++: ``not_shim.so``, ``old_shim.so``."""
    import shutil
    import subprocess

    if shutil.which("g++") is None:
        pytest.skip("no g++ to build the test libraries")
    folder = tmp_path_factory.mktemp("elves")
    for name, text in ELVES.items():
        (folder / f"{name}.cpp").write_text(text)
        argv = ["g++", "-shared", "-fPIC", "-o", f"{name}.so", f"{name}.cpp"]
        subprocess.run(argv, cwd=folder, check=True, capture_output=True)
    return folder


@pytest.fixture
def cache(tmp_path, monkeypatch, on_path, real_shim):
    """A fresh cache, and a stand-in compiler whose "build" is a copy of ``real_shim``;
    ``(cache folder, library path, folder of the compiler's call log)``."""
    from test_native_build import fake_compiler

    from toolkit.plant.native.build import library_path

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setenv("ELTEAM_TEST_MARK", str(tmp_path / "mark"))
    monkeypatch.setenv("CXX", fake_compiler(tmp_path, copy=real_shim))
    on_path("auto")
    target = library_path()
    return target.parent, target, tmp_path


def plant(target, source) -> None:
    """Put ``source`` in the cache as ``target``, with a valid digest."""
    import shutil

    from toolkit.plant.native.build import write_digest

    shutil.copyfile(source, target)
    target.chmod(0o700)
    write_digest(target)


def built(folder) -> int:
    from test_native_build import calls

    return calls(folder)


@pytest.mark.parametrize("spoil", ["truncated", "digest-mismatch", "group-writable"])
def test_a_spoiled_cached_shim_is_rebuilt_not_loaded(cache, real_shim, capsys, spoil):
    import os

    _, target, log = cache
    plant(target, real_shim)
    if spoil == "truncated":  # before: Bus error on every run, never rebuilt
        target.write_bytes(real_shim.read_bytes()[:4096])
    elif spoil == "digest-mismatch":
        with open(target, "ab") as f:
            f.write(b"\0")
    else:
        os.chmod(target, 0o770)
    assert dynamics_path() == NATIVE and library.shim().path == target
    assert built(log) == 1 and target.read_bytes() == real_shim.read_bytes()
    assert "the cached shim cannot be used" in capsys.readouterr().err


def test_a_library_planted_in_a_group_writable_cache_is_never_loaded(cache, elves, capsys):
    folder, target, log = cache
    plant(target, elves / "not_shim.so")
    folder.chmod(0o775)
    assert dynamics_path() == NATIVE and library.shim().path.parent != folder
    assert not (log / "mark").exists()  # the planted library's constructor never ran
    err = capsys.readouterr().err
    assert "not using the native cache" in err and "writable by its group" in err


@pytest.mark.parametrize(
    ("planted", "why"),
    [("not_shim.so", "is not the elteam shim"), ("old_shim.so", "another version of the shim")],
)
def test_a_wrong_library_in_the_cache_is_rebuilt_once(cache, elves, capsys, planted, why):
    _, target, log = cache
    plant(target, elves / planted)  # the user's own file, so it is loaded: not the shim
    assert dynamics_path() == NATIVE and library.path_reason() == ""
    assert built(log) == 1 and library.shim().path == target
    err = capsys.readouterr().err
    assert why in err and "building it again" in err and "unavailable" not in err


@pytest.mark.parametrize("planted", ["not_shim.so", "old_shim.so"])
def test_a_build_that_is_not_the_shim_falls_back_with_one_notice(
    cache, elves, monkeypatch, capsys, planted
):
    from test_native_build import fake_compiler

    log = cache[2]
    monkeypatch.setenv("CXX", fake_compiler(log, copy=elves / planted))
    library.reset()
    assert dynamics_path() == PYTHON_ABA and library.shim() is None
    assert built(log) == 2  # the build, and one more after the load failed
    err = capsys.readouterr().err
    assert err.count("native forward dynamics unavailable") == 1 and "Error" not in err


def test_a_build_that_is_not_the_shim_is_an_error_when_native_is_required(
    cache, elves, monkeypatch, on_path
):
    from test_native_build import fake_compiler

    log = cache[2]
    monkeypatch.setenv("CXX", fake_compiler(log, copy=elves / "not_shim.so"))
    on_path("1")
    with pytest.raises(NativePathError, match="is not the elteam shim"):
        dynamics_path()


def test_a_build_is_pending_only_while_undecided_with_native_on_and_no_cached_shim(
    monkeypatch, tmp_path
):
    import shutil

    monkeypatch.setattr(library, "_STATE", None)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # an empty cache
    monkeypatch.setenv(library.ENV_NATIVE, "0")
    assert not library.build_pending()
    monkeypatch.delenv(library.ENV_NATIVE)
    if shutil.which("g++") is None:
        pytest.skip("no compiler: nothing to build")
    assert library.build_pending()
    monkeypatch.setattr(library, "library_problem", lambda _path: "")  # a cached shim
    assert not library.build_pending()


@pytest.mark.parametrize(
    "value, mode", [("", "auto"), ("0", "off"), ("off", "off"), ("1", "on"), ("yes", "on"),
                    ("maybe", "auto")],
)  # fmt: skip
def test_native_mode_reads_the_environment(monkeypatch, value, mode):
    from toolkit.plant.native import native_mode

    monkeypatch.setenv("ELTEAM_NATIVE", value)
    assert native_mode() == mode
