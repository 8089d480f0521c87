"""toolkit.plant.sources: where a follower comes from: names, URDF text, paths, locked
and kept joints, continuous joints, limit overrides, package roots, the load-time checks."""

from __future__ import annotations

import math
import pickle
from pathlib import Path

import numpy as np
import pinocchio
import pytest

from toolkit.errors import RobotModelError
from toolkit.plant.robot import (
    BUILTIN_ROBOTS,
    RobotOptionError,
    load_robot,
)
from toolkit.plant.sources import RobotOverrides, resolve_robot, robot_names
from toolkit.urdf_gen import TABLE2, ArmParameters, arm_urdf_text

PANDA_ARM = [f"panda_joint{k}" for k in range(1, 8)]
FINGERS = {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}


def same_dynamics(a: pinocchio.Model, b: pinocchio.Model, n: int = 10) -> float:
    """Largest difference of M and RNEA between two models over random states."""
    da, db = a.createData(), b.createData()
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(n):
        q, v, w = (rng.uniform(-1, 1, a.nv) for _ in range(3))
        Ma, Mb = pinocchio.crba(a, da, q), pinocchio.crba(b, db, q)
        ta, tb = pinocchio.rnea(a, da, q, v, w), pinocchio.rnea(b, db, q, v, w)
        worst = max(worst, float(np.abs(Ma - Mb).max()), float(np.abs(ta - tb).max()))
    return worst


# --------------------------------------------------------------------------- names


def test_example_robot_data_name_gives_paths_for_the_replay() -> None:
    ur5 = resolve_robot("ur5")
    assert ur5.nv == 6 and ur5.joint_names[0] == "shoulder_pan_joint"
    np.testing.assert_array_equal(ur5.limits.effort, [150, 150, 150, 28, 28, 28])
    assert Path(ur5.source).is_file() and Path(ur5.urdf_dir) == Path(ur5.source).parent
    # package://example-robot-data/robots/... resolves under a root named example-robot-data
    (root,) = ur5.package_dirs
    assert Path(root).name == "example-robot-data"
    assert (Path(root) / "robots" / "ur_description" / "meshes").is_dir()


def test_builtin_names_keep_priority() -> None:
    robot = resolve_robot("follower_2", name="f2")
    assert robot.urdf_text == arm_urdf_text(TABLE2[1])
    assert robot.name == "f2" and robot.source == "<text>"
    assert robot.urdf_dir is None and robot.package_dirs == ()
    assert robot_names()[:4] == tuple(BUILTIN_ROBOTS)
    assert {"ur5", "panda", "so100", "kinova", "z1", "xarm7"} <= set(robot_names())


def test_unknown_name_lists_the_names_offered() -> None:
    with pytest.raises(RobotOptionError, match="unknown robot name") as info:
        resolve_robot("ur6")
    exc = info.value
    assert exc.option == "robot" and exc.value == "ur6"
    assert "follower_1" in str(exc) and "'ur5'" in str(exc) and "'panda'" in str(exc)
    assert exc.choices == robot_names()


@pytest.mark.parametrize("name", ["ur5", "panda", "so100", "kinova", "z1", "xarm7"])
def test_arms_of_example_robot_data_load_and_pass_properties(name: str) -> None:
    robot = resolve_robot(name)  # validate=True: Properties 1 and 2 on 20 samples
    assert robot.nq == robot.nv >= 6
    assert np.all(robot.limits.lower < robot.limits.upper)
    assert np.all(robot.limits.effort > 0) and np.all(robot.limits.velocity > 0)
    assert 0.3 < robot.reach < 2.0


# --------------------------------------------------------------------------- text and path


def test_text_and_path_sources(tmp_path: Path) -> None:
    text = arm_urdf_text(TABLE2[0])
    from_text = resolve_robot(text, "urdf_text", name="t")
    assert from_text.source == "<text>" and from_text.urdf_dir is None
    (tmp_path / "arms").mkdir()
    (tmp_path / "arms" / "a.urdf").write_text(text)
    from_path = resolve_robot("arms/a.urdf", "urdf", base_dir=tmp_path)
    assert from_path.name == "follower_1"  # the URDF's <robot name>
    assert Path(from_path.urdf_dir) == (tmp_path / "arms").resolve()
    assert same_dynamics(from_text.model, from_path.model) == 0.0
    with pytest.raises(RobotModelError, match="not found"):
        resolve_robot("arms/missing.urdf", "urdf", base_dir=tmp_path)
    with pytest.raises(RobotOptionError, match="kind"):
        resolve_robot(text, "xml")


def test_fixed_joints_are_merged() -> None:
    ur5 = resolve_robot("ur5")  # 6 revolute and 4 fixed joints in the URDF
    assert ur5.urdf_text.count('type="fixed"') == 4
    assert ur5.model.njoints == 7


# --------------------------------------------------------------------------- lock and joints


def test_lock_gripper_fingers_with_reduced_model() -> None:
    panda = resolve_robot("panda", overrides=RobotOverrides(lock=FINGERS))
    assert panda.joint_names == tuple(PANDA_ARM)
    assert panda.locked == FINGERS
    # the URDF kept for the replay has exactly the model's movable joints and dynamics
    display = pinocchio.buildModelFromXML(panda.urdf_text)
    assert list(display.names) == list(panda.model.names)
    assert same_dynamics(display, panda.model) < 1e-12
    # the locked value matters: the fingers' bodies sit at q = 0.02 m
    other = resolve_robot(
        "panda",
        overrides=RobotOverrides(lock={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.04}),
    )
    assert same_dynamics(other.model, panda.model) > 1e-9


def test_joints_keeps_a_subset_and_locks_the_rest_at_zero_clipped() -> None:
    arm = resolve_robot("panda", overrides=RobotOverrides(joints=["panda_joint2", "panda_joint1"]))
    assert arm.joint_names == ("panda_joint1", "panda_joint2")  # model order
    locked = arm.locked
    assert locked["panda_joint3"] == 0.0
    assert locked["panda_joint4"] == pytest.approx(-0.0698)  # 0 clipped into [-3.07, -0.07]
    assert locked["panda_finger_joint1"] == 0.0


def test_joints_and_lock_combine() -> None:
    arm = resolve_robot(
        "ur5", overrides=RobotOverrides(joints=["shoulder_pan_joint"], lock={"elbow_joint": 1.0})
    )
    assert arm.nv == 1 and arm.locked["elbow_joint"] == 1.0


def test_bad_joint_names_list_the_models_joints() -> None:
    with pytest.raises(RobotOptionError, match="'panda_joint9' is not a movable joint") as info:
        resolve_robot("panda", overrides=RobotOverrides(joints=[*PANDA_ARM, "panda_joint9"]))
    assert info.value.option == "joints" and "panda_finger_joint1" in str(info.value)
    assert "panda_finger_joint2" in info.value.choices
    with pytest.raises(RobotOptionError, match="cannot lock 'panda_hand_joint'") as info:
        resolve_robot(
            "panda", overrides=RobotOverrides(lock={"panda_hand_joint": 0.0})
        )  # a fixed joint
    assert info.value.option == "lock"
    with pytest.raises(RobotOptionError, match="listed twice"):
        resolve_robot("panda", overrides=RobotOverrides(joints=["panda_joint1", "panda_joint1"]))
    with pytest.raises(RobotOptionError, match="both kept"):
        resolve_robot(
            "panda", overrides=RobotOverrides(joints=["panda_joint1"], lock={"panda_joint1": 0.0})
        )
    with pytest.raises(RobotOptionError, match="every movable joint would be locked"):
        resolve_robot("follower_1", overrides=RobotOverrides(lock={"joint_1": 0.0, "joint_2": 0.0}))


def test_lock_value_outside_the_limits_is_refused() -> None:
    with pytest.raises(
        RobotOptionError, match=r"locked at 0\.5, outside its limits \[0\.0, 0\.04\]"
    ):
        resolve_robot("panda", overrides=RobotOverrides(lock={"panda_finger_joint1": 0.5}))


def test_lock_when_pinocchio_cannot_reduce_by_name() -> None:
    # SO-100 has a joint and a link both named "gripper": buildReducedModel refuses it,
    # the fixed-joint URDF gives the same model
    so100 = resolve_robot("so100", overrides=RobotOverrides(lock={"gripper": 0.3}))
    assert so100.nv == 5 and "gripper" not in so100.joint_names
    full = resolve_robot("so100")
    q = np.r_[np.zeros(5), 0.3]
    M_full = pinocchio.crba(full.model, full.model.createData(), q)
    M_red = pinocchio.crba(so100.model, so100.model.createData(), q[:5])
    np.testing.assert_allclose(np.triu(M_red), np.triu(M_full)[:5, :5], atol=1e-12)


def test_locked_robot_pickles() -> None:
    panda = resolve_robot("panda", name="p", overrides=RobotOverrides(lock=FINGERS))
    back = pickle.loads(pickle.dumps(panda))
    assert back.name == "p" and back.joint_names == panda.joint_names
    assert back.locked == FINGERS and back.package_dirs == panda.package_dirs
    assert same_dynamics(back.model, panda.model) == 0.0


# --------------------------------------------------------------------------- continuous


def test_continuous_joints_become_revolute_with_the_urdf_range() -> None:
    kinova = resolve_robot("kinova")  # joints 1, 4, 6 are continuous, <limit> gives ±2π
    assert kinova.nq == kinova.nv == 6
    assert kinova.limits.lower[0] == pytest.approx(-2 * math.pi)
    assert kinova.limits.upper[3] == pytest.approx(2 * math.pi)
    assert 'type="continuous"' not in kinova.urdf_text
    # load_robot stays strict
    with pytest.raises(RobotModelError, match="continuous"):
        load_robot(kinova.source)


def test_continuous_without_range_gets_pi_and_effort_override() -> None:
    # double_pendulum_continuous: lower = upper = 0, effort = velocity = 0 in the URDF
    with pytest.raises(RobotModelError, match=r"effort limit is 0\.0.*effort = "):
        resolve_robot("double_pendulum_continuous")
    robot = resolve_robot(
        "double_pendulum_continuous", overrides=RobotOverrides(effort=5.0, velocity=[8.0, 9.0])
    )
    np.testing.assert_allclose(robot.limits.lower, [-math.pi, -math.pi])
    np.testing.assert_allclose(robot.limits.upper, [math.pi, math.pi])
    np.testing.assert_array_equal(robot.limits.effort, [5.0, 5.0])
    np.testing.assert_array_equal(robot.limits.velocity, [8.0, 9.0])


def test_limit_overrides_for_double_pendulum() -> None:
    with pytest.raises(RobotModelError, match="leave no range"):
        resolve_robot("double_pendulum", overrides=RobotOverrides(effort=5.0, velocity=10.0))
    robot = resolve_robot(
        "double_pendulum",
        overrides=RobotOverrides(effort=[5.0, 2.0], velocity=10.0, lower=-3.0, upper=3.0),
    )
    np.testing.assert_array_equal(robot.limits.effort, [5.0, 2.0])
    np.testing.assert_array_equal(robot.limits.lower, [-3.0, -3.0])
    with pytest.raises(RobotOptionError, match="one per kept joint") as info:
        resolve_robot(
            "double_pendulum", overrides=RobotOverrides(effort=[5.0, 2.0, 1.0], velocity=10.0)
        )
    assert info.value.option == "effort"
    with pytest.raises(RobotOptionError, match="must be finite and > 0"):
        resolve_robot("follower_1", overrides=RobotOverrides(effort=-1.0))


# --------------------------------------------------------------------------- package dirs


def test_package_dirs_are_resolved_against_base_dir(tmp_path: Path) -> None:
    (tmp_path / "meshes_root").mkdir()
    robot = resolve_robot(
        "ur5", base_dir=tmp_path, overrides=RobotOverrides(package_dirs=["meshes_root"])
    )
    assert robot.package_dirs[0] == str((tmp_path / "meshes_root").resolve())
    assert Path(robot.package_dirs[1]).name == "example-robot-data"
    with pytest.raises(RobotOptionError, match="not a folder") as info:
        resolve_robot(
            "follower_1", base_dir=tmp_path, overrides=RobotOverrides(package_dirs=["nowhere"])
        )
    assert info.value.option == "package_dirs"


# --------------------------------------------------------------------------- reach, checks


def test_reach_bounds_the_arm() -> None:
    robot = resolve_robot("follower_1")
    l1, l2 = TABLE2[0].lengths
    assert robot.reach == pytest.approx(l1 + l2)
    ur5 = resolve_robot("ur5")
    data = ur5.model.createData()
    rng = np.random.default_rng(0)
    for _ in range(20):
        pinocchio.framesForwardKinematics(ur5.model, data, rng.uniform(-3, 3, 6))
        far = max(float(np.linalg.norm(f.translation)) for f in data.oMf)
        assert far <= ur5.reach + 1e-12


def test_property_failure_refuses_the_model(monkeypatch: pytest.MonkeyPatch) -> None:
    from toolkit.plant import validate

    failed = validate.Property2Result(-1.0, 1.0, False)
    monkeypatch.setattr(validate, "check_property2", lambda robot, n_samples: failed)
    with pytest.raises(RobotModelError, match="Property 2 fails"):
        resolve_robot("follower_1")
    assert resolve_robot("follower_1", validate=False).nv == 2


def test_validation_on_load_draws_a_bounded_sample(monkeypatch) -> None:
    """Load-time validation stays cheap: it checks a few sampled states, not thousands."""
    from toolkit.plant import validate

    seen = []
    real1, real2 = validate.check_property1, validate.check_property2

    def spy1(robot, n_samples):
        seen.append(n_samples)
        return real1(robot, n_samples=n_samples)

    def spy2(robot, n_samples):
        seen.append(n_samples)
        return real2(robot, n_samples=n_samples)

    monkeypatch.setattr(validate, "check_property1", spy1)
    monkeypatch.setattr(validate, "check_property2", spy2)
    resolve_robot("ur5")
    assert len(seen) == 2 and all(1 <= n <= 100 for n in seen), seen


def test_user_arm_from_urdf_gen(tmp_path: Path) -> None:
    params = ArmParameters(
        masses=(2.0, 1.5, 1.0), lengths=(0.5, 0.4, 0.3), inertias=(0.05, 0.03, 0.01), name="mine"
    )
    path = tmp_path / "mine.urdf"
    path.write_text(arm_urdf_text(params))
    robot = resolve_robot(str(path), "urdf")
    assert robot.nv == 3 and robot.reach == pytest.approx(1.2)


def test_cli_validate_accepts_robot_names(capsys: pytest.CaptureFixture[str]) -> None:
    from toolkit.cli import main

    assert main(["validate", "ur5", "follower_3", "--samples", "5"]) == 0
    out = capsys.readouterr().out
    assert "== ur5" in out and "== follower_3" in out and "closed_form.M" in out
    assert main(["validate", "no_such_robot"]) == 2
    assert "unknown robot name" in capsys.readouterr().err


def test_a_name_the_upstream_loader_maps_to_another_model_is_named() -> None:
    robot = resolve_robot("ur3", validate=False)
    assert robot.source.endswith("ur5_robot.urdf")  # upstream's mapping, kept
    (line,) = robot.notices
    assert "'ur3'" in line and "ur5_robot.urdf" in line and 'urdf = "' in line
    assert "ur3_robot.urdf" in line
    assert resolve_robot("ur5", validate=False).notices == ()


@pytest.mark.parametrize("name", ["solo12", "b1_z1"])
def test_dropping_a_floating_base_is_announced(name: str) -> None:
    robot = resolve_robot(name, validate=False)
    assert any(f"robot {name!r}" in n and "floating base" in n for n in robot.notices)


@pytest.mark.parametrize(
    ("name", "link"),
    [("tiago", "base_antenna_left_link"), ("pr2", "sensor_mount_link"), ("b1_z1", "'base'")],
)
def test_real_arms_with_odd_fixed_link_inertias_load_with_a_notice(name: str, link: str) -> None:
    robot = resolve_robot(name, validate=False)
    assert any(link in n for n in robot.notices)


def test_a_urdf_path_inside_example_robot_data_gets_its_package_root() -> None:
    from toolkit.plant.sources import installed_package_root

    by_name = resolve_robot("ur5", validate=False)
    by_path = resolve_robot(by_name.source, "urdf", validate=False)
    assert by_path.package_dirs == by_name.package_dirs
    assert installed_package_root(Path(by_name.source)) is not None
    assert installed_package_root(Path(__file__)) is None


def test_the_urdf_parser_says_nothing_when_an_override_mends_the_limits(capfd) -> None:
    """urdfdom prints six lines per joint without effort; the override mends them silently."""
    text = arm_urdf_text(TABLE2[0])
    import re

    text = re.sub(r'effort="[^"]*"', "", text)
    with pytest.raises(RobotModelError, match="effort limit is None"):
        resolve_robot(text, "urdf_text")
    robot = resolve_robot(text, "urdf_text", overrides=RobotOverrides(effort=5.0))
    np.testing.assert_array_equal(robot.limits.effort, [5.0] * robot.nv)
    assert capfd.readouterr().err == ""
