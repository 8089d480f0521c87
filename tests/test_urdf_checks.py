"""Tests of toolkit.plant.urdf_checks: each refusal names the file, the offending value, the fix."""

from __future__ import annotations

import re

import pytest

from toolkit.errors import RobotModelError
from toolkit.plant import urdf_checks
from toolkit.plant.urdf_checks import check_structure, parse_urdf, read_urdf

INERTIAL = (
    '<inertial><mass value="{mass}"/>'
    '<inertia ixx="{ixx}" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>'
)
LIMIT = '<limit lower="-1" upper="1" effort="10" velocity="2"/>'


def urdf(
    joint_type: str = "revolute",
    limit: str | None = LIMIT,
    axis: str = '<axis xyz="0 0 1"/>',
    child: str = "l1",
    mass: str = "1.0",
    ixx: str = "0.1",
    extra: str = "",
) -> str:
    limit_el = limit or ""
    return (
        '<robot name="arm">'
        '<link name="base"/>'
        f'<link name="l1">{INERTIAL.format(mass=mass, ixx=ixx)}</link>'
        f'<joint name="j1" type="{joint_type}"><parent link="base"/><child link="{child}"/>'
        f"{axis}{limit_el}</joint>"
        f"{extra}</robot>"
    )


def refusal(text: str, **kwargs) -> str:
    with pytest.raises(RobotModelError) as info:
        check_structure(parse_urdf(text, "arm.urdf"), "arm.urdf", **kwargs)
    message = str(info.value)
    assert "arm.urdf" in message
    return message


def test_a_valid_description_passes() -> None:
    check_structure(parse_urdf(urdf(), "arm.urdf"), "arm.urdf")
    check_structure(parse_urdf(urdf("prismatic"), "arm.urdf"), "arm.urdf")


def test_unknown_joint_type() -> None:
    msg = refusal(urdf("spherical"))
    assert "joint 'j1' (line 1) has unknown type 'spherical'" in msg
    assert "'revolute', 'prismatic' or 'fixed'" in msg


def test_floating_joint() -> None:
    msg = refusal(urdf("floating"))
    assert "joint 'j1' (line 1) is a 'floating' joint" in msg and "fixed base" in msg


def test_continuous_joint_unless_locked() -> None:
    msg = refusal(urdf("continuous"))
    assert "joint 'j1' (line 1) is 'continuous'" in msg and 'type="revolute"' in msg
    # a locked continuous joint is not checked and does not count as movable
    msg = refusal(urdf("continuous"), locked={"j1"})
    assert "no movable joint" in msg


def test_planar_joint() -> None:
    msg = refusal(urdf("planar"))
    assert "joint 'j1' (line 1) is 'planar'" in msg and "two 'prismatic' joints" in msg


def test_child_naming_no_link() -> None:
    msg = refusal(urdf(child="l9"))
    assert "<child link=...> is missing or names no <link> (got 'l9')" in msg


def test_missing_parent() -> None:
    text = urdf().replace('<parent link="base"/>', "")
    msg = refusal(text)
    assert "<parent link=...> is missing or names no <link> (got None)" in msg


def test_no_limit_with_and_without_hint() -> None:
    msg = refusal(urdf(limit=None))
    assert "joint 'j1' (line 1) has no <limit>" in msg and "scenario table" not in msg
    msg = refusal(urdf(limit=None), hint=True)
    assert "scenario table (lower, upper, effort, velocity = a number or a list)" in msg


@pytest.mark.parametrize(
    ("limit", "expected"),
    [
        ('<limit lower="-1" upper="1" velocity="2"/>', "effort limit is None"),
        ('<limit lower="-1" upper="1" effort="0" velocity="2"/>', "effort limit is 0.0"),
        ('<limit lower="-1" upper="1" effort="10"/>', "velocity limit is None"),
        ('<limit lower="-1" upper="1" effort="10" velocity="-2"/>', "velocity limit is -2.0"),
        (
            '<limit lower="1" upper="1" effort="10" velocity="2"/>',
            "position limits lower=1.0 upper=1.0 leave no range",
        ),
        (
            '<limit effort="10" velocity="2"/>',
            "position limits lower=0.0 upper=0.0 leave no range",
        ),
    ],
)
def test_limits(limit: str, expected: str) -> None:
    assert expected in refusal(urdf(limit=limit))


def test_limit_hint_names_the_field() -> None:
    msg = refusal(urdf(limit='<limit lower="-1" upper="1" effort="10"/>'), hint=True)
    assert "velocity limit is None" in msg and "(velocity = a number or a list)" in msg


def test_non_numeric_attribute() -> None:
    msg = refusal(urdf(limit='<limit lower="-1" upper="1" effort="ten" velocity="2"/>'))
    assert "attribute effort='ten' (line 1) is not a number" in msg


@pytest.mark.parametrize("xyz", ["0 0 0", "0 1", "a b c"])
def test_bad_axis(xyz: str) -> None:
    msg = refusal(urdf(axis=f'<axis xyz="{xyz}"/>'))
    assert f"<axis xyz={xyz!r}> is not a non-zero 3-vector" in msg


def test_no_movable_joint() -> None:
    msg = refusal(urdf("fixed"))
    assert "the URDF has no movable joint" in msg


def test_moved_link_needs_mass_and_inertial() -> None:
    msg = refusal(urdf(mass="0"))
    assert "link 'l1' (line 1) has mass 0.0 kg" in msg
    msg = refusal(re.sub(r"<inertial>.*?</inertial>", "", urdf()))
    assert "link 'l1' (line 1) is moved by a joint but has no <inertial>" in msg


def test_non_physical_inertia() -> None:
    msg = refusal(urdf(ixx="1.0"))  # 1.0 > 0.1 + 0.1: the triangle inequality fails
    assert "non-physical inertia ixx=1.0 iyy=0.1 izz=0.1" in msg
    assert "positive definite" in msg


def test_non_finite_mass() -> None:
    assert "non-finite mass or inertia" in refusal(urdf(mass="inf"))


def test_parse_refusals() -> None:
    with pytest.raises(RobotModelError, match="malformed XML at line 1"):
        parse_urdf("<robot><link></robot>", "arm.urdf")
    with pytest.raises(RobotModelError, match=r"root element is <sdf>, expected <robot>"):
        parse_urdf("<sdf/>", "arm.urdf")
    with pytest.raises(RobotModelError, match="declares a <!DOCTYPE>"):
        parse_urdf('<!DOCTYPE robot []><robot name="x"/>', "arm.urdf")


def test_count_limits(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(urdf_checks, "MAX_URDF_ELEMENTS", 2)
    with pytest.raises(RobotModelError, match="3 <joint> and <link> elements, more than 2"):
        parse_urdf(urdf(), "arm.urdf")
    monkeypatch.setattr(urdf_checks, "MAX_URDF_BYTES", 10)
    with pytest.raises(RobotModelError, match="characters, larger than a URDF may be"):
        parse_urdf(urdf(), "arm.urdf")


def test_read_refusals(tmp_path) -> None:
    with pytest.raises(RobotModelError, match="URDF file not found"):
        read_urdf(tmp_path / "missing.urdf", "missing.urdf")
    with pytest.raises(RobotModelError, match="is not a file"):
        read_urdf(tmp_path, "folder")
    bad = tmp_path / "latin1.urdf"
    bad.write_bytes(b"<robot name='\xe9'/>")
    with pytest.raises(RobotModelError, match=r"is not UTF-8 text \(byte 13\)"):
        read_urdf(bad, "latin1.urdf")
    good = tmp_path / "arm.urdf"
    good.write_text(urdf(), encoding="utf-8")
    assert read_urdf(good, "arm.urdf") == urdf()


def test_every_limit_problem_is_reported_at_once() -> None:
    """Effort, velocity and range of two joints: one error naming each joint and field."""
    bad = '<limit lower="1" upper="1" effort="0"/>'
    extra = (
        f'<link name="l2">{INERTIAL.format(mass="1.0", ixx="0.1")}</link>'
        '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>'
        f'<axis xyz="0 0 1"/>{bad}</joint>'
    )
    msg = refusal(urdf(limit='<limit lower="-1" upper="1" velocity="2"/>', extra=extra), hint=True)
    assert "4 joint limit problems" in msg
    assert "joint 'j1' (line 1): effort limit is None" in msg
    assert "joint 'j2' (line 1): effort limit is 0.0" in msg
    assert "joint 'j2' (line 1): velocity limit is None" in msg
    assert "joint 'j2' (line 1): position limits lower=1.0 upper=1.0 leave no range" in msg
    assert "effort = a number or a list; velocity = a number or a list" in msg


def test_a_link_no_kept_joint_moves_gets_a_notice_not_a_refusal() -> None:
    """A bad inertia on the fixed root side (a sensor mount) cannot change M(q)."""
    bad = INERTIAL.format(mass="0.1", ixx="-1")
    text = urdf().replace(
        '<link name="base"/>', f'<link name="base"/><link name="mount">{bad}</link>'
    )
    text = text.replace(
        "</robot>",
        '<joint name="m" type="fixed"><parent link="base"/><child link="mount"/></joint></robot>',
    )
    notices = check_structure(parse_urdf(text, "arm.urdf"), "arm.urdf")
    assert len(notices) == 1 and "link 'mount' moves with no kept joint" in notices[0]
    # the same link below the kept joint still is refused
    moved = text.replace(
        '<parent link="base"/><child link="mount"/>', '<parent link="l1"/><child link="mount"/>'
    )
    assert "non-physical inertia" in refusal(moved)


def test_a_fixed_link_that_only_breaks_the_triangle_inequality_is_announced() -> None:
    """pr2's sensor mount: PSD, but one moment above the sum of the others."""
    odd = (
        '<inertial><mass value="0.1"/>'
        '<inertia ixx="0.001" iyy="0.001" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
    )
    text = urdf(
        extra=f'<link name="s">{odd}</link>'
        '<joint name="sj" type="fixed"><parent link="l1"/><child link="s"/></joint>'
    )
    notices = check_structure(parse_urdf(text, "arm.urdf"), "arm.urdf")
    assert len(notices) == 1 and "link 's'" in notices[0] and "triangle" in notices[0]


def test_a_xacro_file_gets_its_own_message() -> None:
    text = (
        '<robot name="a" xmlns:xacro="http://www.ros.org/wiki/xacro">'
        '<xacro:macro name="m"><link name="x"/></xacro:macro><link name="base"/></robot>'
    )
    for source in ("arm.urdf", "arm.urdf.xacro"):
        with pytest.raises(RobotModelError, match=r"run xacro first: `xacro FILE > out.urdf`"):
            check_structure(parse_urdf(text, source), source)
    with pytest.raises(RobotModelError, match="xacro FILE"):
        check_structure(
            parse_urdf('<robot name="a"><link name="b"/></robot>', "a.xacro"), "a.xacro"
        )
