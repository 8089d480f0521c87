"""Comparing two records of one team (toolkit.records.compare): the differences equal a
hand computation, a record against itself gives zeros, other teams are refused, and
differing time grids are compared on the common span."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from toolkit.errors import RecordError
from toolkit.records.compare import compare_records, format_comparison
from toolkit.records.record import Record
from toolkit.scenario import parse_scenario
from toolkit.sim.loop import run_once


@pytest.fixture(scope="module")
def two_laws(paper_data):
    out = []
    for law in ("algorithm1", "algorithm2"):
        d = copy.deepcopy(paper_data)
        d["sim"]["horizon"] = 0.3
        d["controller"]["law"] = law
        out.append(run_once(parse_scenario(d)))
    return out


def test_two_laws_differ_by_what_the_arrays_say(two_laws):
    a, b = two_laws
    c = compare_records(a, b)
    assert not c.interpolated and c.samples == a.t.size and c.t_end == pytest.approx(0.3)
    for i in range(len(a.followers)):
        dq = a["q"][:, a.joints(i)] - b["q"][:, b.joints(i)]
        assert c.max_q[i] == np.abs(dq).max() > 0
        assert c.rms_q[i] == pytest.approx(np.sqrt(np.mean(dq**2)), rel=1e-12)
        dz = a["Z1"][:, a.joints(i)] - b["Z1"][:, b.joints(i)]
        assert c.max_z1[i] == np.abs(dz).max()
        assert c.max_eta[i] == np.abs(a["eta"][:, i] - b["eta"][:, i]).max()
    text = format_comparison(c)
    assert "max|Δq| [rad]" in text and "f4" in text and "same samples" in text
    assert format_comparison(c, markdown=True).startswith("| follower")


def test_a_record_against_itself_gives_zeros(two_laws):
    c = compare_records(two_laws[0], two_laws[0])
    assert max(c.max_q) == max(c.rms_q) == max(c.max_z1) == max(c.max_eta) == 0.0


def _rec(t, q, followers=("f1",), offsets=(0, 2)) -> Record:
    meta = {"followers": list(followers), "joint_offsets": list(offsets), "status": "complete"}
    return Record({"t": t, "q": q}, meta)


def test_other_teams_are_refused():
    t = np.linspace(0, 1, 11)
    a = _rec(t, np.zeros((11, 2)))
    with pytest.raises(RecordError, match="different followers"):
        compare_records(a, _rec(t, np.zeros((11, 2)), followers=("f2",)))
    with pytest.raises(RecordError, match="f1 has 2 joints in one record and 3"):
        compare_records(a, _rec(t, np.zeros((11, 3)), offsets=(0, 3)))


def test_differing_grids_are_compared_on_the_common_span_interpolating_b():
    ta, tb = np.linspace(0, 2, 201), np.linspace(0.5, 3, 51)
    a = _rec(ta, np.c_[ta, 2 * ta])
    b = _rec(tb, np.c_[tb + 0.1, 2 * tb])  # linear: interpolation is exact
    c = compare_records(a, b)
    assert c.interpolated and c.t_start == pytest.approx(0.5) and c.t_end == 2.0
    assert c.max_q[0] == pytest.approx(0.1) and c.rms_q[0] == pytest.approx(0.1 / np.sqrt(2))
    assert np.isnan(c.max_z1[0]) and c.max_eta is None
    with pytest.raises(RecordError, match="do not overlap"):
        compare_records(a, _rec(tb + 10, np.zeros((51, 2))))
