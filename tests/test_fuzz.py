"""Property-based fuzzing of scenarios on the built-in 2-link followers.

Hypothesis draws valid and invalid scenarios: random graphs (sometimes violating
Assumption 1), delays (0, at least a step, negative, or between 0 and a step),
envelopes (sometimes infeasible), gains (sometimes negative, zero, NaN or huge),
leaders (sometimes violating Assumption 3), short horizons, and sometimes a plant
that raises. The properties:

* loading (``parse_scenario`` and ``loop.build``) raises nothing but
  :class:`~toolkit.errors.ToolkitError` subclasses;
* an accepted scenario runs to its horizon or stops with a recorded fault
  (``status`` complete or fault), never an exception;
* no non-finite number reaches the record unmarked: every signal is finite, or
  the run stopped on a ``non_finite`` fault and kept only the samples before it.

``test_fuzz_summary`` prints how many examples ran and which outcomes they hit.
"""

from __future__ import annotations

import collections
import contextlib
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from toolkit.errors import ToolkitError
from toolkit.plant.team import TeamPlant
from toolkit.records.record import SIGNALS
from toolkit.scenario import parse_scenario
from toolkit.sim import loop

MAX_EXAMPLES = 600
OUTCOMES: collections.Counter[str] = collections.Counter()
FAULT_KINDS = {"barrier", "non_finite", "saturation", "plant"}
STATE = ("t", "q", "qd", "Z1", "q_r", "ka", "kb", "eta", "v", "q_leader")
"""Signals that must be finite in every record, whatever its status."""
MARKED = "non-finite controller signals before a non_finite fault"

BAD_NUMBERS = [math.nan, math.inf, -math.inf, -1.0, 0.0, 1e300, -1e300, True, "abc", "1/0"]


def number(lo: float, hi: float, bad: float = 0.1) -> st.SearchStrategy:
    """Mostly a float in [lo, hi]; with probability ~``bad`` something hostile."""
    good = st.floats(lo, hi, allow_nan=False, allow_infinity=False)
    if not bad:
        return good
    weight = max(1, round(1 / bad) - 1)
    return st.one_of(*([good] * weight), st.sampled_from(BAD_NUMBERS))


@st.composite
def scenarios(draw) -> tuple[dict, int | None]:
    """A scenario dict and, sometimes, the plant call at which to inject a failure.

    About 70 % of the draws are meant to be valid (stressed: tight envelopes,
    huge gains, large initial velocities, short saturation limits); the rest carry
    hostile values anywhere (bad numbers, sub-step or negative delays, graphs that
    miss a follower, unstable or misshapen leaders).
    """
    valid = draw(st.integers(0, 9)) < 7
    bad = 0.0 if valid else 0.12

    def num(lo: float, hi: float) -> st.SearchStrategy:
        return number(lo, hi, bad)

    n = draw(st.integers(1, 4))
    names = [f"f{i + 1}" for i in range(n)]
    step = draw(st.sampled_from([1e-3, 2e-3]))
    k = draw(st.integers(round(0.02 / step), round(0.2 / step)))
    sim: dict = {"horizon": k * step, "step": step}
    if draw(st.booleans()):
        sim["record_every"] = draw(st.integers(1, 20))
    if draw(st.booleans()):
        sim["disturbance"] = draw(num(0.0, 0.2))
    if draw(st.integers(0, 3)) == 0:
        sim["max_saturation"] = draw(num(0.002, 0.05))
        sim["on_fault"] = draw(st.sampled_from(["stop", "continue"]))

    followers = []
    for name in names:
        f: dict = {
            "name": name,
            "robot": draw(st.sampled_from([f"follower_{j}" for j in range(1, 5)])),
            "q0": [draw(num(-1.0, 1.0)) for _ in range(2)],
        }
        if draw(st.booleans()):
            f["qd0"] = [draw(num(-30.0, 30.0)) for _ in range(2)]
        followers.append(f)

    # graph: a random edge set, with a spanning chain from the leader when valid
    pairs = [(s, t) for s in ["leader", *names] for t in names if s != t]
    edges = set(draw(st.lists(st.sampled_from(pairs), max_size=8)))
    if valid or draw(st.booleans()):
        edges |= {("leader", names[0])} | {(names[i], names[i + 1]) for i in range(n - 1)}
    if not edges:
        edges = {("leader", names[0])}
    good_delay = st.one_of(st.just(0.0), st.floats(step, 0.05))
    delay = (
        good_delay
        if valid
        else st.one_of(
            good_delay,
            st.floats(1e-6, 0.99 * step),  # between 0 and a step: refused
            st.floats(-0.1, -1e-6),  # negative: refused
            st.sampled_from([math.nan, math.inf]),
        )
    )
    graph: dict = {
        "edges": [[s, t, draw(delay)] if draw(st.booleans()) else [s, t] for s, t in sorted(edges)]
    }
    if draw(st.booleans()):
        graph["delay"] = draw(delay)

    # leader: an oscillator on the imaginary axis (or not, or misshapen)
    kinds = ["rotation", "paper"] if valid else ["rotation", "unstable", "misshapen"]
    leader_kind = draw(st.sampled_from(kinds))
    if leader_kind == "paper":
        w = 0.1 * math.pi
        S = [[0, w, 0], [-w, 0, 0], [0, 0, 0]]
        v0 = [0, 1, 1]
    else:
        w = draw(st.floats(0.1, 3.0))
        S = [[0, w], [-w, 0]] if leader_kind != "unstable" else [[0.1, w], [-w, 0.0]]
        v0 = [0.0, 1.0]
    m = len(v0)
    F = [[draw(st.floats(-1.0, 1.0)) for _ in range(m)] for _ in range(2)]
    if leader_kind == "misshapen":
        F = F[:1]
    leader = {"S": S, "v0": v0, "F": F}

    # envelope (sometimes too tight to hold, or infeasible), or bounds on q
    def curve(offset_lo: float, offset_hi: float, amp_lo: float) -> dict:
        c = {
            "offset": draw(num(offset_lo, offset_hi)),
            "amplitude": draw(num(amp_lo, 5.0)),
            "rate": draw(num(0.0, 3.0)),
        }
        if draw(st.integers(0, 4)) == 0:
            c["offset"] = [draw(num(offset_lo, offset_hi)) for _ in range(n)]
        return c

    shape = draw(st.integers(0, 9))
    if shape == 0:
        constraint = {
            "kind": "bounds",
            "lower": curve(-4.0, -1.0, -1.0),
            "upper": curve(1.0, 4.0, 0.0),
        }
    elif shape == 1:  # tight: a barrier fault, or infeasible at t = 0
        tight = {"offset": draw(st.floats(0.02, 0.3)), "amplitude": 0.0, "rate": 0.0}
        constraint = {"kind": "envelope", "ka": tight, "kb": dict(tight)}
    elif shape == 2:  # enormous, with arms thrown hard: the plant's state overflows
        wide = {"offset": draw(st.sampled_from([1e12, 1e100, 1e300])), "amplitude": 0.0}
        constraint = {"kind": "envelope", "ka": wide, "kb": dict(wide)}
        speed = draw(st.sampled_from([1e4, 1e5, 1e6]))
        for f in followers:
            f["qd0"] = [speed, -speed]
    else:
        lo = 0.05 if valid else -0.5
        constraint = {"kind": "envelope", "ka": curve(0.05, 3.0, lo), "kb": curve(0.05, 3.0, lo)}

    law = draw(st.sampled_from(["algorithm1", "algorithm2", "sign"]))
    gains = {}
    keys = st.sampled_from(["k1", "K2", "alpha", "mu", "beta", "iota", "delta"])
    for key in draw(st.lists(keys, max_size=4, unique=True)):
        huge = st.sampled_from([1e4, 1e5, 1e6])  # diverging: non_finite or saturation
        gains[key] = draw(st.one_of(num(0.1, 100.0), num(0.1, 100.0), huge))
    controller: dict = {"law": law, "laws": [law]}
    if gains:
        controller["gains"] = {law: gains}
    if draw(st.integers(0, 5)) == 0:
        controller["network"] = {"nodes": draw(st.integers(1, 12)), "width": draw(num(0.5, 5.0))}

    data = {
        "name": "fuzz",
        "sim": sim,
        "followers": followers,
        "graph": graph,
        "leader": leader,
        "constraint": constraint,
        "controller": controller,
        "observer": {"compensate": draw(st.booleans())},
    }
    fail_at = draw(st.one_of(st.none(), st.none(), st.none(), st.integers(1, 400)))
    return data, fail_at


@contextlib.contextmanager
def plant_raising_at(call: int | None):
    """The team's forward dynamics raises RuntimeError at call number ``call``."""
    if call is None:
        yield
        return
    original = TeamPlant.forward_dynamics_call

    def patched(self):
        aba, model, data, scale = original(self)
        count = [0]

        def failing(*args):
            count[0] += 1
            if count[0] == call:
                raise RuntimeError("injected plant failure")
            return aba(*args)

        return failing, model, data, scale

    TeamPlant.forward_dynamics_call = patched
    try:
        yield
    finally:
        TeamPlant.forward_dynamics_call = original


def check_record(rec, sc) -> str:
    meta = rec.meta
    status = meta.status
    assert status in ("complete", "fault"), status
    T = len(rec.t)
    for name in SIGNALS:
        assert rec[name].shape[0] == T, name
    every = sc.sim.record_every
    if status == "complete":
        assert meta.fault is None and meta.partial is False
        assert meta.steps_done == sc.sim.n_steps
        assert sc.sim.n_steps // every + 1 == T
        assert all(f.kind == "saturation" for f in meta.faults)  # on_fault = continue
        outcome = "complete" + ("+continued" if meta.faults else "")
    else:
        fault = meta.fault
        assert meta.partial is True and fault in meta.faults
        assert fault.kind in FAULT_KINDS
        assert set(fault.to_dict()) >= {"kind", "time", "follower", "joint", "message"}
        assert 0.0 <= fault.time <= sc.sim.horizon + 1e-12
        assert T >= 1 and rec.t[-1] <= fault.time + 1e-12
        if fault.kind != "plant":
            assert fault.follower in meta.followers and fault.joint in (0, 1)
        outcome = f"fault:{fault.kind}"
    # the state and the reference are always finite in the record
    for name in STATE:
        assert np.isfinite(rec[name]).all(), name
    # any other non-finite sample must be marked: a non_finite fault, samples before it only
    bad = [name for name in SIGNALS if not np.isfinite(rec[name]).all()]
    if bad:
        assert status == "fault" and meta.fault.kind == "non_finite", (status, bad)
        assert rec.t[-1] < meta.fault.time, bad
        OUTCOMES[MARKED] += 1
    return outcome


@settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    derandomize=True,  # the same examples on every run: a CI failure reproduces
    database=None,
    phases=[Phase.explicit, Phase.reuse, Phase.generate],  # no shrinking: it can take minutes
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(scenarios())
def test_fuzzed_scenarios_load_run_and_record_safely(case):
    data, fail_at = case
    OUTCOMES["examples"] += 1
    try:
        sc = parse_scenario(data)
        loop.build(sc)
    except ToolkitError as exc:
        OUTCOMES[f"refused:{type(exc).__name__}"] += 1
        return
    with plant_raising_at(fail_at):
        rec = loop.run_once(sc)
    OUTCOMES[check_record(rec, sc)] += 1


def test_fuzz_summary(capsys):
    if OUTCOMES["examples"] == 0:
        pytest.skip("the fuzz test did not run in this session")
    with capsys.disabled():
        print(f"\nfuzz: {OUTCOMES['examples']} examples")
        for key, count in sorted(OUTCOMES.items()):
            if key != "examples":
                print(f"  {key}: {count}")
    kinds = {k.split(":", 1)[1] for k in OUTCOMES if k.startswith("fault:")}
    assert OUTCOMES["examples"] >= MAX_EXAMPLES // 2
    assert any(k.startswith("refused:") for k in OUTCOMES)
    assert any(k.startswith("complete") for k in OUTCOMES)
    assert len(kinds) >= 2, kinds
