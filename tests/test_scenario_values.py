"""Tests of toolkit.scenario.values: the readers of numbers (with pi arithmetic), vectors,
matrices, strings and whole numbers, and the table checks; every refusal names the field."""

from __future__ import annotations

import copy
import math

import pytest

from toolkit.errors import ScenarioError
from toolkit.scenario import SimSpec, parse_scenario
from toolkit.scenario.values import (
    field_names,
    integer,
    known_keys,
    matrix,
    nested,
    number,
    string,
    strings,
    subtable,
    vector,
)

PI = math.pi

# ----------------------------------------------------------------------- moved from test_scenario


@pytest.mark.parametrize(
    ("text", "value"),
    [("pi/5", PI / 5), ("-2*pi/3", -2 * PI / 3), ("0.1*pi", 0.1 * PI), ("2**3", 8.0), ("+1", 1.0)],
)
def test_number_strings(paper_data, text, value):
    d = copy.deepcopy(paper_data)
    d["followers"][0]["q0"] = [text, 0]
    assert parse_scenario(d).followers[0].q0[0] == pytest.approx(value, rel=1e-15)


@pytest.mark.parametrize(
    "text",
    [
        "__import__('os')",
        "__import__('os').system('true')",
        "open('/etc/passwd')",
        "pi.__class__",
        "(lambda: 1)()",
        "[1][0]",
        "9**9**9",
        "1e308*10",
        "1/0",
        "x",
        "True",
        "1j",
        "'a'",
        "pi" * 60,
    ],
)
def test_malicious_or_bad_strings_refused(paper_data, text):
    d = copy.deepcopy(paper_data)
    d["followers"][0]["q0"] = [text, 0]
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert info.value.field == "followers[0].q0[0]"


# ----------------------------------------------------------------------- numbers


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("pi", PI),
        ("2*pi", 2 * PI),
        ("pi/2 - pi/4", PI / 4),
        ("-(pi)", -PI),
        ("pi**2", PI**2),
        ("(1 + 2) * 3", 9.0),
        ("2**-1", 0.5),
        ("1.5e-3", 1.5e-3),
        ("7", 7.0),
    ],
)
def test_pi_arithmetic(text, value):
    assert number(text, "x") == pytest.approx(value, rel=1e-15)


@pytest.mark.parametrize("value", [3, 2.5, -1, 0])
def test_plain_numbers_come_back_as_floats(value):
    x = number(value, "x")
    assert type(x) is float and x == value


@pytest.mark.parametrize(
    ("value", "words"),
    [
        (True, "boolean"),
        (None, "NoneType"),
        ([1.0], "list"),
        ("2**65", "exponent"),
        ("x" * 101, "str"),  # longer than a number string may be
        ("pi pi", "cannot read"),
        (math.nan, "finite"),
        (-math.inf, "finite"),
        (2**1100, "bits"),
    ],
)
def test_bad_numbers_are_refused_naming_the_field(value, words):
    with pytest.raises(ScenarioError) as info:
        number(value, "sim.step")
    assert info.value.field == "sim.step"
    assert words in str(info.value)
    assert str(info.value).startswith("sim.step")


def test_sign_flags():
    assert number("pi", "x", positive=True) == PI
    assert number(0, "x", nonneg=True) == 0.0
    with pytest.raises(ScenarioError, match="> 0"):
        number(0, "x", positive=True)
    with pytest.raises(ScenarioError, match=">= 0"):
        number("-pi", "x", nonneg=True)


# ----------------------------------------------------------------------- vectors and matrices


def test_vectors():
    assert vector([1, "pi", -2.5], "v") == (1.0, PI, -2.5)
    assert vector([], "v") == ()
    assert vector([0, 0], "v", 2) == (0.0, 0.0)


@pytest.mark.parametrize(
    ("value", "length", "field"),
    [
        ((1, 2), None, "v"),  # a tuple is not a TOML list
        ("1, 2", None, "v"),
        ([1, 2, 3], 2, "v"),
        ([1, "nan"], None, "v[1]"),
        ([0, 1, True], 3, "v[2]"),
    ],
)
def test_bad_vectors_name_the_entry(value, length, field):
    with pytest.raises(ScenarioError) as info:
        vector(value, "v", length)
    assert info.value.field == field


def test_matrices():
    assert matrix([[1, 0], [0, "pi"]], "M", (2, 2)) == ((1.0, 0.0), (0.0, PI))
    assert matrix([[1, 2, 3]], "M", (None, None)) == ((1.0, 2.0, 3.0),)
    with pytest.raises(ScenarioError) as info:
        matrix([[1, 2], [3]], "M", (None, None))  # ragged: the width is the first row's
    assert info.value.field == "M[1]"
    with pytest.raises(ScenarioError, match="3 rows"):
        matrix([[1], [2]], "M", (3, None))
    for bad in ([], "I", [1, 2]):
        with pytest.raises(ScenarioError) as info:
            matrix(bad, "M", (None, None))
        assert info.value.field.startswith("M")


def test_nested_scalars_per_follower_and_per_joint():
    assert nested("pi", "r") == PI
    assert nested([1, [2, 3]], "r") == [1.0, [2.0, 3.0]]
    with pytest.raises(ScenarioError) as info:
        nested([1, [2, [3]]], "r")
    assert info.value.field == "r[1][1]"
    with pytest.raises(ScenarioError) as info:
        nested([1, -2], "r", nonneg=True)
    assert info.value.field == "r[1]"


# ----------------------------------------------------------------------- strings, integers, tables


def test_strings_and_whole_numbers():
    assert string("f1", "name") == "f1"
    assert strings(["a", "b"], "joints") == ("a", "b")
    assert integer(5, "n") == 5 and integer(0, "n", minimum=0) == 0
    for bad, field in [("", "name"), (3, "name")]:
        with pytest.raises(ScenarioError) as info:
            string(bad, "name")
        assert info.value.field == field
    with pytest.raises(ScenarioError) as info:
        strings(["a", ""], "joints")
    assert info.value.field == "joints[1]"
    for bad in (True, 2.0, 0, 11, "3"):
        with pytest.raises(ScenarioError) as info:
            integer(bad, "n", 1, 10)
        assert info.value.field == "n" and "[1, 10]" in str(info.value)


def test_unknown_keys_name_the_key_and_list_the_known_ones():
    known_keys({"a": 1}, "sec.", {"a", "b"})
    with pytest.raises(ScenarioError) as info:
        known_keys({"a": 1, "zz": 2}, "sec.", {"a", "b"})
    assert info.value.field == "sec.zz"
    assert "['a', 'b']" in str(info.value)


def test_tables():
    assert subtable({"sim": {"step": 1}}, "sim") == {"step": 1}
    assert subtable({}, "sim", required=False) == {}
    with pytest.raises(ScenarioError, match="missing section") as info:
        subtable({}, "leader")
    assert info.value.field == "leader"
    with pytest.raises(ScenarioError, match="must be a table, got int") as info:
        subtable({"leader": 3}, "leader", required=False)
    assert info.value.field == "leader"


def test_field_names_are_the_dataclass_fields():
    assert field_names(SimSpec) == {
        "horizon", "step", "record_every", "gravity", "disturbance", "max_saturation", "on_fault"
    }  # fmt: skip


def test_a_number_string_reaches_the_spec_through_the_parser(paper_data):
    d = copy.deepcopy(paper_data)
    d["sim"]["horizon"] = "2*pi/pi"  # 2 s
    assert parse_scenario(d).sim.horizon == 2.0


@pytest.mark.parametrize("char", ["\u202e", "\u202a", "\u2066", "\u2069", "\u200b", "\u2028"])
def test_names_with_invisible_characters_are_refused_naming_the_code_point(paper_data, char):
    from toolkit.scenario.values import visible_name

    assert visible_name("paper-é_1", "name") == "paper-é_1"
    with pytest.raises(ScenarioError, match=f"U\\+{ord(char):04X}") as info:
        visible_name(f"report{char}dm.exe", "name")
    assert info.value.field == "name" and "position 6" in str(info.value)
    data = copy.deepcopy(paper_data)
    data["name"] = f"paper{char}fdp"
    with pytest.raises(ScenarioError, match=f"U\\+{ord(char):04X}") as info:
        parse_scenario(data)
    assert info.value.field == "name"
    data = copy.deepcopy(paper_data)
    data["followers"][1]["name"] = f"f{char}2"
    with pytest.raises(ScenarioError, match=f"U\\+{ord(char):04X}") as info:
        parse_scenario(data)
    assert info.value.field == "followers[1].name"
