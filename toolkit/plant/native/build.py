"""Build the C++ shim (``shim.cpp``) into a per-user cache, once per source and Pinocchio.

The ``pin`` wheel ships Pinocchio's headers and libraries under ``cmeel.prefix`` in
site-packages, and ``cmeel-eigen`` adds Eigen's headers there. The shim is compiled
with g++ (or ``$CXX``) against them, on first use:

* into ``$XDG_CACHE_HOME/elteam/native`` (default ``~/.cache/elteam/native``), a folder
  made private (mode 0700);
* named by a hash of the shim's source, the ``pin`` version, the compiler's version
  and the command line, so a new Pinocchio or a changed shim builds anew;
* under a file lock, so parallel sweep workers build it once: the others wait for
  the lock and load the finished library.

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
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from toolkit.errors import ToolkitError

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

FLAGS = ("-O2", "-std=c++17", "-fPIC", "-shared", "-w")
"""Compiler flags (``-w``: Pinocchio's headers warn about their own deprecations)."""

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
    """The private folder built shims are kept in (created with mode 0700)."""
    root = os.environ.get(ENV_CACHE) or str(Path.home() / ".cache")
    folder = Path(root) / "elteam" / "native"
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    with contextlib.suppress(OSError):  # a folder made by someone else stays as it is
        folder.chmod(0o700)
    return folder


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


def build_library(say: Callable[[str], None] | None = None) -> tuple[Path, float]:
    """The built shim, compiled first if it is not cached yet.

    Args:
        say: Told once, before a build starts (default: print to stderr).

    Returns:
        ``(path, seconds)``: the library, and how long the build took (0 if cached).

    Raises:
        NativeBuildError: for a missing compiler or headers, or a failed build (with
            the compiler's output).
    """
    cxx = compiler()
    prefix = cmeel_prefix()
    folder = cache_dir()
    target = folder / f"elteam_shim_{library_key(cxx, prefix)}.so"
    if target.is_file():
        return target, 0.0
    with _locked(folder / (target.name + ".lock")):
        if target.is_file():  # another process built it while this one waited
            return target, 0.0
        say = say or (lambda line: print(line, file=sys.stderr, flush=True))
        say(
            "elteam: building the native forward dynamics (Pinocchio's C++ aba, g++; once, "
            f"about a minute; cached in {folder}) ..."
        )
        tmp = folder / f"{target.stem}.{os.getpid()}.tmp.so"
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(
                command(cxx, prefix, tmp),
                capture_output=True,
                text=True,
                timeout=BUILD_TIMEOUT,
                check=False,
            )
        except (OSError, subprocess.SubprocessError) as exc:
            tmp.unlink(missing_ok=True)
            raise NativeBuildError(f"the compiler did not run: {exc}") from exc
        if proc.returncode != 0 or not tmp.is_file():
            tmp.unlink(missing_ok=True)
            log = (proc.stderr or proc.stdout)[-4000:]
            last = log.strip().splitlines()[-1] if log.strip() else ""
            raise NativeBuildError(
                f"the shim did not compile (exit {proc.returncode}): {last}", log
            )
        tmp.chmod(0o700)
        os.replace(tmp, target)
        return target, time.perf_counter() - t0
