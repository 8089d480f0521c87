"""Sweep specs: expansion, special paths, field errors, limits (sweep.spec, .parse, .paths)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from test_sweep import small

from toolkit.cli import main
from toolkit.errors import ScenarioError
from toolkit.sweep import load_sweep, parse_sweep

ROOT = Path(__file__).resolve().parents[1]


def test_expansion_is_deterministic_with_common_random_numbers():
    a, b = parse_sweep(small()), parse_sweep(small())
    runs_a, runs_b = list(a.runs()), list(b.runs())
    assert a.n_runs == len(runs_a) == 8
    assert [r.run_id for r in runs_a] == [r.run_id for r in runs_b]
    assert len({r.run_id for r in runs_a}) == 8
    q0 = [np.array([f["q0"] for f in r.data["followers"]]) for r in runs_a]
    # replicate-major: the 4 grid points of a replicate share its draws, replicates differ
    assert all(np.array_equal(q0[0], q) for q in q0[1:4])
    assert not np.allclose(q0[0], q0[4])
    paper_q0 = np.array([f["q0"] for f in a.base["followers"]])
    assert 0 < np.abs(q0[0] - paper_q0).max() < 0.3
    # another seed gives other draws and other ids
    c = parse_sweep(small(seed=8))
    assert {r.run_id for r in c.runs()}.isdisjoint(r.run_id for r in runs_a)


def test_special_paths_delay_topology_and_follower_names():
    spec = parse_sweep(
        {
            "set": {"followers.f3.qd0": [0.1, 0.0], "controller.gains.*.k1": 12.0},
            "grid": {"graph.topology": ["paper", "chain"], "graph.delay": [0.2]},
            "topologies": {
                "paper": [["leader", "f1"], ["leader", "f2"], ["f1", "f3"], ["f2", "f4"]],
                "chain": [["leader", "f1"], ["f1", "f2"], ["f2", "f3"], ["f3", "f4", 0.7]],
            },
        }
    )
    runs = list(spec.runs())
    assert spec.base["followers"][2]["qd0"] == [0.1, 0.0]
    assert {g["k1"] for g in spec.base["controller"]["gains"].values()} == {12.0}
    chain = runs[1].data["graph"]["edges"]
    assert [(e["from"], e["to"]) for e in chain][-1] == ("f3", "f4")
    assert {e["delay"] for e in chain} == {0.2}  # the swept delay applies to every edge


@pytest.mark.parametrize(
    ("spec", "field"),
    [
        ({"grid": {"sim.nonexistent": [1.0]}}, 'grid."sim.nonexistent"'),
        ({"grid": {"graph.delay": [0.0, 0.0005]}}, 'grid."graph.delay"[1]: graph.edges[0].delay'),
        ({"grid": {"controller.law": ["algorithm9"]}}, 'grid."controller.law"[0]: controller.law'),
        ({"random": {"sim.disturbance": {"gauss": 1}}}, 'random."sim.disturbance"'),
        ({"random": {"controller.law": {"normal": 0.1}}}, 'random."controller.law"'),
        ({"metrics": ["rms_z9"]}, "metrics[0]"),
        ({"grid": {"followers.*.mass_scale": [1.0, -2.0]}}, "followers[0].mass_scale"),
        ({"grid": {"graph.topology": ["ring"]}}, 'grid."graph.topology"[0]'),
        ({"seed": -1}, "seed"),
        ({"griid": {}}, "griid"),
    ],
)
def test_bad_spec_fields_are_named(spec, field):
    with pytest.raises(ScenarioError) as err:
        parse_sweep(spec)
    assert field in err.value.field


def test_example_delay_study_expands_as_documented():
    spec = load_sweep(ROOT / "examples" / "delay_study.toml")
    assert spec.n_runs == 7 * 3 * 2 * 8
    assert spec.base["sim"]["horizon"] == 20.0
    assert os.path.isdir(spec.base_dir) or spec.base_dir == "."


@pytest.mark.parametrize("name", ["..", ".", ".hidden", "a/b", "x" * 101, ""])
def test_sweep_names_must_be_plain_file_names(name):
    with pytest.raises(ScenarioError) as err:
        parse_sweep({"name": name})
    assert err.value.field == "name"


def test_a_ten_million_run_spec_is_refused_at_once():
    with pytest.raises(ScenarioError, match="more than 100000; split the study"):
        parse_sweep({"replicates": 1_000_000, "grid": {"controller.law": ["sign", "algorithm1"]}})


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("seed = " + "9" * 5000, "too long"),
        ("seed = 1" + "0" * 400, "seed"),
        ('[set]\n"controller.gains.algorithm1.k1" = 1' + "0" * 400, "beyond"),
        ('[set]\n"sim.horizon" = ' + "[" * 3000 + "]" * 3000, "nested"),
        ('[set]\n"sim.horizon" = ' + "[" * 20 + "1" + "]" * 20, "nested more than"),
    ],
)
def test_hostile_spec_numbers_and_nesting_are_one_line_errors(text, match, tmp_path, capsys):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=match):
        load_sweep(path)
    assert main(["sweep", str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_huge_spec_file_is_refused_before_it_is_parsed(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text("# " + "x" * (2 * 2**20))
    with pytest.raises(ScenarioError, match="larger than a sweep spec may be"):
        load_sweep(path)


def test_old_metric_names_say_what_they_became():
    with pytest.raises(ScenarioError, match="renamed 'rms_z1_steady'"):
        parse_sweep({"name": "x", "base": "paper", "metrics": ["rms_z1_after_10s"]})
