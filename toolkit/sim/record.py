"""Results file of one run: every signal, the scenario, URDF texts and versions.

The file is a NumPy ``.npz`` archive holding only numeric arrays and one JSON
document (as a byte array), so it loads with plain NumPy and
``allow_pickle=False``: nothing is ever unpickled. It is written to a temporary
file in the target folder and renamed into place, so a results file is either
complete or absent.

Loading checks every member's array header before any data is read: only plain
numeric arrays, each holding exactly the bytes its header declares, and in total
no more than this machine's memory (a lying or zip-bomb header is refused
without allocating).

Per-joint signals are flat over the team, follower after follower, with
``joint_offsets`` telling where each follower's joints start.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib import format as npy_format

from toolkit.errors import RecordError
from toolkit.files import atomic_file

FORMAT = "elteam-record/1"

SIGNALS: dict[str, tuple[str, str]] = {
    "t": ("time", "s"),
    "q": ("joint positions", "rad"),
    "qd": ("joint velocities", "rad/s"),
    "q_leader": ("leader output F_i v mapped to each joint", "rad"),
    "q_r": ("reference F_i eta_i from the follower's observer", "rad"),
    "Z1": ("tracking error q - q_r", "rad"),
    "Z2": ("velocity error q' - r", "rad/s"),
    "r": ("virtual control", "rad/s"),
    "tau_cmd": ("commanded torque before saturation", "N·m"),
    "tau": ("applied torque after saturation", "N·m"),
    "tau_tv": ("cumulative total variation of the applied torque, at full rate", "N·m"),
    "ka": ("lower barrier half-width, Z1 > -ka", "rad"),
    "kb": ("upper barrier half-width, Z1 < kb", "rad"),
    "eta": ("observer estimate of the leader state, shape (T, n, m)", "-"),
    "v": ("leader state, shape (T, m)", "-"),
    "W_norm": ("Frobenius norm of W_hat per follower, shape (T, n)", "-"),
}
"""Recorded signals: name -> (description, unit). Per-joint unless stated: shape (T, nv)."""


MAX_MEMBERS = 4096
"""Most arrays a results file may hold (a record has about twenty)."""


def _memory_bytes() -> int:
    """Physical memory of this machine [bytes] (a generous bound if unknown)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 1 << 40


def _check_members(path: Path) -> None:
    """Refuse an archive whose members are not plain numeric arrays of honest size.

    Reads only the zip directory and each member's ``.npy`` header, so nothing is
    unpickled and no array is allocated.
    """
    try:
        zf = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as exc:
        raise RecordError(f"{path}: unreadable results file ({exc})") from exc
    with zf:
        infos = zf.infolist()
        if len(infos) > MAX_MEMBERS:
            raise RecordError(f"{path}: refused, {len(infos)} members (at most {MAX_MEMBERS})")
        total = 0
        for info in infos:
            name = info.filename
            try:
                with zf.open(info) as fh:
                    version = npy_format.read_magic(fh)
                    if version == (1, 0):
                        shape, _, dtype = npy_format.read_array_header_1_0(fh)
                    elif version == (2, 0):
                        shape, _, dtype = npy_format.read_array_header_2_0(fh)
                    else:
                        raise ValueError(f"unsupported .npy version {version}")
                    header = fh.tell()
            except (ValueError, OSError, EOFError, zipfile.BadZipFile, RuntimeError) as exc:
                raise RecordError(
                    f"{path}: refused, member {name!r} is not a plain array ({exc})"
                ) from exc
            if dtype.hasobject or dtype.kind not in "fiub":
                raise RecordError(
                    f"{path}: refused, member {name!r} holds a non-numeric object (dtype {dtype})"
                )
            declared = dtype.itemsize
            for d in shape:
                declared *= int(d)
            if declared != info.file_size - header:
                raise RecordError(
                    f"{path}: refused, member {name!r} declares {declared} bytes of data "
                    f"but holds {info.file_size - header}"
                )
            total += declared
        if total > _memory_bytes():
            raise RecordError(
                f"{path}: refused, it would take {total / 2**30:.1f} GiB to load, more than "
                "this machine's memory"
            )


@dataclass
class Record:
    """A run's recorded signals and metadata.

    Attributes:
        signals: Arrays by name, see :data:`SIGNALS`. Time-major, ``T`` samples.
        meta: JSON-serialisable metadata: ``followers`` (names), ``joint_offsets``
            (length n + 1), ``law``, ``compensate``, ``status`` (``"complete"``,
            ``"fault"`` or ``"interrupted"``), ``fault`` (or ``None``), ``scenario``
            (normalised dict), ``urdf`` (text per follower), ``versions``.
    """

    signals: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @property
    def t(self) -> np.ndarray:
        """Sample times [s]. Shape (T,)."""
        return self.signals["t"]

    @property
    def followers(self) -> list[str]:
        """Follower names, in team order."""
        return list(self.meta["followers"])

    def joints(self, i: int) -> slice:
        """Columns of follower ``i`` in per-joint signals."""
        off = self.meta["joint_offsets"]
        return slice(off[i], off[i + 1])

    def follower_signal(self, name: str, i: int) -> np.ndarray:
        """Per-joint signal ``name`` of follower ``i``. Shape (T, p_i)."""
        return self.signals[name][:, self.joints(i)]

    @property
    def complete(self) -> bool:
        """True when the run reached its horizon without a fault."""
        return self.meta.get("status") == "complete"

    def save(self, path: str | os.PathLike) -> Path:
        """Write the record atomically to ``path`` (``.npz``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = json.dumps({"format": FORMAT, **self.meta}, allow_nan=False)
        arrays = {f"signal_{k}": np.ascontiguousarray(v) for k, v in self.signals.items()}
        arrays["meta_json"] = np.frombuffer(meta.encode("utf-8"), dtype=np.uint8)
        with atomic_file(path, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Record:
        """Read a record written by :meth:`save`.

        Raises:
            RecordError: if the file is missing, not an archive of this format, or
                holds anything but plain numeric arrays (e.g. a pickled object).
        """
        path = Path(path)
        if not path.is_file():
            raise RecordError(f"{path}: no such results file")
        _check_members(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                names = list(data.files)
                if "meta_json" not in names:
                    raise RecordError(f"{path}: not an elteam results file (no metadata)")
                meta = json.loads(bytes(data["meta_json"]).decode("utf-8"))
                signals = {
                    k.removeprefix("signal_"): data[k] for k in names if k.startswith("signal_")
                }
        except RecordError:
            raise
        except ValueError as exc:  # object arrays refused by allow_pickle=False
            raise RecordError(
                f"{path}: refused, the file holds a non-numeric object ({exc})"
            ) from exc
        except MemoryError as exc:
            raise RecordError(f"{path}: refused, too large to load ({exc})") from exc
        except (
            OSError,
            zipfile.BadZipFile,
            json.JSONDecodeError,
            UnicodeDecodeError,
            RecursionError,
        ) as exc:
            raise RecordError(f"{path}: unreadable results file ({exc})") from exc
        if not isinstance(meta, dict):
            raise RecordError(f"{path}: the metadata is not a JSON object")
        if meta.get("format") != FORMAT:
            raise RecordError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
        for k, v in signals.items():
            if v.dtype.kind not in "fiub":
                raise RecordError(f"{path}: signal {k!r} has dtype {v.dtype}, not numeric")
        meta.pop("format")
        return cls(signals, meta)
