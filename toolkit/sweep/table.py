"""``runs.csv``, the sweep's table: append-only, one fsynced row per run, lists as columns.

The table is opened without following symbolic links (:func:`toolkit.files.open_nofollow`).

A value that is a list (a per-joint metric such as ``max_z1_transient``, a drawn
``q0``) gets one real column per element, named with 1-based indices:
``max_z1_transient[1]``, ``max_z1_transient[2]``, and ``followers.*.q0[2][1]``
(follower 2, joint 1) for nested lists. So a spreadsheet or
``pandas.read_csv("runs.csv")`` sees numbers, not JSON strings. The shape of each
list column (its *layout*) is fixed when the sweep starts; a value whose shape
does not fit it (a ragged list) is written as JSON in the column's first cell.

:func:`read_table` reassembles the lists, so rows read back carry the values that
were written.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import ScenarioError
from toolkit.files import open_nofollow, refuse_symlink, write_text

TEXT_COLUMNS = ("run_id", "status", "fault_kind", "fault_message")
"""Columns read back as text, never as numbers."""

TABLE = "runs.csv"
MAX_TABLE_BYTES = 512 * 2**20
"""Largest ``runs.csv`` a resume reads [bytes]: 10⁵ runs (the most a sweep may have) of
a few kB each, read whole before anything of it is used."""
"""The table's file name in a sweep folder."""

_INDEX = re.compile(r"^(.*?)((?:\[\d+\])+)$")


def format_cell(v: Any) -> str:
    """One value as a CSV cell: ``""`` for ``None``, ``true``/``false``, ``repr`` of a
    float (exact), one-line text, else compact JSON (lists, tables)."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | str):
        return str(v).replace("\r", " ").replace("\n", " ")
    if isinstance(v, float):
        return repr(v)
    return json.dumps(v, allow_nan=True, separators=(",", ":"))


def _uncell(s: str) -> Any:
    if s == "":
        return None
    if s in ("true", "false"):
        return s == "true"
    for conv in (int, float, json.loads):
        with contextlib.suppress(ValueError):
            return conv(s)
    return s


def shape_of(values: Sequence[Any]) -> tuple[int, ...]:
    """The common list shape of ``values``; ``()`` for scalars, mixed shapes or ragged lists."""
    shapes = set()
    for v in values:
        if not isinstance(v, list):
            shapes.add(())
            continue
        try:
            with np.errstate(all="ignore"):
                shapes.add(np.asarray(v, dtype=object).shape if _rectangular(v) else None)
        except ValueError:
            shapes.add(None)
    if len(shapes) != 1 or None in shapes:
        return ()
    return shapes.pop()


def _rectangular(v: Any) -> bool:
    if not isinstance(v, list):
        return True
    if not v:
        return False
    kinds = {isinstance(x, list) for x in v}
    if kinds == {True}:
        return len({len(x) for x in v}) == 1 and all(_rectangular(x) for x in v)
    return kinds == {False}


def table_columns(columns: Sequence[str], layout: Mapping[str, tuple[int, ...]]) -> list[str]:
    """The CSV header: each list column expanded to one column per element."""
    out = []
    for c in columns:
        shape = layout.get(c, ())
        if not shape:
            out.append(c)
        else:
            out += [c + "".join(f"[{k + 1}]" for k in idx) for idx in np.ndindex(*shape)]
    return out


def _flatten(v: Any, shape: tuple[int, ...]) -> list[str]:
    size = math.prod(shape)
    if v is None:
        return [""] * size
    if isinstance(v, list) and _rectangular(v) and np.asarray(v, dtype=object).shape == shape:
        return [format_cell(x) for x in np.asarray(v, dtype=object).reshape(-1).tolist()]
    return [format_cell(v), *[""] * (size - 1)]  # does not fit the layout: JSON in the first cell


class RunTable:
    """``runs.csv`` open for appending: header once, one flushed and fsynced line per run.

    Args:
        path: The table file (opened without following symbolic links).
        columns: Logical columns (:attr:`~toolkit.sweep.spec.SweepSpec.columns`).
        layout: Shape of each list column (:attr:`~toolkit.sweep.spec.SweepSpec.layout`).

    Raises:
        ScenarioError: The file exists with another header (another sweep's table).
    """

    def __init__(
        self,
        path: Path,
        columns: Sequence[str],
        layout: Mapping[str, tuple[int, ...]] | None = None,
    ) -> None:
        self.path = path
        self.columns = list(columns)
        self.layout = dict(layout or {})
        header = table_columns(self.columns, self.layout)
        refuse_symlink(path, "file")
        if path.is_file() and path.stat().st_size:
            _drop_torn_line(path)
            with open_nofollow(path, "r") as fh:
                old = next(csv.reader(fh), None)
            if old != header:
                raise ScenarioError(
                    "--out",
                    f"{path} was written by a sweep with other axes or metrics; "
                    "use another output folder",
                    old,
                )
            self._fh = open_nofollow(path, "a")
            self._csv = csv.writer(self._fh)
        else:
            self._fh = open_nofollow(path, "w")
            self._csv = csv.writer(self._fh)
            self._write(header)

    def _write(self, cells: Sequence[str]) -> None:
        self._csv.writerow(cells)
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def write(self, row: Mapping[str, Any]) -> None:
        """Append one run's row (missing columns are empty), flushed and fsynced."""
        cells: list[str] = []
        for c in self.columns:
            shape = self.layout.get(c, ())
            cells += _flatten(row.get(c), shape) if shape else [format_cell(row.get(c))]
        self._write(cells)

    def close(self) -> None:
        """Close the file."""
        self._fh.close()


def _drop_torn_line(path: Path) -> None:
    """Cut a last line that a crash left without its newline."""
    with open_nofollow(path, "rb+") as fh:
        data = fh.read()
        if data and not data.endswith(b"\n"):
            fh.truncate(data.rfind(b"\n") + 1)


def _groups(header: Sequence[str]) -> list[tuple[str, list[int], tuple[int, ...]]]:
    """``(column, cell positions, shape)`` for each logical column of a header."""
    out: list[tuple[str, list[int], list[tuple[int, ...]]]] = []
    for k, name in enumerate(header):
        m = _INDEX.match(name)
        base, idx = (
            (m.group(1), tuple(int(x) for x in re.findall(r"\d+", m.group(2))))
            if m
            else (
                name,
                (),
            )
        )
        if out and out[-1][0] == base and idx:
            out[-1][1].append(k)
            out[-1][2].append(idx)
        else:
            out.append((base, [k], [idx] if idx else []))
    return [(b, pos, tuple(max(i[d] for i in idx) for d in range(len(idx[0]))) if idx else ())
            for b, pos, idx in out]  # fmt: skip


def read_table(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Rows of a ``runs.csv``, values decoded (numbers, booleans, strings), lists reassembled."""
    path = Path(path)
    refuse_symlink(path, "file")
    if not path.is_file():
        return []
    with open_nofollow(path, "r") as fh:
        lines = fh.read().splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]
    reader = csv.reader(lines)
    header = next(reader, None)
    if not header:
        return []
    groups = _groups(header)
    rows = []
    for cells in reader:
        if len(cells) != len(header):
            continue
        row: dict[str, Any] = {}
        for name, pos, shape in groups:
            if not shape:
                v = cells[pos[0]]
                row[name] = (v or None) if name in TEXT_COLUMNS else _uncell(v)
                continue
            vals = [_uncell(cells[p]) for p in pos]
            if all(v is None for v in vals):
                row[name] = None
            elif isinstance(vals[0], list) and all(v is None for v in vals[1:]):
                row[name] = vals[0]  # a value that did not fit the layout, as JSON
            else:
                row[name] = np.asarray(vals, dtype=object).reshape(shape).tolist()
        rows.append(row)
    return rows


def resume_table(path: Path, columns: Sequence[str]) -> set[str]:
    """Ids of the runs already in the table (none if it is missing or empty).

    ``columns`` is the expected header (:attr:`~toolkit.sweep.spec.SweepSpec.table_header`).

    Rewrites the table without ``crash`` rows (so they are redone), malformed rows,
    and repeated run ids (the first row of an id is kept).
    """
    refuse_symlink(path, "file")
    if not path.is_file() or not path.stat().st_size:
        return set()
    if (size := path.stat().st_size) > MAX_TABLE_BYTES:
        raise ScenarioError(
            "--out",
            f"{path} is {size} bytes, more than a sweep's table may be ({MAX_TABLE_BYTES}); "
            "use another output folder",
            size,
        )
    _drop_torn_line(path)
    with open_nofollow(path, "r") as fh:
        lines = list(csv.reader(fh))
    if lines[0] != list(columns):
        raise ScenarioError(
            "--out",
            f"{path} was written by a sweep with other axes or metrics; use another output folder",
            lines[0],
        )
    status = columns.index("status")
    keep = [cells for cells in lines[1:] if len(cells) == len(columns)]
    kept, seen = [], set()
    for cells in keep:
        if cells[status] != "crash" and cells[0] not in seen:
            seen.add(cells[0])
            kept.append(cells)
    if len(kept) != len(lines) - 1:  # rewrite without crashed or malformed rows
        buf = io.StringIO(newline="")
        csv.writer(buf).writerows([lines[0], *kept])
        write_text(path, buf.getvalue())
    return {cells[0] for cells in kept}
