"""Build the C++ shim (``shim.cpp``) into a per-user cache, once per source and Pinocchio.

The ``pin`` wheel ships Pinocchio's headers and libraries under ``cmeel.prefix`` in
site-packages, and ``cmeel-eigen`` adds Eigen's headers there. The shim is compiled
with g++ (or ``$CXX``) against them, on first use:

* into ``$XDG_CACHE_HOME/elteam/native`` (default ``~/.cache/elteam/native``), a folder
  made private (mode 0700); one that is not the user's own, or is writable by group
  or others, is not used (the shim is built into a private temporary folder);
* named by a hash of the shim's source, the ``pin`` version, the compiler's version
  and the command line, so a new Pinocchio or a changed shim builds anew;
* under a file lock, so parallel sweep workers build it once: the others wait for
  the lock and load the finished library;
* checked before it is loaded: the library and its ``<name>.sha256`` sidecar (written
  after the library is renamed into place) must be the user's own and writable by
  nobody else, and the library's sha256 the sidecar's; one that fails is built again;
* through a temporary file removed whatever happens (a killed build's is swept by the
  next one); Ctrl-C or SIGTERM stops the compiler at once (:func:`compile_interruptibly`).

The build takes about a minute on two cores; :func:`build_library` says so once
before it starts.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from toolkit.errors import ToolkitError
from toolkit.files import owner_only, private_cache
from toolkit.interrupts import Interrupts

SOURCE = Path(__file__).with_name("shim.cpp")
"""The shim's C++ source."""

DEFINES = (
    "BOOST_MPL_LIMIT_LIST_SIZE=30",
    "BOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "BOOST_FUSION_INVOKE_MAX_ARITY=12",
    "PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",
)
"""Preprocessor definitions Pinocchio's own build uses (its CMake config exports them)."""

FLAGS = ("-O2", "-std=c++17", "-fPIC", "-shared", "-pthread", "-w")
"""Compiler flags (``-w``: Pinocchio's headers warn about their own deprecations;
``-pthread``: a split handle's helper thread)."""

LIBS = ("-lpinocchio_default", "-lboost_serialization")
"""Libraries: Pinocchio's explicit instantiations (``aba`` among them) and Boost's archives."""

ENV_CACHE = "XDG_CACHE_HOME"
"""Environment variable of the user's cache root (default ``~/.cache``)."""

BUILD_TIMEOUT = 900.0
"""Longest a build may take [s] before it is abandoned."""


class NativeBuildError(ToolkitError):
    """The shim could not be built or loaded.

    Attributes:
        reason: One line saying what is missing or what failed.
        log: The compiler's output (its end), if it ran.
    """

    def __init__(self, reason: str, log: str = "") -> None:
        self.reason = reason
        self.log = log
        super().__init__(reason)


def cmeel_prefix() -> Path:
    """The ``cmeel.prefix`` folder of the installed ``pin`` wheel.

    Raises:
        NativeBuildError: if Pinocchio is not installed from its wheel.
    """
    spec = importlib.util.find_spec("pinocchio")
    if spec is None or spec.origin is None:
        raise NativeBuildError("Pinocchio is not installed (pip install pin)")
    for parent in Path(spec.origin).resolve().parents:
        if parent.name == "cmeel.prefix":
            return parent
    raise NativeBuildError(
        f"Pinocchio at {spec.origin} is not the pin wheel's (no cmeel.prefix above it); "
        "install it with pip install pin"
    )


def compiler() -> str:
    """The C++ compiler: ``$CXX`` or ``g++``.

    Raises:
        NativeBuildError: if it is not on ``PATH``.
    """
    name = os.environ.get("CXX") or "g++"
    path = shutil.which(name)
    if path is None:
        raise NativeBuildError(f"no C++ compiler ({name!r} is not on PATH; install g++)")
    return path


def command(cxx: str, prefix: Path, out: Path, source: Path | None = None) -> list[str]:
    """The compile-and-link command line for ``source`` (default the shim) into ``out``.

    Raises:
        NativeBuildError: if Pinocchio's or Eigen's headers are missing.
    """
    include = prefix / "include"
    eigen = include / "eigen3"
    if not (include / "pinocchio" / "multibody.hpp").is_file():
        raise NativeBuildError(f"the pin wheel has no C++ headers under {include}")
    if not (eigen / "Eigen" / "Core").is_file():
        raise NativeBuildError(f"Eigen's headers are missing ({eigen}); pip install cmeel-eigen")
    lib = prefix / "lib"
    return [
        cxx,
        *FLAGS,
        f"-I{include}",
        f"-I{eigen}",
        *(f"-D{d}" for d in DEFINES),
        str(SOURCE if source is None else source),
        "-o",
        str(out),
        f"-L{lib}",
        *LIBS,
        f"-Wl,-rpath,{lib}",
    ]


def cache_dir() -> Path:
    """The private folder built shims are kept in (``private_cache("native")``: mode
    0700, the user's own; a private temporary folder when the cache fails that check)."""
    return private_cache("native")[0]


def digest_path(library: Path) -> Path:
    """The sidecar holding the library's sha256 (``<name>.sha256``)."""
    return library.with_name(library.name + ".sha256")


def _sha256(path: Path) -> str:
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    with os.fdopen(fd, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def write_digest(library: Path) -> Path:
    """Write the sidecar of ``library`` (its sha256, mode 0600), atomically; its path."""
    sidecar = digest_path(library)
    tmp = library.with_name(f".{sidecar.name}.{os.getpid()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(_sha256(library) + "\n")
        os.replace(tmp, sidecar)
    finally:
        tmp.unlink(missing_ok=True)
    return sidecar


def library_problem(library: Path) -> str:
    """Why the cached ``library`` may not be loaded ("" when it may).

    It must exist, it and its sidecar must be the user's own and writable by nobody
    else (:func:`~toolkit.files.owner_only`), and its sha256 must be the sidecar's:
    a library truncated or changed after it was built fails.
    """
    if not os.path.lexists(library):
        return "is not built yet"
    for path in (library, digest_path(library)):
        problem = owner_only(path)
        if problem:
            return problem
    try:
        recorded = digest_path(library).read_text(encoding="ascii").strip()
        actual = _sha256(library)
    except (OSError, UnicodeDecodeError) as exc:
        return f"{library} cannot be checked ({exc})"
    if recorded != actual:
        return f"{library} is not the library that was built (its sha256 differs)"
    return ""


def _compiler_version(cxx: str) -> str:
    try:
        out = subprocess.run(
            [cxx, "--version"], capture_output=True, text=True, timeout=30, check=False
        )
        return out.stdout.splitlines()[0] if out.stdout else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def library_key(cxx: str, prefix: Path) -> str:
    """Hash naming the built library: source text, pin version, compiler, command line
    (with the source's folder left out: another checkout of the same shim shares it)."""
    h = hashlib.sha256()
    h.update(SOURCE.read_bytes())
    with contextlib.suppress(importlib.metadata.PackageNotFoundError):
        h.update(importlib.metadata.version("pin").encode())
    h.update(_compiler_version(cxx).encode())
    h.update(" ".join(command(cxx, prefix, Path("shim.so"), Path("shim.cpp"))).encode())
    h.update(sys.implementation.cache_tag.encode())
    return h.hexdigest()[:20]


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``path`` (created 0600) for the block."""
    import fcntl

    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def library_path() -> Path:
    """Where the shim for this source, Pinocchio and compiler is (or will be) cached.

    Raises:
        NativeBuildError: for a missing compiler, Pinocchio wheel or Eigen headers.
    """
    cxx = compiler()
    prefix = cmeel_prefix()
    return cache_dir() / f"elteam_shim_{library_key(cxx, prefix)}.so"


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def build_library(
    say: Callable[[str], None] | None = None, *, stale: str = ""
) -> tuple[Path, float]:
    """The built shim, checked (:func:`library_problem`), compiled first if it is not
    cached yet or fails its check.

    A cache folder that is not private (see :func:`~toolkit.files.private_cache`) is
    not used: the shim is built into a private temporary folder, with a notice.

    Args:
        say: Told of a build before it starts, and why (default: print to stderr).
        stale: Why the cached library must be built again although it passed its
            check (it is not the shim, or another version of it).

    Returns:
        ``(path, seconds)``: the library, and how long the build took (0 if cached).

    Raises:
        NativeBuildError: for a missing compiler or headers, or a failed build (with
            the compiler's output).
        Interrupted: Ctrl-C or SIGTERM during the build (the compiler is stopped at
            once, nothing is cached).
    """
    cxx = compiler()
    prefix = cmeel_prefix()
    say = say or _stderr
    folder, bypassed = private_cache("native")
    if bypassed:
        say(
            f"elteam: not using the native cache ({bypassed}); building the shim into a "
            "private temporary folder for this process"
        )
    target = folder / f"elteam_shim_{library_key(cxx, prefix)}.so"
    if not stale and not library_problem(target):
        return target, 0.0
    started = _STARTED.pop(target, None)
    if started is not None:  # start_build's compiler, under its lock
        if not stale:
            return target, started.finish()
        started.abandon()  # its lock is released before this build takes it
    with _locked(folder / (target.name + ".lock")):
        problem = stale or library_problem(target)
        if not problem:  # another process built it while this one waited
            return target, 0.0
        _sweep(target, time.time())
        if os.path.lexists(target):
            say(f"elteam: the cached shim cannot be used ({problem}); building it again")
        say(
            "elteam: building the native forward dynamics (Pinocchio's C++ aba, g++; once, "
            f"about a minute; cached in {folder}) ..."
        )
        t0 = time.perf_counter()
        _build(cxx, prefix, target)
        return target, time.perf_counter() - t0


def _sweep(target: Path, since: float) -> None:
    """Remove the temporary files of earlier builds of ``target`` (killed ones), older
    than ``since`` [s since the epoch]: only the lock holder builds, so they are stale."""
    patterns = (f"{target.stem}.*.tmp.so", f".{digest_path(target).name}.*.tmp")
    for pattern in patterns:
        for old in target.parent.glob(pattern):
            with contextlib.suppress(OSError):
                if old.lstat().st_mtime < since:
                    old.unlink()


def _build(cxx: str, prefix: Path, target: Path) -> None:
    """Compile into a temporary file (removed whatever happens), rename it to ``target``,
    then write its digest."""
    tmp = _temporary(target)
    try:
        code, log = compile_interruptibly(command(cxx, prefix, tmp))
        _install(code, log, tmp, target)
    finally:
        tmp.unlink(missing_ok=True)


def _temporary(target: Path) -> Path:
    return target.with_name(f"{target.stem}.{os.getpid()}.tmp.so")


def _install(code: int, log: str, tmp: Path, target: Path) -> None:
    """Rename a successful build ``tmp`` to ``target`` and write its digest; raise for a
    failed one."""
    if code != 0 or not tmp.is_file():
        log = log[-4000:]
        last = log.strip().splitlines()[-1] if log.strip() else ""
        raise NativeBuildError(f"the shim did not compile (exit {code}): {last}", log)
    tmp.chmod(0o700)
    digest_path(target).unlink(missing_ok=True)
    os.replace(tmp, target)
    write_digest(target)


class StartedBuild:
    """A compiler started by :func:`start_build`, its cache lock held until it is done.

    Args:
        target: The library it builds.
        lock: The open, locked lock file's descriptor.
    """

    def __init__(self, target: Path, lock: int) -> None:
        self.target, self.lock, self.tmp = target, lock, _temporary(target)
        self.t0 = time.perf_counter()
        self.proc = _spawn(command(compiler(), cmeel_prefix(), self.tmp))

    def finish(self) -> float:
        """Wait for the compiler (a signal stops it at once, as in
        :func:`compile_interruptibly`), install the library; the build's seconds.

        Raises:
            NativeBuildError: the build failed or ran too long.
            Interrupted: a stop signal came.
        """
        try:
            code, log = _wait(self.proc)
            _install(code, log, self.tmp, self.target)
        finally:
            self.abandon()
        return time.perf_counter() - self.t0

    def abandon(self) -> None:
        """Stop the compiler if it runs, remove its output, release the lock (idempotent;
        registered with :mod:`atexit` for a process that never waits for it)."""
        _kill_group(self.proc)
        with contextlib.suppress(OSError, ValueError):
            self.proc.communicate(timeout=5)
        self.tmp.unlink(missing_ok=True)
        if self.lock >= 0:
            import fcntl

            with contextlib.suppress(OSError):
                fcntl.flock(self.lock, fcntl.LOCK_UN)
                os.close(self.lock)
            self.lock = -1


_STARTED: dict[Path, StartedBuild] = {}


def start_build(say: Callable[[str], None] | None = None) -> bool:
    """Start compiling the shim now, in the background, when it is not cached: the next
    :func:`build_library` of this process waits for this compiler instead of starting
    its own, so the build overlaps whatever the process does meanwhile (importing and
    compiling the numba kernels).

    Nothing is started when the cache folder is not private, the library is cached,
    another process holds the build lock (:func:`build_library` will wait for it), or
    a build was started already.

    Returns:
        True when a compiler was started.

    Raises:
        NativeBuildError: for a missing compiler, Pinocchio wheel or Eigen headers.
    """
    import atexit
    import fcntl

    target = library_path()
    folder, bypassed = private_cache("native")
    if bypassed or target in _STARTED or not library_problem(target):
        return False
    fd = os.open(folder / (target.name + ".lock"), os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:  # another process builds it
        os.close(fd)
        return False
    started = None
    try:
        if library_problem(target):  # not built while the lock was free
            _sweep(target, time.time())
            (say or _stderr)(
                "elteam: building the native forward dynamics (Pinocchio's C++ aba, g++; "
                f"once, about a minute; cached in {folder}) ..."
            )
            started = StartedBuild(target, fd)
    finally:
        if started is None:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)
    if started is None:
        return False
    _STARTED[target] = started
    atexit.register(started.abandon)
    return True


def _kill_group(proc: subprocess.Popen) -> None:
    if proc.returncode is None:
        with contextlib.suppress(OSError):
            os.killpg(proc.pid, signal.SIGKILL)


def compile_interruptibly(argv: list[str], timeout: float | None = None) -> tuple[int, str]:
    """Run a compiler in its own process group; ``(exit code, output)``.

    The first Ctrl-C or SIGTERM kills the whole group (the compiler's own children
    too) at once, and :class:`~toolkit.interrupts.Interrupted` is raised once it is
    gone (a signal this process ignores, Ctrl-C in a sweep's worker, stays ignored).
    A compiler running beyond ``timeout`` (default :data:`BUILD_TIMEOUT`) is
    killed too.

    Raises:
        NativeBuildError: the compiler did not start, or ran too long.
        Interrupted: a stop signal came.
    """
    return _wait(None, timeout, argv)


def _spawn(argv: list[str]) -> subprocess.Popen:
    """The compiler, started in its own process group (session)."""
    try:
        return subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            errors="replace",
            start_new_session=True,
        )
    except OSError as exc:
        raise NativeBuildError(f"the compiler did not run: {exc}") from exc


def _wait(
    proc: subprocess.Popen | None, timeout: float | None = None, argv: list[str] | None = None
) -> tuple[int, str]:
    """Wait for ``proc`` (or start ``argv`` first) as :func:`compile_interruptibly` says."""
    running: list[subprocess.Popen] = []

    def stop_now(_name: str) -> None:
        for p in running:
            _kill_group(p)

    with Interrupts(on_signal=stop_now, keep_ignored=True) as stop:
        proc = proc if proc is not None else _spawn(argv or [])
        running.append(proc)
        try:
            if stop.requested:  # it came while the compiler was starting
                _kill_group(proc)
            out, _ = proc.communicate(timeout=timeout or BUILD_TIMEOUT)
        except subprocess.TimeoutExpired as exc:
            raise NativeBuildError(
                f"the compiler did not finish in {timeout or BUILD_TIMEOUT:.0f} s"
            ) from exc
        finally:
            if proc.returncode is None:
                _kill_group(proc)
                proc.communicate()
    stop.raise_if_requested()
    return proc.returncode, out or ""
