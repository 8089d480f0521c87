"""toolkit.files: atomic writes, no-follow opens, symlink refusal and the folder lock."""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import pytest

from toolkit.errors import OutputError
from toolkit.files import (
    FolderLock,
    UnsafePathError,
    atomic_file,
    check_file_target,
    ensure_folder,
    make_dir,
    open_nofollow,
    owner_only,
    private_cache,
    refuse_symlink,
    write_bytes,
    write_text,
)


def test_write_text_replaces_the_file_whole_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "sub" / "out.txt"
    write_text(path, "first")
    write_text(path, "second, longer than the first")
    assert path.read_text(encoding="utf-8") == "second, longer than the first"
    assert sorted(p.name for p in path.parent.iterdir()) == ["out.txt"]


def test_a_failed_write_keeps_the_old_file_and_removes_the_temporary(tmp_path):
    path = tmp_path / "out.bin"
    write_bytes(path, b"old")
    with pytest.raises(RuntimeError, match="disk on fire"), atomic_file(path, "wb") as fh:
        fh.write(b"half of the new cont")
        raise RuntimeError("disk on fire")
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]


def test_written_files_get_the_umask_permissions(tmp_path):
    old = os.umask(0o027)
    try:
        path = write_text(tmp_path / "p.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o640


def test_an_atomic_write_replaces_a_symlink_instead_of_writing_through_it(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    link = tmp_path / "out.txt"
    link.symlink_to(target)
    write_text(link, "new")
    assert target.read_text() == "keep me"
    assert not link.is_symlink() and link.read_text() == "new"


@pytest.mark.parametrize("mode", ["r", "a", "w", "r+"])
def test_open_nofollow_refuses_a_symlink_and_names_it(tmp_path, mode):
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    link = tmp_path / "runs.csv"
    link.symlink_to(target)
    with pytest.raises(UnsafePathError, match="symbolic link") as info:
        open_nofollow(link, mode)
    assert info.value.path == str(link) and str(link) in str(info.value)
    assert target.read_text() == "keep me"  # neither truncated nor appended to


def test_open_nofollow_refuses_a_dangling_symlink_without_creating_its_target(tmp_path):
    link = tmp_path / "runs.csv"
    link.symlink_to(tmp_path / "nowhere.txt")
    with pytest.raises(UnsafePathError):
        open_nofollow(link, "a")
    assert not (tmp_path / "nowhere.txt").exists()


def test_open_nofollow_appends_and_truncates_plain_files(tmp_path):
    path = tmp_path / "t.csv"
    with open_nofollow(path, "a") as fh:
        fh.write("a\n")
    with open_nofollow(path, "a") as fh:
        fh.write("b\n")
    assert path.read_text() == "a\nb\n"
    with open_nofollow(path, "w") as fh:
        fh.write("c\n")
    assert path.read_text() == "c\n"


def test_open_nofollow_refuses_a_folder(tmp_path):
    with pytest.raises((UnsafePathError, IsADirectoryError)):
        open_nofollow(tmp_path, "r")


def test_refuse_symlink_checks_the_kind(tmp_path):
    refuse_symlink(tmp_path / "missing")  # a missing path passes
    (tmp_path / "f").write_text("")
    refuse_symlink(tmp_path / "f", "file")
    with pytest.raises(UnsafePathError, match="not a folder"):
        refuse_symlink(tmp_path / "f", "dir")
    with pytest.raises(UnsafePathError, match="not a regular file"):
        refuse_symlink(tmp_path, "file")


def test_make_dir_refuses_a_symlinked_folder(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "out").symlink_to(real)
    with pytest.raises(UnsafePathError, match="symbolic link"):
        make_dir(tmp_path / "out")
    assert make_dir(tmp_path / "a" / "b").is_dir()


def test_ensure_folder_names_a_file_in_the_way(tmp_path):
    (tmp_path / "results").write_text("not a folder")
    with pytest.raises(OutputError, match="is a file, not a folder") as info:
        ensure_folder(tmp_path / "results")
    assert str(tmp_path / "results") in str(info.value)


def test_check_file_target_refuses_a_folder(tmp_path):
    with pytest.raises(OutputError, match="is a folder; name a file"):
        check_file_target(tmp_path)
    assert check_file_target(tmp_path / "new" / "replay.html").parent.is_dir()


def test_the_folder_lock_keeps_a_second_writer_out_and_names_the_holder(tmp_path):
    code = (
        "import sys, time\n"
        "from toolkit.files import FolderLock\n"
        f"with FolderLock({str(tmp_path)!r}, 'sweep'):\n"
        "    print('locked', flush=True)\n"
        "    sys.stdin.readline()\n"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(UnsafePathError, match=rf"another sweep \(pid {holder.pid}\)"):
            FolderLock(tmp_path, "sweep").acquire()
    finally:
        holder.communicate("\n", timeout=60)
    with FolderLock(tmp_path, "sweep") as lock:  # free again once the holder is gone
        assert lock.path.read_text().strip() == str(os.getpid())


def test_the_lock_is_released_on_exit_and_reusable(tmp_path):
    lock = FolderLock(tmp_path)
    with lock:
        pass
    lock.release()  # idempotent
    with FolderLock(tmp_path):
        pass


def test_owner_only_names_what_may_not_be_trusted(tmp_path, monkeypatch):
    mine = tmp_path / "mine"
    mine.write_text("x")
    mine.chmod(0o644)
    assert owner_only(mine) == "" and owner_only(tmp_path, "dir") == ""
    mine.chmod(0o664)
    assert "writable by its group or by others (mode 664)" in owner_only(mine)
    mine.chmod(0o646)
    assert "mode 646" in owner_only(mine)
    link = tmp_path / "link"
    link.symlink_to(mine)
    assert "symbolic link" in owner_only(link) and "not a folder" in owner_only(mine, "dir")
    assert "cannot be examined" in owner_only(tmp_path / "missing")
    uid = os.geteuid()
    monkeypatch.setattr(os, "geteuid", lambda: uid + 1)
    assert f"belongs to uid {uid}" in owner_only(tmp_path, "dir")


def test_private_cache_is_made_private_or_bypassed_with_the_reason(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    folder, reason = private_cache("things")
    assert folder == tmp_path / "elteam" / "things" and reason == ""
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    assert stat.S_IMODE((tmp_path / "elteam").stat().st_mode) == 0o700
    (tmp_path / "elteam").chmod(0o777)  # anyone could swap "things" for their own folder
    other, reason = private_cache("things")
    assert other != folder and str(tmp_path / "elteam") in reason
    assert stat.S_IMODE(other.stat().st_mode) == 0o700 and not list(other.iterdir())
    assert private_cache("things")[0] == other  # one stand-in per process


# ----------------------------------------------------------------------------- input files


def test_check_regular_file_names_what_the_path_is(tmp_path):
    from toolkit.files import InputFileError, check_regular_file, read_regular_file

    plain = tmp_path / "a.toml"
    plain.write_text("x = 1\n")
    assert check_regular_file(plain).st_size == 6
    assert read_regular_file(plain, 6) == b"x = 1\n"
    with pytest.raises(InputFileError, match="is larger than 5 bytes"):
        read_regular_file(plain, 5)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    zero = tmp_path / "zero.urdf"
    zero.symlink_to("/dev/zero")
    cases = {
        fifo: r"is not a regular file \(a FIFO \(named pipe\)\)",
        zero: r"is not a regular file \(a character device\)",
        tmp_path: r"is not a file but a folder",
    }
    if os.path.exists("/proc/self/status"):
        cases[os.path.realpath("/proc/self/status")] = r"a kernel interface under /proc"
    for path, message in cases.items():
        with pytest.raises(InputFileError, match=message):
            check_regular_file(path)
        with pytest.raises(InputFileError, match=message):
            read_regular_file(path, 100)
    with pytest.raises(FileNotFoundError):
        check_regular_file(tmp_path / "missing")


def _elteam(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(  # a timeout, not a timing: a FIFO once blocked forever
        [sys.executable, "-m", "toolkit.cli", *argv], capture_output=True, text=True, timeout=120
    )


def test_elteam_refuses_a_fifo_and_a_link_to_dev_zero_at_once(tmp_path):
    fifo = tmp_path / "arm.urdf"
    os.mkfifo(fifo)
    zero = tmp_path / "zero.toml"
    zero.symlink_to("/dev/zero")
    for argv, message in (
        (["validate", str(fifo)], "is not a regular file (a FIFO (named pipe))"),
        (["validate", str(zero)], "is not a regular file (a character device)"),
        (["run", str(zero), "--out", str(tmp_path / "o")], "is not a regular file (a character"),
        (["run", str(fifo), "--out", str(tmp_path / "o")], "is not a regular file (a FIFO"),
        (["replay", str(zero)], "is not a regular file (a character device)"),
        (["run", "--plugin", str(fifo), "--out", str(tmp_path / "o")], "is not a regular file"),
    ):
        out = _elteam(*argv)
        assert out.returncode == 2, (argv, out.stderr)
        assert message in out.stderr and out.stderr.count("\n") == 1, (argv, out.stderr)
        assert "not found" not in out.stderr and "no such" not in out.stderr


def test_numba_caches_under_xdg_cache_home_unless_numba_cache_dir_is_set(monkeypatch, tmp_path):
    from numba.core import config

    from toolkit.files import use_private_numba_cache

    monkeypatch.setattr(config, "CACHE_DIR", config.CACHE_DIR)  # restored afterwards
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "own"))
    use_private_numba_cache()
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "own")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    use_private_numba_cache()
    folder = tmp_path / "xdg" / "elteam" / "numba"
    assert os.environ["NUMBA_CACHE_DIR"] == str(folder) == config.CACHE_DIR
    assert folder.is_dir() and stat.S_IMODE(folder.stat().st_mode) == 0o700
