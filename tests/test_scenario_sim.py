"""Tests of toolkit.scenario.sim: ``[sim]`` (time grid, plant options) and ``[metrics]``
(metric windows); every refusal names the field."""

from __future__ import annotations

import copy

import pytest
from conftest import mutate

from toolkit.errors import ScenarioError
from toolkit.scenario import MAX_STEPS, WINDOW_FRACTIONS, MetricsSpec, SimSpec, parse_scenario

# ----------------------------------------------------------------------- moved from test_scenario


def test_step_limit_constant(paper_data):
    d = mutate(paper_data, "sim/horizon", MAX_STEPS * 1e-3 * 1.01)
    with pytest.raises(ScenarioError, match="steps"):
        parse_scenario(d)


# ----------------------------------------------------------------------- [sim]


def sim_of(paper_data, **fields) -> SimSpec:
    d = copy.deepcopy(paper_data)
    d["sim"] = fields
    return parse_scenario(d).sim


def test_defaults():
    d = SimSpec()
    assert (d.horizon, d.step, d.gravity, d.disturbance) == (20.0, 1e-3, 9.8, 0.0)
    assert d.max_saturation is None and d.on_fault == "stop" and d.n_steps == 20_000


@pytest.mark.parametrize(("step", "every"), [(1e-3, 10), (2e-3, 5), (4e-3, 2), (0.02, 1)])
def test_record_every_defaults_to_100_hz(paper_data, step, every):
    s = sim_of(paper_data, horizon=1.0, step=step)
    assert s.record_every == every
    assert s.n_steps == round(1.0 / step)


def test_n_steps_is_rounded_not_truncated():
    # 0.3 / 0.1 is 2.9999999999999996 in floating point
    assert SimSpec(horizon=0.3, step=0.1).n_steps == 3


def test_the_parsed_fields(paper_data):
    s = sim_of(paper_data, horizon=2.0, max_saturation=0.25, on_fault="continue", gravity=0.0)
    assert (s.horizon, s.max_saturation, s.on_fault, s.gravity) == (2.0, 0.25, "continue", 0.0)


@pytest.mark.parametrize(
    ("fields", "field", "words"),
    [
        ({"horizon": 0.6, "step": 0.06}, "sim.step", "0.05"),
        ({"horizon": 1.0, "step": 0.3}, "sim.horizon", "whole number of steps"),
        ({"horizon": 1.0, "record_every": 1001}, "sim.record_every", "[1, 1000]"),
        ({"on_fault": "retry"}, "sim.on_fault", "'stop' or 'continue'"),
        ({"max_saturation": 0.0}, "sim.max_saturation", "> 0"),
        ({"disturbance": 1.0}, "sim.disturbance", "below 1"),
        ({"disturbance": -0.1}, "sim.disturbance", ">= 0"),
        ({"substeps": 4}, "sim.substeps", "unknown"),
    ],
)
def test_bad_sim_fields_name_the_field(paper_data, fields, field, words):
    d = copy.deepcopy(paper_data)
    d["sim"] = fields
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert info.value.field == field and words in str(info.value)


def test_the_step_limit_is_inclusive(paper_data):
    ok = mutate(paper_data, "sim/horizon", MAX_STEPS * 1e-3)
    ok["sim"]["record_every"] = 10_000
    assert parse_scenario(ok).sim.n_steps == MAX_STEPS


@pytest.mark.parametrize(
    ("fields", "field", "words"),
    [
        ({"horizon": 1e308}, "sim.horizon", "above the limit"),
        ({"horizon": 2**63}, "sim.horizon", "above the limit"),
        ({"horizon": 1e-10}, "sim.horizon", "at least one step"),
        ({"horizon": 1e-296, "step": 1e-300}, "sim.step", "[1e-06, 0.05] s"),
        ({"horizon": 1e-300, "step": 1e-300}, "sim.step", "[1e-06, 0.05] s"),
        ({"horizon": 0.2, "step": 1e-300}, "sim.horizon", "above the limit"),
        ({"horizon": 1e308, "step": 1e308}, "sim.step", "0.05"),
    ],
)
def test_extreme_time_grids_are_one_line_errors(paper_data, fields, field, words):
    d = copy.deepcopy(paper_data)
    d["sim"] = fields
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert info.value.field == field and words in str(info.value), info.value


def test_check_grid_counts_the_steps_and_names_the_option():
    from toolkit.scenario.sim import MIN_STEP, check_grid

    assert check_grid(1e-3, 1e-3) == 1
    assert check_grid(MAX_STEPS * MIN_STEP, MIN_STEP) == MAX_STEPS
    with pytest.raises(ScenarioError, match="at least one step") as info:
        check_grid(1e-300, 1e-3, "--horizon")
    assert info.value.field == "--horizon"


# ----------------------------------------------------------------------- [metrics]


def test_metric_windows_default_to_fractions_of_the_horizon():
    assert WINDOW_FRACTIONS == {"transient": 0.15, "settled": 0.25, "steady": 0.5}
    assert MetricsSpec().resolve(20.0) == pytest.approx(
        {"transient": 3.0, "settled": 5.0, "steady": 10.0}
    )
    assert MetricsSpec(settled=1.0).resolve(4.0) == pytest.approx(
        {"transient": 0.6, "settled": 1.0, "steady": 2.0}
    )


def test_metrics_table_round_trips_only_what_is_set(paper_data):
    d = copy.deepcopy(paper_data)
    d["metrics"] = {"steady": 12.0}
    s = parse_scenario(d)
    assert s.metrics == MetricsSpec(steady=12.0)
    assert s.to_dict()["metrics"] == {"steady": 12.0}
    assert parse_scenario(paper_data).to_dict()["metrics"] == {}


@pytest.mark.parametrize(
    ("metrics", "field"),
    [
        ({"steady": 20.0}, "metrics.steady"),  # at the horizon: an empty window
        ({"transient": -1.0}, "metrics.transient"),
        ({"settled": "soon"}, "metrics.settled"),
        ({"final": 1.0}, "metrics.final"),
    ],
)
def test_bad_metric_windows_name_the_field(paper_data, metrics, field):
    d = copy.deepcopy(paper_data)
    d["metrics"] = metrics
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert info.value.field == field
