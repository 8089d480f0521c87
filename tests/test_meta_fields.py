"""The field checkers of the run metadata (toolkit.sim.meta_fields)."""

from __future__ import annotations

import math

import pytest

from toolkit.errors import RecordError
from toolkit.sim import meta_fields as mf


def test_scalars_are_checked_and_named():
    assert mf._str("a", "law") == "a"
    assert mf._bool(True, "sampled") is True
    assert mf._int(3, "steps_done") == 3
    assert mf._float(2, "step") == 2.0
    for check, value in ((mf._str, 1), (mf._bool, 1), (mf._int, True), (mf._int, -1)):
        with pytest.raises(RecordError, match="metadata field 'x'"):
            check(value, "x")
    with pytest.raises(RecordError):
        mf._float(math.nan, "x")
    with pytest.raises(RecordError):
        mf._positive_step(0.0, "step")


def test_nullable_checkers_pass_none():
    check = mf._check(mf._bool)["check"]
    assert check(None, "x") is None
    strict = mf._check(mf._bool, nullable=False)["check"]
    with pytest.raises(RecordError):
        strict(None, "x")


def test_offsets_and_placements():
    assert mf._offsets([0, 2, 5], "joint_offsets") == (0, 2, 5)
    with pytest.raises(RecordError):
        mf._offsets([0, 3, 2], "joint_offsets")
    eye = [[1.0 if i == j else 0.0 for j in range(4)] for i in range(4)]
    assert mf._placements([eye], "base_placements")[0][0] == (1.0, 0.0, 0.0, 0.0)
    with pytest.raises(RecordError):
        mf._placements([[["a"] * 4] * 4], "base_placements")


def test_free_form_json_is_bounded_in_depth():
    assert mf._json({"a": [1, 2.0, None, "s"]}, "extra") == {"a": [1, 2.0, None, "s"]}
    deep: object = 0
    for _ in range(mf.MAX_EXTRA_DEPTH + 2):
        deep = [deep]
    with pytest.raises(RecordError, match="nested more than"):
        mf._json(deep, "extra")
