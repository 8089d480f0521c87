"""The sampled-data driver (toolkit.sim.drive_sampled): zero-order hold of the laws,
sensor noise, quantisation."""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from importlib import resources

import numpy as np
import pytest
from conftest import shortened

from toolkit.errors import ScenarioError
from toolkit.interrupts import Interrupts
from toolkit.records.metrics import compute_metrics
from toolkit.scenario import parse_scenario
from toolkit.sim.assemble import assemble
from toolkit.sim.drive_sampled import run_sampled_loop
from toolkit.sim.loop import run_once
from toolkit.sim.stepping import collect_signals, prepare

pytestmark = pytest.mark.fallback  # run again on the Python aba path (.ci/run)


def test_a_sampled_run_holds_what_the_laws_measured(paper):
    sc = dataclasses.replace(
        shortened(paper, 0.1), controller=dataclasses.replace(paper.controller, rate=100.0)
    )
    st = prepare(assemble(sc), Interrupts())
    out = run_sampled_loop(st)
    assert out.fault is None and out.k_done == 100 and out.rows_done == 101
    q_meas, qd_meas = out.meas
    assert q_meas.shape == (101, 8) and qd_meas.shape == (101, 8)
    signals = collect_signals(st, out)
    # a sample every 10 steps: the measurement is held in between
    held = signals["q_meas"][1:10]
    assert np.array_equal(held, np.repeat(signals["q_meas"][:1], 9, axis=0))
    np.testing.assert_array_equal(signals["q_meas"][0], signals["q"][0])
    assert not np.array_equal(signals["q_meas"][10], signals["q_meas"][0])
    assert "qd_meas" in signals


@pytest.fixture(scope="module")
def paper_data() -> dict:
    text = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")
    d = tomllib.loads(text)
    d["controller"]["law"] = "algorithm2"
    return d


def sampled(data: dict, horizon: float, rate=None, sensor=None, every: int = 1) -> dict:
    d = copy.deepcopy(data)
    d["sim"]["horizon"] = horizon
    d["sim"]["record_every"] = every
    if rate is not None:
        d["controller"]["rate"] = rate
    if sensor is not None:
        d["controller"]["sensor"] = sensor
    return d


def test_zoh_torques_are_constant_between_samples(paper_data):
    rec = run_once(parse_scenario(sampled(paper_data, 1.0, rate=50.0)))
    assert rec.meta.status == "complete" and rec.meta.extra["sampled"]
    tau = rec["tau_cmd"]  # one row per step; a sample every 20 steps
    assert tau.shape[0] == 1001
    windows = tau[:1000].reshape(50, 20, -1)
    assert np.array_equal(windows, np.repeat(windows[:, :1], 20, axis=1))  # held
    assert np.all(np.any(np.diff(windows[:, 0], axis=0) != 0, axis=1))  # and re-sampled
    applied = rec["tau"][:1000].reshape(50, 20, -1)
    assert np.array_equal(applied, np.repeat(applied[:, :1], 20, axis=1))


def test_the_law_sees_noisy_quantised_measurements(paper_data):
    sensor = {"q_std": 2e-3, "qd_std": 0.02, "q_quantum": 1e-3, "seed": 4}
    rec = run_once(parse_scenario(sampled(paper_data, 2.0, rate=100.0, sensor=sensor)))
    q_meas, qd_meas = rec["q_meas"], rec["qd_meas"]
    at = np.arange(0, 2000, 10)  # sample rows: what the law measured there
    steps = np.round(q_meas / 1e-3)
    np.testing.assert_allclose(q_meas, steps * 1e-3, rtol=0, atol=1e-12)  # encoder grid
    err_q = (q_meas - rec["q"])[at]
    err_qd = (qd_meas - rec["qd"])[at]
    want_q = np.sqrt(2e-3**2 + 1e-3**2 / 12)
    assert abs(err_q.std() / want_q - 1) < 0.1 and abs(err_q.mean()) < 3e-4
    assert abs(err_qd.std() / 0.02 - 1) < 0.1
    held = q_meas[:2000].reshape(200, 10, -1)
    assert np.array_equal(held, np.repeat(held[:, :1], 10, axis=1))


def test_sampling_at_every_step_tracks_like_the_continuous_law(paper_data):
    cont = compute_metrics(run_once(parse_scenario(sampled(paper_data, 20.0, every=10))))
    zoh = compute_metrics(run_once(parse_scenario(sampled(paper_data, 20.0, 1000.0, every=10))))
    assert abs(zoh.rms_z1_steady / cont.rms_z1_steady - 1) < 0.01


def test_sensor_noise_is_seeded(paper_data):
    sensor = {"q_std": 1e-3, "seed": 9}
    a = run_once(parse_scenario(sampled(paper_data, 0.5, rate=200.0, sensor=sensor)))
    b = run_once(parse_scenario(sampled(paper_data, 0.5, rate=200.0, sensor=sensor)))
    assert np.array_equal(a["q"], b["q"]) and np.array_equal(a["q_meas"], b["q_meas"])
    c = run_once(
        parse_scenario(sampled(paper_data, 0.5, rate=200.0, sensor={**sensor, "seed": 10}))
    )
    assert not np.array_equal(a["q_meas"], c["q_meas"])


def test_sampled_fields_round_trip(paper_data):
    sensor = {"q_std": [1e-3, [1e-3, 2e-3], 0.0, 0.0], "q_quantum": 1e-4, "seed": 2}
    sc = parse_scenario(sampled(paper_data, 1.0, rate=250.0, sensor=sensor))
    assert parse_scenario(sc.to_dict()) == sc and sc.controller.sampled
    assert not parse_scenario(paper_data).controller.sampled


BAD = [
    ({"rate": 2000.0}, "controller.rate"),  # above 1 / step
    ({"rate": 300.0}, "controller.rate"),  # 3.33 steps per sample
    ({"rate": 0.0}, "controller.rate"),
    ({"sensor": {"q_std": -1e-3}}, "controller.sensor.q_std"),
    ({"sensor": {"qd_std": "nan"}}, "controller.sensor.qd_std"),
    ({"sensor": {"bias": 1.0}}, "controller.sensor.bias"),
    ({"sensor": {"seed": 1.5}}, "controller.sensor.seed"),
]


@pytest.mark.parametrize(("fields", "field"), BAD, ids=[str(f) for f, _ in BAD])
def test_bad_sampling_input_names_the_field(paper_data, fields, field):
    d = copy.deepcopy(paper_data)
    d["controller"].update(fields)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert info.value.field == field and "\n" not in str(info.value), str(info.value)


@pytest.mark.parametrize(
    ("sensor", "what"),
    [
        ({"q_quantum": 5e-324}, "measured q "),  # q / q_quantum is inf
        ({"q_quantum": [1e-320, 1e-4, 1e-4, 1e-4]}, "measured q "),
    ],
)
def test_a_sensor_overflow_is_reported_as_one_not_as_a_barrier(paper_data, sensor, what):
    """The scenario refuses such sensor errors; a spec made in code that bypasses the
    check overflows the measurement, and the fault says so (not "Z1 reached its barrier")."""
    from toolkit.scenario.sensor import SensorSpec

    sc = parse_scenario(sampled(paper_data, 0.01, rate=1000.0))
    with pytest.raises(ScenarioError):
        parse_scenario(sampled(paper_data, 0.01, rate=1000.0, sensor=sensor))
    spec = SensorSpec(**sensor)
    sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, sensor=spec))
    with np.errstate(over="ignore", invalid="ignore"):
        rec = run_once(sc)
    fault = rec.meta.fault
    assert fault is not None and fault.kind == "non_finite" and fault.time == 0.0
    assert fault.message.startswith("f1 joint 1: ") and what in fault.message
    assert "sensor overflow" in fault.message and "barrier" not in fault.message


def test_the_native_hold_step_gives_the_python_steps_bits():
    """The compiled RK4 step on the shim's aba against the Python one, over many steps
    and torques: equal to the last bit (so the sampled path may run on either)."""
    from toolkit.sim.drive_sampled import ZeroOrderHold

    loop = assemble(parse_scenario(_paper_text_with_rate(200.0)))
    native = loop.team.plant.native_dynamics()
    if native is None:
        pytest.skip("the native shim is not built here (ELTEAM_NATIVE=0 or no compiler)")
    aba, model, data, scale = loop.team.plant.forward_dynamics_call()
    holds = []
    for dyn in (None, native):
        st = prepare(loop, Interrupts())
        holds.append(ZeroOrderHold(st.buf, aba, model, data, 5, None, None, dyn))
    rng = np.random.default_rng(11)
    for _ in range(20):
        tau = rng.uniform(-50, 50, loop.team.plant.nv) * scale
        for zoh in holds:
            zoh.tau_aba[:] = tau
        for _ in range(25):
            for zoh in holds:
                zoh.step()
        np.testing.assert_array_equal(holds[1].X, holds[0].X)
    assert np.any(prepare(loop, Interrupts()).buf.work[: holds[0].X.size] != holds[0].X)


def test_a_sampled_run_on_the_native_path_says_so():
    from toolkit.plant.native import NATIVE, dynamics_path

    rec = run_once(parse_scenario(_paper_text_with_rate(200.0, horizon=0.2)))
    assert rec.meta.status == "complete"
    assert rec.meta.dynamics == dynamics_path()
    if dynamics_path() == NATIVE:
        assert rec.meta.dynamics == "native"


def _paper_text_with_rate(rate: float, horizon: float = 1.0) -> dict:
    text = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")
    d = copy.deepcopy(tomllib.loads(text))
    d["sim"]["horizon"] = horizon
    d["controller"]["rate"] = rate
    return d


def _paths(sc, on_path):
    """The run on the Python aba path, then on the shim (compiled block of steps)."""
    from conftest import native_or_skip

    native_or_skip()
    out = []
    for mode in ("0", "auto"):
        on_path(mode)
        with np.errstate(over="ignore", invalid="ignore"):
            out.append(run_once(sc))
    return out


def _assert_same(python, native) -> None:
    assert python.meta.dynamics == "python-aba" and native.meta.dynamics == "native"
    assert python.meta.status == native.meta.status
    assert python.meta.steps_done == native.meta.steps_done
    assert python.meta.fault == native.meta.fault
    assert python.meta.faults == native.meta.faults
    assert set(python.signals) == set(native.signals)
    for name in python.signals:
        a, b = np.asarray(python[name]), np.asarray(native[name])
        if name == "W_norm":  # summed in sequence, not pairwise: the last bits
            np.testing.assert_allclose(b, a, rtol=1e-14, atol=0, err_msg=name)
        else:
            np.testing.assert_array_equal(b, a, err_msg=name)


@pytest.mark.parametrize(
    ("rate", "sensor", "law"),
    [
        (200.0, None, "algorithm2"),
        (1000.0, None, "algorithm1"),
        (200.0, {"q_std": 1e-3, "qd_std": 0.01, "q_quantum": 1e-4, "seed": 3}, "algorithm2"),
        (None, {"q_std": [1e-3, 0.0, 2e-3, 0.0], "q_quantum": 2e-4, "seed": 5}, "sign"),
        (100.0, None, "pd"),
        (200.0, {"q_std": 1e-3, "qd_std": 0.01, "seed": 4}, "computed_torque"),
    ],
    ids=["200Hz", "1kHz", "sensors", "sensors-every-step", "pd", "model-based"],
)
def test_the_compiled_sampled_steps_give_the_python_loops_bits(
    paper_data, on_path, rate, sensor, law
):
    d = sampled(paper_data, 1.3, rate=rate, sensor=sensor, every=3)
    d["controller"]["law"] = law
    _assert_same(*_paths(parse_scenario(d), on_path))


def test_compiled_sampled_steps_fault_and_continue_where_python_does(paper_data, on_path):
    d = sampled(paper_data, 1.2, rate=250.0, every=7)
    d["sim"]["max_saturation"] = 0.002
    d["sim"]["on_fault"] = "continue"
    python, native = _paths(parse_scenario(d), on_path)
    assert len(native.meta.faults) > 0 and native.meta.status == "complete"
    _assert_same(python, native)
    d["sim"]["on_fault"] = "stop"
    python, native = _paths(parse_scenario(d), on_path)
    assert native.meta.status == "fault" and native.meta.fault.kind == "saturation"
    _assert_same(python, native)


def test_a_sensor_overflow_in_compiled_steps_is_the_python_loops_fault(paper_data, on_path):
    from toolkit.scenario.sensor import SensorSpec

    sc = parse_scenario(sampled(paper_data, 0.05, rate=1000.0))
    for spec in (SensorSpec(qd_std=1.7e308, seed=2), SensorSpec(q_quantum=5e-324)):
        bad = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, sensor=spec))
        python, native = _paths(bad, on_path)
        assert native.meta.fault.kind == "non_finite"
        _assert_same(python, native)


def test_compiled_sampled_steps_hand_the_callback_the_python_loops_samples(paper_data, on_path):
    from conftest import native_or_skip

    native_or_skip()
    sc = parse_scenario(sampled(paper_data, 0.5, rate=200.0, every=2))
    seen = {}
    for mode in ("0", "auto"):
        on_path(mode)
        calls = []
        rec = run_once(sc, callback=lambda t, q, calls=calls: calls.append((t, q.copy())))
        seen[mode] = (rec.meta.dynamics, calls)
    (p_path, p_calls), (n_path, n_calls) = seen["0"], seen["auto"]
    assert (p_path, n_path) == ("python-aba", "native") and len(n_calls) > 10
    assert [t for t, _ in n_calls] == [t for t, _ in p_calls]
    for (_, a), (_, b) in zip(p_calls, n_calls, strict=True):
        np.testing.assert_array_equal(b, a)
