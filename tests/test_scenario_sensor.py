"""What a sampled-data law measures, as the scenario writes it: ``controller.rate`` and
``[controller.sensor]`` parsed, every refusal naming its field (toolkit.scenario.sensor)."""

from __future__ import annotations

import pytest

from toolkit.errors import ScenarioError
from toolkit.scenario.sensor import SensorSpec, parse_rate, parse_sensor

# ----------------------------------------------------------------------------- parsing


def test_controller_rate_is_a_whole_number_of_steps_per_sample():
    assert parse_rate(200.0, 1e-3) == 5
    assert parse_rate(1000.0, 1e-3) == 1
    assert parse_rate(0.5, 1e-3) == 2000


@pytest.mark.parametrize(
    ("rate", "match"),
    [
        (2000.0, "above 1/step = 1000 Hz"),
        (300.0, "not a whole number of steps"),
        (0.0, "must be > 0"),
    ],
)
def test_a_rate_that_does_not_fit_the_step_is_refused_naming_it(rate, match):
    with pytest.raises(ScenarioError, match=match) as err:
        parse_rate(rate, 1e-3)
    assert err.value.field == "controller.rate"


def test_a_sensor_table_is_parsed_with_its_defaults():
    spec = parse_sensor({"q_std": 1e-3, "qd_std": [0.01, 0.02], "seed": 3})
    assert spec == SensorSpec(q_std=1e-3, qd_std=[0.01, 0.02], q_quantum=0.0, seed=3)
    assert spec.active and not parse_sensor({}).active
    assert parse_sensor(spec.to_dict()) == spec
    assert SensorSpec(q_quantum=[[0.0, 1e-4], [0.0, 0.0, 0.0]]).active


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ({"q_std": -1.0}, "controller.sensor.q_std"),
        ({"qd_std": [0.1, float("nan")]}, "controller.sensor.qd_std[1]"),
        ({"q_quantum": "fine"}, "controller.sensor.q_quantum"),
        ({"seed": -2}, "controller.sensor.seed"),
        ({"q_sd": 0.1}, "controller.sensor.q_sd"),
    ],
)
def test_a_bad_sensor_field_is_refused_naming_it(table, field):
    with pytest.raises(ScenarioError) as err:
        parse_sensor(table)
    assert err.value.field == field


def test_a_sensor_entry_that_is_no_table_is_refused():
    with pytest.raises(ScenarioError) as err:
        parse_sensor(0.1)
    assert err.value.field == "controller.sensor"


# ------------------------------------------------- extreme values: one-line errors (issue 25)


@pytest.mark.parametrize(
    ("rate", "match"),
    [
        (1e-300, "longer than the horizon"),
        (5e-324, "longer than the horizon"),
        (1.0, "longer than the horizon"),
        (1e308, "above 1/step"),
    ],
)
def test_a_sample_period_beyond_the_horizon_is_refused(rate, match):
    with pytest.raises(ScenarioError, match=match) as err:
        parse_rate(rate, 1e-3, horizon=0.2)
    assert err.value.field == "controller.rate"
    assert "[5, 1000] Hz" in str(err.value) or "above" in str(err.value)
    assert parse_rate(5.0, 1e-3, horizon=0.2) == 200  # one period is the horizon: accepted
    with pytest.raises(ScenarioError, match="longer than the longest run"):
        parse_rate(1e-300, 1e-3)  # without a horizon: the longest run's


@pytest.mark.parametrize(
    ("table", "field", "words"),
    [
        ({"q_quantum": 1e-300}, "controller.sensor.q_quantum", "[1e-12, 3.14159] rad"),
        ({"q_quantum": 5e-324}, "controller.sensor.q_quantum", "[1e-12, 3.14159] rad"),
        ({"q_quantum": 1e308}, "controller.sensor.q_quantum", "[1e-12, 3.14159] rad"),
        ({"q_quantum": [0.0, [1e-4, 1e-20]]}, "controller.sensor.q_quantum[1][1]", "1e-12"),
        ({"q_std": 1e308}, "controller.sensor.q_std", "(0, 3.14159] rad"),
        ({"q_std": [1e-3, 1e6]}, "controller.sensor.q_std[1]", "3.14159"),
        ({"qd_std": 1e200}, "controller.sensor.qd_std", "(0, 1000] rad/s"),
        ({"seed": 2**63}, "controller.sensor.seed", "[0, 9223372036854775807]"),
    ],
)
def test_extreme_sensor_errors_are_refused_naming_the_entry(table, field, words):
    with pytest.raises(ScenarioError) as err:
        parse_sensor(table)
    assert err.value.field == field and words in str(err.value), err.value


def test_the_sensor_ranges_are_inclusive():
    from toolkit.scenario.sensor import MAX_Q_QUANTUM, MAX_Q_STD, MAX_QD_STD, MIN_Q_QUANTUM

    spec = parse_sensor({"q_std": MAX_Q_STD, "qd_std": MAX_QD_STD, "q_quantum": MIN_Q_QUANTUM})
    assert spec.q_std == MAX_Q_STD and spec.q_quantum == MIN_Q_QUANTUM
    assert parse_sensor({"q_quantum": [MAX_Q_QUANTUM, 0.0]}).q_quantum == [MAX_Q_QUANTUM, 0.0]


def test_a_scenario_refuses_a_rate_slower_than_its_horizon(paper_data):
    import copy

    from toolkit.scenario import parse_scenario

    d = copy.deepcopy(paper_data)
    d["sim"]["horizon"] = 0.2
    d["controller"]["rate"] = 1e-300
    with pytest.raises(ScenarioError, match="longer than the horizon") as err:
        parse_scenario(d)
    assert err.value.field == "controller.rate"
