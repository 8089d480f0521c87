"""A model-based law's nominal terms in compiled code (toolkit.plant.native.nominal_kernel):
the same numbers as the Python nominal model writes, for every kind of nominal model."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import native_or_skip
from test_nominal import paper_with, states

from toolkit.plant.closed_form import paper_eq61
from toolkit.plant.native.nominal_kernel import (
    NativeNominal,
    has_terms,
    no_nominal,
    nominal_fill,
    printed_eq61,
)
from toolkit.scenario import parse_scenario
from toolkit.sim.loop import build
from toolkit.urdf_gen import TABLE2

pytestmark = pytest.mark.fallback  # run again on the Python aba path (.ci/run)


@pytest.mark.parametrize("seed", range(4))
def test_printed_eq61_is_the_python_functions_arithmetic(seed):
    rng = np.random.default_rng(seed)
    params = TABLE2[seed]
    row = np.array([*params.masses, *params.lengths, *params.inertias])
    out = np.empty(6)
    for _ in range(20):
        q, qd = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)
        printed_eq61(row, 9.8, q[0], q[1], qd[0], qd[1], out)
        dyn = paper_eq61(params, q, qd, 9.8)
        np.testing.assert_allclose(out[:4], dyn.M.ravel(), rtol=0, atol=1e-15)
        np.testing.assert_allclose(out[4:], dyn.C @ qd + dyn.g, rtol=0, atol=1e-13)


def spans_of(loop) -> list[tuple[int, int]]:
    """A nominal block per follower in a work array of their own, with a gap each."""
    spans, start = [], 3
    for r in loop.team.robots:
        spans.append((start, r.nv))
        start += (r.nv + 1) * r.nv + 2
    return spans


CASES = {
    "own description": None,
    "scaled": {"mass_scale": 1.3, "inertia_scale": 0.8},
    "printed": {"printed": True},
}


@pytest.mark.parametrize("nominal", CASES.values(), ids=CASES.keys())
def test_the_compiled_fill_writes_what_the_python_fill_writes(nominal):
    native_or_skip()
    data = paper_with(nominal)
    if nominal is None:  # and one follower on eq. (61): both kinds in one team
        data["followers"][2]["nominal"] = {"printed": True}
    loop = build(parse_scenario(data))
    spans = spans_of(loop)
    size = spans[-1][0] + sum(p * (p + 1) + 2 for _, p in spans[-1:]) + 5
    model = loop.nominal
    model.bind(spans)
    nom = model.native(spans)
    assert isinstance(nom, NativeNominal) and has_terms(nom)
    assert (nom.handle != 0) == (nominal != {"printed": True})
    assert len(nom.printed) == (4 if nominal == {"printed": True} else int(nominal is None))
    for q, qd in states(loop.team.plant.nv, n=8, seed=5):
        python, native = np.full(size, 7.0), np.full(size, 7.0)
        model.fill(q, qd, python)
        assert nominal_fill(nom, q, qd, native) == 0
        np.testing.assert_allclose(native, python, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(native == 7.0, python == 7.0)  # the same entries


def test_a_mixed_team_fills_each_followers_block_from_its_own_model():
    native_or_skip()
    from test_native import mixed_team

    sc = mixed_team("computed_torque", False)
    loop = build(sc)
    spans = spans_of(loop)
    size = spans[-1][0] + spans[-1][1] * (spans[-1][1] + 1) + 1
    loop.nominal.bind(spans)
    nom = loop.nominal.native(spans)
    assert nom.m.size == sum(p * p for _, p in spans)  # one model per follower, no zeros
    for q, qd in states(loop.team.plant.nv, n=5, seed=9):
        python, native = np.zeros(size), np.zeros(size)
        loop.nominal.fill(q, qd, python)
        nominal_fill(nom, q, qd, native)
        np.testing.assert_allclose(native, python, rtol=0, atol=1e-12 * np.abs(python).max())


def test_no_nominal_writes_nothing():
    assert not has_terms(no_nominal())
    work = np.arange(5.0)
    assert nominal_fill(no_nominal(), np.zeros(2), np.zeros(2), work) == 0
    np.testing.assert_array_equal(work, np.arange(5.0))
