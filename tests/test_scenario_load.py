"""Tests of toolkit.scenario.load: files (size cap, TOML), read_toml on hostile input, and
parse_scenario's whole-scenario checks."""

from __future__ import annotations

import copy
from importlib import resources

import pytest

from toolkit.errors import ScenarioError
from toolkit.scenario import MAX_SCENARIO_BYTES, load_scenario, parse_scenario, read_toml

PAPER_TEXT = resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8")

# ----------------------------------------------------------------------- moved from test_scenario


def test_load_scenario_files(tmp_path, paper_data):
    with pytest.raises(ScenarioError):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed", "utf-8")
    with pytest.raises(ScenarioError, match="TOML"):
        load_scenario(bad)
    good = tmp_path / "paper.toml"
    good.write_text(
        resources.files("toolkit.scenarios").joinpath("paper.toml").read_text("utf-8"), "utf-8"
    )
    s = load_scenario(good)
    assert s == load_scenario()
    assert s.base_dir == str(tmp_path.resolve())


# ----------------------------------------------------------------------- the size cap


def test_a_file_at_the_size_cap_loads_and_one_byte_more_is_refused(tmp_path):
    at_cap = tmp_path / "at_cap.toml"
    pad = MAX_SCENARIO_BYTES - len(PAPER_TEXT.encode()) - 2
    at_cap.write_bytes(PAPER_TEXT.encode() + b"\n#" + b"x" * pad)
    assert at_cap.stat().st_size == MAX_SCENARIO_BYTES
    assert load_scenario(at_cap) == load_scenario()
    over = tmp_path / "over.toml"
    over.write_bytes(at_cap.read_bytes() + b"x")
    with pytest.raises(ScenarioError) as info:
        load_scenario(over)
    assert info.value.field == str(over)
    assert f"{MAX_SCENARIO_BYTES + 1} bytes" in str(info.value)
    assert str(MAX_SCENARIO_BYTES) in str(info.value).split("bytes", 1)[1]


def test_a_folder_is_not_a_scenario_file(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file") as info:
        load_scenario(tmp_path)
    assert info.value.field == str(tmp_path)


# ----------------------------------------------------------------------- hostile TOML


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b"x = " + b"[" * 5000 + b"]" * 5000, "not valid TOML"),
        (b"x = " + b"9" * 5000, "too long"),
        (b"name = \xff\xfe", "not valid TOML"),
        (b"a = 1\na = 2", "not valid TOML"),
    ],
    ids=["deep", "long-int", "not-utf8", "duplicate-key"],
)
def test_read_toml_turns_every_failure_into_one_scenario_error(tmp_path, content, words):
    path = tmp_path / "hostile.toml"
    path.write_bytes(content)
    with pytest.raises(ScenarioError) as info:
        read_toml(path)
    assert info.value.field == str(path) and words in str(info.value)


def test_read_toml_reads_plain_data(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('name = "x"\n[sim]\nstep = 0.002\n', "utf-8")
    assert read_toml(path) == {"name": "x", "sim": {"step": 0.002}}


# ----------------------------------------------------------------------- whole-scenario checks


def test_the_top_level_keys_are_checked(paper_data):
    d = copy.deepcopy(paper_data)
    d["plant"] = {}
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert info.value.field == "plant" and "'followers'" in str(info.value)


def test_name_defaults_and_base_dir_is_kept(paper_data):
    d = copy.deepcopy(paper_data)
    del d["name"]
    s = parse_scenario(d, base_dir="somewhere")
    assert s.name == "scenario" and s.base_dir == "somewhere"


def test_package_dirs_outside_the_scenario_folder_need_trust(tmp_path, paper_data):
    inside, outside = tmp_path / "scen", tmp_path / "meshes"
    inside.mkdir()
    outside.mkdir()
    d = copy.deepcopy(paper_data)
    d["followers"][1]["package_dirs"] = ["../meshes"]
    with pytest.raises(ScenarioError, match="outside the scenario's folder") as info:
        parse_scenario(d, base_dir=str(inside))
    assert info.value.field == "followers[1].package_dirs"
    s = parse_scenario(d, base_dir=str(inside), trusted_dirs=[outside])
    assert s.followers[1].package_dirs == ("../meshes",)
    d = copy.deepcopy(paper_data)
    d["package_dirs"] = [str(outside)]
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d, base_dir=str(inside))
    assert info.value.field == "package_dirs"


def test_load_scenario_passes_trusted_dirs(tmp_path):
    folder, meshes = tmp_path / "s", tmp_path / "m"
    folder.mkdir()
    meshes.mkdir()
    text = PAPER_TEXT.replace('name = "paper"', 'name = "paper"\npackage_dirs = ["../m"]', 1)
    path = folder / "s.toml"
    path.write_text(text, "utf-8")
    with pytest.raises(ScenarioError, match="--package-dir"):
        load_scenario(path)
    s = load_scenario(path, trusted_dirs=[meshes])
    assert all(f.package_dirs == ("../m",) for f in s.followers)
