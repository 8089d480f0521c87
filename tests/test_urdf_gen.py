"""Tests of toolkit.urdf_gen: parameters, URDF structure, convention, drift."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pinocchio
import pytest
import yourdfpy

from toolkit.errors import ScenarioError, ToolkitError
from toolkit.plant import load_robot
from toolkit.urdf_gen import (
    TABLE2,
    ArmParameters,
    arm_urdf,
    arm_urdf_text,
    follower_filename,
    write_followers,
)

URDF_DIR = Path(__file__).resolve().parents[1] / "urdf"

# Table 2 of the paper: m1, m2 [kg], l1, l2 [m], J1, J2 [kg m^2].
PAPER_TABLE2 = (
    (1.01, 1.12, 1.0, 0.96, 0.23, 0.41),
    (0.96, 1.14, 0.95, 1.0, 0.21, 0.40),
    (1.0, 1.03, 0.98, 0.95, 0.19, 0.42),
    (1.04, 1.09, 1.0, 1.0, 0.21, 0.41),
)


def test_table2_matches_paper() -> None:
    assert len(TABLE2) == 4
    for k, (p, row) in enumerate(zip(TABLE2, PAPER_TABLE2, strict=True), start=1):
        m1, m2, l1, l2, J1, J2 = row
        assert p.name == f"follower_{k}"
        assert p.masses == (m1, m2)
        assert p.lengths == (l1, l2)
        assert p.inertias == (J1, J2)
        assert p.com_distances == (l1 / 2, l2 / 2)
        assert p.lower == (-math.pi, -math.pi) and p.upper == (math.pi, math.pi)
        assert p.effort_limit == (50.0, 50.0)
    assert len({p.color for p in TABLE2}) == 4


def test_table2_limits_cover_paper_scenario() -> None:
    # q1 of follower 4 starts at 4 pi / 5; the leader's q1 reaches ~2.1 rad, q2 within ±2.1.
    for p in TABLE2:
        assert p.lower[0] < -2.1 and p.upper[0] > 4 * math.pi / 5
        assert p.lower[1] < -2.1 and p.upper[1] > 2.1


def test_scalars_are_broadcast() -> None:
    p = ArmParameters(
        masses=(1, 2, 3),
        lengths=(1, 1, 0.5),
        inertias=(0.1, 0.1, 0.1),
        velocity_limit=3,
        effort_limit=(1, 2, 3),
        lower=-1.0,
        upper=2.0,
        name="user_arm",
    )
    assert p.n_links == 3
    assert p.velocity_limit == (3.0, 3.0, 3.0)
    assert p.effort_limit == (1.0, 2.0, 3.0)
    assert p.lower == (-1.0,) * 3 and p.upper == (2.0,) * 3
    assert p.com_distances == (0.5, 0.5, 0.25)
    assert all(isinstance(m, float) for m in p.masses)


@pytest.mark.parametrize(
    ("kwargs", "field", "value"),
    [
        ({"masses": (1.0, -1.0)}, "masses[1]", -1.0),
        ({"masses": (1.0, float("nan"))}, "masses[1]", None),
        ({"lengths": (0.0, 1.0)}, "lengths[0]", 0.0),
        ({"inertias": (0.2, 0.0)}, "inertias[1]", 0.0),
        ({"lengths": (1.0,)}, "lengths", (1.0,)),
        ({"lower": (-1.0, 2.0), "upper": (1.0, 1.0)}, "lower[1]", (2.0, 1.0)),
        ({"effort_limit": 0.0}, "effort_limit[0]", 0.0),
        ({"velocity_limit": -1.0}, "velocity_limit[0]", -1.0),
        ({"color": (1.0, 0.0, 0.0)}, "color", (1.0, 0.0, 0.0)),
        ({"color": (2.0, 0.0, 0.0, 1.0)}, "color", (2.0, 0.0, 0.0, 1.0)),
        ({"name": "has space"}, "name", "has space"),
        ({"name": "a/b"}, "name", "a/b"),
        ({"link_width": 0.0}, "link_width", 0.0),
        ({"inertias": (1e-6, 0.4), "link_width": 0.1}, "inertias[0]", 1e-6),
        ({"masses": ()}, "masses", ()),
    ],
)
def test_invalid_parameters(kwargs: dict, field: str, value: object) -> None:
    base = {"masses": (1.0, 1.0), "lengths": (1.0, 1.0), "inertias": (0.2, 0.2)}
    base.update(kwargs)
    with pytest.raises(ScenarioError) as info:
        ArmParameters(**base)
    err = info.value
    assert isinstance(err, ToolkitError) and isinstance(err, ValueError)
    assert err.field.endswith(field)
    if value is not None:
        assert err.value == value


def test_parameters_are_frozen() -> None:
    with pytest.raises(AttributeError):
        TABLE2[0].masses = (1.0, 1.0)  # type: ignore[misc]


def test_arm_urdf_object_model() -> None:
    urdf = arm_urdf(TABLE2[0])
    assert isinstance(urdf, yourdfpy.URDF)
    robot = urdf.robot
    assert robot.name == "follower_1"
    assert [link.name for link in robot.links] == ["base_link", "link_1", "link_2", "tip"]
    joints = {j.name: j for j in robot.joints}
    assert [j.type for j in robot.joints] == ["revolute", "revolute", "fixed"]
    np.testing.assert_array_equal(joints["joint_1"].axis, [0.0, -1.0, 0.0])
    np.testing.assert_array_equal(joints["joint_2"].origin[:3, 3], [1.0, 0.0, 0.0])
    link2 = robot.links[2]
    assert link2.inertial.mass == 1.12
    np.testing.assert_array_equal(link2.inertial.origin[:3, 3], [0.48, 0.0, 0.0])
    assert link2.inertial.inertia[1, 1] == 0.41
    # a box per link, a sphere at each joint, follower colour on the link body
    assert link2.visuals[0].geometry.box is not None
    assert link2.visuals[1].geometry.sphere is not None
    np.testing.assert_array_equal(link2.visuals[0].material.color.rgba, TABLE2[0].color)


def test_text_is_deterministic_and_parses_back() -> None:
    text = arm_urdf_text(TABLE2[2])
    assert text == arm_urdf_text(TABLE2[2])
    assert text.startswith("<?xml") and text.endswith("\n")
    assert "elteam urdf" in text
    back = yourdfpy.URDF.load(
        io.BytesIO(text.encode("utf-8")), build_scene_graph=False, load_meshes=False
    )
    assert back.robot.name == "follower_3"
    assert [j.limit.effort for j in back.robot.joints if j.type == "revolute"] == [50.0, 50.0]
    assert back.robot.links[1].inertial.mass == 1.0


def test_zero_configuration_is_horizontal_and_positive_raises() -> None:
    p = TABLE2[0]
    robot = load_robot(arm_urdf_text(p))
    model = robot.model
    data = model.createData()
    tip = model.getFrameId("tip")
    l1, l2 = p.lengths

    def tip_position(q: list[float]) -> np.ndarray:
        pinocchio.framesForwardKinematics(model, data, np.array(q))
        return data.oMf[tip].translation.copy()

    np.testing.assert_allclose(tip_position([0.0, 0.0]), [l1 + l2, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(tip_position([math.pi / 2, 0.0]), [0.0, 0.0, l1 + l2], atol=1e-12)
    np.testing.assert_allclose(tip_position([0.0, math.pi / 2]), [l1, 0.0, l2], atol=1e-12)


def test_generic_three_link_arm() -> None:
    p = ArmParameters(
        masses=(1.0, 0.8, 0.5),
        lengths=(0.6, 0.5, 0.4),
        inertias=(0.05, 0.03, 0.01),
        name="user_arm",
    )
    robot = load_robot(arm_urdf_text(p))
    assert robot.nv == 3
    assert robot.joint_names == ("joint_1", "joint_2", "joint_3")
    np.testing.assert_allclose(sum(i.mass for i in robot.model.inertias), 2.3)


def test_write_followers(tmp_path: Path) -> None:
    paths = write_followers(tmp_path / "out")
    assert [p.name for p in paths] == [follower_filename(k) for k in range(1, 5)]
    for p, params in zip(paths, TABLE2, strict=True):
        assert p.read_text(encoding="utf-8") == arm_urdf_text(params)


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_committed_urdf_has_not_drifted(k: int) -> None:
    path = URDF_DIR / follower_filename(k)
    assert path.is_file(), f"{path.name} is missing: run `elteam urdf` to regenerate"
    expected = arm_urdf_text(TABLE2[k - 1]).encode("utf-8")
    assert path.read_bytes() == expected, (
        f"urdf/{path.name} differs from toolkit.urdf_gen output: run `elteam urdf` to regenerate"
    )


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_the_builtin_robots_shipped_text_is_the_generators(k: int) -> None:
    from toolkit.plant.robot import builtin_urdf_text

    name = follower_filename(k).removesuffix(".urdf")
    assert builtin_urdf_text(name) == arm_urdf_text(TABLE2[k - 1]), (
        f"toolkit/plant/builtin/{name}.urdf differs from toolkit.urdf_gen output: run "
        "`elteam urdf --out toolkit/plant/builtin` to regenerate"
    )


def test_a_run_of_a_builtin_team_loads_no_urdf_writer() -> None:
    import subprocess
    import sys

    probe = (
        "import sys; from toolkit.scenario import load_scenario; "
        "from toolkit.sim.assemble import assemble_team; assemble_team(load_scenario()); "
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'yourdfpy', 'trimesh'}))"
    )
    out = subprocess.run([sys.executable, "-P", "-c", probe], capture_output=True, text=True,
                         timeout=120, check=True)  # fmt: skip
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_generated_text_has_no_machine_paths() -> None:
    for p in TABLE2:
        text = arm_urdf_text(p)
        assert "/home" not in text and "/work" not in text and "file://" not in text
