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
