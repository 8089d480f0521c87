"""Results file of one run: every signal, the scenario, URDF texts and versions.

The file is a NumPy ``.npz`` archive holding only numeric arrays and one JSON
document (as a byte array), so it loads with plain NumPy and
``allow_pickle=False``: nothing is ever unpickled. It is written to a temporary
file in the target folder and renamed into place, so a results file is either
complete or absent.

Loading checks every member's array header before any data is read: only plain
numeric arrays, each holding exactly the bytes its header declares, and in total
(over the members asked for: a replay reads only ``t``, ``q`` and ``q_leader``)
no more than the memory budget (:mod:`toolkit.limits`), so a lying or zip-bomb
header is refused without allocating. The metadata's JSON text is counted as it
is inflated, before it is parsed (:class:`~toolkit.records.meta.JsonScan`: depth,
lists and objects, values), so what parsing builds is bounded too. The metadata is
then checked against its schema (:class:`~toolkit.records.meta.RunMeta`) and the
signals' shapes against it.

A long float list of the metadata (a table delay, held by every edge's channel and
by the scenario) is written once, as the array member ``table_<k>``, and referenced
from the JSON (:func:`~toolkit.records.meta.extract_tables`). Such a file says
:data:`FORMAT_TABLES` instead of :data:`FORMAT`, so a reader that predates the tables
refuses it instead of reading a reference as the table.

Per-joint signals are flat over the team, follower after follower, with
``joint_offsets`` telling where each follower's joints start.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib import format as npy_format

from toolkit.errors import RecordError
from toolkit.files import InputFileError, atomic_file, check_regular_file
from toolkit.limits import budget_hint, format_bytes, memory_budget
from toolkit.records.meta import (
    JsonScan,
    RunMeta,
    Status,
    extract_tables,
    restore_tables,
)

FORMAT = "elteam-record/1"
"""The format of a results file whose metadata holds every value inline."""
FORMAT_TABLES = "elteam-record/2"
"""The format of a results file that stores its long tables once, as ``table_<k>`` members."""
READABLE_FORMATS = (FORMAT, FORMAT_TABLES)
"""Every format :meth:`Record.load` reads."""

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
    "W_norm": ("norm of each follower's adaptive state (W_hat), shape (T, n)", "-"),
}
"""Recorded signals: name -> (description, unit). Per-joint unless stated: shape (T, nv).

A law's own diagnostic signals are recorded too, per joint under their names;
``meta.law_signals`` gives their units and descriptions.

A deployment's record (:mod:`toolkit.deploy.recorder`) adds **event tables**: signals
whose names start with ``packet_`` or ``tick_``
(:data:`~toolkit.records.meta.EVENT_PREFIXES`) hold one entry per packet or per control
tick, not per sample. Each is 1-D, of any length (not ``T``):

* ``packet_send``, ``packet_recv`` [s]: a packet's send and receive time (``nan`` = lost);
  ``packet_age`` [s]: ``recv - send``; ``packet_edge``: an integer index into
  ``meta.extra["packet_edges"]``, the ``[source, target]`` pairs (``"leader"`` edges too);
* ``tick_follower`` (a follower's index), ``tick_release``, ``tick_start``, ``tick_finish``
  [s] and ``tick_missed`` (1 when the tick finished after the next release)."""


MAX_MEMBERS = 4096
"""Most arrays a results file may hold (a record has about twenty)."""

MAX_META_BYTES = 128 * 2**20
"""Largest accepted metadata document [bytes] (4096 UR5 URDF texts take about 80 MiB)."""

__all__ = [
    "FORMAT",
    "FORMAT_TABLES",
    "READABLE_FORMATS",
    "SIGNALS",
    "Record",
]


def _check_members(path: Path, wanted: Collection[str] | None = None) -> None:
    """Refuse an archive whose members are not plain numeric arrays of honest size.

    Reads only the zip directory and each member's ``.npy`` header, so nothing is
    unpickled and no array is allocated. ``wanted``: the members that will be
    loaded (default all); only they count towards the memory budget.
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
            if name == "meta_json.npy":
                if declared > MAX_META_BYTES:
                    raise RecordError(
                        f"{path}: refused, its metadata takes {format_bytes(declared)} "
                        f"(at most {format_bytes(MAX_META_BYTES)})"
                    )
                _scan_meta(zf, info, header, path)
            key = name.removesuffix(".npy")
            if wanted is None or key in wanted or key.startswith("table_"):
                total += declared
        budget = memory_budget()
        if total > budget:
            raise RecordError(
                f"{path}: refused, it would take {format_bytes(total)} to load; {budget_hint()}"
            )


SCAN_CHUNK = 256 * 2**10
"""Bytes of metadata text inflated and counted at a time (:class:`JsonScan`)."""


def _scan_meta(zf: zipfile.ZipFile, info: zipfile.ZipInfo, header: int, path: Path) -> None:
    """Count the metadata's JSON text as it is inflated, before anything parses it."""
    scan = JsonScan(str(path))
    try:
        with zf.open(info) as fh:
            fh.read(header)
            while chunk := fh.read(SCAN_CHUNK):
                scan.feed(chunk)
    except (OSError, zipfile.BadZipFile, RuntimeError, EOFError) as exc:
        raise RecordError(f"{path}: unreadable results file ({exc})") from exc


def _restore(meta: Any, data: Any, path: Path) -> Any:
    """``meta`` with its table references resolved from the open archive ``data``."""
    names = set(data.files)
    try:
        return restore_tables(meta, lambda k: data[f"table_{k}"] if f"table_{k}" in names else None)
    except RecordError as exc:
        raise RecordError(f"{path}: refused, {exc}") from exc


NPZ_COMPRESSLEVEL = 0
"""zlib level of the results file's members: 0, deflate's stored blocks. Recorded
floats compress by less than a third (level 1 takes the paper's 18.6 MB record to 13 MB, in 0.45 s
against 0.08 s at level 0), so the save spends no time compressing; the members
stay deflate streams that :func:`numpy.load` and every reader of ``.npz`` read."""


def write_npz(fh, arrays: Mapping[str, np.ndarray]) -> None:
    """Write ``arrays`` to the open binary file ``fh`` as a deflate ``.npz`` archive.

    The same archive as :func:`numpy.savez_compressed` (one ``NAME.npy`` member per
    array, readable by :func:`numpy.load`), at zlib level :data:`NPZ_COMPRESSLEVEL`.
    """
    with zipfile.ZipFile(
        fh, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=NPZ_COMPRESSLEVEL,
        allowZip64=True,
    ) as zf:  # fmt: skip
        for name, value in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                npy_format.write_array(member, np.asanyarray(value), allow_pickle=False)


@dataclass
class Record:
    """A run's recorded signals and metadata.

    Attributes:
        signals: Arrays by name, see :data:`SIGNALS`. Time-major, ``T`` samples.
        meta: The checked metadata (a plain dict given here is checked and
            converted), see :class:`~toolkit.records.meta.RunMeta`.

    Raises:
        RecordError: the metadata does not fit its schema or the signals' shapes.
    """

    signals: dict[str, np.ndarray]
    meta: RunMeta = field(default_factory=RunMeta)

    def __post_init__(self) -> None:
        if not isinstance(self.meta, RunMeta):
            if not isinstance(self.meta, Mapping):
                raise RecordError("the metadata is not a JSON object")
            self.meta = RunMeta.from_dict(self.meta)
        self.meta.check_signals(self.signals)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @property
    def t(self) -> np.ndarray:
        """Sample times [s]. Shape (T,)."""
        return self.signals["t"]

    @property
    def followers(self) -> list[str]:
        """Follower names, in team order."""
        return list(self.meta.followers)

    def joints(self, i: int) -> slice:
        """Columns of follower ``i`` in per-joint signals."""
        off = self.meta.joint_offsets
        return slice(off[i], off[i + 1])

    def follower_signal(self, name: str, i: int) -> np.ndarray:
        """Per-joint signal ``name`` of follower ``i``. Shape (T, p_i)."""
        return self.signals[name][:, self.joints(i)]

    @property
    def nv(self) -> int:
        """Joints over the team: the columns of a per-joint signal."""
        return self.meta.nv

    def n_joints(self, i: int) -> int:
        """Joints of follower ``i`` (``p_i``)."""
        s = self.joints(i)
        return s.stop - s.start

    @property
    def max_joints(self) -> int:
        """Most joints of any follower (0 for an empty team)."""
        return max((self.n_joints(i) for i in range(len(self.meta.followers))), default=0)

    def followers_with_joint(self, joint: int) -> list[int]:
        """Followers having a joint ``joint`` (0-based), in team order.

        Raises:
            ValueError: for a negative ``joint``, or one that no follower has.
        """
        if joint < 0:
            raise ValueError(f"joint must be >= 0 (0-based), got {joint}")
        have = [i for i in range(len(self.meta.followers)) if self.n_joints(i) > joint]
        if not have:
            raise ValueError(
                f"joint {joint} (0-based) exists for no follower; the team has at most "
                f"{self.max_joints} joints"
            )
        return have

    def column(self, i: int, joint: int) -> int:
        """Column of joint ``joint`` (0-based) of follower ``i`` in per-joint signals."""
        return self.joints(i).start + joint

    def joint_label(self, i: int, joint: int) -> str:
        """E.g. ``"f4, joint 1"``: follower ``i``'s name, ``joint`` (0-based) counted from 1."""
        return f"{self.meta.followers[i]}, joint {joint + 1}"

    def to_pandas(self, signals: Sequence[str] | None = None) -> Any:
        """The per-joint signals as a long (tidy) :class:`pandas.DataFrame`.

        One row per sample, follower and joint, with the columns ``t`` [s],
        ``follower`` (its name), ``joint`` (the joint's name in its URDF, e.g.
        ``"shoulder_pan_joint"``), ``joint_index`` (1-based), then one column per
        signal (units in :data:`SIGNALS`). ``W_norm`` (per follower) is repeated
        on each joint row of its follower. Filter with ``df[df.follower == "f1"]``,
        or pivot to a wide table with
        ``df.pivot_table(index="t", columns=["follower", "joint"], values="q")``.

        Args:
            signals: The signals to include (default: every per-joint one, and ``W_norm``).

        Returns:
            The data frame, ``T * nv`` rows.

        Raises:
            ImportError: if pandas is not installed (``pip install "elteam[pandas]"``).
            KeyError: for a signal the record lacks or that is not per joint.
        """
        try:
            import pandas as pd
        except ImportError as exc:  # an optional extra
            raise ImportError(
                'Record.to_pandas needs pandas: pip install "elteam[pandas]" '
                '(in a checkout: pip install -e ".[pandas]")'
            ) from exc
        off = self.meta.joint_offsets
        nv, T = off[-1], self.t.shape[0]
        per_joint = [k for k, v in self.signals.items() if v.ndim == 2 and v.shape[1] == nv]
        names = signals if signals is not None else [*per_joint, "W_norm"]
        names = [k for k in names if k in self.signals or signals is not None]
        follower = np.repeat(np.arange(len(off) - 1), np.diff(off))
        joint_names = self.meta.joint_names or [f"joint_{k}" for k in range(nv)]
        local = [str(n).split("/", 1)[-1] for n in joint_names]
        index = np.concatenate([np.arange(off[i + 1] - off[i]) + 1 for i in range(len(off) - 1)])
        cols: dict[str, Any] = {
            "t": np.repeat(self.t, nv),
            "follower": pd.Categorical.from_codes(np.tile(follower, T), self.followers),
            "joint": np.tile(np.asarray(local, dtype=object), T),
            "joint_index": np.tile(index, T),
        }
        for k in names:
            if k not in self.signals:
                raise KeyError(f"no signal {k!r}; the record has {sorted(self.signals)}")
            v = self.signals[k]
            if k == "W_norm":
                cols[k] = v[:, follower].reshape(-1)
            elif v.ndim == 2 and v.shape[1] == nv:
                cols[k] = v.reshape(-1)
            else:
                raise KeyError(f"signal {k!r} is not per joint (shape {v.shape})")
        return pd.DataFrame(cols)

    @property
    def complete(self) -> bool:
        """True when the run reached its horizon without a fault."""
        return self.meta.status == Status.COMPLETE

    def save(self, path: str | os.PathLike) -> Path:
        """Write the record atomically to ``path`` (``.npz``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        plain, tables = extract_tables({"format": FORMAT, **self.meta.to_dict()})
        if tables:
            plain["format"] = FORMAT_TABLES
        meta = json.dumps(plain, allow_nan=False)
        arrays = {f"signal_{k}": np.ascontiguousarray(v) for k, v in self.signals.items()}
        arrays |= {f"table_{k}": a for k, a in enumerate(tables)}
        arrays["meta_json"] = np.frombuffer(meta.encode("utf-8"), dtype=np.uint8)
        with atomic_file(path, "wb") as fh:
            write_npz(fh, arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, signals: Collection[str] | None = None) -> Record:
        """Read a record written by :meth:`save`.

        Args:
            path: The results file.
            signals: Load only these signals (e.g. ``("t", "q", "q_leader")`` for a
                replay); the others are neither read nor counted. Default all.

        Raises:
            RecordError: if the file is missing, not an archive of this format,
                holds anything but plain numeric arrays (e.g. a pickled object),
                would take more than the memory budget, or its metadata does not
                fit the schema (:class:`~toolkit.records.meta.RunMeta`).
        """
        path = Path(path)
        try:
            check_regular_file(path)
        except FileNotFoundError:
            raise RecordError(f"{path}: no such results file") from None
        except InputFileError as exc:
            raise RecordError(f"{path}: {exc.problem}; give a results file (.npz)") from None
        wanted = None if signals is None else {"meta_json", *(f"signal_{k}" for k in signals)}
        _check_members(path, wanted)
        try:
            with np.load(path, allow_pickle=False) as data:
                names = list(data.files)
                if "meta_json" not in names:
                    raise RecordError(f"{path}: not an elteam results file (no metadata)")
                meta = json.loads(bytes(data["meta_json"]).decode("utf-8"))
                if any(k.startswith("table_") for k in names):
                    meta = _restore(meta, data, path)
                arrays = {
                    k.removeprefix("signal_"): data[k]
                    for k in names
                    if k.startswith("signal_") and (wanted is None or k in wanted)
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
        if meta.get("format") not in READABLE_FORMATS:
            raise RecordError(
                f"{path}: format {meta.get('format')!r}, expected one of {list(READABLE_FORMATS)}"
            )
        for k, v in arrays.items():
            if v.dtype.kind not in "fiub":
                raise RecordError(f"{path}: signal {k!r} has dtype {v.dtype}, not numeric")
        meta.pop("format")
        try:
            return cls(arrays, RunMeta.from_dict(meta))
        except RecordError as exc:
            raise RecordError(f"{path}: refused, {exc}") from exc
