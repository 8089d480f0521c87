"""Safe file writes: atomic replacement, no-follow opens and folder locks.

Every output of the toolkit (results files, figures, replays, tables, reports)
is written to a temporary ``.<name>.*.tmp`` file in the target folder, flushed
to disk, given the usual permissions (``0666`` less the umask) and renamed into
place: it is either complete or absent, never torn. The rename replaces a
symbolic link at the target rather than writing through it.

Files appended to in place (a sweep's ``runs.csv``) are opened with
:func:`open_nofollow`, folders an output goes into are made with
:func:`make_dir`, which refuse symbolic links, and :class:`FolderLock` keeps two
writers out of one folder.

What is loaded back from a cache (the native shim, plug-in kernels) lives in a
:func:`private_cache` folder, and is trusted only if :func:`owner_only` says so.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from toolkit.errors import OutputError, ToolkitError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file that replaces ``path`` when the block ends without error.

    Args:
        path: Final file path; its folder is created if missing.
        mode: ``"wb"`` or ``"w"`` (UTF-8 text).

    Yields:
        The open temporary file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if "b" not in mode else {})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_file(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_file(path, "w") as fh:
        fh.write(text)
    return Path(path)


# ----------------------------------------------------------------------------- shared folders


class UnsafePathError(ToolkitError, ValueError):
    """An output path is a symbolic link, or not what it must be (a file, a folder).

    Attributes:
        path: The offending path.
    """

    def __init__(self, path: str | os.PathLike[str], message: str) -> None:
        self.path = str(path)
        super().__init__(f"{path}: {message}")


def refuse_symlink(path: str | os.PathLike[str], kind: str | None = None) -> None:
    """Refuse ``path`` if it is a symbolic link (or, if ``kind`` is given, not a ``"file"``
    or ``"dir"``). A missing path passes.

    Raises:
        UnsafePathError: naming the path.
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if stat.S_ISLNK(st.st_mode):
        raise UnsafePathError(
            path, "is a symbolic link; an output folder's entries must be plain files and folders"
        )
    if kind == "file" and not stat.S_ISREG(st.st_mode):
        raise UnsafePathError(path, "is not a regular file")
    if kind == "dir" and not stat.S_ISDIR(st.st_mode):
        raise UnsafePathError(path, "is not a folder")


def make_dir(path: str | os.PathLike[str]) -> Path:
    """Create the folder ``path`` (and its parents) unless it exists; refuse a symlink.

    Raises:
        UnsafePathError: ``path`` is a symbolic link or not a folder.
    """
    path = Path(path)
    refuse_symlink(path, "dir")
    path.mkdir(parents=True, exist_ok=True)
    refuse_symlink(path, "dir")
    return path


def open_nofollow(path: str | os.PathLike[str], mode: str = "r") -> IO:
    """Open a regular file without following a symbolic link, as text (UTF-8, ``newline=""``).

    ``mode`` is ``"r"`` (read), ``"a"`` (append, created if missing), ``"w"``
    (truncate or create) or ``"r+"``/``"rb+"``. The link check is made by the
    kernel (``O_NOFOLLOW``) when the file is opened, and the file type on the
    open descriptor, so nothing is truncated or created through a link.

    Raises:
        UnsafePathError: ``path`` is a symbolic link (dangling or not) or not a regular file.
    """
    flags = {
        "r": os.O_RDONLY,
        "rb": os.O_RDONLY,
        "a": os.O_WRONLY | os.O_APPEND | os.O_CREAT,
        "w": os.O_WRONLY | os.O_CREAT,
        "r+": os.O_RDWR,
        "rb+": os.O_RDWR,
    }[mode]
    flags |= getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as exc:
        if exc.errno == errno.ELOOP or os.path.islink(path):
            raise UnsafePathError(path, "is a symbolic link; refusing to open it") from exc
        raise
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise UnsafePathError(path, "is not a regular file")
        if mode == "w":
            os.ftruncate(fd, 0)
    except BaseException:
        os.close(fd)
        raise
    text = "b" not in mode
    py_mode = {"r": "r", "rb": "rb", "a": "a", "w": "w", "r+": "r+", "rb+": "rb+"}[mode]
    if text:
        return os.fdopen(fd, py_mode, encoding="utf-8", newline="")
    return os.fdopen(fd, py_mode)


class FolderLock:
    """An exclusive lock on a folder (``flock`` on ``<folder>/.lock``), held by one writer.

    Args:
        folder: The folder to lock (it must exist).
        what: What holds the lock, for the error message (e.g. ``"sweep"``).

    Raises:
        UnsafePathError: another process holds the lock (its pid is named when known),
            or ``.lock`` is a symbolic link.
    """

    NAME = ".lock"

    def __init__(self, folder: str | os.PathLike[str], what: str = "process") -> None:
        self.path = Path(folder) / self.NAME
        self.what = what
        self._fh: IO | None = None

    def acquire(self) -> FolderLock:
        """Take the lock without waiting."""
        import fcntl

        fh = open_nofollow(self.path, "a")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            fh.close()
            try:
                holder = self.path.read_text("utf-8").strip() or "unknown"
            except OSError:
                holder = "unknown"
            raise UnsafePathError(
                self.path.parent,
                f"another {self.what} (pid {holder}) is writing into this folder; wait for "
                "it to finish or use another folder",
            ) from exc
        os.ftruncate(fh.fileno(), 0)
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        self._fh = fh
        return self

    def release(self) -> None:
        """Release the lock (idempotent)."""
        if self._fh is not None:
            self._fh.close()  # closing the descriptor releases the flock
            self._fh = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def ensure_folder(path: str | os.PathLike[str]) -> Path:
    """Create the output folder ``path`` (and its parents) if missing; return it.

    Like :func:`make_dir`, it refuses a symbolic link.

    Raises:
        OutputError: if ``path`` names an existing file, or the folder cannot be
            created (a parent is a file, no permission, read-only file system).
        UnsafePathError: if ``path`` is a symbolic link.
    """
    path = Path(path)
    if path.exists() and not path.is_dir() and not path.is_symlink():
        raise OutputError(path, "is a file, not a folder; name a folder for the outputs")
    try:
        return make_dir(path)
    except OSError as exc:
        raise OutputError(path, f"cannot create this folder ({exc.strerror or exc})") from exc


def check_file_target(path: str | os.PathLike[str]) -> Path:
    """Refuse an output file path that names a folder, or lies in a folder that cannot be made.

    Raises:
        OutputError: naming the path and what to do instead.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(path, "is a folder; name a file to write, e.g. replay.html inside it")
    ensure_folder(path.parent)
    return path


def owner_only(path: str | os.PathLike[str], kind: str = "file") -> str:
    """Why ``path`` may not be trusted as the effective user's own ("" when it may).

    Trusted: a ``kind`` (``"file"`` or ``"dir"``) that is no symbolic link, is owned
    by the effective user and is writable by neither its group nor others, so that
    nobody else can have put it there or changed it (what is loaded from a cache).

    Returns:
        One line naming the path and what is wrong with it, or ``""``.
    """
    try:
        st = os.lstat(path)
    except OSError as exc:
        return f"{path} cannot be examined ({exc.strerror or exc})"
    mode = stat.S_IMODE(st.st_mode)
    if stat.S_ISLNK(st.st_mode):
        return f"{path} is a symbolic link"
    if not (stat.S_ISDIR if kind == "dir" else stat.S_ISREG)(st.st_mode):
        return f"{path} is not a {'folder' if kind == 'dir' else 'regular file'}"
    if st.st_uid != os.geteuid():
        return f"{path} belongs to uid {st.st_uid}, not to this user (uid {os.geteuid()})"
    if mode & 0o022:
        return f"{path} is writable by its group or by others (mode {mode:o})"
    return ""


_PRIVATE_TEMP: dict[str, Path] = {}


def private_cache(name: str) -> tuple[Path, str]:
    """The per-user cache folder ``$XDG_CACHE_HOME/elteam/<name>`` (default root
    ``~/.cache``), made with mode 0700 and checked with :func:`owner_only`.

    When ``elteam`` or ``<name>`` there fails the check (another user's, writable by
    group or others, a symbolic link) or cannot be made, nothing in it is used: a fresh
    private temporary folder stands in for this process (removed at exit).

    Returns:
        ``(folder, reason)``: the cache folder and ``""``, or the stand-in and why the
        cache was bypassed (one line naming the offending folder).
    """
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    top, folder = root / "elteam", root / "elteam" / name
    reason = ""
    try:
        root.mkdir(parents=True, exist_ok=True)
        for path in (top, folder):
            with contextlib.suppress(FileExistsError):
                path.mkdir(mode=0o700)
            reason = owner_only(path, "dir")
            if reason:
                break
    except OSError as exc:
        reason = f"{folder} cannot be made ({exc.strerror or exc})"
    if not reason:
        with contextlib.suppress(OSError):
            folder.chmod(0o700)
        return folder, ""
    if name not in _PRIVATE_TEMP:
        import atexit
        import shutil

        temp = Path(tempfile.mkdtemp(prefix=f"elteam-{name}-"))
        atexit.register(shutil.rmtree, temp, ignore_errors=True)
        _PRIVATE_TEMP[name] = temp
    return _PRIVATE_TEMP[name], reason


def use_private_numba_cache() -> None:
    """Point numba's on-disk cache at ``$XDG_CACHE_HOME/elteam/numba`` unless
    ``NUMBA_CACHE_DIR`` names a folder already.

    Without it numba writes its cache next to each source file, in the package's
    ``__pycache__`` folders, so every cache the toolkit keeps would not be under
    ``XDG_CACHE_HOME``. The folder is :func:`private_cache`'s (the compiled code in it is
    loaded and run, so it must be the user's own). Set in the environment, so that
    helper and worker processes use the same cache; called when :mod:`toolkit` is
    imported, before any kernel is decorated (numba fixes a kernel's cache folder then).
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    folder, _ = private_cache("numba")
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba imported first: its configuration is read already
        config.CACHE_DIR = str(folder)


# ----------------------------------------------------------------------------- input files

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
)

KERNEL_FOLDERS = ("/proc", "/sys")
"""Folders of kernel interfaces: their "regular" files may block when read (``/proc/kmsg``)."""


class InputFileError(ToolkitError, ValueError):
    """An input file (URDF, scenario, sweep spec, record, plug-in, mesh) cannot be read as one.

    Attributes:
        path: The path as given.
        problem: What is wrong with it (e.g. ``"is not a regular file (a FIFO (named pipe))"``).
    """

    def __init__(self, path: str | os.PathLike[str], problem: str) -> None:
        self.path, self.problem = str(path), problem
        super().__init__(f"{path}: {problem}")


def file_kind(mode: int) -> str:
    """What a file of mode ``mode`` is: ``"a folder"``, ``"a character device"``, ..."""
    for test, kind in _KINDS:
        if test(mode):
            return kind
    return "a regular file" if stat.S_ISREG(mode) else "a special file"


def check_regular_file(path: str | os.PathLike[str]) -> os.stat_result:
    """The ``os.stat`` of an input file that is a regular file once symbolic links are
    resolved, checked before it is opened: a FIFO, a device (a link to ``/dev/zero``),
    a socket, a folder or a kernel interface under ``/proc`` or ``/sys`` is refused.

    Raises:
        FileNotFoundError: ``path`` does not exist (a dangling link included); the
            caller says what was missing.
        InputFileError: ``path`` is no regular file, naming what it is.
    """
    st = os.stat(path)
    if stat.S_ISDIR(st.st_mode):
        raise InputFileError(path, "is not a file but a folder")
    if not stat.S_ISREG(st.st_mode):
        raise InputFileError(path, f"is not a regular file ({file_kind(st.st_mode)})")
    real = os.path.realpath(path)
    for top in KERNEL_FOLDERS:
        if real == top or real.startswith(top + os.sep):
            raise InputFileError(path, f"is not a regular file (a kernel interface under {top})")
    return st


def read_regular_file(path: str | os.PathLike[str], cap: int) -> bytes:
    """The bytes of an input file checked by :func:`check_regular_file`, at most ``cap``.

    The file is opened without blocking (a path swapped for a FIFO after the check
    does not hang) and checked again on the open descriptor; no more than ``cap``
    bytes are read even if it grows meanwhile.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        InputFileError: not a regular file, or larger than ``cap`` bytes.
        OSError: it cannot be read (permissions).
    """
    check_regular_file(path)
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputFileError(path, f"is not a regular file ({file_kind(st.st_mode)})")
        data = fh.read(cap + 1)
    if len(data) > cap:
        raise InputFileError(path, f"is larger than {cap} bytes")
    return data
