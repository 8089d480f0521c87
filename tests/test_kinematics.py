"""Link placements from Pinocchio (toolkit.plant.kinematics): a closed form, the old numbers."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pinocchio
import pytest

from toolkit.errors import RobotModelError
from toolkit.plant.kinematics import Kinematics, link_visuals
from toolkit.plant.robot import load_robot
from toolkit.plant.sources import RobotOverrides, resolve_robot
from toolkit.urdf_gen import TABLE2, arm_urdf_text

BEFORE = Path(__file__).parent / "data" / "replay_link_poses_before_pinocchio.json"


def _rot_about_minus_y(angle: np.ndarray) -> np.ndarray:
    """Rotation by ``angle`` about -y (the paper arm's joint axis). (F,) -> (F, 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros((*angle.shape, 3, 3))
    R[..., 0, 0], R[..., 0, 2] = c, -s
    R[..., 1, 1] = 1.0
    R[..., 2, 0], R[..., 2, 2] = s, c
    return R


@pytest.mark.parametrize("params", TABLE2, ids=lambda p: p.name)
def test_paper_arm_links_follow_the_closed_form(params) -> None:
    kin = Kinematics(load_robot(arm_urdf_text(params)))
    assert kin.tree.names == ("base_link", "link_1", "link_2", "tip")
    assert kin.tree.parents == (-1, 0, 1, 2)
    assert kin.tree.motions == ("fixed", "revolute", "revolute", "fixed")
    assert kin.tree.columns == (None, 0, 1, None)
    l1, l2 = params.lengths
    rng = np.random.default_rng(7)
    q = rng.uniform(-3.0, 3.0, size=(9, 2))
    q1, q12 = q[:, 0], q[:, 0] + q[:, 1]
    elbow = l1 * np.stack([np.cos(q1), np.zeros_like(q1), np.sin(q1)], axis=1)
    tip = elbow + l2 * np.stack([np.cos(q12), np.zeros_like(q1), np.sin(q12)], axis=1)
    poses = kin.placements(q)
    assert poses.shape == (9, 4, 4, 4)
    np.testing.assert_allclose(poses[:, 0], np.broadcast_to(np.eye(4), (9, 4, 4)), atol=1e-15)
    for k, (p, R) in enumerate(
        [(np.zeros_like(elbow), _rot_about_minus_y(q1)), (elbow, _rot_about_minus_y(q12))], 1
    ):
        np.testing.assert_allclose(poses[:, k, :3, 3], p, atol=1e-12)
        np.testing.assert_allclose(poses[:, k, :3, :3], R, atol=1e-12)
    np.testing.assert_allclose(poses[:, 3, :3, 3], tip, atol=1e-12)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_link_placements_agree_with_the_replays_old_kinematic_tree(name: str) -> None:
    ref = json.loads(BEFORE.read_text())["robots"][name]
    kin = Kinematics(resolve_robot(name, overrides=RobotOverrides(**ref["options"])))
    poses = kin.link_poses(np.array(ref["q"]))
    assert set(poses) == set(ref["links"])
    for link, old in ref["links"].items():
        np.testing.assert_allclose(poses[link][:, :3, :], np.array(old), atol=1e-12, err_msg=link)


def test_relative_placements_compose_to_the_world_ones() -> None:
    kin = Kinematics(resolve_robot("ur5"))
    q = np.random.default_rng(2).uniform(-2, 2, size=(5, kin.nv))
    world, rel = kin.placements(q), kin.relative(q)
    for k, parent in enumerate(kin.tree.parents):
        expected = world[:, k] if parent < 0 else world[:, parent] @ rel[:, k]
        np.testing.assert_allclose(world[:, k], expected, atol=1e-12)
    fixed = [k for k, m in enumerate(kin.tree.motions) if m == "fixed"]
    assert fixed and np.ptp(rel[:, fixed], axis=0).max() < 1e-12  # fixed links do not move


def test_quaternions_are_continuous_and_match_the_rotations() -> None:
    kin = Kinematics(load_robot(arm_urdf_text(TABLE2[0])))
    q = np.stack([np.linspace(0, 12.0, 200), np.linspace(0, -9.0, 200)], axis=1)  # several turns
    xyzquat, rel = kin.relative_xyzquat(q), kin.relative(q)
    np.testing.assert_allclose(xyzquat[..., :3], rel[..., :3, 3], atol=1e-12)
    quat = xyzquat[..., 3:]
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=1e-12)
    assert np.all(np.einsum("flk,flk->fl", quat[1:], quat[:-1]) >= 0)
    x, y, z, w = np.moveaxis(quat[:, 1], -1, 0)  # link_1: rotation from the quaternion
    R00, R02 = 1 - 2 * (y * y + z * z), 2 * (x * z + w * y)
    np.testing.assert_allclose(R00, rel[:, 1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(R02, rel[:, 1, 0, 2], atol=1e-12)


def test_prismatic_and_continuous_joints() -> None:
    text = (
        '<robot name="r"><link name="a"/><link name="b"/><link name="c"/>'
        '<joint name="slide" type="prismatic"><parent link="a"/><child link="b"/>'
        '<axis xyz="0 0 1"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint>'
        '<joint name="spin" type="continuous"><parent link="b"/><child link="c"/>'
        '<origin xyz="0.5 0 0"/><axis xyz="0 0 1"/></joint></robot>'
    )
    kin = Kinematics.from_urdf(text)
    assert kin.nv == 2 and kin.model.nq == 3
    assert kin.tree.motions == ("fixed", "prismatic", "revolute")
    poses = kin.placements(np.array([[0.25, np.pi / 2]]))[0]
    np.testing.assert_allclose(poses[1, :3, 3], [0.0, 0.0, 0.25], atol=1e-15)
    np.testing.assert_allclose(poses[2, :3, 3], [0.5, 0.0, 0.25], atol=1e-15)
    np.testing.assert_allclose(poses[2, :3, 0], [0.0, 1.0, 0.0], atol=1e-15)


def test_bad_input_is_refused() -> None:
    kin = Kinematics(load_robot(arm_urdf_text(TABLE2[0])))
    with pytest.raises(ValueError, match="3 columns, the robot has nv = 2"):
        kin.placements(np.zeros((1, 3)))
    with pytest.raises(RobotModelError, match="Pinocchio cannot build"):
        Kinematics.from_urdf("<robot name='x'><link name='a'/><joint/></robot>")
    floating = (
        '<robot name="f"><link name="a"/><link name="b"/><joint name="j" type="floating">'
        '<parent link="a"/><child link="b"/></joint></robot>'
    )
    with pytest.raises(RobotModelError, match=r"\['j'\] have more than one degree of freedom"):
        Kinematics.from_urdf(floating)


def test_link_visuals_read_shapes_offsets_and_colours() -> None:
    text = (
        '<robot name="v"><material name="red"><color rgba="1 0 0 1"/></material>'
        '<link name="a"><visual><origin xyz="0 0 0.5"/><geometry><cylinder length="1" '
        'radius="0.1"/></geometry><material name="red"/></visual>'
        '<visual><geometry><mesh filename="package://p/m.stl" scale="2 2 2"/></geometry></visual>'
        '</link><link name="b"/><joint name="j" type="fixed"><parent link="a"/><child link="b"/>'
        "</joint></robot>"
    )
    vis = link_visuals(text)
    assert list(vis) == ["a", "b"] and vis["b"] == []
    cyl, mesh = vis["a"]
    assert (cyl.kind, cyl.size, cyl.rgba, cyl.filename) == (
        "cylinder",
        (1.0, 0.1),
        (1, 0, 0, 1),
        None,
    )
    np.testing.assert_allclose(cyl.origin[:3, 3], [0, 0, 0.5])
    assert (mesh.kind, mesh.filename, mesh.rgba) == ("mesh", "package://p/m.stl", None)
    np.testing.assert_allclose(mesh.scale, [2, 2, 2])


def test_a_frame_tree_with_a_loop_is_refused_not_walked_forever() -> None:
    # pinocchio.buildReducedModel may leave a frame that is its own parent (locked fingers)
    robot = resolve_robot(
        "panda",
        overrides=RobotOverrides(lock={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}),
    )
    frames = robot.model.frames
    if not any(frames[i].parentFrame == i for i in range(1, len(frames))):
        pytest.skip("this Pinocchio keeps the reduced model's frame tree whole")
    with pytest.raises(RobotModelError, match="its own ancestor"):
        Kinematics(robot.model)
    assert Kinematics(robot).tree.names[-1] == "panda_hand_tcp"  # rebuilt from the URDF text


def _robot_files() -> list[Path]:
    """Every URDF of the example-robot-data package."""
    import example_robot_data

    ur5 = Path(example_robot_data.getModelPath("ur_description/urdf/ur5_robot.urdf"))
    return sorted(ur5.glob("**/*.urdf"))


def _yourdfpy_visuals(text: str) -> dict[str, list[tuple]] | None:
    """The reference reading: what yourdfpy makes of every visual, or None if it cannot."""
    import yourdfpy

    try:
        urdf = yourdfpy.URDF.load(
            io.BytesIO(text.encode()),
            load_meshes=False,
            build_scene_graph=False,
            build_collision_scene_graph=False,
            load_collision_meshes=False,
        )
    except Exception:  # yourdfpy raises assorted errors on files it cannot read
        return None
    robot = urdf.robot
    named = {m.name: m for m in robot.materials or [] if m.name}
    out = {}
    for link in robot.links:
        rows = []
        for v in link.visuals or []:
            if v.geometry is None:
                continue
            mat, color = v.material, None
            if mat is not None:
                color = mat.color or getattr(named.get(mat.name), "color", None)
            rgba = None if color is None else tuple(float(c) for c in color.rgba[:4])
            g = v.geometry
            mesh = None
            if g.mesh is not None:
                scale = g.mesh.scale if g.mesh.scale is not None else 1.0
                mesh = (g.mesh.filename, np.broadcast_to(np.asarray(scale, float), (3,)))
            origin = v.origin if v.origin is not None else np.eye(4)
            rows.append((origin, rgba, mesh))
        out[link.name] = rows
    return out


def test_link_visuals_agree_with_yourdfpy_on_every_example_robot() -> None:
    files, compared, visuals = _robot_files(), 0, 0
    assert len(files) > 50  # the package's robots, not an empty folder
    for path in files:
        text = path.read_text()
        ref = _yourdfpy_visuals(text)
        if ref is None:
            continue
        ours = link_visuals(text)
        assert list(ours) == list(ref), path.name
        for link, rows in ref.items():
            assert len(ours[link]) == len(rows), (path.name, link)
            for (origin, rgba, mesh), vis in zip(rows, ours[link], strict=True):
                np.testing.assert_allclose(vis.origin, origin, atol=1e-12, err_msg=path.name)
                assert vis.rgba == rgba, (path.name, link)
                if mesh is not None:
                    assert (vis.kind, vis.filename) == ("mesh", mesh[0])
                    np.testing.assert_allclose(vis.scale, mesh[1])
                visuals += 1
        compared += 1
    assert compared > 50 and visuals > 1000


@pytest.mark.parametrize(
    ("visual", "message"),
    [
        ("<geometry><sphere/></geometry>", r"link 'a': <sphere radius=...> is missing"),
        ('<geometry><box size="1 2"/></geometry>', r"is '1 2'; it needs 3 finite numbers"),
        ('<origin xyz="0 0 x"/><geometry><sphere radius="1"/></geometry>', r"'0 0 x', not numbers"),
        ("<geometry><mesh/></geometry>", r"a <mesh> has no filename"),
        ('<geometry><cylinder length="nan" radius="1"/></geometry>', "1 finite numbers"),
    ],
)
def test_a_malformed_visual_is_refused_naming_link_and_attribute(visual: str, message: str) -> None:
    text = f'<robot name="v"><link name="a"><visual>{visual}</visual></link></robot>'
    with pytest.raises(RobotModelError, match=message):
        link_visuals(text)


def test_link_visuals_skip_unknown_shapes_and_read_rpy_as_fixed_axes() -> None:
    text = (
        '<robot name="v"><link name="a"><visual><geometry><capsule radius="1" length="2"/>'
        '</geometry></visual><visual><origin rpy="0.3 -0.4 1.2"/><geometry><!-- a note -->'
        '<sphere radius="0.5"/></geometry></visual></link></robot>'
    )
    (sphere,) = link_visuals(text)["a"]
    assert sphere.kind == "sphere" and sphere.size == (0.5,)
    np.testing.assert_allclose(sphere.origin[:3, :3], pinocchio.rpy.rpyToMatrix(0.3, -0.4, 1.2))


def _rotation(quat: np.ndarray) -> np.ndarray:
    x, y, z, w = np.moveaxis(quat, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def test_relative_xyzquat_equals_forward_kinematics_on_every_example_robot() -> None:
    rng, checked = np.random.default_rng(7), 0
    for path in _robot_files():
        try:
            kin = Kinematics.from_urdf(path.read_text(), path.name)
        except RobotModelError:  # two of the package's files are not valid URDF
            continue
        q = rng.uniform(-4.0, 4.0, (40, kin.nv))
        ours, ref = kin.relative_xyzquat(q), kin.relative(q)
        np.testing.assert_allclose(ours[..., :3], ref[..., :3, 3], atol=1e-12, err_msg=path.name)
        np.testing.assert_allclose(_rotation(ours[..., 3:]), ref[..., :3, :3], atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(ours[..., 3:], axis=-1), 1.0, atol=1e-12)
        checked += 1
    assert checked > 50


def test_relative_xyzquat_keeps_each_quaternion_on_one_side_over_many_turns() -> None:
    kin = Kinematics(load_robot(arm_urdf_text(TABLE2[0])))
    fine = np.stack([np.linspace(0.0, 20.0, 400), np.linspace(0.0, -13.0, 400)], axis=1)
    coarse = np.stack([np.arange(0.0, 40.0, 4.0), np.arange(0.0, -50.0, -5.0)], axis=1)
    for q in (fine, coarse):  # 4 and 5 rad a row: the half-angle form alone would flip
        xyzquat = kin.relative_xyzquat(q)
        dots = np.einsum("flk,flk->fl", xyzquat[1:, :, 3:], xyzquat[:-1, :, 3:])
        assert (dots >= 0.0).all()
        ref = kin.relative(q)[..., :3, :3]
        np.testing.assert_allclose(_rotation(xyzquat[..., 3:]), ref, atol=1e-12)
