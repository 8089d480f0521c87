"""One URDF for display (toolkit.viz.replay.arm): link placements, which mesh folders are used."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from replay_fixtures import (
    COLOURS,
    STL,
    mesh_urdf,
    static_scene,
    team_record,
    two_link_urdf,
)

from toolkit.viz.meshes import MeshPathError
from toolkit.viz.replay import (
    write_replay_html,
)


def test_link_poses_match_pinocchio() -> None:
    import pinocchio

    text = two_link_urdf("arm", COLOURS[0], cylinder=True)
    rec = team_record(horizon=0.1, urdfs=[text])
    _, _, scene = static_scene(rec)
    model = scene.models[0]
    rng = np.random.default_rng(0)
    q = rng.uniform(-3.0, 3.0, size=(6, 2))
    poses = model.link_poses(q)
    pm = pinocchio.buildModelFromXML(text)
    data = pm.createData()
    for k in range(q.shape[0]):
        pinocchio.framesForwardKinematics(pm, data, q[k])
        for link, T in poses.items():
            expected = data.oMf[pm.getFrameId(link)].homogeneous
            np.testing.assert_allclose(T[k], expected, atol=1e-12)


def test_mesh_outside_the_roots_is_refused(tmp_path: Path) -> None:
    secret = tmp_path / "home" / "private.stl"
    secret.parent.mkdir()
    secret.write_bytes(STL)
    robot_dir = tmp_path / "robot"
    robot_dir.mkdir()
    robots = [{"name": "m", "source": "x", "urdf_dir": str(robot_dir), "package_dirs": []}]
    for uri in (str(secret), "../home/private.stl"):
        rec = team_record(horizon=0.2, urdfs=[mesh_urdf(uri)], robots=robots)
        with pytest.raises(MeshPathError, match="outside every allowed root"):
            write_replay_html(rec, tmp_path / "leak.html", trust_record_paths=True)
        assert not (tmp_path / "leak.html").exists()


def test_folders_named_by_a_strangers_record_are_not_used(tmp_path: Path) -> None:
    # a results file names a folder of the replaying user's; its mesh must not be embedded
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "secret.stl").write_bytes(STL)
    for robots in (
        [{"name": "m", "source": "x", "urdf_dir": str(victim), "package_dirs": []}],
        [{"name": "m", "source": "x", "urdf_dir": None, "package_dirs": [str(victim)]}],
    ):
        uri = "secret.stl" if robots[0]["urdf_dir"] else "package://victim/secret.stl"
        rec = team_record(horizon=0.2, urdfs=[mesh_urdf(uri)], robots=robots)
        with pytest.raises(MeshPathError):
            write_replay_html(rec, tmp_path / "leak.html")
        assert not (tmp_path / "leak.html").exists()
        # the owner of the record may opt in
        out = write_replay_html(rec, tmp_path / "own.html", trust_record_paths=True)
        assert out.stat().st_size > 0
