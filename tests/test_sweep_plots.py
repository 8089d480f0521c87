"""Sweep summary plots: each drawn only when its axis is swept (toolkit.sweep.plots)."""

from __future__ import annotations

import math

from toolkit.cli import main
from toolkit.sweep import FIGURES, parse_sweep, read_table, write_sweep_figures

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def rows(axis: str, values: list, laws=("algorithm1",)) -> list[dict]:
    """Synthetic table rows: per law and value, one success and one barrier fault."""
    out = []
    for law in laws:
        for k, v in enumerate(values):
            ok = {"status": "complete", "fault_kind": None, "rms_z1_tail": 0.01 * (k + 1),
                  "leader_error_tail": 0.02 * (k + 1)}  # fmt: skip
            bad = {"status": "fault", "fault_kind": "barrier", "rms_z1_tail": math.nan,
                   "leader_error_tail": math.nan}  # fmt: skip
            out += [{"controller.law": law, axis: v, **ok}, {"controller.law": law, axis: v, **bad}]
    return out


def is_png(path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == PNG_MAGIC


def test_error_against_delay_for_a_swept_delay(tmp_path):
    spec = parse_sweep(
        {"grid": {"graph.delay": [0.0, 0.5], "controller.law": ["algorithm1", "sign"]}}
    )
    files = write_sweep_figures(
        spec, rows("graph.delay", [0.0, 0.5], ("algorithm1", "sign")), tmp_path
    )
    assert [f.name for f in files] == ["error_vs_delay.png"]
    assert all(is_png(f) for f in files)


def test_violations_against_a_swept_or_drawn_disturbance(tmp_path):
    (tmp_path / "grid").mkdir()
    (tmp_path / "drawn").mkdir()
    grid = parse_sweep({"grid": {"sim.disturbance": [0.0, 0.1]}})
    files = write_sweep_figures(grid, rows("sim.disturbance", [0.0, 0.1]), tmp_path / "grid")
    assert [f.name for f in files] == ["violations_vs_disturbance.png"] and is_png(files[0])
    drawn = parse_sweep({"random": {"sim.disturbance": {"uniform": [0.0, 0.2]}}})
    values = [0.0, 0.03, 0.07, 0.11, 0.2]
    files = write_sweep_figures(drawn, rows("sim.disturbance", values), tmp_path / "drawn")
    assert [f.name for f in files] == ["violations_vs_disturbance.png"] and is_png(files[0])


def test_no_figure_without_its_axis_or_without_rows(tmp_path):
    laws = parse_sweep({"grid": {"controller.law": ["algorithm1", "sign"]}})
    assert write_sweep_figures(laws, rows("controller.law", ["algorithm1", "sign"]), tmp_path) == []
    delay = parse_sweep({"grid": {"graph.delay": [0.0, 0.5]}})
    assert write_sweep_figures(delay, [], tmp_path) == []
    # delay models (jitter) have no single delay to put on an axis
    model = {"kind": "uniform", "low": 0.3, "high": 0.7}
    jitter = parse_sweep({"grid": {"graph.delay": [0.0, model]}})
    assert write_sweep_figures(jitter, rows("graph.delay", [0.0, model]), tmp_path) == []
    assert not any((tmp_path / name).exists() for name in FIGURES)


def test_cli_sweep_writes_table_summary_and_plots(tmp_path, capsys):
    spec_path = tmp_path / "study.toml"
    spec_path.write_text(
        'name = "study"\nseed = 3\n[set]\n"sim.horizon" = 0.2\n'
        '[grid]\n"graph.delay" = [0.0, 0.25]\n"observer.compensate" = [false, true]\n'
        '"sim.disturbance" = [0.0, 0.1]\n'
    )
    assert main(["sweep", str(spec_path), "--dry-run"]) == 0
    assert "8 runs = 2 x 2 x 2 x 1 replicates" in capsys.readouterr().out
    out = tmp_path / "out"
    rc = main(["sweep", str(spec_path), "--out", str(out), "--workers", "0", "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "graph.delay" in text and "success" in text and "lead.err p95" in text
    for name in ("runs.csv", "sweep.json", "summary.md", "error_vs_delay.png"):
        assert (out / name).is_file(), name
    assert (out / "violations_vs_disturbance.png").is_file()
    assert len(read_table(out / "runs.csv")) == 8
    assert main(["sweep", str(spec_path), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    assert "0 runs written (0 failed), 8 resumed" in capsys.readouterr().out
