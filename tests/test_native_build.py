"""Building the shim: the private cache, the library's name (its cache key) and the build
itself, with a stand-in compiler so that nothing is compiled here (toolkit.plant.native.build).

Tests that need Pinocchio's headers skip without them, as the build would fall back.
"""

from __future__ import annotations

import hashlib
import os
import stat
import sys
import time

import pytest

import toolkit.plant.native.build as build
from toolkit.interrupts import Interrupted, Interrupts
from toolkit.plant.native.build import NativeBuildError, cache_dir, library_path


def key_or_skip() -> str:
    """The library's name here, or a skip when the shim cannot be built at all."""
    try:
        return library_path().name
    except NativeBuildError as exc:
        pytest.skip(str(exc))


def fake_compiler(
    folder, *, exit_code: int = 0, output: bytes = b"not a real library", copy=None, then=""
) -> str:
    """A stand-in ``$CXX``: writes ``output`` (or a copy of the file ``copy``) to its ``-o``
    file (and says so in ``folder/calls``), or fails; ``then``: Python run after that."""
    path = folder / "fake-cxx"
    log = folder / "calls"
    write = (
        f"open(out, 'wb').write({output!r})"
        if copy is None
        else f"import shutil; shutil.copyfile({str(copy)!r}, out)"
    )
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
        "out = args[args.index('-o') + 1]\n"
        f"{write}\n"
        f"{then}\n"
    )
    path.chmod(0o755)
    return str(path)


def calls(folder) -> int:
    """How many builds the fake compiler in ``folder`` made."""
    log = folder / "calls"
    return len(log.read_text().splitlines()) if log.exists() else 0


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


def test_temporary_files_of_a_killed_build_are_swept_by_the_next(
    tmp_path, private_cache, monkeypatch
):
    key_or_skip()
    monkeypatch.setenv("CXX", fake_compiler(tmp_path))
    target = library_path()
    stale = [target.with_name(f"{target.stem}.4242.tmp.so"),
             target.with_name(f".{target.name}.sha256.4242.tmp")]  # fmt: skip
    for path in stale:
        path.write_bytes(b"half a library")
        os.utime(path, (1000.0, 1000.0))  # long before this build took the lock
    other = target.with_name("elteam_shim_0123456789abcdef0123.4242.tmp.so")  # another key's
    other.write_bytes(b"being built")
    build.build_library(say=lambda _line: None)
    assert not any(p.exists() for p in stale) and other.exists()
    assert list(private_cache.glob("*.tmp*")) == [other]


def test_a_group_writable_cache_folder_is_not_used(tmp_path, private_cache, monkeypatch):
    key_or_skip()
    monkeypatch.setenv("CXX", fake_compiler(tmp_path))
    target = library_path()
    target.write_bytes(b"planted")
    build.write_digest(target)
    private_cache.chmod(0o770)
    said: list[str] = []
    path, _ = build.build_library(say=said.append)
    assert path.parent != private_cache and path.read_bytes() == b"not a real library"
    assert "not using the native cache" in said[0] and "writable by its group" in said[0]
    assert str(private_cache) in said[0] and calls(tmp_path) == 1
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700


def test_a_cache_folder_of_another_user_is_not_used(tmp_path, private_cache, monkeypatch):
    key_or_skip()
    monkeypatch.setenv("CXX", fake_compiler(tmp_path))
    target = library_path()
    uid = os.geteuid()
    monkeypatch.setattr(os, "geteuid", lambda: uid + 1)  # the cache is now someone else's
    said: list[str] = []
    path, _ = build.build_library(say=said.append)
    assert path.parent != target.parent and f"belongs to uid {uid}" in said[0]


@pytest.mark.parametrize(
    "spoil",
    [
        lambda p: p.chmod(0o775),  # group-writable
        lambda p: p.chmod(0o702),  # writable by others
        lambda p: p.write_bytes(p.read_bytes()[:5]),  # truncated after the build
        lambda p: build.digest_path(p).unlink(),  # no digest (a build killed after its rename)
        lambda p: build.digest_path(p).write_text("0" * 64),  # another digest
        lambda p: build.digest_path(p).chmod(0o666),  # a digest anyone may rewrite
    ],
    ids=["group-writable", "other-writable", "truncated", "no-digest", "digest-mismatch",
         "digest-writable"],
)  # fmt: skip
def test_a_cached_library_that_fails_its_check_is_built_again(
    tmp_path, private_cache, monkeypatch, spoil
):
    key_or_skip()
    monkeypatch.setenv("CXX", fake_compiler(tmp_path))
    path, _ = build.build_library(say=lambda _line: None)
    spoil(path)
    said: list[str] = []
    assert build.build_library(say=said.append)[0] == path and calls(tmp_path) == 2
    assert "cannot be used" in said[0] and str(path) in said[0]
    assert path.read_bytes() == b"not a real library" and build.library_problem(path) == ""
    assert stat.S_IMODE(path.stat().st_mode) == 0o700


STALL = """
import os, signal, subprocess
child = subprocess.Popen(["sleep", "30"])  # the compiler's own child (cc1plus)
open(os.path.join(os.path.dirname(out), "..", "..", "..", "sleeper"), "w").write(str(child.pid))
os.kill(os.getppid(), signal.{sig})
child.wait()
"""


def gone(pid: int) -> bool:
    """``pid`` has ended (absent, or a zombie waiting for its reaper)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_during_the_build_stops_the_compiler_at_once(
    tmp_path, private_cache, monkeypatch, sig
):
    key_or_skip()
    cxx = fake_compiler(tmp_path, output=b"half a lib", then=STALL.format(sig=sig))
    monkeypatch.setenv("CXX", cxx)
    t0 = time.monotonic()
    with pytest.raises(Interrupted, match=sig):
        build.build_library(say=lambda _line: None)
    assert time.monotonic() - t0 < 10  # the compiler's child sleeps 30 s
    assert [p.suffix for p in private_cache.iterdir()] == [".lock"]  # no library, no temp
    sleeper = int((tmp_path / "sleeper").read_text())
    deadline = time.monotonic() + 5
    while not gone(sleeper) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert gone(sleeper)
    with Interrupts() as after:  # the build's handlers are gone
        pass
    assert after.requested is None


def test_a_started_build_is_the_one_build_library_waits_for(tmp_path, private_cache, monkeypatch):
    import fcntl

    key_or_skip()
    monkeypatch.setenv("CXX", fake_compiler(tmp_path))
    said: list[str] = []
    assert build.start_build(say=said.append)
    assert not build.start_build(say=said.append)  # started already
    path, seconds = build.build_library(say=said.append)
    assert path.read_bytes() == b"not a real library" and seconds > 0
    assert len(said) == 1 and "building the native forward dynamics" in said[0]
    assert calls(tmp_path) == 1 and not build.library_problem(path)
    fd = os.open(private_cache / (path.name + ".lock"), os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # released
    finally:
        os.close(fd)
    assert not build.start_build(say=said.append)  # cached now
    assert calls(tmp_path) == 1


def test_a_started_build_that_fails_says_why_and_an_abandoned_one_leaves_nothing(
    tmp_path, private_cache, monkeypatch
):
    key_or_skip()
    monkeypatch.setenv("CXX", fake_compiler(tmp_path, exit_code=3))
    assert build.start_build(say=lambda _line: None)
    with pytest.raises(NativeBuildError, match="did not compile \\(exit 3\\)"):
        build.build_library(say=lambda _line: None)
    assert [p.suffix for p in private_cache.iterdir()] == [".lock"]
    monkeypatch.setenv("CXX", fake_compiler(tmp_path, then="import time; time.sleep(30)"))
    assert build.start_build(say=lambda _line: None)
    started = build._STARTED.pop(library_path())
    t0 = time.monotonic()
    started.abandon()  # what atexit does when the process never waits for it
    started.abandon()
    assert time.monotonic() - t0 < 10
    assert [p.suffix for p in private_cache.iterdir()] == [".lock"]
