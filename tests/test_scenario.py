"""Tests of toolkit.scenario across its sections: the paper scenario, refusals naming the
field, the checks of build, and the docs' schema table. Tests of one section's module are
in tests/test_scenario_<module>.py."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from conftest import mutate

from toolkit.control.graph import Edge
from toolkit.errors import ConstraintError, ScenarioError, ToolkitError
from toolkit.scenario import parse_scenario

PI = math.pi


# ----------------------------------------------------------------------- the paper scenario


def test_paper_values(scenario):
    s = scenario
    assert s.name == "paper"
    assert [f.name for f in s.followers] == ["f1", "f2", "f3", "f4"]
    assert [f.source for f in s.followers] == [f"follower_{i}" for i in range(1, 5)]
    q0 = [f.q0 for f in s.followers]
    expected = [
        (PI / 5, -PI / 3),
        (2 * PI / 5, -PI / 6),
        (3 * PI / 5, PI / 6),
        (4 * PI / 5, PI / 3),
    ]
    np.testing.assert_allclose(q0, expected, rtol=1e-15)
    assert all(f.qd0 == (0.0, 0.0) for f in s.followers)
    # topology of the notes, delay 0.5 s on every edge
    assert s.edges == (
        Edge("leader", "f1", 0.5),
        Edge("leader", "f2", 0.5),
        Edge("f1", "f3", 0.5),
        Edge("f2", "f4", 0.5),
        Edge("f3", "f4", 0.5),
        Edge("f4", "f3", 0.5),
    )
    np.testing.assert_array_equal(s.graph().d, [1, 1, 0.5, 0.5])
    assert s.sim.horizon == 20.0 and s.sim.step == 1e-3 and s.sim.n_steps == 20_000
    assert s.sim.gravity == 9.8 and s.sim.disturbance == 0.05
    w = 0.1 * PI
    np.testing.assert_allclose(s.leader.S, [[0, w, 0], [-w, 0, 0], [0, 0, 0]])
    np.testing.assert_allclose(s.leader.v0, [0, 1, 1])
    np.testing.assert_allclose(s.leader.F, [[0, PI / 6, PI / 2], [0, 2 * PI / 3, 0]])
    np.testing.assert_allclose(s.output_map(2), s.leader.F)
    assert s.constraint.kind == "envelope"
    assert s.constraint.low.offset == 1.8 and s.constraint.high.offset == 2.2
    assert s.constraint.low.amplitude == 15.0
    assert s.constraint.low.rate == [0.8, 0.5, 0.35, 0.25]
    assert s.controller.law == "algorithm1"
    assert s.controller.laws == ("algorithm1", "algorithm2", "sign")
    g1, g2, gs = (s.controller.gains[k] for k in ("algorithm1", "algorithm2", "sign"))
    assert (g1.k1, g1.K2, g1.alpha, g1.mu, g1.beta) == (10, 20, 1, 10, 1)
    assert (g2.k1, g2.iota, g2.delta) == (20, 80, 0.5)
    assert not hasattr(g2, "mu")  # Algorithm 2 has no leakage
    assert (gs.k1, gs.mu, gs.iota) == (20, 10, 80)
    assert s.controller.network.nodes == 6 and s.controller.network.width == 2.0
    assert s.observer.compensate is False
    assert s.observer.eta0 == ((0.0, 0.0, 0.0),) * 4


# ----------------------------------------------------------------------- refusals


BAD = [
    # (path, value, expected field prefix)
    # f4 hears nobody (Assumption 1)
    ("graph/edges", [["leader", "f1"], ["leader", "f2"], ["f1", "f3"], ["f4", "f3"]], "graph"),
    ("leader/S", [[0.1, 0, 0], [0, 0, 0], [0, 0, 0]], "leader.S"),
    ("leader/S", [[0, 1, 0], [0, 0, 0], [0, 0, 0]], "leader.S"),
    ("leader/S", [[0, 1], [-1, 0]], "leader.S"),
    ("leader/S", "pi", "leader.S"),
    ("leader/v0", [0, 1], "leader.S"),
    ("leader/F", [[0, 1], [0, 1]], "leader.F"),
    ("leader/F", [[0, 1, 0]], "leader.F"),
    ("leader/F", [[0, 1, 0], [0, 1, "nan"]], "leader.F[1][2]"),
    ("followers/0/F", [[0, 1, 0]], "followers[0].F"),
    ("followers/0/F", [[0, 1], [1, 0]], "followers[0].F"),
    ("controller/law", "pid", "controller.law"),
    ("controller/laws", ["algorithm1", "lqr"], "controller.laws[1]"),
    ("controller/laws", [], "controller.laws"),
    ("controller/gains/algorithm1/k1", -10.0, "controller.gains.algorithm1.k1"),
    ("controller/gains/algorithm1/K2", -20.0, "controller.gains.algorithm1.K2"),
    ("controller/gains/algorithm1/K2", [20, -1], "controller.gains.algorithm1.K2[1]"),
    ("controller/gains/algorithm2/mu", -1.0, "controller.gains.algorithm2.mu"),
    ("controller/gains/sign/iota", "nan", "controller.gains.sign.iota"),
    ("controller/gains/algorithm1/alpha", math.inf, "controller.gains.algorithm1.alpha"),
    ("controller/gains/algorithm1/kappa", 1.0, "controller.gains.algorithm1.kappa"),
    ("controller/gains/pid", {"k1": 1.0}, "controller.gains.pid"),
    ("controller/gains", [1, 2], "controller.gains"),
    ("controller/gains/algorithm1", 3, "controller.gains.algorithm1"),
    ("controller/network/nodes", 0, "controller.network.nodes"),
    ("controller/network/nodes", 2.5, "controller.network.nodes"),
    ("controller/network/width", -2.0, "controller.network.width"),
    ("controller/network/centers", "random", "controller.network.centers"),
    ("controller/network", [1], "controller.network"),
    ("controller/network", "paper", "controller.network"),
    ("graph/delay", -0.5, "graph.delay"),
    ("graph/edges/2", ["f1", "f3", -0.1], "graph.edges[2].delay"),
    ("graph/edges/2", ["f1", "f3", 0.0005], "graph.edges[2].delay"),
    ("graph/edges/2", ["f1", "f3", "inf"], "graph.edges[2].delay"),
    ("graph/edges/2", ["f1", "f1"], "graph.edges[2]"),
    ("graph/edges/2", ["f1", "ghost"], "graph"),
    ("graph/edges/2", ["f1"], "graph.edges[2]"),
    ("graph/edges/2", {"from": "f1", "to": "f3", "lag": 1}, "graph.edges[2].lag"),
    ("graph/edges/2", [1, "f3"], "graph.edges[2].from"),
    ("graph/edges", [], "graph.edges"),
    ("graph/edges", "leader->f1", "graph.edges"),
    ("sim/horizon", 1e6, "sim.horizon"),  # 10^9 steps of 1 ms
    ("sim/horizon", -1.0, "sim.horizon"),
    ("sim/horizon", 20.0005, "sim.horizon"),
    ("sim/horizon", math.nan, "sim.horizon"),
    ("sim/step", 0.0, "sim.step"),
    ("sim/step", 0.1, "sim.step"),
    ("sim/step", "inf", "sim.step"),
    ("sim/record_every", 0, "sim.record_every"),
    ("sim/record_every", True, "sim.record_every"),
    ("sim/disturbance", 1.5, "sim.disturbance"),
    ("sim/gravity", -9.8, "sim.gravity"),
    ("sim/dt", 0.001, "sim.dt"),
    ("sim", 5, "sim"),
    ("followers", [], "followers"),
    ("followers", {"name": "f1"}, "followers"),
    ("followers/0", "f1", "followers[0]"),
    ("followers/0/q0", "pi/5", "followers[0].q0"),
    ("followers/0/q0", [0.1, math.inf], "followers[0].q0[1]"),
    ("followers/0/q0", [0.1, True], "followers[0].q0[1]"),
    ("followers/0/qd0", [0.0], "followers[0].qd0"),
    ("followers/0/q0", [], "followers[0].q0"),
    ("followers/0/name", 7, "followers[0].name"),
    ("followers/0/name", "leader", "followers[0].name"),
    ("followers/1/name", "f1", "followers[1].name"),
    ("followers/0/urdf", "arm.urdf", "followers[0]"),
    ("followers/0/colour", "red", "followers[0].colour"),
    ("followers/0/base", [[1, 0, 0], [0, 1, 0]], "followers[0].base"),
    ("constraint/kind", "box", "constraint.kind"),
    ("constraint/kind", ["envelope"], "constraint.kind"),
    ("constraint/ka", 1.8, "constraint.ka"),
    ("constraint/ka/rate", -0.8, "constraint.ka.rate"),
    ("constraint/ka/rate", [0.8, "nan", 0.3, 0.2], "constraint.ka.rate[1]"),
    ("constraint/ka/shape", 1, "constraint.ka.shape"),
    ("constraint/ka/rate", [[[0.8], [0.8]], 0.5, 0.35, 0.25], "constraint.ka.rate[0][0]"),
    ("constraint/lower", {"offset": 1.0}, "constraint.lower"),
    ("observer/compensate", "yes", "observer.compensate"),
    ("observer/eta0", [0, 1], "observer.eta0"),
    ("observer/eta0", [[0, 1, 1]] * 3, "observer.eta0"),
    ("observer/eta0", "one", "observer.eta0"),
    ("observer/eta1", 0, "observer.eta1"),
    ("observer", [], "observer"),
    ("colour", "red", "colour"),
    ("name", "", "name"),
]


@pytest.mark.parametrize(
    ("path", "value", "field"), BAD, ids=[f"{p}={v!r}"[:60] for p, v, _ in BAD]
)
def test_bad_input_names_the_field(paper_data, path, value, field):
    d = mutate(paper_data, path, value)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert info.value.field.startswith(field), (info.value.field, str(info.value))
    assert isinstance(info.value, ToolkitError)
    assert str(info.value).startswith(info.value.field)


def test_unreachable_follower_is_a_graph_error(paper_data):
    edges = [["leader", "f1"], ["leader", "f2"], ["f1", "f3"], ["f4", "f2"]]
    with pytest.raises(ScenarioError) as info:
        parse_scenario(mutate(paper_data, "graph/edges", edges))
    assert info.value.field == "graph"
    assert "f4" in str(info.value)


@pytest.mark.parametrize(
    "path",
    [
        "leader",
        "graph",
        "constraint",
        "controller",
        "followers",
        "leader/S",
        "leader/F",
        "leader/v0",
        "followers/0/q0",
        "constraint/ka",
        "graph/edges",
    ],
)
def test_missing_fields(paper_data, path):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(mutate(paper_data, path, delete=True))
    assert info.value.field.startswith(path.split("/")[0])
    assert path.split("/")[-1] in info.value.field


def test_optional_sections_default(paper_data):
    d = mutate(paper_data, "observer", delete=True)
    d = mutate(d, "sim", delete=True)
    s = parse_scenario(d)
    assert s.sim.horizon == 20.0 and s.sim.step == 1e-3 and s.sim.disturbance == 0.0
    assert s.observer.eta0 == ((0.0,) * 3,) * 4


def test_delay_just_one_step_accepted(paper_data):
    d = mutate(paper_data, "graph/delay", 0.001)
    assert all(e.delay == 0.001 for e in parse_scenario(d).edges)
    d = mutate(paper_data, "graph/delay", 0.0)
    assert all(e.delay == 0.0 for e in parse_scenario(d).edges)


# ----------------------------------------------------------------------- build


def test_build_refuses_literal_eq62_bounds(paper_data):
    """eq. (62) read literally as bounds on q is infeasible for this leader (notes)."""
    pytest.importorskip("pinocchio")
    from toolkit.sim.loop import build

    d = copy.deepcopy(paper_data)
    d["constraint"] = {
        "kind": "bounds",
        "lower": {"offset": 1.8, "amplitude": 15.0, "rate": [0.8, 0.5, 0.35, 0.25]},
        "upper": {"offset": 2.2, "amplitude": 15.0, "rate": [0.8, 0.5, 0.35, 0.25]},
    }
    s = parse_scenario(d)  # well-formed: the parser accepts it
    assert s.constraint.kind == "bounds"
    with pytest.raises(ConstraintError) as info:
        build(s)
    assert isinstance(info.value, ToolkitError)
    assert "infeasible" in str(info.value)


def test_build_refuses_z1_outside_envelope(paper_data):
    pytest.importorskip("pinocchio")
    from toolkit.sim.loop import build

    d = copy.deepcopy(paper_data)
    d["constraint"]["ka"] = {"offset": 0.5, "amplitude": 0.0, "rate": 0.0}
    with pytest.raises(ConstraintError, match="outside"):
        build(parse_scenario(d))


def test_build_paper_scenario(scenario):
    pytest.importorskip("pinocchio")
    from toolkit.sim.loop import build

    loop = build(scenario)
    assert loop.observer.n == 4 and loop.team.plant.nv == 8
    np.testing.assert_array_equal(loop.team.offsets, [0, 2, 4, 6, 8])


@pytest.mark.parametrize(
    ("rate", "field"),
    [
        ([0.8, 0.5, 0.35], "constraint.ka.rate"),
        ([[0.8, 0.1, 0.2], 0.5, 0.35, 0.25], "constraint.ka.rate[0]"),
    ],
)
def test_build_refuses_misshaped_curves(paper_data, rate, field):
    pytest.importorskip("pinocchio")
    from toolkit.sim.loop import build

    d = mutate(paper_data, "constraint/ka/rate", rate)
    with pytest.raises(ScenarioError) as info:
        build(parse_scenario(d))
    assert info.value.field == field


def test_per_follower_per_joint_curves(paper_data):
    pytest.importorskip("pinocchio")
    from toolkit.sim.loop import build

    d = mutate(paper_data, "constraint/ka/rate", [[0.8, 0.7], 0.5, 0.35, 0.25])
    loop = build(parse_scenario(d))
    np.testing.assert_allclose(
        loop.team.envelope.ka.rate, [0.8, 0.7, 0.5, 0.5, 0.35, 0.35, 0.25, 0.25]
    )


# ----------------------------------------------------------------------- the docs


def test_docs_name_every_section_field():
    """docs/scenarios.md names, in its table row of each section, every key the schema takes."""
    import dataclasses
    from pathlib import Path

    from toolkit.scenario import FOLLOWER_KEYS, MetricsSpec, SimSpec

    text = (Path(__file__).parent.parent / "docs" / "scenarios.md").read_text("utf-8")
    rows = {
        line.split("|")[1].strip(): line.split("|")[2]
        for line in text.splitlines()
        if line.startswith("| `[")
    }
    sections = {
        "`[[followers]]`": FOLLOWER_KEYS - {"gains"},  # written gains.<law>
        "`[sim]`": {f.name for f in dataclasses.fields(SimSpec)},
        "`[metrics]`": {f.name for f in dataclasses.fields(MetricsSpec)},
        "`[observer]`": {"compensate", "eta0"},
    }
    for section, keys in sections.items():
        missing = sorted(k for k in keys if f"`{k}`" not in rows[section])
        assert not missing, f"{section}: docs/scenarios.md does not name {missing}"
    assert "`gains.<law>`" in rows["`[[followers]]`"]
