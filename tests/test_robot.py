"""Tests of toolkit.plant.robot: loading, limits, and every refused description."""

from __future__ import annotations

import math
import pickle
from pathlib import Path

import example_robot_data
import numpy as np
import pytest

from toolkit.errors import RobotModelError
from toolkit.plant import JointLimits, Robot, load_robot
from toolkit.urdf_gen import TABLE2, arm_urdf_text

URDF_DIR = Path(__file__).resolve().parents[1] / "urdf"

INERTIAL = (
    '<inertial><origin xyz="0.5 0 0"/><mass value="1"/>'
    '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.2"/></inertial>'
)
LIMIT = '<limit lower="-3" upper="3" effort="50" velocity="10"/>'


def urdf(
    joint_type: str = "revolute", limit: str = LIMIT, inertial: str = INERTIAL, extra: str = ""
) -> str:
    return (
        '<?xml version="1.0"?>\n<robot name="bad">\n'
        '  <link name="base_link"/>\n'
        f'  <link name="link_1">{inertial}</link>\n'
        f'  <joint name="joint_1" type="{joint_type}">\n'
        '    <parent link="base_link"/><child link="link_1"/>\n'
        f'    <axis xyz="0 -1 0"/>{limit}\n'
        f"  </joint>\n{extra}</robot>\n"
    )


@pytest.fixture(scope="module")
def erd_paths() -> dict[str, str]:
    return {name: example_robot_data.load(name).urdf for name in ("ur5", "panda")}


def test_load_committed_follower_from_path() -> None:
    path = URDF_DIR / "follower_1.urdf"
    robot = load_robot(path)
    assert isinstance(robot, Robot)
    assert robot.name == "follower_1"
    assert robot.source == str(path)
    assert robot.nq == robot.nv == 2
    assert robot.joint_names == ("joint_1", "joint_2")
    assert robot.urdf_text == path.read_text(encoding="utf-8")
    lim = robot.limits
    assert isinstance(lim, JointLimits)
    np.testing.assert_array_equal(lim.lower, [-math.pi, -math.pi])
    np.testing.assert_array_equal(lim.upper, [math.pi, math.pi])
    np.testing.assert_array_equal(lim.velocity, [10.0, 10.0])
    np.testing.assert_array_equal(lim.effort, [50.0, 50.0])
    for a in (lim.lower, lim.upper, lim.velocity, lim.effort):
        assert a.shape == (2,)
        assert not a.flags.writeable
    # str path and text give the same model
    assert load_robot(str(path)).nv == 2
    text_robot = load_robot(robot.urdf_text, name="renamed")
    assert text_robot.source == "<text>" and text_robot.name == "renamed"
    assert text_robot.model.name == "renamed"


def test_leading_whitespace_text_is_recognised() -> None:
    robot = load_robot("\n   " + arm_urdf_text(TABLE2[1]))
    assert robot.name == "follower_2"


def test_robot_is_read_only_and_pickles() -> None:
    robot = load_robot(arm_urdf_text(TABLE2[0]))
    with pytest.raises(AttributeError):
        robot.name = "x"  # type: ignore[misc]
    back = pickle.loads(pickle.dumps(robot))
    assert back.name == robot.name and back.urdf_text == robot.urdf_text
    assert back.joint_names == robot.joint_names


def test_example_robot_data_ur5_and_panda(erd_paths: dict[str, str]) -> None:
    ur5 = load_robot(erd_paths["ur5"])
    assert ur5.nv == 6 and ur5.name == "ur5"
    assert ur5.joint_names[0] == "shoulder_pan_joint"
    np.testing.assert_array_equal(ur5.limits.effort, [150, 150, 150, 28, 28, 28])
    panda = load_robot(erd_paths["panda"])
    # 7 revolute arm joints + 2 prismatic fingers (the mimic tag is ignored).
    assert panda.nv == 9
    assert panda.joint_names[-2:] == ("panda_finger_joint1", "panda_finger_joint2")
    np.testing.assert_array_equal(panda.limits.upper[-2:], [0.04, 0.04])


def test_example_robot_data_continuous_joints_are_refused() -> None:
    path = example_robot_data.getModelPath(
        "double_pendulum_description/urdf/double_pendulum_continuous.urdf"
    )
    path = f"{path}/double_pendulum_description/urdf/double_pendulum_continuous.urdf"
    with pytest.raises(RobotModelError, match=r"continuous.*revolute"):
        load_robot(path)


# --- refused descriptions: each message names the file, the problem and the fix ---


def write(tmp_path: Path, text: str, name: str = "robot.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def refused(source: str | Path, *fragments: str) -> RobotModelError:
    with pytest.raises(RobotModelError) as info:
        load_robot(source)
    err = info.value
    message = str(err)
    assert isinstance(err, ValueError)
    assert err.source == str(source)
    assert message.startswith(str(source))
    for fragment in fragments:
        assert fragment in message, message
    return err


def test_missing_file(tmp_path: Path) -> None:
    refused(tmp_path / "nope.urdf", "not found", "check the path")


def test_directory(tmp_path: Path) -> None:
    refused(tmp_path, "not a file")


def test_malformed_xml_reports_line_and_column(tmp_path: Path) -> None:
    text = urdf().replace("</joint>", "</joint", 1)
    err = refused(write(tmp_path, text), "malformed XML", "line 9")
    assert "column" in str(err)


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin.urdf"
    path.write_bytes(urdf().replace("bad", "b\xe4d").encode("latin-1"))
    refused(path, "UTF-8")


def test_doctype_entities_refused(tmp_path: Path) -> None:
    text = urdf().replace(
        '<?xml version="1.0"?>', '<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY x "y">]>'
    )
    refused(write(tmp_path, text), "DOCTYPE", "remove it")


def test_wrong_root(tmp_path: Path) -> None:
    refused(write(tmp_path, "<sdf><model/></sdf>"), "expected <robot>")


def test_no_movable_joint(tmp_path: Path) -> None:
    text = urdf(joint_type="fixed", limit="")
    refused(write(tmp_path, text), "no movable joint", "revolute")


def test_floating_base(tmp_path: Path) -> None:
    refused(write(tmp_path, urdf(joint_type="floating", limit="")), "floating", "fixed base")


def test_continuous_joint(tmp_path: Path) -> None:
    refused(
        write(tmp_path, urdf(joint_type="continuous")), "continuous", 'type="revolute"', "<limit"
    )


def test_planar_joint(tmp_path: Path) -> None:
    refused(write(tmp_path, urdf(joint_type="planar")), "planar", "prismatic")


def test_unknown_joint_type(tmp_path: Path) -> None:
    refused(write(tmp_path, urdf(joint_type="ball")), "unknown type")


def test_missing_inertial(tmp_path: Path) -> None:
    refused(
        write(tmp_path, urdf(inertial="")),
        "link 'link_1'",
        "no <inertial>",
        "zero mass",
        "add <inertial>",
    )


def test_zero_mass(tmp_path: Path) -> None:
    refused(
        write(tmp_path, urdf(inertial=INERTIAL.replace('value="1"', 'value="0"'))),
        "link 'link_1'",
        "mass 0.0",
        "positive <mass",
    )


def test_non_positive_definite_inertia(tmp_path: Path) -> None:
    bad = INERTIAL.replace('iyy="0.2"', 'iyy="-0.2"')
    refused(
        write(tmp_path, urdf(inertial=bad)),
        "link 'link_1'",
        "non-physical inertia",
        "iyy=-0.2",
        "positive definite",
    )


def test_triangle_inequality_violation(tmp_path: Path) -> None:
    bad = INERTIAL.replace('izz="0.2"', 'izz="0.5"')  # 0.01 + 0.2 < 0.5
    refused(
        write(tmp_path, urdf(inertial=bad)),
        "link 'link_1'",
        "izz=0.5",
        "at most the sum of the other two",
    )


def test_unmoved_link_with_bad_inertia(tmp_path: Path) -> None:
    extra = (
        '  <link name="tool">'
        '<inertial><mass value="0.1"/><inertia ixx="-1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>'
        '</inertial></link>\n  <joint name="tool_joint" type="fixed"><parent link="link_1"/>'
        '<child link="tool"/></joint>\n'
    )
    refused(write(tmp_path, urdf(extra=extra)), "link 'tool'", "positive semi-definite")


def test_massless_fixed_frames_are_fine(tmp_path: Path) -> None:
    extra = (
        '  <link name="tool"/>\n  <joint name="tool_joint" type="fixed"><parent link="link_1"/>'
        '<child link="tool"/></joint>\n'
    )
    assert load_robot(write(tmp_path, urdf(extra=extra))).nv == 1


def test_missing_limit(tmp_path: Path) -> None:
    refused(write(tmp_path, urdf(limit="")), "no <limit>", "effort=")


def test_missing_or_zero_effort(tmp_path: Path) -> None:
    refused(
        write(tmp_path, urdf(limit='<limit lower="-1" upper="1" velocity="1"/>')),
        "effort limit is None",
        "<limit effort=",
    )
    refused(
        write(tmp_path, urdf(limit=LIMIT.replace('effort="50"', 'effort="0"')), "b.urdf"),
        "effort limit is 0.0",
        "<limit effort=",
    )


def test_missing_velocity_and_empty_range(tmp_path: Path) -> None:
    refused(
        write(tmp_path, urdf(limit='<limit lower="-1" upper="1" effort="1"/>')), "velocity limit"
    )
    refused(
        write(tmp_path, urdf(limit='<limit effort="1" velocity="1"/>'), "b.urdf"), "lower < upper"
    )


def test_bad_number_and_bad_link_reference(tmp_path: Path) -> None:
    refused(
        write(tmp_path, urdf(limit=LIMIT.replace('effort="50"', 'effort="lots"'))),
        "'lots'",
        "not a number",
    )
    text = urdf().replace('<child link="link_1"/>', '<child link="link_9"/>')
    refused(write(tmp_path, text, "b.urdf"), "<child link=...>", "'link_9'")


def test_text_source_is_named_text() -> None:
    with pytest.raises(RobotModelError, match=r"^<text>: .*continuous"):
        load_robot(urdf(joint_type="continuous"))
