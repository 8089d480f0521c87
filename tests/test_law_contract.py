"""The contract every registered law keeps, the example plug-in included.

No test here knows a law: inputs are drawn from each law's declaration (its
gains, constants, state size, whether it needs a nominal model). A new law is
covered by registering it.

* its reference (the kernel's ``py_func``) and its compiled kernel agree to
  1e-12 on every output (torque, state derivative, Z1, Z2, r, its own signals);
* it writes every output, and ``Z1 = q - q_r``;
* a closed loop longer than twice the largest delay agrees with a naive
  reference loop written here (numpy RK4, Pinocchio ``aba`` per arm, the law's
  ``py_func``), and the record carries its declared signals;
* a bad gain names the law, the field and the value;
* a follower's outputs depend on its own inputs only; the barrier stops a run
  only for a law that declares it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.control.laws import (
    FollowerContext,
    available_laws,
    get_law,
    load_plugin,
)
from toolkit.control.laws.layout import D_Z1, OK, STANDARD_SIGNALS
from toolkit.control.laws.team import team_evaluator
from toolkit.control.observer import LEVELS
from toolkit.errors import GainError, ScenarioError
from toolkit.plant.sources import resolve_robot
from toolkit.scenario import NetworkSpec, load_scenario, parse_scenario
from toolkit.sim import controllers, kernels
from toolkit.sim.delay_line import DelayLine
from toolkit.sim.loop import build, run_once

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "my_law.py"
load_plugin(EXAMPLE)
LAWS = available_laws()
NETWORK = NetworkSpec()


def follower(law, p: int, rng) -> tuple:
    """The law's data for one random follower of ``p`` joints, and random inputs."""
    ones = np.ones(p)
    ctx = FollowerContext(0, "f", p, -3 * ones, 3 * ones, 4 * ones, 40 * ones, NETWORK)
    fl = law.for_follower(law.gains(), ctx)
    q, qd = rng.uniform(-1, 1, p), rng.uniform(-1, 1, p)
    ka, kb = rng.uniform(0.5, 3.0, p), rng.uniform(0.5, 3.0, p)
    u = rng.uniform(-0.9, 0.9, p)
    z1 = np.where(u < 0, u * ka, u * kb)  # inside (-ka, kb)
    ref = np.vstack([q - z1, rng.uniform(-1, 1, (3, p))])
    env = np.vstack([ka, kb, rng.uniform(-1, 1, (4, p))])
    state = rng.normal(size=fl.n_state)
    if law.needs_nominal:
        A = rng.normal(size=(p, p))
        nominal = np.vstack([A @ A.T + p * np.eye(p), rng.normal(size=p)])
    else:
        nominal = np.zeros((0, p))
    return fl, (q, qd, ref, env, fl.gain_matrix, fl.consts, state, nominal)


def evaluate(law, fl, inputs, fn, fill=0.0):
    p = fl.p
    outs = (
        np.full(p, fill),
        np.full(fl.n_state, fill),
        np.full((law.n_diag, p), fill),
        np.full(fl.n_scratch, fill),
    )
    fn(0.7, *inputs, *outs)
    return outs[:3]


# ----------------------------------------------------------------------- one evaluation


@pytest.mark.parametrize("name", LAWS)
@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), p=st.integers(1, 6))
def test_reference_and_compiled_agree(name, seed, p):
    law = get_law(name)
    fl, inputs = follower(law, p, np.random.default_rng(seed))
    compiled = evaluate(law, fl, inputs, law.kernel)
    reference = evaluate(law, fl, inputs, law.reference)
    for what, a, b in zip(("tau", "dstate", "diag"), compiled, reference, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=f"{name}: {what}")


@pytest.mark.parametrize("name", LAWS)
def test_every_output_is_written_and_z1_is_q_minus_q_r(name):
    law = get_law(name)
    for seed in range(5):
        fl, inputs = follower(law, 3, np.random.default_rng(seed))
        tau, dstate, diag = evaluate(law, fl, inputs, law.kernel, fill=np.nan)
        assert np.all(np.isfinite(tau)) and np.all(np.isfinite(dstate)), name
        assert np.all(np.isfinite(diag)), f"{name} leaves a diag row unwritten"
        q, ref = inputs[0], inputs[2]
        np.testing.assert_array_equal(diag[D_Z1], q - ref[0])
    assert law.signal_names[:3] == STANDARD_SIGNALS


@pytest.mark.parametrize("name", LAWS)
def test_bad_gains_name_the_law_field_and_value(name):
    law = get_law(name)
    for info in law.gains.describe():
        for bad in (-1e9, math.nan, "x"):
            with pytest.raises(GainError) as exc:
                law.make_gains(**{info.name: bad})
            err = exc.value
            assert (err.law, err.field) == (name, info.name)
            assert str(err).startswith(f"{name}: gain {info.name} = {bad!r}"[:30])
    paper = load_scenario().to_dict()
    field = law.gains.describe()[0].name
    paper["controller"]["gains"] = {name: {field: -1.0}}
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(paper)
    assert exc.value.field == f"controller.gains.{name}.{field}"


# ----------------------------------------------------------------------- the team stage


def team_layout(law, rng, p=(2, 3), team=True):
    """Two followers of ``law`` laid out for the stage, with one input row."""
    fls, inputs = zip(*(follower(law, k, rng) for k in p), strict=True)
    offsets = np.concatenate([[0], np.cumsum(p)])
    input_offsets = [0, 10 * p[0]]
    packed = controllers.pack(
        law,
        list(fls),
        offsets,
        input_offsets,
        effort=np.full(offsets[-1], 1e9),
        h=1e-3,
        scale=1.0,
        max_saturation=np.inf,
        team=team,
    )
    buf = kernels.StageBuffers(packed)
    nv = int(offsets[-1])
    row = np.concatenate([np.vstack([x[2], x[3]]).ravel() for x in inputs])
    for i, x in enumerate(inputs):
        sl = slice(offsets[i], offsets[i + 1])
        buf.qs[sl], buf.qds[sl] = x[0], x[1]
        row0 = kernels.HEADER + i * kernels.FOLLOWER_COLS
        s0 = packed.work.xs + 2 * nv + int(packed.iparams[row0 + kernels.F_STATE])
        buf.work[s0 : s0 + fls[i].n_state] = x[6]
    for start, k in buf.nominal:
        i = 0 if start == buf.nominal[0][0] else 1
        buf.work[start : start + (k + 1) * k] = inputs[i][7].ravel()
    return packed, buf, row, fls, inputs, offsets


@pytest.mark.parametrize("name", LAWS)
def test_the_stage_calls_each_follower_with_its_own_data(name):
    law = get_law(name)
    packed, buf, row, fls, inputs, offsets = team_layout(law, np.random.default_rng(1))
    assert kernels.evaluate_at(0.7, buf.work, buf.iparams, row) == OK
    w = packed.work
    tau = buf.work[w.tau_cmd : w.tau_cmd + offsets[-1]]
    for i, (fl, x) in enumerate(zip(fls, inputs, strict=True)):
        want, _, diag = evaluate(law, fl, x, law.kernel)
        np.testing.assert_array_equal(tau[offsets[i] : offsets[i + 1]], want)
        d0 = w.diag + law.n_diag * offsets[i]
        got = buf.work[d0 : d0 + diag.size].reshape(diag.shape)
        np.testing.assert_array_equal(got, diag)
    before = tau[: offsets[1]].copy()
    row2 = row.copy()
    row2[10 * 2 :] += 0.05  # move the second follower's references and envelope only
    buf.qs[2:] += 0.01
    assert kernels.evaluate_at(0.7, buf.work, buf.iparams, row2) == OK
    np.testing.assert_array_equal(tau[: offsets[1]], before)


@pytest.mark.parametrize("name", LAWS)
def test_the_team_evaluator_is_the_kernel_called_per_follower(name):
    """The compiled team loop (the kernel inlined) and the generic path agree."""
    law = get_law(name)
    assert team_evaluator(law.kernel) is not None, name
    outs = []
    for team in (True, False):
        packed, buf, row, *_ = team_layout(law, np.random.default_rng(3), team=team)
        assert bool(packed.iparams[kernels.H_TEAM] != 0) is team
        assert kernels.evaluate_at(0.7, buf.work, buf.iparams, row) == OK
        outs.append(buf.work[: packed.work.scratch].copy())  # state, slopes, torque, diag
    np.testing.assert_allclose(outs[0], outs[1], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", LAWS)
@pytest.mark.parametrize("team", [True, False])
def test_only_a_law_with_a_barrier_stops_at_it(name, team):
    law = get_law(name)
    _, buf, row, _, inputs, _ = team_layout(law, np.random.default_rng(2), team=team)
    kb = inputs[1][3][1, 1]
    buf.qs[3] = inputs[1][2][0, 1] + kb  # follower 2, joint 2: Z1 = kb exactly
    code = kernels.evaluate_at(0.7, buf.work, buf.iparams, row)
    assert code == (3 if law.barrier else OK)


# ----------------------------------------------------------------------- closed loop

DELAY = 0.02
HORIZON = 0.05  # > 2 * DELAY: the second follower hears the first's delayed packets


def short_team():
    """Leader -> f1 -> f2 (two Table-2 arms), 20 ms delays, 50 ms."""
    data = load_scenario().to_dict()
    data["followers"] = data["followers"][:2]
    data["graph"] = {"edges": [{"from": "leader", "to": "f1"}, {"from": "f1", "to": "f2"}]}
    data["graph"]["delay"] = DELAY
    for e in data["graph"]["edges"]:
        e["delay"] = DELAY
    for k in ("ka", "kb"):
        data["constraint"][k]["rate"] = [0.8, 0.5]
    eta0 = np.array([0.3, 0.9, 1.0])
    data["observer"]["eta0"] = [eta0.tolist()] * 2
    q_r0 = np.array(data["leader"]["F"]) @ eta0  # start near the reference: no saturation
    data["followers"][0]["q0"] = (q_r0 + np.array([0.05, -0.03])).tolist()
    data["followers"][1]["q0"] = (q_r0 + np.array([-0.04, 0.02])).tolist()
    data["sim"]["horizon"] = HORIZON
    data["controller"] = {"law": "algorithm1", "laws": ["algorithm1"]}
    return parse_scenario(data)


def naive_loop(sc):
    """numpy RK4; per arm per stage one pinocchio aba and one call of the law's py_func."""
    loop = build(sc)
    law, obs = loop.law, loop.observer
    h, n = sc.sim.step, len(sc.followers)
    leader = sc.leader.exosystem()
    arms = []
    for i, f in enumerate(sc.followers):
        robot = resolve_robot(f.source, f.kind)
        model = robot.model  # its own model: not the toolkit's team plant
        model.gravity = pinocchio.Motion(np.array([0, 0, -sc.sim.gravity]), np.zeros(3))
        fl = loop.follower_laws[i]
        env = loop.team.envelope.take(np.arange(loop.team.offsets[i], loop.team.offsets[i + 1]))
        arms.append((model, model.createData(), fl, env, sc.output_map(i), robot.limits.effort))
    eta0 = np.array(sc.observer.eta0)
    xi, v = obs.initial_innovation(eta0), leader.v0.copy()
    init = np.zeros((n, LEVELS, obs.m))
    init[:, 0] = eta0
    line = DelayLine(obs.follower_edges.source, obs.follower_edges.delay, h, init)
    E_half, E_full = obs.propagator(0.5 * h).T, obs.propagator(h).T
    L_half, L_full = leader.transition(0.5 * h), leader.transition(h)

    def est(k, stage, xi_, v_):
        return obs.estimate(xi_, line.read(k, stage), obs.leader_packets(v_))

    def rhs(i, t, e, q, qd, W):
        model, data, fl, env, F, effort = arms[i]
        p = fl.p
        ref = np.ascontiguousarray((F @ e[i].T).T)
        ev = np.ascontiguousarray(np.broadcast_arrays(*env.evaluate(t, *ref[:3]), np.zeros(p))[:6])
        nominal = np.zeros((0, p))
        if law.needs_nominal:
            M = pinocchio.crba(model, data, q)
            nominal = np.vstack([np.triu(M) + np.triu(M, 1).T, pinocchio.nle(model, data, q, qd)])
        tau, dW, diag = np.zeros(p), np.zeros(fl.n_state), np.zeros((law.n_diag, p))
        law.reference(t, q, qd, ref, ev, fl.gain_matrix, fl.consts, W, nominal, tau, dW, diag,
                      np.zeros(fl.n_scratch))  # fmt: skip
        tau = np.clip(tau, -effort, effort) / (1.0 - sc.sim.disturbance)
        return np.array(pinocchio.aba(model, data, q, qd, tau)), dW, diag

    q = [np.array(f.q0, float) for f in sc.followers]
    qd = [np.array(f.qd0, float) for f in sc.followers]
    W = [np.zeros(fl.n_state) for _, _, fl, *_ in arms]
    now = est(0, 0, xi, v)
    for k in range(sc.sim.n_steps):
        t = k * h
        line.push(k, now)
        e0 = now
        e_half = est(k, 1, xi @ E_half, L_half @ v)
        xi, v = xi @ E_full, L_full @ v
        now = est(k, 2, xi, v)
        for i in range(n):
            x, u, w = q[i], qd[i], W[i]
            a1, w1, _ = rhs(i, t, e0, x, u, w)
            x2, u2, W2 = x + 0.5 * h * u, u + 0.5 * h * a1, w + 0.5 * h * w1
            a2, w2, _ = rhs(i, t + 0.5 * h, e_half, x2, u2, W2)
            x3, u3, W3 = x + 0.5 * h * u2, u + 0.5 * h * a2, w + 0.5 * h * w2
            a3, w3, _ = rhs(i, t + 0.5 * h, e_half, x3, u3, W3)
            x4, u4, W4 = x + h * u3, u + h * a3, w + h * w3
            a4, w4, _ = rhs(i, t + h, now, x4, u4, W4)
            q[i] = x + h / 6.0 * (u + 2.0 * u2 + 2.0 * u3 + u4)
            qd[i] = u + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            W[i] = w + h / 6.0 * (w1 + 2.0 * w2 + 2.0 * w3 + w4)
    t_end = sc.sim.n_steps * h
    diag = [rhs(i, t_end, now, q[i], qd[i], W[i])[2] for i in range(n)]
    return np.concatenate(q), np.concatenate(diag, axis=1)


@pytest.fixture(scope="module")
def team():
    return short_team()


@pytest.mark.parametrize("name", LAWS)
def test_closed_loop_agrees_with_the_naive_loop(team, name):
    sc = team.with_run(law=name)
    assert sc.sim.horizon > 2 * max(e.delay for e in sc.edges)
    rec = run_once(sc)
    assert rec.meta.status == "complete", rec.meta.fault
    q_naive, diag_naive = naive_loop(sc)
    np.testing.assert_allclose(rec["q"][-1], q_naive, rtol=0, atol=1e-9)
    law = get_law(name)
    for k, signal in enumerate(law.signal_names):  # recorded, as the law computes them
        assert rec[signal].shape == rec["q"].shape, signal
        np.testing.assert_allclose(rec[signal][-1], diag_naive[k], rtol=1e-7, atol=1e-9)
    assert [s["name"] for s in rec.meta.law_signals] == [s.name for s in law.signals]
    assert rec.meta.model_based is law.needs_nominal
    assert (rec.meta.nominal is not None) is law.needs_nominal


def test_the_closed_loop_tells_the_laws_apart(team):
    """The agreement above is not vacuous: the laws move the arms differently (and
    no torque saturates), so a wrong law or wiring would show."""
    assert [f.source for f in team.followers] == ["follower_1", "follower_2"]
    finals = {}
    for name in ("algorithm1", "pd", "computed_torque"):
        rec = run_once(team.with_run(law=name))
        assert np.abs(rec["tau_cmd"]).max() < 50.0  # below the effort limit
        finals[name] = rec["q"][-1]
    assert np.abs(finals["algorithm1"] - finals["pd"]).max() > 1e-3
    assert np.abs(finals["pd"] - finals["computed_torque"]).max() > 1e-3
