"""toolkit.sweep.paths: dotted paths into a scenario, setting values and random draws."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import ScenarioError
from toolkit.sweep.paths import _apply, _digest, _draw, _key, _leaves
from toolkit.sweep.spec import RandomAxis


def data():
    return {
        "sim": {"horizon": 1.0},
        "graph": {"edges": [{"from": "leader", "to": "f1", "delay": 0.5}]},
        "followers": [
            {"name": "f1", "q0": [0.1, 0.2]},
            {"name": "f2", "q0": [0.3, 0.4]},
        ],
        "controller": {"gains": {"algorithm1": {"k1": 1.0}, "sign": {"k1": 2.0, "k2": 3.0}}},
    }


def test_selection_by_index_name_and_star():
    d = data()
    assert [c[k] for c, k in _leaves(d, "followers.1.q0", "w")] == [[0.3, 0.4]]
    assert [c[k] for c, k in _leaves(d, "followers.f1.q0", "w")] == [[0.1, 0.2]]
    assert len(_leaves(d, "followers.*.q0", "w")) == 2
    assert [c[k] for c, k in _leaves(d, "controller.gains.*.k2", "w")] == [3.0]
    assert [c[k] for c, k in _leaves(d, "graph.delay", "w")] == [0.5]


@pytest.mark.parametrize(
    ("path", "match"),
    [
        ("sim.nothing", "no such scenario field 'nothing'"),
        ("followers.7.q0", "index 7 out of range"),
        ("followers.f9.q0", "no entry named 'f9'"),
        ("sim.horizon.x", "not a table or list"),
        ("sim..horizon", "not a dotted path"),
        ("sim.mass_scale", "mass_scale is a follower field"),
    ],
)
def test_a_bad_path_says_what_is_wrong_where(path, match):
    with pytest.raises(ScenarioError, match=match) as info:
        _leaves(data(), path, f'grid."{path}"')
    assert info.value.field == f'grid."{path}"'


def test_apply_sets_every_match_with_its_own_copy():
    d = data()
    _apply(d, "followers.*.q0", [0.0, 0.0], {})
    d["followers"][0]["q0"][0] = 9.0
    assert d["followers"][1]["q0"] == [0.0, 0.0]


def test_apply_of_a_topology_replaces_the_edges():
    d = data()
    chain = ({"from": "leader", "to": "f2", "delay": 0.1},)
    _apply(d, "graph.topology", "chain", {"chain": chain})
    assert d["graph"]["edges"] == [{"from": "leader", "to": "f2", "delay": 0.1}]
    with pytest.raises(ScenarioError, match="unknown topology"):
        _apply(d, "graph.topology", "ring", {"chain": chain})


def test_draws_keep_shapes_and_repeat_with_the_seed():
    axis = RandomAxis("followers.*.q0", "normal", (0.1,))
    a, b = data(), data()
    drawn_a = _draw(a, axis, np.random.default_rng(3))
    drawn_b = _draw(b, axis, np.random.default_rng(3))
    assert drawn_a == drawn_b and np.shape(drawn_a) == (2, 2)
    assert a["followers"][0]["q0"] != [0.1, 0.2]  # drawn into the data
    u = _draw(data(), RandomAxis("sim.horizon", "uniform", (2.0, 3.0)), np.random.default_rng(0))
    assert 2.0 <= u <= 3.0
    c = _draw(data(), RandomAxis("sim.horizon", "choice", (5.0, 6.0)), np.random.default_rng(0))
    assert c in (5.0, 6.0)


def test_a_numeric_draw_of_text_is_refused():
    d = data()
    d["sim"]["mode"] = "fast"
    with pytest.raises(ScenarioError, match="needs a numeric field"):
        _draw(d, RandomAxis("sim.mode", "normal", (0.1,)), np.random.default_rng(0))


def test_keys_and_digests_are_stable():
    assert _key(RandomAxis("a.b", "normal", (1.0,))) == _key(RandomAxis("a.b", "uniform", (0, 1)))
    assert _key(RandomAxis("a.b", "normal", (1.0,))) != _key(RandomAxis("a.c", "normal", (1.0,)))
    assert _digest({"b": 1, "a": [1, 2]}) == _digest({"a": [1, 2], "b": 1})
    assert len(_digest([1.0])) == 64
