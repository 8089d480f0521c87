"""What a sampled-data law measures: noise statistics per seeded stream and encoder
quantisation (toolkit.sim.sensors); the fields themselves are tests/test_scenario_sensor.py."""

from __future__ import annotations

import numpy as np

from toolkit.scenario.sensor import SensorSpec
from toolkit.sim.sensors import Sensors

OFFSETS = np.array([0, 2, 5])  # two followers: 2 and 3 joints
NAMES = ["f1", "f2"]


def per_joint(value, offsets, where):
    """A number for every joint, one per follower, or one list per follower (one per joint)."""
    nv = int(offsets[-1])
    if not isinstance(value, (list, tuple)):
        return np.full(nv, float(value))
    out = np.empty(nv)
    for i, v in enumerate(value):
        out[offsets[i] : offsets[i + 1]] = v
    return out


def sensors(spec: SensorSpec, samples: int = 1, names=NAMES, offsets=OFFSETS) -> Sensors:
    return Sensors(spec, list(names), offsets, samples, per_joint)


# ----------------------------------------------------------------------------- noise


def test_noise_has_the_standard_deviation_asked_per_follower_and_joint():
    spec = SensorSpec(q_std=[0.01, [0.001, 0.002, 0.004]], qd_std=0.05, seed=5)
    s = sensors(spec, samples=20_000)
    want_q = np.array([0.01, 0.01, 0.001, 0.002, 0.004])
    np.testing.assert_allclose(s.noise_q.std(axis=0), want_q, rtol=0.03)
    np.testing.assert_allclose(s.noise_qd.std(axis=0), 0.05, rtol=0.03)
    # zero mean: within 4 standard errors
    assert np.all(np.abs(s.noise_q.mean(axis=0)) < 4 * want_q / np.sqrt(20_000))
    # joints, and q against q', draw independently
    corr = np.corrcoef(np.hstack([s.noise_q, s.noise_qd]).T)
    assert np.max(np.abs(corr - np.eye(10))) < 0.05


def test_noise_repeats_with_the_seed_and_follows_the_followers_name():
    spec = SensorSpec(q_std=0.01, qd_std=0.02, seed=9)
    a, b = sensors(spec, 50), sensors(spec, 50)
    np.testing.assert_array_equal(a.noise_q, b.noise_q)
    np.testing.assert_array_equal(a.noise_qd, b.noise_qd)
    other = sensors(SensorSpec(q_std=0.01, qd_std=0.02, seed=10), 50)
    assert not np.allclose(a.noise_q, other.noise_q)
    # the same arm under another name in another slot: its own stream moves with it
    swapped = sensors(spec, 50, names=["g", "f1"], offsets=np.array([0, 3, 5]))
    np.testing.assert_array_equal(swapped.noise_q[:, 3:], a.noise_q[:, :2])


def test_without_errors_the_law_sees_the_state():
    s = sensors(SensorSpec(), samples=3)
    q, qd = np.linspace(-1, 1, 5), np.linspace(2, 3, 5)
    qm, qdm = s.measure(2, q, qd)
    np.testing.assert_array_equal(qm, q)
    np.testing.assert_array_equal(qdm, qd)


def test_measurements_add_that_samples_noise():
    s = sensors(SensorSpec(q_std=0.1, qd_std=0.2, seed=1), samples=4)
    q, qd = np.zeros(5), np.ones(5)
    for k in range(4):
        qm, qdm = s.measure(k, q, qd)
        np.testing.assert_array_equal(qm, s.noise_q[k])
        np.testing.assert_array_equal(qdm, 1.0 + s.noise_qd[k])
    assert not np.array_equal(s.noise_q[0], s.noise_q[1])


# ----------------------------------------------------------------------------- quantisation


def test_quantisation_rounds_q_to_the_encoders_resolution_only_where_asked():
    spec = SensorSpec(q_quantum=[[1e-3, 0.0], [0.01, 0.01, 0.25]])
    s = sensors(spec)
    q = np.array([0.12345, 0.12345, -0.0149, 0.0151, 0.3])
    qd = np.array([0.12345] * 5)
    qm, qdm = s.measure(0, q, qd)
    np.testing.assert_allclose(qm, [0.123, 0.12345, -0.01, 0.02, 0.25], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(qdm, qd)  # q' is never quantised
    np.testing.assert_array_equal(q, [0.12345, 0.12345, -0.0149, 0.0151, 0.3])  # input kept


def test_quantisation_error_is_at_most_half_a_step_and_comes_after_the_noise():
    quantum = 1e-3
    s = sensors(SensorSpec(q_std=0.01, q_quantum=quantum, seed=2), samples=2000)
    rng = np.random.default_rng(0)
    for k in range(0, 2000, 7):
        q = rng.uniform(-3, 3, 5)
        qm, _ = s.measure(k, q, np.zeros(5))
        steps = qm / quantum
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)  # on the grid
        assert np.all(np.abs(qm - (q + s.noise_q[k])) <= quantum / 2 + 1e-12)


def test_noise_drawn_a_chunk_at_a_time_is_the_noise_of_every_sample(monkeypatch):
    """A run draws CHUNK_SAMPLES samples at a time (q' after skipping q): the same noise,
    whatever the chunk; a sample before the chunk held starts the draws over."""
    import toolkit.sim.sensors as sensors_module

    spec = SensorSpec(q_std=[0.01, 0.0], qd_std=[0.0, [0.1, 0.2, 0.3]], seed=4)
    whole = sensors(spec, samples=50)
    monkeypatch.setattr(sensors_module, "CHUNK_SAMPLES", 7)
    s = sensors(spec, samples=50)
    assert s.chunk == 7
    for k in [*range(50), 3, 49]:
        q, qd = s.noise(k)
        np.testing.assert_array_equal(q, whole.noise_q[k])
        np.testing.assert_array_equal(qd, whole.noise_qd[k])


def test_a_longer_run_begins_with_the_noise_of_a_shorter_one():
    spec = SensorSpec(q_std=0.01, qd_std=0.02, seed=2)
    short, long = sensors(spec, samples=40), sensors(spec, samples=10**9)
    for k in range(40):  # q' has a stream of its own: nothing to skip over the q draws
        np.testing.assert_array_equal(long.noise(k)[0], short.noise_q[k])
        np.testing.assert_array_equal(long.noise(k)[1], short.noise_qd[k])


def test_a_follower_without_noise_draws_nothing():
    spec = SensorSpec(q_std=[0.0, 0.01], qd_std=0.0, seed=4)
    s = sensors(spec, samples=10**9)  # a long run: nothing is drawn up front
    assert s.streams[0][1] is None and s.streams[1][1] is not None
    assert s.block_q.shape == (4096, 5)
    q, _ = s.noise(3)
    assert (q[:2] == 0).all() and (q[2:] != 0).all()
