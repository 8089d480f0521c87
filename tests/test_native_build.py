"""Building the shim: the private cache, the library's name (its cache key) and the build
itself, with a stand-in compiler so that nothing is compiled here (toolkit.plant.native.build).

Tests that need Pinocchio's headers skip without them, as the build would fall back.
"""

from __future__ import annotations

import hashlib
import os
import stat
import sys

import pytest

import toolkit.plant.native.build as build
from toolkit.plant.native.build import NativeBuildError, cache_dir, library_path


def key_or_skip() -> str:
    """The library's name here, or a skip when the shim cannot be built at all."""
    try:
        return library_path().name
    except NativeBuildError as exc:
        pytest.skip(str(exc))


def fake_compiler(folder, *, exit_code: int = 0, output: bytes = b"not a real library") -> str:
    """A stand-in ``$CXX``: writes ``output`` to its ``-o`` file (and says so), or fails."""
    path = folder / "fake-cxx"
    log = folder / "calls"
    path.write_text(
        f"#!{sys.executable}\n"
        "import sys\n"
        "args = sys.argv[1:]\n"
        "if args == ['--version']:\n"
        "    print('fake-cxx 1.0'); sys.exit(0)\n"
        f"open({str(log)!r}, 'a').write(' '.join(args) + '\\n')\n"
        f"if {exit_code}:\n"
        "    print('shim.cpp:1: error: something is wrong', file=sys.stderr)\n"
        f"    sys.exit({exit_code})\n"
        f"open(args[args.index('-o') + 1], 'wb').write({output!r})\n"
    )
    path.chmod(0o755)
    return str(path)


@pytest.fixture
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return tmp_path / "cache" / "elteam" / "native"


def test_the_cache_folder_is_private(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    folder = cache_dir()
    assert folder == tmp_path / "elteam" / "native"
    assert stat.S_IMODE(os.stat(folder).st_mode) == 0o700


def test_the_library_name_depends_on_the_source(tmp_path, monkeypatch):
    import toolkit.plant.native.build as build

    try:
        before = library_path()
    except NativeBuildError as exc:
        pytest.skip(str(exc))
    changed = tmp_path / "shim.cpp"
    changed.write_text(build.SOURCE.read_text() + "\n// another version\n")
    monkeypatch.setattr(build, "SOURCE", changed)
    after = library_path()
    assert before.parent == after.parent and before.name != after.name


def test_another_checkout_of_the_same_shim_shares_the_library(tmp_path, monkeypatch):
    import toolkit.plant.native.build as build

    try:
        before = library_path()
    except NativeBuildError as exc:
        pytest.skip(str(exc))
    copy = tmp_path / "elsewhere" / "shim.cpp"
    copy.parent.mkdir()
    copy.write_text(build.SOURCE.read_text())
    monkeypatch.setattr(build, "SOURCE", copy)
    assert library_path() == before


@pytest.mark.parametrize(
    ("name", "value"),
    [("FLAGS", (*build.FLAGS, "-O3")), ("DEFINES", build.DEFINES[1:]), ("LIBS", build.LIBS[:1])],
)
def test_the_library_name_depends_on_the_command_line(monkeypatch, name, value):
    before = key_or_skip()
    monkeypatch.setattr(build, name, value)
    assert library_path().name != before


def test_the_library_name_depends_on_the_compiler(tmp_path, monkeypatch):
    before = key_or_skip()
    monkeypatch.setenv("CXX", fake_compiler(tmp_path))
    assert library_path().name != before


def test_the_library_name_is_the_same_in_another_cache(tmp_path, monkeypatch):
    before = key_or_skip()
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    after = library_path()
    assert after.name == before and after.parent == tmp_path / "elteam" / "native"


def test_a_missing_compiler_is_named(monkeypatch):
    monkeypatch.setenv("CXX", "no-such-compiler-anywhere")
    with pytest.raises(NativeBuildError, match="'no-such-compiler-anywhere' is not on PATH"):
        build.compiler()
    with pytest.raises(NativeBuildError, match="no-such-compiler-anywhere"):
        build.build_library(say=lambda _line: None)


def test_a_prefix_without_headers_is_refused_naming_it(tmp_path):
    with pytest.raises(NativeBuildError, match="no C\\+\\+ headers") as err:
        build.command("g++", tmp_path, tmp_path / "out.so")
    assert str(tmp_path / "include") in str(err.value)


def test_a_build_is_made_once_then_found_in_the_cache(tmp_path, private_cache, monkeypatch):
    key_or_skip()
    monkeypatch.setenv("CXX", fake_compiler(tmp_path))
    said: list[str] = []
    path, _seconds = build.build_library(say=said.append)
    assert path.parent == private_cache and path.read_bytes() == b"not a real library"
    assert len(said) == 1 and "building the native forward dynamics" in said[0]
    assert stat.S_IMODE(path.stat().st_mode) == 0o700
    assert build.build_library(say=said.append) == (path, 0.0)  # cached: no second build
    assert len(said) == 1 and len((tmp_path / "calls").read_text().splitlines()) == 1
    names = [path.name, path.name + ".lock", path.name + ".sha256"]
    assert sorted(p.name for p in private_cache.iterdir()) == names
    digest = hashlib.sha256(b"not a real library").hexdigest()
    assert (private_cache / names[2]).read_text().strip() == digest
    assert stat.S_IMODE((private_cache / names[2]).stat().st_mode) == 0o600


def test_a_failed_build_says_why_and_leaves_nothing_behind(tmp_path, private_cache, monkeypatch):
    key_or_skip()
    monkeypatch.setenv("CXX", fake_compiler(tmp_path, exit_code=3))
    with pytest.raises(NativeBuildError, match="did not compile \\(exit 3\\)") as err:
        build.build_library(say=lambda _line: None)
    assert "something is wrong" in str(err.value) and "something is wrong" in err.value.log
    assert [p.suffix for p in private_cache.iterdir()] == [".lock"]  # no library, no temp
