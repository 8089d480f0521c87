"""The built shim, loaded with ctypes: model handles and the addresses of its functions.

Which forward-dynamics path a run takes is decided here, once per process
(:func:`dynamics_path`):

* ``"native"``: the shim is built (or found in the cache) and loaded; compiled code
  calls Pinocchio's C++ ``aba`` (and a nominal model's ``crba``, ``nonLinearEffects``)
  directly;
* ``"python-aba"``: the Python binding ``pinocchio.aba``, called from the Python loop,
  when the environment variable ``ELTEAM_NATIVE=0`` asks for it, or, with one notice,
  when the shim cannot be built (no compiler, no headers) or what was built cannot be
  loaded (a library that is not the shim is built again once first).

``ELTEAM_NATIVE=1`` requires the native path: a failed build is then an error.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

from toolkit.errors import ToolkitError
from toolkit.plant.native.build import (
    NativeBuildError,
    build_library,
    library_path,
    library_problem,
)

ENV_NATIVE = "ELTEAM_NATIVE"
"""``0``: always the Python ``aba``; ``1``: the native path or an error; unset: native if
it builds, else the Python ``aba`` with a notice."""

NATIVE = "native"
"""Path name: the compiled block with Pinocchio's C++ ``aba``."""
PYTHON_ABA = "python-aba"
"""Path name: the Python loop calling ``pinocchio.aba``."""

BACKGROUND_BUILD = "the native shim was being built in the background"
"""Why a run took the Python ``aba`` path while its shim was built by another process
(:func:`use_python_path`; :mod:`toolkit.sim.prepare`)."""

SHIM_VERSION = 3
"""Interface version the shim must report (``elteam_shim_version``)."""


ENV_THREADS = "ELTEAM_THREADS"
"""``1`` or ``2``: threads the plant's native ``aba`` runs on; unset: see
:func:`native_threads`."""

THREADS_MIN_NV = 24
"""Smallest team (joints) whose native ``aba`` runs on two threads by default. The
second thread starts each call a few µs late and spins while it waits for the next, so
it doubles the CPU a run takes; on the 2-core machine this was measured on (OpenBLAS
on one thread, see :func:`toolkit.cli.one_blas_thread`) it took 0.88 of the time at
2-link × 4 (8 joints), 0.75 at UR5 × 4 (24), 0.65-0.80 from 32 to 384 joints. Below
24 joints the gain does not pay for the second core. ``ELTEAM_THREADS=2`` asks for two
threads whatever the team."""


def native_threads(nv: int) -> int:
    """Threads the native ``aba`` of a team of ``nv`` joints runs on.

    ``ELTEAM_THREADS`` when set; else 2 for a team of at least :data:`THREADS_MIN_NV`
    joints in a process that may use two CPUs or more, else 1. (Sweep workers run
    one thread each: a pool already fills the CPUs.)

    Raises:
        NativePathError: ``ELTEAM_THREADS`` is set to something else than 1 or 2.
    """
    value = os.environ.get(ENV_THREADS, "").strip()
    if value:
        if value not in ("1", "2"):
            raise NativePathError(
                f"{ENV_THREADS}={value!r}: use 1 or 2, or leave it unset (2 threads for "
                f"teams of {THREADS_MIN_NV} joints or more when two CPUs are free)"
            )
        return int(value)
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return 2 if cpus >= 2 and nv >= THREADS_MIN_NV else 1


class NativePathError(ToolkitError):
    """``ELTEAM_NATIVE=1`` asked for the native path and it is not available."""


class Shim:
    """The loaded shim library.

    Attributes:
        path: The library file.
        aba_address: Address of ``elteam_aba(handle, q, v, tau, out) -> int``.
        nominal_address: Address of ``elteam_nominal(handle, q, v, m, h) -> int`` (a
            nominal model's ``M`` and ``h``, see :meth:`ModelHandle.nominal`).
        build_seconds: How long building it took in this process (0 if cached).
        load_seconds: How long loading it took [s].
    """

    def __init__(self, path, build_seconds: float = 0.0) -> None:
        t0 = time.perf_counter()
        lib = ctypes.CDLL(str(path))
        try:
            self._bind(lib, path)
        except (AttributeError, NativeBuildError) as exc:  # a shared library, not the shim
            _close(lib)  # else loading the rebuilt file at this path gets this one again
            if isinstance(exc, NativeBuildError):
                raise
            why = str(exc).replace(f"{path}: ", "")
            raise NativeBuildError(f"{path} is not the elteam shim ({why})") from exc
        self.lib = lib
        self.path = path
        self.aba_address = int(ctypes.cast(lib.elteam_aba, ctypes.c_void_p).value)
        self.nominal_address = int(ctypes.cast(lib.elteam_nominal, ctypes.c_void_p).value)
        self.build_seconds = build_seconds
        self.load_seconds = time.perf_counter() - t0

    @staticmethod
    def _bind(lib: ctypes.CDLL, path) -> None:
        """Check the shim's version and declare its functions' signatures."""
        lib.elteam_shim_version.restype = ctypes.c_int
        version = lib.elteam_shim_version()
        if version != SHIM_VERSION:
            raise NativeBuildError(
                f"{path} is another version of the shim ({version}, not {SHIM_VERSION})"
            )
        lib.elteam_new.restype = ctypes.c_void_p
        lib.elteam_add.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_long]
        lib.elteam_add.restype = ctypes.c_long
        lib.elteam_free.argtypes = [ctypes.c_void_p]
        lib.elteam_free.restype = None
        lib.elteam_nv.argtypes = [ctypes.c_void_p]
        lib.elteam_nv.restype = ctypes.c_long
        dp = ctypes.POINTER(ctypes.c_double)
        lib.elteam_aba.argtypes = [ctypes.c_void_p, dp, dp, dp, dp]
        lib.elteam_aba.restype = ctypes.c_int
        lib.elteam_nominal.argtypes = [ctypes.c_void_p, dp, dp, dp, dp]
        lib.elteam_nominal.restype = ctypes.c_int
        lib.elteam_threads.argtypes = [ctypes.c_void_p, ctypes.c_long]
        lib.elteam_threads.restype = ctypes.c_int

    def models(self, texts: Sequence[bytes], threads: int = 1) -> ModelHandle:
        """A handle on the models (``Model.saveToString()`` texts), chunk after chunk;
        its ``aba`` runs on ``threads`` threads (1 or 2)."""
        return ModelHandle(self, texts, threads)


def _close(lib: ctypes.CDLL) -> None:
    """``dlclose`` a library that is not to be used (the loader keeps it by path)."""
    import _ctypes

    with contextlib.suppress(AttributeError, OSError):
        _ctypes.dlclose(lib._handle)


class ModelHandle:
    """Models loaded into the shim, freed with this object.

    Args:
        shim: The loaded shim.
        texts: Each chunk's ``pinocchio.Model.saveToString()``, encoded.
        threads: 1: ``aba`` on the calling thread; 2: each call's chunks shared with the
            process's helper thread (the caller takes them from the front, the helper
            from the back). Two threads need two chunks or more.

    Attributes:
        address: The handle, as an integer for compiled code.
        nv: Joints of all chunks.
        threads: Threads its ``aba`` runs on (1 or 2).
    """

    def __init__(self, shim: Shim, texts: Sequence[bytes], threads: int = 1) -> None:
        self._lib = shim.lib
        handle = shim.lib.elteam_new()
        if not handle:
            raise NativeBuildError("the shim could not allocate a handle")
        self.address = int(handle)
        nv, sizes = 0, []
        for k, text in enumerate(texts):
            total = shim.lib.elteam_add(self.address, text, len(text))
            if total < 0:
                self.close()
                raise NativeBuildError(f"the shim could not load model chunk {k}")
            sizes.append(int(total - nv))
            nv = total
        self.nv = int(nv)
        self._chunk_nv = tuple(sizes)
        if threads != 1 and shim.lib.elteam_threads(self.address, int(threads)) != 0:
            self.close()
            raise NativeBuildError(
                f"a handle of {len(texts)} chunks cannot run on {threads} threads "
                "(1, or 2 with two chunks or more)"
            )
        self.threads = int(threads)

    def aba(self, q, v, tau, out) -> int:
        """``out = aba(q, v, tau)`` through ctypes (tests and checks; compiled code calls
        the address). All C-contiguous float64 arrays of shape (nv,). Returns 0 on success."""
        dp = ctypes.POINTER(ctypes.c_double)
        args = [a.ctypes.data_as(dp) for a in (q, v, tau, out)]
        return int(self._lib.elteam_aba(self.address, *args))

    def nominal(self, q, v, m, h) -> int:
        """``M(q)`` and ``h(q, v) = C v + g`` through ctypes (tests; compiled code calls
        the address): chunk k's ``M`` (upper triangle) as a row-major block of
        ``nv_k²`` entries of ``m`` after the chunks before it, ``h`` of shape (nv,).
        C-contiguous float64 arrays. Returns 0 on success."""
        dp = ctypes.POINTER(ctypes.c_double)
        args = [a.ctypes.data_as(dp) for a in (q, v, m, h)]
        return int(self._lib.elteam_nominal(self.address, *args))

    @property
    def chunk_nv(self) -> tuple[int, ...]:
        """Joints of each chunk, in order."""
        return self._chunk_nv

    def close(self) -> None:
        """Free the models (idempotent)."""
        if self.address:
            self._lib.elteam_free(self.address)
            self.address = 0

    def __del__(self) -> None:
        self.close()


class _State(NamedTuple):
    path: str
    shim: Shim | None
    reason: str


_STATE: _State | None = None


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def dynamics_path(say: Callable[[str], None] | None = None) -> str:
    """``"native"`` or ``"python-aba"``: the path this process runs (decided once).

    The first call builds the shim if needed (it says so) or, if it cannot be built,
    says once why the Python ``aba`` is used instead.

    Raises:
        NativePathError: under ``ELTEAM_NATIVE=1`` when the shim cannot be built.
    """
    global _STATE
    if _STATE is None:
        _STATE = _decide(say or _say)
    return _STATE.path


def native_mode() -> str:
    """What :data:`ENV_NATIVE` asks: ``"off"`` (``0``), ``"on"`` (``1``: the native path
    or an error) or ``"auto"`` (unset: native if it builds, else the Python ``aba``)."""
    mode = os.environ.get(ENV_NATIVE, "").strip().lower()
    if mode in ("0", "off", "no", "false"):
        return "off"
    return "on" if mode in ("1", "on", "yes", "true") else "auto"


def use_python_path(reason: str) -> None:
    """Take the Python ``aba`` path in this process, for ``reason`` (one line, recorded
    as the runs' ``dynamics_note``), without building the shim.

    Raises:
        NativePathError: under ``ELTEAM_NATIVE=1``, which asks for the native path.
    """
    global _STATE
    if native_mode() == "on":
        raise NativePathError(f"{ENV_NATIVE}=1 asks for the native forward dynamics ({reason})")
    _STATE = _State(PYTHON_ABA, None, reason)


def build_pending() -> bool:
    """True when deciding the path (:func:`dynamics_path`, not called yet in this process)
    will compile the shim first: the native path is not turned off, a compiler and the
    headers are there, and no cached library passes its check."""
    if _STATE is not None:
        return False
    if native_mode() == "off":
        return False
    try:
        return bool(library_problem(library_path()))
    except (NativeBuildError, OSError):
        return False


def _decide(say: Callable[[str], None]) -> _State:
    mode = os.environ.get(ENV_NATIVE, "").strip().lower()  # as given, for the messages
    if native_mode() == "off":
        return _State(PYTHON_ABA, None, f"{ENV_NATIVE}={mode}")
    try:
        shim = _load(say)
    except (NativeBuildError, OSError) as exc:
        if native_mode() == "on":
            raise NativePathError(
                f"{ENV_NATIVE}={mode} asks for the native forward dynamics, but {exc}; "
                f"install g++ and cmeel-eigen, or unset {ENV_NATIVE}"
            ) from exc
        say(
            f"elteam: native forward dynamics unavailable ({exc}); running the slower "
            f"Python aba path. Set {ENV_NATIVE}=0 to choose it without this notice."
        )
        return _State(PYTHON_ABA, None, str(exc))
    return _State(NATIVE, shim, "")


def _load(say: Callable[[str], None]) -> Shim:
    """Build (if needed) and load the shim; a library that passes the cache's checks but
    is not the shim (or not its version) is built again, once."""
    path, seconds = build_library(say)
    try:
        return Shim(path, seconds)
    except (NativeBuildError, OSError) as exc:
        stale = str(exc)
    path, seconds = build_library(say, stale=stale)
    return Shim(path, seconds)


def shim() -> Shim | None:
    """The loaded shim, or ``None`` on the Python ``aba`` path (see :func:`dynamics_path`)."""
    dynamics_path()
    return _STATE.shim if _STATE is not None else None


def path_reason() -> str:
    """Why this process runs the Python ``aba`` path ("" on the native path)."""
    dynamics_path()
    return _STATE.reason if _STATE is not None else ""


def path_note() -> str:
    """Why this process runs the Python ``aba`` path, as a record's ``dynamics_note``
    says it ("" on the native path): ``ELTEAM_NATIVE=0 chose the Python aba path``,
    :data:`BACKGROUND_BUILD`, or that the shim could not be built and why."""
    reason = path_reason()
    if not reason or reason == BACKGROUND_BUILD:
        return reason
    if reason.startswith(ENV_NATIVE):
        return f"{reason} chose the Python aba path"
    return f"the native shim could not be built: {reason}"


def reset() -> None:
    """Decide the path again at the next call (after changing ``ELTEAM_NATIVE``; tests)."""
    global _STATE
    _STATE = None
