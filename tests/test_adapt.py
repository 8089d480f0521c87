"""Tests of toolkit.plant.adapt: joints kept or locked, continuous made revolute, overrides."""

from __future__ import annotations

import math

import numpy as np
import pinocchio
import pytest

from toolkit import xmlsafe
from toolkit.errors import RobotOptionError
from toolkit.plant import adapt
from toolkit.plant.adapt import (
    Recipe,
    RobotOverrides,
    apply_limit_overrides,
    convert_continuous,
    lock_values,
    locked_as_fixed,
    locked_joints,
    movable_order,
    total_armature,
)

INERTIAL = (
    '<inertial><mass value="1"/>'
    '<inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>'
)


def chain(types: tuple[str, ...] = ("revolute", "prismatic", "revolute")) -> str:
    """A serial chain base - l1 - l2 - ... with joints j1, j2, ... of the given types."""
    links = '<link name="base"/>' + "".join(
        f'<link name="l{k + 1}">{INERTIAL}</link>' for k in range(len(types))
    )
    joints = ""
    for k, t in enumerate(types):
        parent = "base" if k == 0 else f"l{k}"
        limit = "" if t == "continuous" else '<limit lower="-1" upper="1" effort="5" velocity="2"/>'
        joints += (
            f'<joint name="j{k + 1}" type="{t}"><parent link="{parent}"/>'
            f'<child link="l{k + 1}"/><origin xyz="0 0 0.5" rpy="0 0 0"/>'
            f'<axis xyz="0 0 1"/>{limit}</joint>'
        )
    return f'<robot name="arm">{links}{joints}</robot>'


def recipe(**kwargs) -> Recipe:
    return Recipe(text=chain(), source="arm.urdf", name=None, overrides=RobotOverrides(**kwargs))


ORDER = ["j1", "j2", "j3"]


def testmovable_order_follows_pinocchio() -> None:
    text = chain(("revolute", "fixed", "continuous"))
    assert movable_order(xmlsafe.parse(text), text) == ["j1", "j3"]
    # unparsable by Pinocchio: the XML order is returned, the later checks report
    broken = text.replace('<child link="l3"/>', '<child link="nowhere"/>')
    assert movable_order(xmlsafe.parse(broken), broken) == ["j1", "j3"]


def testlocked_joints_from_lock_and_joints() -> None:
    assert locked_joints(recipe(lock=(("j2", 0.3),)), ORDER) == {"j2": 0.3}
    assert locked_joints(recipe(joints=("j3", "j1")), ORDER) == {"j2": None}
    assert locked_joints(recipe(joints=("j1",), lock=(("j2", 0.1),)), ORDER) == {
        "j2": 0.1,
        "j3": None,
    }


@pytest.mark.parametrize(
    ("kwargs", "option", "match"),
    [
        ({"lock": (("j9", 0.0),)}, "lock", r"cannot lock 'j9': not a movable joint; the model"),
        ({"lock": (("j1", math.inf),)}, "lock", "lock value of 'j1' must be finite"),
        ({"joints": ("j1", "j9")}, "joints", "'j9' is not a movable joint"),
        ({"joints": ("j1", "j1")}, "joints", "'j1' is listed twice"),
        (
            {"joints": ("j1",), "lock": (("j1", 0.0),)},
            "joints",
            "'j1' is both kept",
        ),
        (
            {"lock": (("j1", 0.0), ("j2", 0.0), ("j3", 0.0))},
            "lock",
            r"every movable joint would be locked; keep at least one of \['j1', 'j2', 'j3'\]",
        ),
        ({"joints": ()}, "joints", "every movable joint would be locked"),
    ],
)
def testlocked_joints_refusals(kwargs: dict, option: str, match: str) -> None:
    with pytest.raises(RobotOptionError, match=match) as info:
        locked_joints(recipe(**kwargs), ORDER)
    assert info.value.option == option


def testconvert_continuous_keeps_a_given_range() -> None:
    root = xmlsafe.parse(chain(("continuous", "revolute")))
    convert_continuous(root)
    j1 = root.find("joint")
    assert j1.get("type") == "revolute"
    assert float(j1.find("limit").get("lower")) == -math.pi
    assert float(j1.find("limit").get("upper")) == math.pi
    ranged = chain(("continuous",)).replace(
        '<axis xyz="0 0 1"/>', '<axis xyz="0 0 1"/><limit lower="-0.5" upper="2" effort="3"/>'
    )
    root = xmlsafe.parse(ranged)
    convert_continuous(root)
    limit = root.find("joint").find("limit")
    assert (limit.get("lower"), limit.get("upper"), limit.get("effort")) == ("-0.5", "2", "3")


def testapply_limit_overrides_scalar_and_per_joint() -> None:
    root = xmlsafe.parse(chain())
    apply_limit_overrides(root, ["j1", "j3"], (("effort", 7), ("lower", [-0.2, -0.3])), "arm.urdf")
    limits = {j.get("name"): j.find("limit") for j in root.findall("joint")}
    assert limits["j1"].get("effort") == "7.0" and limits["j3"].get("effort") == "7.0"
    assert limits["j2"].get("effort") == "5"  # not kept: untouched
    assert limits["j1"].get("lower") == "-0.2" and limits["j3"].get("lower") == "-0.3"


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ((("stiffness", 1.0),), "unknown limit field"),
        ((("effort", [1.0, 2.0]),), r"one per kept joint \(3: \['j1', 'j2', 'j3'\]\), got 2"),
        ((("velocity", 0.0),), "velocity of joint 'j1' must be finite and > 0, got 0.0"),
        ((("upper", math.nan),), "upper of joint 'j1' must be finite, got nan"),
    ],
)
def testapply_limit_overrides_refusals(overrides: tuple, match: str) -> None:
    with pytest.raises(RobotOptionError, match=match):
        apply_limit_overrides(xmlsafe.parse(chain()), ORDER, overrides, "arm.urdf")


def test_armature_adds_to_the_model() -> None:
    model = pinocchio.buildModelFromXML(chain())
    np.testing.assert_array_equal(total_armature(0.5, model, "arm.urdf"), model.armature + 0.5)
    np.testing.assert_array_equal(
        total_armature((0.1, 0.2, 0.3), model, "arm.urdf"),
        model.armature + np.array([0.1, 0.2, 0.3]),
    )
    with pytest.raises(RobotOptionError, match=r"\(3: \['j1', 'j2', 'j3'\]\), got 2"):
        total_armature((0.1, 0.2), model, "arm.urdf")
    with pytest.raises(RobotOptionError, match=r"finite and >= 0 \[kg·m²\], got \[-1.0"):
        total_armature(-1.0, model, "arm.urdf")


def testlock_values_default_and_range() -> None:
    model = pinocchio.buildModelFromXML(chain().replace('lower="-1"', 'lower="0.25"', 1))
    assert lock_values(model, {"j1": None, "j2": None, "j3": 0.5}, "arm.urdf") == {
        "j1": 0.25,  # 0 clipped into [0.25, 1]
        "j2": 0.0,
        "j3": 0.5,
    }
    with pytest.raises(RobotOptionError, match=r"'j2' locked at 3.0, outside its limits"):
        lock_values(model, {"j2": 3.0}, "arm.urdf")


def testlocked_as_fixed_moves_the_origin() -> None:
    text = chain()
    fixed = locked_as_fixed(xmlsafe.parse(text), {"j1": math.pi / 2, "j2": 0.25})
    joints = {j.get("name"): j for j in xmlsafe.parse(fixed).findall("joint")}
    assert [joints[n].get("type") for n in ORDER] == ["fixed", "fixed", "revolute"]
    assert joints["j1"].find("limit") is None and joints["j1"].find("axis") is None
    # prismatic: the origin moves along the axis; revolute: it turns about it
    xyz = [float(v) for v in joints["j2"].find("origin").get("xyz").split()]
    np.testing.assert_allclose(xyz, [0.0, 0.0, 0.75])
    rpy = [float(v) for v in joints["j1"].find("origin").get("rpy").split()]
    np.testing.assert_allclose(rpy, [0.0, 0.0, math.pi / 2], atol=1e-12)
    # the locked model keeps the same forward kinematics at the locked values
    full = pinocchio.buildModelFromXML(text)
    small = pinocchio.buildModelFromXML(fixed)
    q_full = np.array([math.pi / 2, 0.25, 0.3])
    d_full, d_small = full.createData(), small.createData()
    pinocchio.forwardKinematics(full, d_full, q_full)
    pinocchio.forwardKinematics(small, d_small, np.array([0.3]))
    np.testing.assert_allclose(
        d_small.oMi[small.njoints - 1].homogeneous,
        d_full.oMi[full.njoints - 1].homogeneous,
        atol=1e-12,
    )


def test_robot_overrides_are_normalised_and_type_checked() -> None:
    given = RobotOverrides(
        joints=["j1"], lock={"j2": 1}, effort=[5, 6], armature=0, package_dirs=[]
    )
    assert given == RobotOverrides(
        joints=("j1",), lock=(("j2", 1.0),), effort=(5.0, 6.0), armature=0.0
    )
    assert hash(given) == hash(
        RobotOverrides(joints=("j1",), lock=(("j2", 1.0),), effort=(5.0, 6.0), armature=0.0)
    )
    assert given.limits == (("effort", (5.0, 6.0)),) and given.adapts
    assert not RobotOverrides(armature=0.1).adapts
    for kwargs, option in [
        ({"effort": "strong"}, "effort"),
        ({"lock": {"j1": "up"}}, "lock"),
        ({"joints": "j1"}, "joints"),
        ({"package_dirs": "meshes"}, "package_dirs"),
    ]:
        with pytest.raises(RobotOptionError) as info:
            RobotOverrides(**kwargs)
        assert info.value.option == option


def test_the_urdf_parser_output_is_held_and_restored(capfd) -> None:
    import os

    with adapt.quiet_parser() as said:
        os.write(2, b"Error: joint limit\nmore\n")
    os.write(2, b"after\n")
    assert said.first_line() == "Error: joint limit"
    assert capfd.readouterr().err == "after\n"
