"""toolkit.bench.figure: µs per step against team size, drawn from the bench's results."""

from __future__ import annotations

import json

import pytest

from toolkit.bench.figure import PAIRINGS, pairing_figure, read_results, write_figure
from toolkit.bench.rows import MJ_COMPILED, MJ_STAGES, NATIVE_FLOOR, TOOLKIT, TOOLKIT_ONCE
from toolkit.cli import main
from toolkit.errors import OutputError, RecordError


def results(variants=(TOOLKIT, MJ_STAGES, TOOLKIT_ONCE, MJ_COMPILED, NATIVE_FLOOR)) -> dict:
    rows = [  # made-up figures, a different one for every team, size and variant
        {"team": team, "n": n, "variant": v, "us_per_step": (k + 1) * n * scale}
        for team, sizes, scale in (("2-link", (4, 16, 64), 2), ("ur5", (4,), 3))
        for n in sizes
        for k, v in enumerate(variants)
    ]  # fmt: skip
    meta = {"date": "2026-12-24T05:00:00", "cpus": 2, "load_average": [0.5, 0.6, 0.7],
            "dynamics": "native"}  # fmt: skip
    return {"meta": meta, "rows": rows}


def test_each_pairing_has_its_two_variants_per_team_and_the_floor():
    fig = pairing_figure(results())
    axes = fig.get_axes()
    for ax, (title, (ours, theirs)) in zip(axes, PAIRINGS, strict=True):
        assert ax.get_title() == f"{title}\n{ours}  vs  {theirs}"
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        assert set(lines) == {f"{v}, {t}" for v in ("toolkit", "MuJoCo", NATIVE_FLOOR)
                              for t in ("2-link", "ur5")}  # fmt: skip
        x, _ = lines["toolkit, 2-link"].get_data()
        assert list(x) == [4, 16, 64]
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert "2 cores, load 0.50" in fig.texts[0].get_text()


def test_the_points_are_the_rows_us_per_step():
    data = results()
    fig = pairing_figure(data)
    lines = {ln.get_label(): ln for ln in fig.get_axes()[1].get_lines()}
    x, y = lines["MuJoCo, ur5"].get_data()
    want = [r["us_per_step"] for r in data["rows"]
            if r["team"] == "ur5" and r["variant"] == MJ_COMPILED]  # fmt: skip
    assert list(x) == [4] and list(y) == want


def test_a_pairing_missing_from_the_results_says_so():
    fig = pairing_figure(results(variants=(TOOLKIT, MJ_STAGES)))
    once = fig.get_axes()[1]
    assert not once.get_lines() and once.texts[0].get_text() == "not in these results"


def test_cli_draws_from_saved_results_and_refuses_bad_input(tmp_path, capsys):
    saved = tmp_path / "bench.json"
    saved.write_text(json.dumps(results()))
    out = tmp_path / "per_step.png"
    assert main(["bench", "--from-json", str(saved), "--figure", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    assert main(["bench", "--from-json", str(saved)]) == 2
    assert "give --figure FILE" in capsys.readouterr().err
    (tmp_path / "other.json").write_text('{"deploy": []}')
    with pytest.raises(RecordError, match="no 'rows' list"):
        read_results(tmp_path / "other.json")
    with pytest.raises(RecordError, match="no such bench results file"):
        read_results(tmp_path / "missing.json")
    with pytest.raises(OutputError, match=r"\.png, \.svg, \.pdf"):
        write_figure(results(), tmp_path / "per_step.gif")
