"""Sweep specs: expansion, special paths, field errors, limits (sweep.spec, .parse); the
dotted paths into a scenario, setting values and random draws (sweep.spec)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from test_sweep import small

from toolkit.cli import main
from toolkit.errors import ScenarioError
from toolkit.sweep import load_sweep, parse_sweep
from toolkit.sweep.spec import RandomAxis, axis_key, digest, draw_axis, path_leaves, set_path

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


# ----------------------------------------------------------------------------- paths


def data():
    return {
        "sim": {"horizon": 1.0},
        "graph": {"edges": [{"from": "leader", "to": "f1", "delay": 0.5}]},
        "followers": [
            {"name": "f1", "q0": [0.1, 0.2]},
            {"name": "f2", "q0": [0.3, 0.4]},
        ],
        "controller": {"gains": {"algorithm1": {"k1": 1.0}, "sign": {"k1": 2.0, "k2": 3.0}}},
    }


def test_selection_by_index_name_and_star():
    d = data()
    assert [c[k] for c, k in path_leaves(d, "followers.1.q0", "w")] == [[0.3, 0.4]]
    assert [c[k] for c, k in path_leaves(d, "followers.f1.q0", "w")] == [[0.1, 0.2]]
    assert len(path_leaves(d, "followers.*.q0", "w")) == 2
    assert [c[k] for c, k in path_leaves(d, "controller.gains.*.k2", "w")] == [3.0]
    assert [c[k] for c, k in path_leaves(d, "graph.delay", "w")] == [0.5]


@pytest.mark.parametrize(
    ("path", "match"),
    [
        ("sim.nothing", "no such scenario field 'nothing'"),
        ("followers.7.q0", "index 7 out of range"),
        ("followers.f9.q0", "no entry named 'f9'"),
        ("sim.horizon.x", "not a table or list"),
        ("sim..horizon", "not a dotted path"),
        ("sim.mass_scale", "mass_scale is a follower field"),
    ],
)
def test_a_bad_path_says_what_is_wrong_where(path, match):
    with pytest.raises(ScenarioError, match=match) as info:
        path_leaves(data(), path, f'grid."{path}"')
    assert info.value.field == f'grid."{path}"'


def test_apply_sets_every_match_with_its_own_copy():
    d = data()
    set_path(d, "followers.*.q0", [0.0, 0.0], {})
    d["followers"][0]["q0"][0] = 9.0
    assert d["followers"][1]["q0"] == [0.0, 0.0]


def test_apply_of_a_topology_replaces_the_edges():
    d = data()
    chain = ({"from": "leader", "to": "f2", "delay": 0.1},)
    set_path(d, "graph.topology", "chain", {"chain": chain})
    assert d["graph"]["edges"] == [{"from": "leader", "to": "f2", "delay": 0.1}]
    with pytest.raises(ScenarioError, match="unknown topology"):
        set_path(d, "graph.topology", "ring", {"chain": chain})


def test_draws_keep_shapes_and_repeat_with_the_seed():
    axis = RandomAxis("followers.*.q0", "normal", (0.1,))
    a, b = data(), data()
    drawn_a = draw_axis(a, axis, np.random.default_rng(3))
    drawn_b = draw_axis(b, axis, np.random.default_rng(3))
    assert drawn_a == drawn_b and np.shape(drawn_a) == (2, 2)
    assert a["followers"][0]["q0"] != [0.1, 0.2]  # drawn into the data
    u = draw_axis(
        data(), RandomAxis("sim.horizon", "uniform", (2.0, 3.0)), np.random.default_rng(0)
    )
    assert 2.0 <= u <= 3.0
    c = draw_axis(data(), RandomAxis("sim.horizon", "choice", (5.0, 6.0)), np.random.default_rng(0))
    assert c in (5.0, 6.0)


def test_a_numeric_draw_of_text_is_refused():
    d = data()
    d["sim"]["mode"] = "fast"
    with pytest.raises(ScenarioError, match="needs a numeric field"):
        draw_axis(d, RandomAxis("sim.mode", "normal", (0.1,)), np.random.default_rng(0))


def test_keys_and_digests_are_stable():
    assert axis_key(RandomAxis("a.b", "normal", (1.0,))) == axis_key(
        RandomAxis("a.b", "uniform", (0, 1))
    )
    assert axis_key(RandomAxis("a.b", "normal", (1.0,))) != axis_key(
        RandomAxis("a.c", "normal", (1.0,))
    )
    assert digest({"b": 1, "a": [1, 2]}) == digest({"a": [1, 2], "b": 1})
    assert len(digest([1.0])) == 64
