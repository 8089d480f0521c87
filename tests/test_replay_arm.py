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


def test_a_mesh_over_its_cap_is_left_out_with_one_warning(tmp_path: Path, capsys) -> None:
    """A sparse 1 GiB mesh (no disk used) costs its visual, not the replay."""
    from toolkit.viz.meshes import MAX_MESH_BYTES

    robot_dir = tmp_path / "robot"
    robot_dir.mkdir()
    with open(robot_dir / "huge.stl", "wb") as fh:
        fh.truncate(2**30)
    robots = [{"name": "m", "source": "x", "urdf_dir": str(robot_dir), "package_dirs": []}]
    rec = team_record(horizon=0.2, urdfs=[mesh_urdf("huge.stl")] * 2, robots=robots * 2)
    out = write_replay_html(rec, tmp_path / "r.html", trust_record_paths=True)
    assert out.stat().st_size < 8 * 2**20
    err = capsys.readouterr().err
    assert err.count("warning: mesh") == 1  # one file, two arms: one warning
    assert str(robot_dir / "huge.stl") in err and "1 GiB" in err and "64 MiB" in err
    _, _, scene = static_scene(rec, trust_record_paths=True)
    kinds = [
        type(v.geometry).__name__ for m in scene.models for vs in m.visuals.values() for v in vs
    ]
    assert kinds and "MeshGeometry" not in kinds  # the other visuals are drawn
    assert MAX_MESH_BYTES == 64 * 2**20


def test_the_meshes_of_a_replay_share_one_total_cap(tmp_path: Path) -> None:
    from toolkit.viz.meshes import MeshBudget

    said: list[str] = []
    budget = MeshBudget(per_file=100, total=150, say=said.append)
    files = []
    for name, size in (("a.stl", 80), ("b.stl", 80), ("c.stl", 60)):
        files.append(tmp_path / name)
        files[-1].write_bytes(b"x" * size)
    assert [budget.admit(p) for p in files] == [True, False, True]
    assert budget.admit(files[0]) and not budget.admit(files[1])  # counted, warned once
    assert budget.used == 140 and len(said) == 1 and "b.stl (80 B)" in said[0]


def test_the_mesh_caps_follow_an_explicit_memory_budget(monkeypatch) -> None:
    from toolkit.viz.meshes import MAX_MESH_BYTES, MAX_MESH_TOTAL, mesh_caps

    monkeypatch.delenv("ELTEAM_MEMORY_BUDGET", raising=False)
    assert mesh_caps() == (MAX_MESH_BYTES, MAX_MESH_TOTAL)
    monkeypatch.setenv("ELTEAM_MEMORY_BUDGET", "8GiB")
    assert mesh_caps() == (256 * 2**20, 2 * 2**30)


def test_a_package_root_equal_to_the_urdf_folder_replays(tmp_path: Path) -> None:
    """The pre-run check accepted it; the replay used to drop it after the first law."""
    pkg = tmp_path / "arm"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "meshes" / "j.stl").write_bytes(STL)
    robots = [{"name": "m", "source": "x", "urdf_dir": str(pkg), "package_dirs": [str(pkg)]}]
    rec = team_record(horizon=0.2, urdfs=[mesh_urdf("package://arm/meshes/j.stl")], robots=robots)
    assert write_replay_html(rec, tmp_path / "r.html", trust_record_paths=True).is_file()


def test_your_own_record_replays_its_relative_meshes(tmp_path: Path) -> None:
    """The recorded URDF file is there with the recorded text: its folder is used."""
    robot_dir = tmp_path / "robot"
    robot_dir.mkdir()
    (robot_dir / "j.stl").write_bytes(STL)
    text = mesh_urdf("j.stl")
    urdf = robot_dir / "arm.urdf"
    urdf.write_text(text, encoding="utf-8")
    robots = [{"name": "m", "source": str(urdf), "urdf_dir": str(robot_dir), "package_dirs": []}]
    rec = team_record(horizon=0.2, urdfs=[text], robots=robots)
    assert write_replay_html(rec, tmp_path / "own.html").is_file()
    # the file changed since: the folder is not read, and the message names the mend
    urdf.write_text(text + "\n", encoding="utf-8")
    with pytest.raises(MeshPathError, match="--trust-record-paths") as info:
        write_replay_html(rec, tmp_path / "changed.html")
    assert "given as text" not in str(info.value)
