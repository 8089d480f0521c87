"""The MJCF writer (plant side): what it writes, read back and held against Pinocchio.

The text is parsed with the toolkit's hardened parser (:mod:`toolkit.xmlsafe`), so
these tests need no MuJoCo; the last one compiles the model with MuJoCo, when the
``bench`` extra is installed, and compares its accelerations with ``aba``.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from toolkit import xmlsafe
from toolkit.errors import RobotModelError
from toolkit.plant.mjcf import (
    _quat_wxyz,
    mjcf_from_arm_parameters,
    mjcf_from_pinocchio,
    team_mjcf,
)
from toolkit.plant.sources import resolve_robot
from toolkit.plant.team import TeamPlant, line_placements
from toolkit.urdf_gen import TABLE2

H = 1e-3


def floats(text: str) -> np.ndarray:
    return np.array([float(x) for x in text.split()])


def joint_bodies(root) -> list:
    """Every body that carries a joint, in document order (= the team's joint order)."""
    return [b for b in root.iter("body") if b.find("joint") is not None]


@pytest.fixture(scope="module")
def ur5_pair() -> TeamPlant:
    return TeamPlant([resolve_robot("ur5", name="a"), resolve_robot("ur5", name="b")])


@pytest.fixture(scope="module")
def planar_team() -> TeamPlant:
    return TeamPlant([resolve_robot(f"follower_{k + 1}") for k in range(4)])


def test_quaternion_is_the_rotation():
    rng = np.random.default_rng(1)
    mats = [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0])]
    mats += [pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3)) for _ in range(50)]
    for R in mats:
        w, x, y, z = _quat_wxyz(R)
        back = pin.Quaternion(w, x, y, z).toRotationMatrix()
        assert abs(np.linalg.norm([w, x, y, z]) - 1.0) < 1e-12
        assert np.allclose(back, R, atol=1e-12)


def test_header_options_and_motors(ur5_pair):
    root = xmlsafe.parse(mjcf_from_pinocchio(ur5_pair.model, H))
    option = root.find("option")
    assert float(option.get("timestep")) == H
    assert option.get("integrator") == "RK4"
    assert floats(option.get("gravity")) == pytest.approx([0.0, 0.0, -ur5_pair.gravity])
    assert option.find("flag").get("contact") == "disable"
    assert root.find("compiler").get("inertiafromgeom") == "false"
    motors = root.find("actuator").findall("motor")
    assert [m.get("joint") for m in motors] == [f"j{c}" for c in range(ur5_pair.nv)]
    assert root.find(".//geom") is None  # no geoms, so no contacts


def test_pinocchio_writer_matches_the_model(ur5_pair):
    model = ur5_pair.model
    root = xmlsafe.parse(mjcf_from_pinocchio(model, H))
    bodies = joint_bodies(root)
    assert len(bodies) == model.njoints - 1 == model.nv == 12
    for j, body in enumerate(bodies, start=1):
        joint, inertial = body.find("joint"), body.find("inertial")
        c = model.joints[j].idx_v
        assert joint.get("name") == f"j{c}"
        Y = model.inertias[j]
        assert float(inertial.get("mass")) == pytest.approx(Y.mass, rel=1e-15)
        assert floats(inertial.get("pos")) == pytest.approx(np.asarray(Y.lever), abs=1e-15)
        xx, yy, zz, xy, xz, yz = floats(inertial.get("fullinertia"))
        inertia = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        assert np.allclose(inertia, Y.inertia, atol=1e-15)
        M = model.jointPlacements[j]
        assert floats(body.get("pos")) == pytest.approx(np.asarray(M.translation), abs=1e-15)
    # the tree: each arm's six bodies are nested, the two arms are siblings
    worldbody = root.find("worldbody")
    assert len(worldbody.findall("body")) == 2
    total = sum(float(b.find("inertial").get("mass")) for b in bodies)
    assert total == pytest.approx(sum(Y.mass for Y in model.inertias[1:]))


def test_arm_parameter_writer_matches_table2(planar_team):
    placements = line_placements(4)
    root = xmlsafe.parse(mjcf_from_arm_parameters(TABLE2, placements, H, 9.8))
    bases = root.find("worldbody").findall("body")
    assert len(bases) == 4
    for arm, base, T in zip(TABLE2, bases, placements, strict=True):
        assert floats(base.get("pos")) == pytest.approx(T[:3, 3])
        links = joint_bodies(base)
        assert len(links) == arm.n_links
        for i, link in enumerate(links):
            inertial = link.find("inertial")
            m, w = arm.masses[i], arm.link_width
            assert float(inertial.get("mass")) == m
            assert floats(inertial.get("diaginertia")) == pytest.approx(
                [m * w * w / 6.0, arm.inertias[i], arm.inertias[i]]
            )
            assert floats(inertial.get("pos")) == pytest.approx([arm.com_distances[i], 0, 0])
            assert floats(link.find("joint").get("axis")) == pytest.approx([0, -1, 0])
    # the same masses as the Pinocchio model of the same arms
    masses = [float(b.find("inertial").get("mass")) for b in joint_bodies(root)]
    assert masses == pytest.approx([Y.mass for Y in planar_team.model.inertias[1:]])


def test_team_mjcf_says_what_it_wrote_from(planar_team):
    xml, how = team_mjcf(planar_team, H, TABLE2)
    assert how == "ArmParameters"
    assert xml == mjcf_from_arm_parameters(
        TABLE2, planar_team.base_placements, H, planar_team.gravity
    )
    xml, how = team_mjcf(planar_team, H)
    assert how == "pinocchio inertias"
    assert xml == mjcf_from_pinocchio(planar_team.model, H)


def test_unsupported_joints_and_models_are_refused():
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(RobotModelError, match=r"joint ball: type JointModelSpherical"):
        mjcf_from_pinocchio(model, H)
    with pytest.raises(RobotModelError, match=r"needs a pinocchio\.Model"):
        mjcf_from_pinocchio("not a model", H)


def test_importing_the_plant_loads_no_mujoco():
    probe = "import sys, toolkit.plant, toolkit.plant.mjcf; print('mujoco' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.strip().splitlines()[-1] == "False"


@pytest.mark.parametrize("team", ["ur5_pair", "planar_team"])
def test_mujoco_compiles_it_to_pinocchio_dynamics(team, request):
    """Planar arms too: their joints are Pinocchio's unaligned revolute joints."""
    mujoco = pytest.importorskip("mujoco")
    plant = request.getfixturevalue(team)
    m = mujoco.MjModel.from_xml_string(mjcf_from_pinocchio(plant.model, H))
    d = mujoco.MjData(m)
    aba, model, data, _ = plant.forward_dynamics_call()
    rng = np.random.default_rng(0)
    nv = plant.nv
    assert m.nv == nv and m.nbody == 1 + nv
    assert m.body_mass[1:] == pytest.approx([Y.mass for Y in plant.model.inertias[1:]])
    for _ in range(10):
        q, qd, tau = (
            rng.uniform(-np.pi, np.pi, nv),
            rng.uniform(-2, 2, nv),
            rng.uniform(-20, 20, nv),
        )
        d.qpos[:], d.qvel[:], d.ctrl[:] = q, qd, tau
        mujoco.mj_forward(m, d)
        ref = np.array(aba(model, data, q, qd, tau))
        assert np.max(np.abs(d.qacc - ref) / np.maximum(1.0, np.abs(ref))) < 1e-8
