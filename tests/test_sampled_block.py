"""The sampled-data loop's compiled steps (toolkit.sim.sampled_block).

That a whole run on them gives the Python loop's bits, faults and callbacks is
checked end to end in ``test_drive_sampled.py``; here, the measurement alone.
"""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.scenario.sensor import SensorSpec
from toolkit.sim.assemble import per_joint
from toolkit.sim.sampled_block import measure
from toolkit.sim.sensors import Sensors


def _sensors(**fields) -> Sensors:
    return Sensors(SensorSpec(**fields), ["a", "b"], np.array([0, 2, 3]), 50, per_joint)


@pytest.mark.parametrize(
    "fields",
    [
        {"q_std": 1e-3, "qd_std": 0.02, "seed": 4},
        {"q_std": [1e-3, 0.0], "q_quantum": [1e-4, 0.0], "seed": 9},
        {"q_quantum": 0.01},
    ],
)
def test_measure_equals_the_sensors_own_measurement(fields) -> None:
    sensors = _sensors(**fields)
    rng = np.random.default_rng(1)
    X = rng.normal(size=3 * 2 + 4)  # q, q', and an adaptive state
    nq, nqd = sensors.rows(7, 20)
    q_meas, qd_meas = np.zeros(3), np.zeros(3)
    for i in range(20):
        assert measure(i, X, nq, nqd, sensors.quantum, q_meas, qd_meas) == -1
        q_ref, qd_ref = sensors.measure(7 + i, X[:3], X[3:6])
        np.testing.assert_array_equal(q_meas, q_ref)
        np.testing.assert_array_equal(qd_meas, qd_ref)


def test_rows_are_the_samples_one_by_one_across_chunks(monkeypatch) -> None:
    monkeypatch.setattr("toolkit.sim.sensors.CHUNK_SAMPLES", 8)
    sensors = _sensors(q_std=1e-3, qd_std=0.02, seed=4)
    nq, nqd = sensors.rows(5, 30)  # samples 5 .. 34: four chunks of 8
    for i in range(30):
        q, qd = sensors.noise(5 + i)
        np.testing.assert_array_equal(nq[i], q)
        np.testing.assert_array_equal(nqd[i], qd)


def test_measure_names_the_first_joint_that_is_not_finite() -> None:
    quantum = np.zeros(3)
    X = np.zeros(6)
    q_meas, qd_meas = np.zeros(3), np.zeros(3)
    noise_q, noise_qd = np.zeros((1, 3)), np.zeros((1, 3))
    noise_qd[0, 1] = np.inf
    assert measure(0, X, noise_q, noise_qd, quantum, q_meas, qd_meas) == 3 + 1  # q' of joint 2
    noise_q[0, 2] = np.nan
    assert measure(0, X, noise_q, noise_qd, quantum, q_meas, qd_meas) == 3 + 1  # joint 2 first
    noise_q[0, 0] = np.inf
    assert measure(0, X, noise_q, noise_qd, quantum, q_meas, qd_meas) == 0
