"""The deployment's plant: the simulated team integrates as the simulator does; the agent's
newest-command rule, watchdog, clip and state messages, without a transport."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import numpy as np
import pytest

from toolkit.deploy.keys import Keys, new_run_id
from toolkit.deploy.plant import PlantAgent, PlantNode, SimulatedPlant
from toolkit.deploy.wire import PLANT, Decoder, Kind, Message, encode, start_data
from toolkit.errors import DeployError
from toolkit.scenario import load_scenario, parse_scenario
from toolkit.sim.assemble import assemble, assemble_team
from toolkit.sim.loop import run_once


@pytest.fixture(scope="module")
def paper_team():
    return assemble_team(load_scenario())


def _sampled_paper(horizon: float, rate: float) -> dict:
    text = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")
    d = copy.deepcopy(tomllib.loads(text))
    d["sim"]["horizon"] = horizon
    d["controller"]["rate"] = rate
    return d


def test_the_simulated_plant_integrates_as_the_sampled_simulator():
    """Fed the simulator's held torques step by step, it reproduces the simulator's q, q'."""
    sc = parse_scenario(_sampled_paper(0.5, 200.0))
    rec = run_once(sc)
    assert rec.meta.status == "complete"
    plant = SimulatedPlant(assemble(sc))
    q, _qd = plant.reset()
    np.testing.assert_array_equal(q, rec["q"][0])
    off = plant.offsets
    for k in range(rec.t.size - 1):
        tau = {n: rec["tau"][k, off[i] : off[i + 1]] for i, n in enumerate(plant.names)}
        plant.advance(tau, plant.step_time)
        np.testing.assert_allclose(plant.q, rec["q"][k + 1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(plant.qd, rec["qd"][k + 1], rtol=0, atol=1e-12)
    assert plant.steps == rec.t.size - 1
    assert plant.scale == pytest.approx(1 / 0.95)  # the paper's 5 % disturbance


def test_the_simulated_plant_steps_like_the_zero_order_hold(paper_team):
    """Against ``ZeroOrderHold.step`` itself, with a held torque, over N steps."""
    from toolkit.interrupts import Interrupts
    from toolkit.sim.drive_sampled import ZeroOrderHold
    from toolkit.sim.stepping import prepare

    sc = paper_team.scenario
    loop = assemble(sc, paper_team)
    st = prepare(loop, Interrupts())
    aba, model, data, scale = paper_team.plant.forward_dynamics_call()
    zoh = ZeroOrderHold(st.buf, aba, model, data, 1, None)
    plant = SimulatedPlant(paper_team)
    plant.reset()
    rng = np.random.default_rng(3)
    for _block in range(5):
        held = rng.uniform(-20, 20, plant.nv)
        zoh.tau_aba[:] = held * scale
        zoh.state_dot[:] = 0.0
        tau = {n: held[plant.joints(n)] for n in plant.names}
        for _ in range(40):
            zoh.step()
        plant.advance(tau, 40 * plant.step_time)  # several steps at once
        nv = plant.nv
        np.testing.assert_allclose(plant.q, zoh.X[:nv], rtol=0, atol=1e-12)
        np.testing.assert_allclose(plant.qd, zoh.X[nv : 2 * nv], rtol=0, atol=1e-12)
    _q, _qd, applied = plant.state("f2")
    np.testing.assert_array_equal(applied, held[plant.joints("f2")])


def test_on_the_native_shim_the_plant_steps_the_python_steps_bits(paper_team, monkeypatch):
    from conftest import native_or_skip

    from toolkit.plant.native import ENV_THREADS, NATIVE, PYTHON_ABA

    native_or_skip()
    monkeypatch.setenv(ENV_THREADS, "2")  # what a run of this team would get
    fast, slow = SimulatedPlant(paper_team), SimulatedPlant(paper_team, native=False)
    assert (fast.path, slow.path) == (NATIVE, PYTHON_ABA)
    assert fast.native.threads == 1  # paced to the clock: no second thread spinning
    rng = np.random.default_rng(8)
    for _block in range(10):
        held = rng.uniform(-30, 30, fast.nv)
        tau = {n: held[fast.joints(n)] for n in fast.names}
        fast.advance(tau, 25 * fast.step_time)
        slow.advance(tau, 25 * slow.step_time)
        np.testing.assert_array_equal(fast.q, slow.q)
        np.testing.assert_array_equal(fast.qd, slow.qd)
    assert fast.steps == slow.steps == 250


def test_the_simulated_plant_refuses_bad_steps_and_sizes(paper_team):
    plant = SimulatedPlant(paper_team)
    with pytest.raises(ValueError, match="whole number"):
        plant.advance({}, 1.5 * plant.step_time)
    with pytest.raises(ValueError, match="f1 takes 2 torques, got 3"):
        plant.advance({"f1": np.zeros(3)}, plant.step_time)
    assert plant.names == ("f1", "f2", "f3", "f4") and plant.dofs == (2, 2, 2, 2)
    np.testing.assert_array_equal(plant.effort_limit("f1"), paper_team.plant.effort_limit[:2])


class Integrator(PlantNode):
    """Two followers of one joint each, q' = tau (Euler), for the agent's logic."""

    names = ("a", "b")
    dofs = (1, 1)
    step_time = 0.01

    def __init__(self):
        self.reset()

    def effort_limit(self, name):
        return np.array([5.0])

    def reset(self):
        self.q = {n: np.zeros(1) for n in self.names}
        self.tau = {n: np.zeros(1) for n in self.names}
        return np.zeros(2), np.zeros(2)

    def advance(self, tau, dt):
        for n in self.names:
            self.tau[n] = np.asarray(tau.get(n, np.zeros(1)), float)
            self.q[n] = self.q[n] + dt * self.tau[n]

    def state(self, name):
        return self.q[name].copy(), self.tau[name].copy(), self.tau[name].copy()


def _cmd(run, sender, t, tau, seq=0):
    return encode(run, Message(Kind.COMMAND, sender, seq, t, np.asarray(tau, float)))


def test_the_agent_keeps_the_newest_command_by_send_time_and_clips_it():
    run = new_run_id()
    agent = PlantAgent(Integrator(), run, watchdog=0.05)
    keys = Keys(run)
    assert agent.on_command(keys.command("a"), _cmd(run, 0, 0.02, [1.0]), now=0.021)
    assert not agent.on_command(keys.command("a"), _cmd(run, 0, 0.01, [9.0], 1), now=0.022)
    assert agent.on_command(keys.command("b"), _cmd(run, 1, 0.02, [-40.0]), now=0.023)
    assert not agent.on_command(keys.command("a"), _cmd(run, 0, 0.03, [1.0, 2.0]), now=0.03)
    assert not agent.on_command(keys.command("a"), _cmd(run, 0, 0.03, [np.nan]), now=0.03)
    assert not agent.on_command(keys.command("a"), b"garbage", now=0.03)
    assert not agent.on_command(keys.command("a"), _cmd(new_run_id(), 0, 0.04, [2.0]), now=0.03)
    assert not agent.on_command(keys.command("zz"), _cmd(run, 0, 0.04, [2.0]), now=0.03)
    tau, flags = agent.torques(0.03, now=0.03)
    assert tau["a"].tolist() == [1.0] and tau["b"].tolist() == [-5.0]  # clipped to the limit
    assert flags == {"a": False, "b": False}
    dropped = agent.dropped_total
    assert dropped["out_of_order"] == 1 and dropped["wrong_size"] == 1
    assert dropped["non_finite"] == 1 and dropped["malformed"] == 1
    assert dropped["other_run"] == 1 and dropped["unknown_follower"] == 1


def test_the_watchdog_zeroes_a_silent_follower_and_records_the_event():
    """A fake clock: ``now`` is handed in; a is silent from 0.1 s to 0.3 s."""
    run = new_run_id()
    node = Integrator()
    agent = PlantAgent(node, run, watchdog=0.045)
    keys = Keys(run)
    sent = []

    def publish(key, payload):
        sent.append((key, payload))

    for k in range(50):
        now = k * node.step_time + 0.001
        if not 10 <= k < 30:
            agent.on_command(keys.command("a"), _cmd(run, 0, now - 0.0005, [2.0], k), now)
        agent.on_command(keys.command("b"), _cmd(run, 1, now - 0.0005, [1.0], k), now)
        agent.catch_up(k, now, publish)
    assert agent.k == 50
    assert len(agent.events) == 1
    ev = agent.events[0]
    assert ev.follower == "a"
    # the last command arrived at 0.091 s: stale once now - 0.091 > 0.045, i.e. from step 14
    assert ev.start == pytest.approx(0.14) and ev.end == pytest.approx(0.30)
    dec = Decoder(run)
    states = [(key, dec.decode(p, Kind.STATE)) for key, p in sent]
    a = [m for key, m in states if key == keys.state("a")]
    assert len(a) == 50 and all(m.sender == PLANT for m in a)
    assert [m.seq for m in a] == list(range(50))
    assert [m.send_time for m in a] == pytest.approx([k * 0.01 for k in range(50)])
    flag = np.array([m.data[3] for m in a])
    assert np.flatnonzero(flag).tolist() == list(range(14, 30))
    tau = np.array([m.data[2] for m in a])
    assert np.all(tau[14:30] == 0) and tau[13] == 2.0 and tau[30] == 2.0
    # the integrator saw exactly the torques of the state messages
    assert node.q["a"][0] == pytest.approx(0.01 * tau.sum())
    b = [m for key, m in states if key == keys.state("b")]
    assert not any(m.data[3] for m in b)


def test_missed_deadlines_are_caught_up_every_state_logged_only_the_newest_sent():
    run = new_run_id()
    node = Integrator()
    agent = PlantAgent(node, run, watchdog=1.0, publish_every=2)
    keys, dec = Keys(run), Decoder(run)
    sent = []
    agent.catch_up(0, 0.0, lambda k, p: sent.append((k, p)))
    agent.catch_up(5, 0.05, lambda k, p: sent.append((k, p)))  # steps 1..4 skipped by the pacer
    agent.catch_up(8, 0.08, lambda k, p: sent.append((k, p)))
    assert agent.k == 9 and agent.late_steps == 4 + 2
    # the followers get the newest state of each catch-up only (a follower takes the
    # newest; the stale ones would queue ahead of it)
    live = sorted({dec.decode(p).send_time for k, p in sent if k == keys.state("a")})
    assert live == pytest.approx([0.0, 0.04, 0.08])
    # the plant log has them all, late ones too, on the grid
    rows = np.concatenate([dec.decode(p).data for k, p in sent if k == keys.plant_log()])
    times = sorted(set(rows.reshape(-1, 2 + 3 + 1)[:, 1].round(9)))
    assert times == pytest.approx([0.0, 0.02, 0.04, 0.06, 0.08])


def test_the_start_and_stop_messages_are_read():
    run = new_run_id()
    agent = PlantAgent(Integrator(), run)
    keys = Keys(run)
    assert agent.watchdog == pytest.approx(4 / 200.0)  # no rate: the default 200 Hz
    assert PlantAgent(Integrator(), run, control_rate=500.0).watchdog == pytest.approx(4 / 500)
    start = Message(Kind.CONTROL, 0xFFFD, 0, 0.0, start_data(123456789012345, 20.0))
    agent.on_control(keys.control("start"), encode(run, start))
    assert agent.epoch_ns == 123456789012345 and agent.horizon == 20.0
    agent.on_control(
        keys.control("stop"), encode(run, Message(Kind.CONTROL, 0xFFFD, 1, 0.0, np.array([2.0])))
    )
    assert agent.stop_reason == 2.0


def test_the_example_custom_plant_runs_as_the_plant_agent():
    """examples/custom_plant.py: a PlantNode of damped double integrators under the agent."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "custom_plant.py"
    spec = importlib.util.spec_from_file_location("custom_plant", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    node = mod.DampedJoints({"f1": 2, "f2": 1}, step_time=0.001, mass=0.5, damping=2.0)
    run = new_run_id()
    agent = PlantAgent(node, run, watchdog=0.1)
    keys = Keys(run)
    sent = []
    for k in range(1000):
        now = k * 0.001
        agent.on_command(keys.command("f1"), _cmd(run, 0, now, [1.0, 80.0], k), now)
        agent.catch_up(k, now, lambda key, p: sent.append(key))
    q, qd, tau = node.state("f1")
    assert tau.tolist() == [1.0, 50.0]  # clipped to the drives' limit
    # the exact solution of m q'' = u - c q' from rest, after 1 s
    a, u = 4.0, 1.0
    t = 1.0
    assert qd[0] == pytest.approx(u / 2.0 * (1 - np.exp(-a * t)), rel=1e-9)
    assert q[0] == pytest.approx(u / 2.0 * (t - (1 - np.exp(-a * t)) / a), rel=1e-9)
    # f2 never sent a command: zero torque, flagged by the watchdog after 0.1 s
    assert [e.follower for e in agent.events] == ["f2"]
    assert agent.events[0].start == pytest.approx(0.101)
    assert node.state("f2")[0].tolist() == [0.0]
    assert sent.count(keys.state("f1")) == 1000


class FakeSession:
    """Enough of a Zenoh session for ``PlantAgent.run``: a ``start`` answers ``ready``."""

    def __init__(self, run, stop_after=None):
        self.run, self.subs, self.put = run, [], []
        self.keys = Keys(run)
        self.stop_after = stop_after

    def declare_subscriber(self, key, callback):
        self.subs.append((key, callback))
        return type("Sub", (), {"undeclare": lambda self: None})()

    def declare_publisher(self, key):
        session = self

        class Pub:
            def put(self, payload):
                session.put.append((key, payload))
                session.react(key)

        return Pub()

    def deliver(self, key, payload):
        sample = type("S", (), {})()
        sample.key_expr, sample.payload = key, type("P", (), {"to_bytes": lambda s: payload})()
        for pattern, cb in self.subs:
            if pattern == key or (pattern.endswith("/**") and key.startswith(pattern[:-2])):
                cb(sample)

    def react(self, key):
        import time

        if key == self.keys.control("ready/plant"):
            data = start_data(time.time_ns() + 50_000_000, 0.1)
            msg = Message(Kind.CONTROL, 0xFFFD, 0, 0.0, data)
            self.deliver(self.keys.control("start"), encode(self.run, msg))
        states = sum(1 for k, _ in self.put if "/state/" in k)
        if self.stop_after is not None and states == self.stop_after:
            msg = Message(Kind.CONTROL, 0xFFFD, 1, 0.0, np.array([0.0]))
            self.deliver(self.keys.control("stop"), encode(self.run, msg))


def test_the_agent_runs_to_a_stop_and_reports_a_failing_node():
    run = new_run_id()
    session = FakeSession(run, stop_after=2 * 30)
    agent = PlantAgent(Integrator(), run, session=session, watchdog=1.0)
    agent.run(start_timeout=5)
    keys = Keys(run)
    assert agent.stop_reason == 0.0 and agent.k >= 29  # (the state of step 0 comes first)
    assert session.put[-1][0] == keys.control("done/plant")

    class Failing(Integrator):
        def advance(self, tau, dt):
            if self.q["a"][0] >= 0.0 and getattr(self, "n", 0) >= 5:
                raise FloatingPointError("the model diverged")
            self.n = getattr(self, "n", 0) + 1
            super().advance(tau, dt)

    session = FakeSession(run)
    agent = PlantAgent(Failing(), run, session=session, watchdog=1.0)
    with pytest.raises(FloatingPointError, match="diverged"):
        agent.run(start_timeout=5)
    key, payload = session.put[-1]
    assert key == keys.control("fault/plant")
    assert Decoder(run).decode(payload).data.tolist() == [pytest.approx(0.05)]


def test_a_stop_before_the_start_ends_the_wait():
    run = new_run_id()
    session = FakeSession(run)
    session.react = lambda key: session.deliver(
        Keys(run).control("stop"), encode(run, Message(Kind.CONTROL, 0xFFFD, 0, 0.0, np.ones(1)))
    )
    with pytest.raises(DeployError, match="stopped before it started"):
        PlantAgent(Integrator(), run, session=session).run(start_timeout=5)


def test_the_plant_log_carries_every_state_message_to_the_recorder(paper_team):
    from toolkit.deploy.recorder import RecorderAgent

    sc = paper_team.scenario
    loop = assemble(sc, paper_team)
    run = new_run_id()
    agent = PlantAgent(SimulatedPlant(paper_team), run, watchdog=1.0, publish_every=5)
    assert agent.log_every == 4  # 20 ms of states at 5 ms each
    rec = RecorderAgent(loop, run)
    keys, dec = Keys(run), Decoder(Keys(run).run)
    states, logs = [], 0
    for k in range(0, 46, 5):  # ten rounds of state messages: two logs, two rounds left
        for key, payload in agent.state_messages(k * agent.h, *agent.torques(k * agent.h, 0.0)):
            if key == keys.plant_log():
                logs += 1
                rec.on_message(key, payload, k * agent.h + 1e-4)
            else:
                msg = dec.decode(payload, Kind.STATE)
                states.append((key.rsplit("/", 1)[1], msg.send_time, msg.data))
        agent.node.advance(
            {n: np.ones(p) for n, p in zip(agent.node.names, agent.node.dofs, strict=True)},
            5 * agent.h,
        )
    assert logs == 2 and len(agent.log_rows) == 2 * len(agent.node.names)
    key, payload = agent.log_message(45 * agent.h)  # the flush at the end
    rec.on_message(key, payload, 0.05)
    for name in agent.node.names:
        got = rec.states[name]
        sent = [(t, d) for n, t, d in states if n == name]
        assert got.time == [t for t, _ in sent]
        for a, (_, b) in zip(got.data, sent, strict=True):
            np.testing.assert_array_equal(a, b)
    assert len(rec.plant_lag) == 3  # one per log, from its newest state
    # a log cut short is refused from the cut on, and counted
    bad = Message(Kind.STATE, PLANT, 99, 0.1, np.array([0.0, 0.1, 1.0]))
    rec.on_message(keys.plant_log(), encode(keys.run, bad), 0.1)
    assert rec.dropped["wrong_size"] == 1
