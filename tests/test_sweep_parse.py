"""Sweep spec parsing: every refusal names its field, and what a valid spec becomes
(toolkit.sweep.parse)."""

from __future__ import annotations

import pytest

from toolkit.errors import ScenarioError
from toolkit.sweep import RENAMED_METRICS, GridAxis, RandomAxis, load_sweep, parse_sweep


@pytest.mark.parametrize(
    ("spec", "field", "value"),
    [
        ({"replicates": 0}, "replicates", 0),
        ({"replicates": True}, "replicates", True),
        ({"replicates": 2.5}, "replicates", 2.5),
        ({"seed": True}, "seed", True),
        ({"seed": 2**63}, "seed", 2**63),
        ({"base": ""}, "base", ""),
        ({"base": 3}, "base", 3),
        ({"metrics": "rms_z1_tail"}, "metrics", "rms_z1_tail"),
        ({"metrics": ["rms_z1_tail", "nope"]}, "metrics[1]", "nope"),
        ({"set": [1, 2]}, "set", [1, 2]),
        ({"grid": {"graph.delay": 0.5}}, 'grid."graph.delay"', 0.5),
        ({"grid": {"graph.delay": []}}, 'grid."graph.delay"', []),
        ({"grid": {"graph.delay": [0.5, 0.5]}}, 'grid."graph.delay"', [0.5, 0.5]),
        ({"grid": {"sim.disturbance": [0.0] * 10_001}}, 'grid."sim.disturbance"', 10_001),
        ({"random": {"sim.disturbance": {"normal": -0.1}}},
         'random."sim.disturbance".normal', -0.1),
        ({"random": {"sim.disturbance": {"uniform": [0.2, 0.1]}}},
         'random."sim.disturbance".uniform', [0.2, 0.1]),
        ({"random": {"sim.disturbance": {"choice": []}}}, 'random."sim.disturbance".choice', []),
        ({"random": {"sim.disturbance": {"normal": 0.1, "uniform": [0, 1]}}},
         'random."sim.disturbance"', {"normal": 0.1, "uniform": [0, 1]}),
        ({"set": {"graph.topology": "chain"}}, 'set."graph.topology"', None),
        ({"topologies": {"t": []}}, "topologies.t", []),
        ({"topologies": {"t": [["leader"]]}}, "topologies.t[0]", ["leader"]),
    ],
)  # fmt: skip
def test_a_bad_field_is_refused_naming_it_with_its_value(spec, field, value):
    with pytest.raises(ScenarioError) as err:
        parse_sweep(spec)
    assert err.value.field == field
    assert err.value.value == value


def test_a_path_swept_two_ways_is_refused():
    with pytest.raises(ScenarioError) as err:
        parse_sweep({"grid": {"sim.disturbance": [0.0, 0.1]},
                     "random": {"sim.disturbance": {"normal": 0.01}}})  # fmt: skip
    assert err.value.field == 'random."sim.disturbance"' and "grid axis" in str(err.value)
    with pytest.raises(ScenarioError, match="on the grid"):
        parse_sweep({"random": {"graph.topology": {"choice": ["paper"]}}})


def test_a_non_finite_number_anywhere_is_refused_naming_where():
    with pytest.raises(ScenarioError) as err:
        parse_sweep({"grid": {"sim.disturbance": [0.0, float("nan")]}})
    assert err.value.field == "spec.grid.sim.disturbance[1]"


def test_a_set_value_the_scenario_refuses_is_named_under_set():
    with pytest.raises(ScenarioError) as err:
        parse_sweep({"set": {"sim.horizon": -1.0}})
    assert err.value.field.startswith("set: sim.horizon")


def test_a_missing_spec_file_or_base_scenario_is_named(tmp_path):
    with pytest.raises(ScenarioError, match="no such sweep spec file"):
        load_sweep(tmp_path / "absent.toml")
    with pytest.raises(ScenarioError):
        parse_sweep({"base": "absent.toml"}, base_dir=str(tmp_path))


def test_every_renamed_metric_says_its_new_name():
    for i, (old, new) in enumerate(RENAMED_METRICS.items()):
        with pytest.raises(ScenarioError, match=f"renamed {new!r}") as err:
            parse_sweep({"metrics": ["rms_z1_tail"] * i + [old]})
        assert err.value.field == f"metrics[{i}]" and err.value.value == old


def test_a_valid_spec_becomes_its_axes_and_defaults():
    spec = parse_sweep(
        {
            "name": "ok",
            "seed": 11,
            "replicates": 3,
            "metrics": ["max_z1_transient", "max_z1_transient", "wall_time"],
            "set": {"sim.horizon": 1.0},
            "grid": {"controller.law": ["algorithm1", "sign"]},
            "random": {
                "sim.disturbance": {"uniform": [0, 0.1]},
                "followers.*.q0": {"normal": 0.01},
                "graph.delay": {"choice": [0.0, 0.5]},
            },
        }
    )
    assert (spec.name, spec.seed, spec.replicates, spec.n_runs) == ("ok", 11, 3, 6)
    assert spec.base["sim"]["horizon"] == 1.0 and spec.fixed == (("sim.horizon", 1.0),)
    assert spec.grid == (GridAxis("controller.law", ("algorithm1", "sign")),)
    assert spec.random == (
        RandomAxis("sim.disturbance", "uniform", (0.0, 0.1)),
        RandomAxis("followers.*.q0", "normal", (0.01,)),
        RandomAxis("graph.delay", "choice", (0.0, 0.5)),
    )
    # duplicates and timing columns dropped; the summary's metrics always there
    assert spec.metrics == (
        "max_z1_transient",
        "rms_z1_tail",
        "leader_error_tail",
        "barrier_violations",
    )


def test_defaults_of_an_empty_spec():
    spec = parse_sweep({})
    assert (spec.name, spec.seed, spec.replicates, spec.n_runs) == ("sweep", 0, 1, 1)
    assert spec.grid == spec.random == spec.fixed == ()
