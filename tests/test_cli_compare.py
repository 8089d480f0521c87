"""``elteam compare``: the table on stdout, the overlay figure, one line for a bad file."""

from __future__ import annotations

import numpy as np

from toolkit.cli import main
from toolkit.records.record import Record


def _save(path, scale: float):
    t = np.linspace(0, 1, 101)
    meta = {"followers": ["f1", "f2"], "joint_offsets": [0, 2, 4], "status": "complete"}
    q = scale * np.c_[np.sin(t), np.cos(t), t, t**2]
    return Record({"t": t, "q": q, "Z1": 0.1 * q}, meta).save(path)


def test_compare_prints_the_table_and_writes_the_figure(tmp_path, capsys):
    a, b = _save(tmp_path / "a.npz", 1.0), _save(tmp_path / "b.npz", 1.5)
    assert main(["compare", str(a), str(b), "--out", str(tmp_path / "cmp")]) == 0
    out = capsys.readouterr().out
    assert "max|Δq| [rad]" in out and "f2" in out and "0.5" in out  # max |q_a - q_b| of f2: 0.5
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 1000


def test_compare_of_a_missing_file_is_one_line_and_exit_2(tmp_path, capsys):
    a = _save(tmp_path / "a.npz", 1.0)
    assert main(["compare", str(a), str(tmp_path / "none.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such results file" in err
