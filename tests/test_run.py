"""``run_scenario`` on short paper runs: what it writes, its summary, variants and refusals.

The runs here are a few hundred steps long; signals and interruptions are covered by
``test_reliability.py``, the helper process by ``test_outputs.py``.
"""

from __future__ import annotations

import dataclasses
import json

import pytest
from conftest import shortened

from toolkit.errors import ScenarioError
from toolkit.records.record import Record
from toolkit.run import COMPENSATION_CHOICES, RunOptions, RunSummary, run_scenario, variants
from toolkit.scenario import ConstraintSpec, CurveSpec
from toolkit.viz.plotting import FORMATS

SHORT = 0.2
"""Horizon of the runs [s]."""


def no_nan(text: str):
    """``json.loads`` that refuses NaN and infinities (strict JSON)."""

    def refuse(constant):
        raise AssertionError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def barrier_fault(paper):
    """The paper team at rest inside a 0.05 rad envelope: Z1 reaches a barrier at once."""
    c = ConstraintSpec("envelope", CurveSpec(0.05, 0.0, 0.0), CurveSpec(0.05, 0.0, 0.0))
    followers = tuple(dataclasses.replace(f, q0=(0.0, 0.0)) for f in paper.followers)
    return dataclasses.replace(shortened(paper, SHORT), constraint=c, followers=followers)


# ----------------------------------------------------------------------------- variants


def test_variants_pair_every_law_with_each_compensation(paper):
    laws = list(paper.controller.laws)
    assert paper.observer.compensate_value is False
    assert variants(paper, None, "scenario") == [(law, False) for law in laws]
    assert variants(paper, ["sign"], "off") == [("sign", False)]
    assert variants(paper, ["algorithm2"], "on") == [("algorithm2", True)]
    assert variants(paper, ["algorithm1", "algorithm2"], "both") == [
        ("algorithm1", False),
        ("algorithm2", False),
        ("algorithm1", True),
        ("algorithm2", True),
    ]
    assert variants(paper.with_run(compensate=True), ["sign"], "scenario") == [("sign", True)]


def test_variants_keep_the_scenarios_way_of_advancing_packets(paper):
    age = paper.with_run(compensate="age")
    assert variants(age, ["algorithm1"], "scenario") == [("algorithm1", "age")]
    assert variants(age, ["algorithm1"], "on") == [("algorithm1", "age")]
    assert variants(age, ["algorithm1"], "both") == [("algorithm1", False), ("algorithm1", "age")]
    assert variants(age, ["algorithm1"], "off") == [("algorithm1", False)]


def test_an_unknown_compensation_choice_is_refused_naming_it_and_the_choices(paper):
    with pytest.raises(ValueError, match="'sometimes'") as err:
        variants(paper, None, "sometimes")
    assert all(c in str(err.value) for c in COMPENSATION_CHOICES)


def test_an_unknown_compensation_choice_is_a_scenario_error(paper, tmp_path):
    with pytest.raises(ScenarioError):
        run_scenario(paper, RunOptions(tmp_path / "o", compensation="sometimes"))


# ----------------------------------------------------------------------------- refusals


@pytest.mark.parametrize(
    "name", ["../up", "/abs", ".hidden", "a\\b", "nul\0", "tab\tname", "x" * 101]
)
def test_a_name_that_is_no_plain_file_name_is_refused_with_its_value(paper, tmp_path, name):
    with pytest.raises(ScenarioError, match="plain file name") as err:
        run_scenario(dataclasses.replace(paper, name=name), RunOptions(tmp_path / "o"))
    assert err.value.field == "name" and err.value.value == name
    assert not (tmp_path / "o").exists()  # refused before anything is written


def test_a_name_of_100_characters_is_a_plain_file_name(paper, tmp_path):
    name = "n" * 100
    sc = dataclasses.replace(shortened(paper, 0.01), name=name)
    summary = run_scenario(
        sc, RunOptions(tmp_path, laws=["algorithm1"], figures=False, replay=False)
    )
    assert summary.runs[0].record_path == tmp_path / f"{name}_algorithm1.npz"
    assert summary.runs[0].record_path.is_file()


def test_an_unknown_figure_format_is_refused_before_anything_is_written(paper, tmp_path):
    with pytest.raises(ScenarioError) as err:
        run_scenario(paper, RunOptions(tmp_path / "o", figure_format="jpg"))
    assert err.value.field == "--format" and err.value.value == "jpg"
    assert all(f in str(err.value) for f in FORMATS)
    assert not (tmp_path / "o").exists()


def test_an_unknown_law_is_refused_naming_it(paper, tmp_path):
    with pytest.raises(ScenarioError, match="unknown law") as err:
        run_scenario(
            paper, RunOptions(tmp_path / "o", laws=["algorithm9"], figures=False, replay=False)
        )
    assert err.value.value == "algorithm9"
    assert not list(tmp_path.rglob("*.npz"))


def test_an_unknown_second_law_is_refused_before_the_first_runs(paper, tmp_path):
    sc = shortened(paper, 0.01)
    with pytest.raises(ScenarioError, match="unknown law"):
        run_scenario(
            sc, RunOptions(tmp_path / "o", laws=["algorithm1", "algorithm9"], figures=False,
                           replay=False)
        )  # fmt: skip
    assert not (tmp_path / "o").exists()


# ----------------------------------------------------------------------------- outputs


def test_a_short_run_writes_records_metrics_and_report(paper, tmp_path):
    out = tmp_path / "out"
    lines: list[str] = []
    laws = ["algorithm1", "algorithm2"]
    summary = run_scenario(
        shortened(paper, SHORT),
        RunOptions(out, laws=laws, figures=False, replay=False, log=lines.append),
    )
    assert isinstance(summary, RunSummary)
    labels = ["paper_algorithm1", "paper_algorithm2"]
    assert [r.label for r in summary.runs] == labels
    assert summary.ok and summary.interrupted is None and summary.comparison == ()
    assert summary.metrics_path == out / "metrics.json"
    assert summary.report_path == out / "report.md"
    for run, law in zip(summary.runs, laws, strict=True):
        assert run.record_path == out / f"{run.label}.npz"
        assert run.folder == out / run.label and run.folder.is_dir()
        assert run.files == (run.record_path,)  # no figures, no replay
        assert run.fault is None
        assert (run.metrics.law, run.metrics.status) == (law, "complete")
        assert run.metrics.duration == pytest.approx(SHORT)
        record = Record.load(run.record_path)
        assert (record.meta.law, record.meta.status) == (law, "complete")
        assert record.t[-1] == pytest.approx(SHORT)
    metrics = no_nan(summary.metrics_path.read_text())
    assert list(metrics) == labels
    for run in summary.runs:
        assert metrics[run.label]["law"] == run.metrics.law and metrics[run.label]["fault"] is None
        assert metrics[run.label]["barrier_violations"] == 0
    report = summary.report_path.read_text()
    assert all(label in report for label in labels)
    # every file complete, no temporary left behind
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [*labels, *(f"{label}.npz" for label in labels), "metrics.json", "report.md"]
    )
    said = [ln for ln in lines if not ln.startswith(" ")]
    assert [ln.split(":")[0] for ln in said] == labels
    assert all(" complete in " in ln and str(out) in ln for ln in said)


def test_both_compensations_are_run_and_labelled(paper, tmp_path):
    sc = shortened(paper, 0.05).with_run(compensate="age")
    summary = run_scenario(
        sc,
        RunOptions(tmp_path, laws=["algorithm2"], compensation="both", figures=False, replay=False),
    )
    assert [r.label for r in summary.runs] == ["paper_algorithm2", "paper_algorithm2_age"]
    plain, age = (Record.load(r.record_path).meta for r in summary.runs)
    assert plain.compensate is False and age.compensate is True
    assert [r.metrics.compensate for r in summary.runs] == [False, True]
    on = run_scenario(shortened(paper, 0.05), RunOptions(tmp_path / "on", laws=["sign"],
                      compensation="on", figures=False, replay=False))  # fmt: skip
    assert [r.label for r in on.runs] == ["paper_sign_comp"]


def test_faults_are_reported_and_the_next_law_still_runs(paper, tmp_path):
    lines: list[str] = []
    summary = run_scenario(
        barrier_fault(paper),
        RunOptions(
            tmp_path,
            laws=["algorithm1", "algorithm2"],
            figures=False,
            replay=False,
            log=lines.append,
        ),
    )
    assert not summary.ok and summary.interrupted is None
    assert [r.label for r in summary.runs] == ["paper_algorithm1", "paper_algorithm2"]
    metrics = no_nan(summary.metrics_path.read_text())
    for run in summary.runs:
        assert run.metrics.status == "fault" and run.fault is not None
        assert run.fault.kind == "barrier" and 0 < run.fault.time < SHORT
        assert run.metrics.barrier_violations >= 1
        assert metrics[run.label]["fault"] == run.fault.to_dict()
        assert metrics[run.label]["status"] == "fault"
        assert f"  fault: {run.fault.message} at t = {run.fault.time:.3f} s" in lines
        assert Record.load(run.record_path).meta.status == "fault"
    assert "barrier" in summary.report_path.read_text()


def test_faults_a_run_continues_past_are_each_said_once(paper, tmp_path):
    sim = {"max_saturation": 0.002, "on_fault": "continue"}
    lines: list[str] = []
    summary = run_scenario(
        shortened(paper, 0.03, **sim),
        RunOptions(tmp_path, laws=["algorithm2"], figures=False, replay=False, log=lines.append),
    )
    (run,) = summary.runs
    assert summary.ok and run.fault is None and run.metrics.status == "complete"
    faults = Record.load(run.record_path).meta.faults
    assert faults and all(f.kind == "saturation" for f in faults)
    continued = [ln for ln in lines if ln.startswith("  fault (continued): ")]
    assert continued == [f"  fault (continued): {f.message} at t = {f.time:.3f} s" for f in faults]


def test_progress_says_the_path_and_each_phase(paper, tmp_path):
    lines: list[str] = []
    run_scenario(
        shortened(paper, 0.02),
        RunOptions(
            tmp_path,
            laws=["algorithm1"],
            figures=False,
            replay=False,
            progress=True,
            log=lines.append,
        ),
    )
    assert lines[0].startswith("forward dynamics: ")
    assert any(ln.startswith("  saved paper_algorithm1.npz in ") for ln in lines)
    quiet: list[str] = []
    run_scenario(shortened(paper, 0.02), RunOptions(tmp_path / "q", laws=["algorithm1"],
                 figures=False, replay=False, log=quiet.append))  # fmt: skip
    assert not any(ln.startswith(("forward dynamics", "  saved")) for ln in quiet)


def test_the_callback_sees_each_run_from_its_start(paper, tmp_path):
    seen: list[float] = []
    run_scenario(
        shortened(paper, 0.2),
        RunOptions(
            tmp_path,
            laws=["algorithm1", "sign"],
            figures=False,
            replay=False,
            callback=lambda t, _q: seen.append(t),
        ),
    )
    restarts = [k for k in range(1, len(seen)) if seen[k] < seen[k - 1]]
    assert len(restarts) == 1  # time runs forward within a run, and starts again once
    assert seen[0] < 0.05 and seen[restarts[0]] < 0.05  # each run reported from its start
    assert 0.15 < seen[restarts[0] - 1] <= 0.2 and 0.15 < seen[-1] <= 0.2  # to its end


@pytest.mark.slow  # drawing a run's figures: about 5-10 s
def test_figures_are_written_in_the_format_asked(paper, tmp_path):
    summary = run_scenario(
        shortened(paper, SHORT, record_every=4),
        RunOptions(tmp_path, laws=["algorithm2"], replay=False, figure_format="svg", helper=False),
    )
    (run,) = summary.runs
    figures = run.files[1:]
    assert figures and all(f.suffix == ".svg" and f.parent == run.folder for f in figures)
    assert all(f.is_file() and f.read_bytes().startswith(b"<?xml") for f in figures)
    assert sorted(run.folder.iterdir()) == sorted(figures)
    assert summary.comparison == ()  # one run: nothing to compare (two or more: test_cli.py)


def test_a_missing_package_root_skips_the_replay_with_one_warning(paper, tmp_path):
    """package:// meshes and no --package-dir: the runs go on, the replay is skipped."""
    from toolkit.plant.robot import BUILTIN_ROBOTS
    from toolkit.urdf_gen import arm_urdf_text

    text = arm_urdf_text(BUILTIN_ROBOTS["follower_1"])
    mesh = '<visual><geometry><mesh filename="package://nowhere/m.stl"/></geometry></visual>'
    text = text.replace("</inertial>", "</inertial>" + mesh, 1)
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(text, encoding="utf-8")
    first = dataclasses.replace(paper.followers[0], source=str(urdf), kind="urdf")
    followers = (first, *paper.followers[1:])
    sc = dataclasses.replace(shortened(paper, SHORT), followers=followers)
    lines: list[str] = []
    summary = run_scenario(
        sc, RunOptions(tmp_path / "out", laws=["algorithm2"], figures=False, log=lines.append)
    )
    assert summary.ok and summary.runs[0].files == (summary.runs[0].record_path,)
    warned = [ln for ln in lines if ln.startswith("warning:")]
    assert (
        len(warned) == 1 and "--package-dir DIR" in warned[0] and "replay is skipped" in warned[0]
    )
