"""Reading packet traces for ``delay = { kind = "trace", file = "PATH" }``.

A trace file holds the send and delivery time of every packet of every edge
(:mod:`toolkit.channel.trace` says how a run replays them). Two layouts:

* **CSV**, header ``send_time,source,target,delivery_time`` (any column order),
  one packet a row, times in seconds; an empty or ``nan`` delivery time is a lost
  packet. Read with the standard :mod:`csv` module.
* **Results file** (``.npz``, what a deployment record writes): the signals
  ``packet_send`` and ``packet_recv`` [s] (``nan`` = lost) and ``packet_edge`` (an
  integer index), all of shape (N,), stored as the members ``signal_packet_send``,
  ``signal_packet_recv``, ``signal_packet_edge``; the metadata key ``packet_edges``
  (``meta.extra["packet_edges"]`` of a :class:`~toolkit.records.meta.RunMeta`)
  lists the edges as ``[source, target]`` pairs, ``packet_edge`` indexing it.

The path is resolved against the scenario file's folder, must be a regular file
of at most :data:`TRACE_CAP` bytes (an ``.npz``'s members are counted as
inflated), and every number must be finite, with ``delivery >= send``. The
trace must reach the horizon: its latest send time (over all edges) at least the
run's horizon. Every error is a :class:`~toolkit.errors.ScenarioError` naming
the field.
"""

from __future__ import annotations

import csv
import io
import json
import math
import zipfile
from array import array
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.channel.trace import TraceDelay
from toolkit.errors import ScenarioError
from toolkit.files import InputFileError, check_regular_file, read_regular_file

TRACE_CAP = 256 * 2**20
"""Largest trace file accepted [bytes] (256 MiB; for ``.npz``, its inflated members)."""
CSV_COLUMNS = ("send_time", "source", "target", "delivery_time")
"""The columns of a CSV trace."""
NPZ_MEMBERS = ("signal_packet_send", "signal_packet_recv", "signal_packet_edge", "meta_json")
"""The members of a results file a trace reads."""

Packets = dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]
"""Per edge ``(send [s], delivery [s])``, ``nan`` delivery = lost."""


def is_trace(value: Any) -> bool:
    """Whether a ``delay`` field is a trace table."""
    return isinstance(value, Mapping) and value.get("kind") == "trace"


@dataclass
class TraceReader:
    """Loads each trace file once and hands each edge its :class:`TraceDelay`.

    Attributes:
        base_dir: Folder relative trace paths resolve against.
        step: Integrator step [s].
        horizon: The run's horizon [s] the trace must reach, or ``None``.
        default: ``(file, where, nominal)`` of a ``[graph]``-level trace, if any.
        missing: ``(where, file, source, target)`` of each edge a trace lacks.
    """

    base_dir: str = "."
    step: float = 1e-3
    horizon: float | None = None
    default: tuple[str, str, float | None] | None = None
    files: dict[str, Packets] = field(default_factory=dict)
    edges: dict[tuple[str, str, str], TraceDelay] = field(default_factory=dict)
    missing: list[tuple[str, str, str, str]] = field(default_factory=list)

    def edge(
        self, spec: tuple[str, str, float | None], source: str, target: str
    ) -> TraceDelay | None:
        """The traced packets of edge ``source -> target``, checked; ``None`` for an edge
        the trace lacks (noted in :attr:`missing`, refused by :meth:`check_missing` once
        every edge is read, so that one error names them all).

        Raises:
            ScenarioError: naming ``where.file`` for an unreadable file, ``where`` for a
                trace shorter than the horizon.
        """
        file, where, nominal = spec
        key = (file, source, target)
        if key in self.edges:
            return self.edges[key]
        packets = self.load(file, where + ".file")
        if (source, target) not in packets:
            self.missing.append((where + ".file", file, source, target))
            return None
        end = max(float(np.max(s)) for s, _ in packets.values())
        if self.horizon is not None and self.horizon > end + 1e-9 * max(1.0, abs(end)):
            raise ScenarioError(
                where,
                f"the horizon {self.horizon:g} s exceeds the trace, whose last packet is sent "
                f"at {end:g} s; shorten sim.horizon or give a longer trace",
                file,
            )
        send, delivery = packets[(source, target)]
        model = TraceDelay.from_times(file, self.step, send, delivery, nominal)
        self.edges[key] = model
        return model

    def check_missing(self) -> None:
        """Refuse the edges the traces lack, naming them all.

        Raises:
            ScenarioError: naming the first such edge's ``where.file``.
        """
        if not self.missing:
            return
        where, file = self.missing[0][:2]
        lacked = ", ".join(f"{s}->{t}" for w, f, s, t in self.missing if f == file)
        held = list(self.files[file])
        shown = ", ".join(f"{s}->{t}" for s, t in held[:8]) + (", ..." if len(held) > 8 else "")
        raise ScenarioError(
            where, f"the trace has no packets of edge(s) {lacked} (it holds {shown})", file
        )

    def load(self, file: str, where: str) -> Packets:
        """Every edge's packets of ``file`` (read once)."""
        if file not in self.files:
            path = Path(file) if Path(file).is_absolute() else Path(self.base_dir) / file
            try:
                if path.suffix.lower() == ".npz":
                    self.files[file] = read_npz_trace(path, where)
                else:
                    self.files[file] = read_csv_trace(path, where)
            except FileNotFoundError:
                raise ScenarioError(where, "no such trace file", file) from None
            except InputFileError as exc:
                raise ScenarioError(where, f"trace file {exc.problem}", file) from None
            except OSError as exc:
                raise ScenarioError(where, f"cannot read the trace file ({exc})", file) from None
        return self.files[file]


def _time(text: str, where: str, row: int, column: str, lost_ok: bool) -> float:
    """A finite time [s] of CSV row ``row``; ``nan`` for an empty/``nan`` delivery time."""
    text = text.strip()
    if lost_ok and text.lower() in ("", "nan"):
        return math.nan
    try:
        x = float(text)
    except ValueError:
        raise ScenarioError(where, f"row {row}: {column} is not a number", text) from None
    if not math.isfinite(x):
        raise ScenarioError(where, f"row {row}: {column} must be finite", text)
    return x


def read_csv_trace(path: Path, where: str) -> Packets:
    """A CSV trace (see the module docstring).

    Raises:
        ScenarioError: naming ``where`` and the row, for a bad header or row.
        FileNotFoundError, InputFileError, OSError: from reading the file.
    """
    data = read_regular_file(path, TRACE_CAP)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ScenarioError(where, "the trace is not UTF-8 text", str(path)) from None
    rows = csv.reader(io.StringIO(text, newline=""))
    header = [h.strip() for h in next(rows, [])]
    if sorted(header) != sorted(CSV_COLUMNS):
        raise ScenarioError(where, f"the header must be {','.join(CSV_COLUMNS)}", header)
    col = [header.index(c) for c in CSV_COLUMNS]
    edges: dict[tuple[str, str], tuple[array, array]] = {}
    for r, row in enumerate(rows, start=2):
        if not row:
            continue
        if len(row) != len(CSV_COLUMNS):
            raise ScenarioError(where, f"row {r}: {len(row)} fields, expected 4", row)
        send = _time(row[col[0]], where, r, "send_time", False)
        delivery = _time(row[col[3]], where, r, "delivery_time", True)
        source, target = row[col[1]].strip(), row[col[2]].strip()
        if not source or not target:
            raise ScenarioError(where, f"row {r}: empty source or target", row)
        if delivery < send:  # False for nan (lost)
            raise ScenarioError(
                where, f"row {r}: delivery_time {delivery} before send_time {send}", row
            )
        s, d = edges.setdefault((source, target), (array("d"), array("d")))
        s.append(send)
        d.append(delivery)
    if not edges:
        raise ScenarioError(where, "the trace holds no packets", str(path))
    return {k: (np.frombuffer(s), np.frombuffer(d)) for k, (s, d) in edges.items()}


def read_npz_trace(path: Path, where: str) -> Packets:
    """A results-file trace (see the module docstring).

    Raises:
        ScenarioError: naming ``where``, for a missing member, bad shapes or values.
        FileNotFoundError, InputFileError, OSError: from reading the file.
    """
    st = check_regular_file(path)
    if st.st_size > TRACE_CAP:
        raise InputFileError(path, f"is larger than {TRACE_CAP} bytes")
    try:
        with zipfile.ZipFile(path) as zf:
            sizes = {i.filename.removesuffix(".npy"): i.file_size for i in zf.infolist()}
        missing = [m for m in NPZ_MEMBERS if m not in sizes]
        if missing:
            raise ScenarioError(where, f"the results file has no {', '.join(missing)}", str(path))
        if sum(sizes[m] for m in NPZ_MEMBERS) > TRACE_CAP:
            raise ScenarioError(where, f"the trace inflates beyond {TRACE_CAP} bytes", str(path))
        with np.load(path, allow_pickle=False) as data:
            send, recv, idx = (np.asarray(data[m]) for m in NPZ_MEMBERS[:3])
            meta = json.loads(bytes(data["meta_json"]).decode("utf-8"))
    except ScenarioError:
        raise
    except (ValueError, zipfile.BadZipFile, UnicodeDecodeError, RecursionError) as exc:
        raise ScenarioError(where, f"unreadable results file ({exc})", str(path)) from None
    names = meta.get("packet_edges", (meta.get("extra") or {}).get("packet_edges"))
    if not isinstance(names, list) or not all(
        isinstance(e, list) and len(e) == 2 and all(isinstance(x, str) and x for x in e)
        for e in names
    ):
        raise ScenarioError(
            where, "the metadata's packet_edges must list [source, target] pairs", str(path)
        )
    if not (send.ndim == recv.ndim == idx.ndim == 1 and send.size == recv.size == idx.size):
        raise ScenarioError(where, "packet_send, packet_recv, packet_edge: one shape (N,)")
    if idx.dtype.kind not in "iu" or send.dtype.kind != "f" or recv.dtype.kind != "f":
        raise ScenarioError(where, "packet_edge must be integers, packet_send/recv floats")
    send, recv = send.astype(float), recv.astype(float)
    if idx.size and (idx.min() < 0 or idx.max() >= len(names)):
        raise ScenarioError(where, f"packet_edge indexes beyond the {len(names)} packet_edges")
    if not np.all(np.isfinite(send)) or np.any(np.isinf(recv)):
        raise ScenarioError(where, "packet times must be finite (packet_recv nan = lost)")
    if np.any(recv < send):
        k = int(np.flatnonzero(recv < send)[0])
        raise ScenarioError(
            where, f"packet {k}: delivery {recv[k]} s before send {send[k]} s", str(path)
        )
    out: Packets = {}
    for e, (s, t) in enumerate(names):
        pick = idx == e
        if pick.any():
            out[(s, t)] = (send[pick], recv[pick])
    if not out:
        raise ScenarioError(where, "the trace holds no packets", str(path))
    return out
