"""The native path: a team's models in one handle, and the two paths agreeing.

The shim's ``aba`` equals ``pinocchio.aba`` bit for bit (``test_native_library.py``;
its build and cache: ``test_native_build.py``). The native block (the whole
integration block in one compiled call) must give the Python ``aba`` path's records: the
same arithmetic, in the same order. Tests that need the shim skip on the Python path
(``ELTEAM_NATIVE=0``, or no compiler).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio
import pytest
from conftest import ZERO_AND_FRACTIONAL_EDGES, native_or_skip, shortened

from toolkit.bench import ur5_team
from toolkit.control.graph import Edge
from toolkit.control.laws import BUILTIN_LAWS
from toolkit.plant import TeamPlant, resolve_robot
from toolkit.plant.native import NATIVE, PYTHON_ABA
from toolkit.scenario import FollowerSpec
from toolkit.sim.loop import run_once

pytestmark = pytest.mark.fallback  # run again on the Python aba path (.ci/run)

SIGNALS = ("q", "qd", "tau", "tau_cmd", "Z1", "Z2", "r", "eta", "v", "W_norm", "ka", "kb")


def random_states(model, count: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = pinocchio.randomConfiguration(model)
        yield q, rng.normal(size=model.nv) * 2.0, rng.normal(size=model.nv) * 20.0


@pytest.mark.parametrize("native_chunk", [2, 8, 16, 64])
def test_a_team_in_several_chunks_is_one_handle(monkeypatch, native_chunk):
    native_or_skip()
    monkeypatch.setattr("toolkit.plant.team.CHUNK_NV", 8)
    monkeypatch.setattr("toolkit.plant.team.NATIVE_CHUNK_NV", native_chunk)
    team = TeamPlant(
        [
            resolve_robot("ur5", name="a"),
            resolve_robot("follower_1", name="b"),
            resolve_robot("ur5", name="c"),
        ],
        disturbance=0.05,
    )
    assert team.n_chunks == 2
    dyn = team.native_dynamics()
    out = np.empty(team.nv)
    data = team.model.createData()
    for q, v, tau in random_states(team.model, 20, seed=3):
        assert dyn.models.aba(q, v, tau * dyn.scale, out) == 0
        np.testing.assert_array_equal(out, team.acceleration(q, v, tau))
        np.testing.assert_array_equal(out, pinocchio.aba(team.model, data, q, v, tau * dyn.scale))


def records(sc, on_path):
    out = {}
    for mode in ("0", "auto"):
        on_path(mode)
        out[mode] = run_once(sc)
    return out["0"], out["auto"]


def assert_same_run(python, native) -> None:
    assert python.meta.dynamics == PYTHON_ABA
    assert python.meta.status == native.meta.status
    assert python.meta.steps_done == native.meta.steps_done
    assert python.meta.fault == native.meta.fault
    assert python.meta.faults == native.meta.faults
    for name in SIGNALS:
        a, b = np.asarray(python[name]), np.asarray(native[name])
        assert a.shape == b.shape, name
        scale = max(1.0, float(np.max(np.abs(a), initial=0.0)))
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * scale, err_msg=name)


@pytest.mark.parametrize("compensate", [False, True])
@pytest.mark.parametrize("law", BUILTIN_LAWS)
def test_paths_agree_on_the_paper_team(paper, on_path, law, compensate):
    native_or_skip()
    sc = shortened(paper, 1.6).with_run(law=law, compensate=compensate)  # four blocks
    python, native = records(sc, on_path)
    assert native.meta.dynamics == NATIVE  # a model-based law's nominal terms included
    assert_same_run(python, native)


@pytest.mark.parametrize("law", ["algorithm2", "computed_torque"])
def test_paths_agree_with_the_plant_on_two_threads(paper, on_path, law, monkeypatch):
    native_or_skip()
    monkeypatch.setenv("ELTEAM_THREADS", "2")
    sc = shortened(paper, 1.6).with_run(law=law, compensate=True)
    python, native = records(sc, on_path)
    assert native.meta.dynamics == NATIVE and native.meta.extra["dynamics_threads"] == 2
    assert python.meta.extra["dynamics_threads"] == 1
    assert_same_run(python, native)


def mixed_team(law: str, compensate: bool):
    """Two UR5 and two 2-link arms: a 2-link follower fed by a UR5, and the reverse."""
    ur5 = ur5_team(2, 0.6, law=law)
    F = tuple(ur5.followers[0].F[:2])  # the 2-link arms track the UR5's first two joints
    q0 = tuple(float(x) + 0.05 for x in np.array(F) @ np.array(ur5.leader.v0))
    arms = tuple(
        FollowerSpec(f"a{k}", f"follower_{k + 1}", q0, (0.0, 0.0), F, kind="robot")
        for k in range(2)
    )
    edges = (*ur5.edges, Edge("u1", "a0", 0.2), Edge("a0", "a1", 0.1), Edge("a1", "u2", 0.15))
    gains = dict(ur5.controller.gains)
    for name in ("algorithm1", "algorithm2"):
        gains[name] = dataclasses.replace(gains[name], K2=10.0)
    sc = dataclasses.replace(
        ur5,
        name="mixed",
        followers=(*ur5.followers, *arms),
        edges=edges,
        leader=dataclasses.replace(ur5.leader, posture=None),
        observer=dataclasses.replace(ur5.observer, eta0=(ur5.observer.eta0[0],) * 4),
        controller=dataclasses.replace(ur5.controller, gains=gains),
    )
    return sc.with_run(law=law, compensate=compensate)


@pytest.mark.parametrize("compensate", [False, True])
@pytest.mark.parametrize("law", BUILTIN_LAWS)
def test_paths_agree_on_a_mixed_team(on_path, law, compensate):
    native_or_skip()
    sc = mixed_team(law, compensate)
    python, native = records(sc, on_path)
    assert_same_run(python, native)


def test_paths_agree_with_zero_delay_edges_and_faults(paper, on_path):
    native_or_skip()
    edges = ZERO_AND_FRACTIONAL_EDGES
    python, native = records(dataclasses.replace(shortened(paper, 0.5), edges=edges), on_path)
    assert_same_run(python, native)  # the zero-delay solve sums in another order: round-off


def test_a_fault_stops_both_paths_at_the_same_step(paper, on_path):
    native_or_skip()
    from toolkit.scenario import ConstraintSpec, CurveSpec

    c = ConstraintSpec("envelope", CurveSpec(0.05, 0.0, 0.0), CurveSpec(0.05, 0.0, 0.0))
    followers = tuple(dataclasses.replace(f, q0=(0.0, 0.0)) for f in paper.followers)
    sc = dataclasses.replace(shortened(paper, 2.0), constraint=c, followers=followers)
    python, native = records(sc, on_path)
    assert native.meta.status == "fault" and native.meta.fault.kind == "barrier"
    assert_same_run(python, native)


def test_saturation_faults_continue_alike(paper, on_path):
    native_or_skip()
    sim = dataclasses.replace(
        paper.sim, horizon=1.2, max_saturation=0.002, on_fault="continue", record_every=7
    )
    sc = dataclasses.replace(paper, sim=sim).with_run(law="algorithm2")
    python, native = records(sc, on_path)
    assert len(native.meta.faults) > 0
    assert native.meta.status == "complete"
    assert_same_run(python, native)


def failing_shim(monkeypatch, at_call: int) -> list:
    """The plant's native ``aba`` returns an error code at call number ``at_call``: a ctypes
    callback in the shim's place, which calls the shim's own ``aba`` otherwise."""
    import ctypes

    from toolkit.plant.native import NativeDynamics

    original = TeamPlant.native_dynamics
    dp = ctypes.POINTER(ctypes.c_double)
    prototype = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, dp, dp, dp, dp)
    keep = []

    def patched(self):
        dyn = original(self)
        real = prototype(dyn.aba)
        calls = [0]

        def aba(handle, q, v, tau, out):
            calls[0] += 1
            return 1 if calls[0] == at_call else real(handle, q, v, tau, out)

        callback = prototype(aba)
        keep.append(callback)
        address = ctypes.cast(callback, ctypes.c_void_p).value
        return NativeDynamics(address, dyn.handle, dyn.effort, dyn.scale, dyn.models)

    monkeypatch.setattr(TeamPlant, "native_dynamics", patched)
    return keep


@pytest.mark.parametrize("at_call", [1, 4 * 10 + 2, 4 * 10 + 1, 4 * 500 + 1])
def test_a_failing_shim_is_a_plant_fault_where_the_python_path_has_it(paper, at_call, monkeypatch):
    native_or_skip()
    failing_shim(monkeypatch, at_call)
    sc = shortened(paper, 1.2)
    rec = run_once(sc)
    fault = rec.meta.fault
    assert rec.meta.dynamics == NATIVE and fault.kind == "plant"
    step = (at_call - 1) // 4  # the Python path calls aba 4 times per step, from step 0
    assert fault.time == pytest.approx(step * sc.sim.step)
    assert rec.meta.steps_done == step and len(rec.t) == step + 1
    assert np.isfinite(rec["q"]).all()


@pytest.mark.parametrize("case", ["ideal", "packets", "sampled"])
def test_a_failing_nominal_model_is_a_plant_fault(paper, case, monkeypatch):
    """The nominal terms' call returns an error code at its 42nd call: the run stops there
    with a plant fault and a finite record, whichever native driver runs it."""
    import ctypes

    from toolkit.plant.nominal import NominalModel

    native_or_skip()
    original = NominalModel.native
    dp = ctypes.POINTER(ctypes.c_double)
    prototype = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, dp, dp, dp, dp)
    keep, calls = [], [0]

    def patched(self, spans):
        nom = original(self, spans)
        real = prototype(nom.address)

        def nominal(handle, q, v, m, h):
            calls[0] += 1
            return 1 if calls[0] == 42 else real(handle, q, v, m, h)

        keep.append(prototype(nominal))
        return nom._replace(address=ctypes.cast(keep[-1], ctypes.c_void_p).value)

    monkeypatch.setattr(NominalModel, "native", patched)
    sc = _model_based("scaled-packets" if case == "packets" else "printed-eq61")
    data = sc.to_dict()
    data["controller"]["nominal"] = {"mass_scale": 1.1}  # on the shim, not eq. (61)
    if case == "sampled":
        data["controller"]["rate"] = 500.0
    from toolkit.scenario import parse_scenario

    rec = run_once(parse_scenario(data))
    fault = rec.meta.fault
    assert calls[0] == 42 and rec.meta.dynamics == NATIVE and fault.kind == "plant"
    if case == "sampled":  # one call per sample: the 42nd sample's step is not run
        assert rec.meta.steps_done == 41 * round(1 / (500.0 * sc.sim.step))
    else:  # four per step: in step 10 (after the first stage's call on the native block)
        assert rec.meta.steps_done == 10
    assert np.isfinite(rec["q"]).all() and np.isfinite(rec["tau"]).all()


def test_sampled_data_control_steps_its_plant_on_the_shim(paper, on_path):
    native_or_skip()
    on_path("auto")
    controller = dataclasses.replace(paper.controller, rate=200.0)
    rec = run_once(dataclasses.replace(shortened(paper, 0.05), controller=controller))
    # the sampled-data loop, its plant steps compiled on the shim's aba
    assert rec.meta.dynamics == NATIVE
    assert "sampled-data" in (rec.meta.dynamics_note or "")


def _switching(law: str, compensate: bool, entries, period=None, horizon: float = 4.0):
    import tomllib
    from importlib import resources

    from toolkit.scenario import parse_scenario

    text = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")
    d = tomllib.loads(text)
    d["controller"]["law"] = law
    d["observer"] = {"compensate": compensate}
    d["sim"]["horizon"] = horizon
    d["graph"]["schedule"] = [{"at": at, "edges": e} for at, e in entries]
    if period is not None:
        d["graph"]["schedule_period"] = period
    return parse_scenario(d)


PAPER_EDGES = [["leader", "f1"], ["leader", "f2"], ["f1", "f3"], ["f2", "f4"], ["f3", "f4"]]
CHAIN_EDGES = [["leader", "f1"], ["f1", "f2"], ["f2", "f3"], ["f3", "f4"]]
LONELY_EDGES = [["leader", "f1"], ["f1", "f3"], ["f2", "f4"]]  # f2 hears nobody


@pytest.mark.parametrize("compensate", [False, True])
@pytest.mark.parametrize(
    ("entries", "period"),
    [
        ([(0.0, PAPER_EDGES), (1.3, CHAIN_EDGES)], 2.6),  # switches inside blocks
        ([(0.7, CHAIN_EDGES), (1.95, LONELY_EDGES), (3.1, PAPER_EDGES)], None),
    ],
    ids=["periodic", "one-off"],
)
def test_paths_agree_on_a_switching_topology(on_path, entries, period, compensate):
    native_or_skip()
    sc = _switching("algorithm2", compensate, entries, period)
    python, native = records(sc, on_path)
    assert native.meta.dynamics == NATIVE and native.meta.dynamics_note is None
    assert_same_run(python, native)
    # the schedule is really followed: the same team without it differs after 0.7 s
    plain = run_once(dataclasses.replace(sc, switching=None))
    assert np.abs(plain["eta"][-1] - native["eta"][-1]).max() > 1e-6


def _model_based(case: str):
    """The paper team on computed torque: a printed-(61) nominal model, a scaled one
    over a jittery, lossy channel, or a switching topology."""
    from toolkit.scenario import parse_scenario

    if case == "switching":
        return _switching("computed_torque", True, [(0.0, PAPER_EDGES), (1.3, CHAIN_EDGES)], 2.6)
    graph = {}
    nominal = {"printed": True}
    if case == "scaled-packets":
        graph = {
            "delay": {"kind": "normal", "mean": 0.5, "std": 0.05, "low": 0.4, "high": 0.6},
            "loss": {"kind": "gilbert", "p_gb": 0.05, "p_bg": 0.3},
            "send_rate": 50.0,
        }
        nominal = {"mass_scale": 1.2}
    data = _networked("computed_torque", "age" if graph else True, graph).to_dict()
    data["controller"]["nominal"] = nominal
    return parse_scenario(data)


@pytest.mark.parametrize("case", ["printed-eq61", "scaled-packets", "switching"])
def test_paths_agree_on_a_model_based_law_in_every_mode(on_path, case):
    native_or_skip()
    python, native = records(_model_based(case), on_path)
    assert native.meta.dynamics == NATIVE
    assert_same_run(python, native)


def _networked(law: str, compensate, graph: dict, horizon: float = 2.0):
    import tomllib
    from importlib import resources

    from toolkit.scenario import parse_scenario

    text = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")
    d = tomllib.loads(text)
    d["controller"]["law"] = law
    d["observer"] = {"compensate": compensate}
    d["sim"]["horizon"] = horizon
    d["graph"].update(graph)
    return parse_scenario(d)


@pytest.mark.parametrize(
    ("law", "compensate", "graph"),
    [
        (
            "algorithm2",
            "age",
            {
                "delay": {"kind": "normal", "mean": 0.5, "std": 0.05, "low": 0.4, "high": 0.6},
                "loss": {"kind": "gilbert", "p_gb": 0.05, "p_bg": 0.3},
                "send_rate": 50.0,
            },
        ),
        (
            "algorithm1",
            True,
            {
                "delay": {"kind": "uniform", "low": 0.3, "high": 0.7},
                "loss": {"kind": "bernoulli", "p": 0.2},
            },
        ),
        (
            "sign",
            False,
            {
                "delay": {"kind": "sine", "mean": 0.5, "amplitude": 0.1, "period": 1.0},
                "send_every": 3,
            },
        ),
    ],
    ids=["normal-gilbert-age", "uniform-bernoulli", "sine-every-3"],
)
def test_paths_agree_with_timestamped_packets(on_path, law, compensate, graph):
    native_or_skip()
    sc = _networked(law, compensate, graph)
    assert sc.packet_mode
    python, native = records(sc, on_path)
    assert native.meta.dynamics == NATIVE
    assert "timestamped packets" in (native.meta.dynamics_note or "")
    assert_same_run(python, native)


def test_timestamped_packets_fault_and_continue_alike_on_the_native_stages(on_path):
    native_or_skip()
    graph = {"delay": {"kind": "uniform", "low": 0.3, "high": 0.7}}
    sc = _networked("algorithm2", "age", graph, horizon=1.2)
    sim = dataclasses.replace(sc.sim, max_saturation=0.002, on_fault="continue", record_every=7)
    python, native = records(dataclasses.replace(sc, sim=sim), on_path)
    assert len(native.meta.faults) > 0 and native.meta.status == "complete"
    assert_same_run(python, native)
    sim = dataclasses.replace(sim, on_fault="stop")
    python, native = records(dataclasses.replace(sc, sim=sim), on_path)
    assert native.meta.status == "fault"
    assert_same_run(python, native)


@pytest.mark.parametrize("at_call", [1, 4 * 10 + 3, 4 * 700 + 1])
def test_a_failing_shim_under_timestamped_packets_is_a_plant_fault(at_call, monkeypatch):
    native_or_skip()
    failing_shim(monkeypatch, at_call)
    sc = _networked("algorithm2", "age", {"delay": {"kind": "uniform", "low": 0.3, "high": 0.7}})
    rec = run_once(sc)
    fault = rec.meta.fault
    assert rec.meta.dynamics == NATIVE and fault.kind == "plant"
    step = (at_call - 1) // 4
    assert fault.time == pytest.approx(step * sc.sim.step)
    assert rec.meta.steps_done == step and len(rec.t) == step + 1
    assert np.isfinite(rec["q"]).all()
