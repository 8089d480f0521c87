"""toolkit.deploy.follower: the follower's tick reproduces the simulator, and it loads no plant.

The closed-form check: the followers' cores, a plant integrated as the simulator's
sampled-data path does and a network with the scenario's exact delays, run in
virtual time in this process, give the simulator's trajectory (rate 200 Hz, the
paper's 0.5 s delays) to round-off. A deployment differs from this only in its
real clock and transport.
"""

from __future__ import annotations

import heapq

import numpy as np
import pytest
from isolation import loaded_by

from toolkit.deploy.follower import LEADER, EdgeInbox, FollowerCore, Held
from toolkit.deploy.plan import DeployedRun, FollowerPlan, deploy_scenario, traced_twin
from toolkit.deploy.planning import make_plans
from toolkit.errors import DeployError
from toolkit.plant.hold import rk4_hold_step
from toolkit.sim.assemble import assemble
from toolkit.sim.loop import simulate


def test_importing_it_loads_no_plant():
    assert loaded_by("toolkit.deploy.follower") == []


def virtual_deployment(sc, loop, plans, log=None):
    """The team's cores, the plant and exact-delay links in virtual time. Returns q (T, nv).

    ``log``: a list that gets ``(send, source, target, delivery)`` of every packet."""
    cores = [FollowerCore(sc, p) for p in plans]
    names = [f.name for f in sc.followers]
    h = sc.sim.step
    r = round(1.0 / (sc.controller.rate * h))
    plant = loop.team.plant
    aba, model, data, scale = plant.forward_dynamics_call()
    nv = plant.nv
    q = np.concatenate([f.q0 for f in sc.followers]).astype(float)
    v = np.concatenate([f.qd0 for f in sc.followers]).astype(float)
    offsets = loop.team.offsets
    leader = loop.team.leader
    queue: list = []  # (arrival, seq, target, source, send, value)
    seq = 0
    tau = np.zeros(nv)
    out = [q.copy()]
    for k in range(sc.sim.n_steps + 1):
        if k % r == 0:
            t = k * h
            while queue and queue[0][0] <= t + 1e-12:
                arrival, _, target, source, send, value = heapq.heappop(queue)
                cores[names.index(target)].inboxes[source].offer(send, arrival, value)
            for i, core in enumerate(cores):
                sl = slice(offsets[i], offsets[i + 1])
                res = core.tick(t, q[sl], v[sl])
                assert res.fault is None
                tau[sl] = res.tau
                for e in sc.edges:
                    if e.source == names[i]:
                        seq += 1
                        heapq.heappush(queue, (t + e.delay, seq, e.target, e.source, t, res.eta))
                        if log is not None:
                            log.append((t, e.source, e.target, t + e.delay))
            for e in sc.edges:
                if e.source == LEADER:
                    seq += 1
                    if log is not None:
                        log.append((t, LEADER, e.target, t + e.delay))
                    vt = leader.transition(t) @ leader.v0
                    heapq.heappush(queue, (t + e.delay, seq, e.target, LEADER, t, vt))
        if k == sc.sim.n_steps:
            break
        q, v = rk4_hold_step(aba, model, data, q, v, tau * scale, h)
        out.append(q.copy())
    return np.array(out)


def write_trace(path, log):
    with open(path, "w") as fh:
        fh.write("send_time,source,target,delivery_time\n")
        for send, src, dst, arrival in log:
            fh.write(f"{send!r},{src},{dst},{arrival!r}\n")


@pytest.mark.parametrize(
    ("law", "compensate", "horizon", "tol"),
    [
        ("algorithm1", "age", 1.5, 1e-9),
        ("algorithm1", False, 1.5, 1e-9),
        # sampled at 200 Hz, Algorithm 2 chatters and amplifies round-off (the simulator
        # and the core order their sums differently): a shorter run, a looser bound
        ("algorithm2", "age", 0.2, 1e-8),
    ],
)
def test_cores_reproduce_the_simulator(tmp_path, law, compensate, horizon, tol):
    """Against the simulation of the same packets (the traced twin) to round-off; with
    age compensation, against the plain simulation too (the leader's past before
    t = 0 no longer matters)."""
    sc = deploy_scenario(DeployedRun(law=law, compensate=compensate, horizon=horizon))
    loop = assemble(sc)
    log: list = []
    q_dep = virtual_deployment(sc, loop, make_plans(sc, loop), log)
    write_trace(tmp_path / "trace.csv", log)
    twin = traced_twin(sc, tmp_path / "trace.csv")
    q_sim = simulate(assemble(twin))["q"]
    assert q_sim.shape == q_dep.shape
    assert np.max(np.abs(q_dep - q_sim)) < tol
    if compensate == "age":
        assert np.max(np.abs(q_dep - simulate(loop)["q"])) < tol


def test_inbox_keeps_the_newest_by_send_time():
    box = EdgeInbox("f1", Held(-0.001, np.zeros(3)))
    box.offer(0.10, 0.60, np.ones(3))
    box.offer(0.05, 0.61, 2 * np.ones(3))  # overtaken: older, arrives later
    box.offer(0.20, 0.90, 3 * np.ones(3))
    box.take_until(0.65)
    assert box.held.send_time == 0.10 and box.out_of_order == 1
    box.take_until(0.89)
    assert box.held.send_time == 0.10  # the third has not arrived by then
    box.take_until(0.90)
    assert box.held.send_time == 0.20 and np.all(box.held.value == 3)


def test_plan_of_another_law_is_refused():
    sc = deploy_scenario(DeployedRun(horizon=1.0))
    plan = make_plans(sc)[0]
    other = FollowerPlan.from_json(plan.to_json().replace('"algorithm1"', '"algorithm2"'))
    with pytest.raises(DeployError, match="make the plans again"):
        FollowerCore(sc, other)
