"""Mesh-path safety: URDF mesh references resolve only inside the allowed roots."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from toolkit.errors import ToolkitError
from toolkit.viz.meshes import MeshPathError, allowed_roots, load_mesh_geometry, resolve_mesh_uri

STL = b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
STL += b"endloop\nendfacet\nendsolid t\n"


@pytest.fixture
def tree(tmp_path: Path) -> dict[str, Path]:
    """robot/urdf/arm.urdf + robot/urdf/meshes/a.stl, pkgs/my_pkg/meshes/b.stl, secret/."""
    urdf_dir = tmp_path / "robot" / "urdf"
    (urdf_dir / "meshes").mkdir(parents=True)
    (urdf_dir / "meshes" / "a.stl").write_bytes(STL)
    (urdf_dir / "arm.urdf").write_text("<robot name='r'/>")
    pkgs = tmp_path / "pkgs"
    (pkgs / "my_pkg" / "meshes").mkdir(parents=True)
    (pkgs / "my_pkg" / "meshes" / "b.stl").write_bytes(STL)
    (pkgs / "my_pkg" / "notes.txt").write_text("not a mesh")
    secret = tmp_path / "secret"
    secret.mkdir()
    (secret / "id_rsa.stl").write_bytes(b"PRIVATE KEY")
    return {"urdf_dir": urdf_dir, "pkgs": pkgs, "secret": secret, "tmp": tmp_path}


def test_relative_path_inside_urdf_folder(tree: dict[str, Path]) -> None:
    got = resolve_mesh_uri("meshes/a.stl", tree["urdf_dir"], [])
    assert got == (tree["urdf_dir"] / "meshes" / "a.stl").resolve()


def test_package_uri_under_a_package_root(tree: dict[str, Path]) -> None:
    got = resolve_mesh_uri("package://my_pkg/meshes/b.stl", None, [str(tree["pkgs"])])
    assert got == (tree["pkgs"] / "my_pkg" / "meshes" / "b.stl").resolve()


def test_package_uri_when_the_root_is_the_package(tree: dict[str, Path]) -> None:
    root = tree["pkgs"] / "my_pkg"
    assert (
        resolve_mesh_uri("package://my_pkg/meshes/b.stl", None, [str(root)])
        == (root / "meshes" / "b.stl").resolve()
    )


def test_file_uri_and_absolute_path_inside_a_root(tree: dict[str, Path]) -> None:
    target = (tree["urdf_dir"] / "meshes" / "a.stl").resolve()
    assert resolve_mesh_uri(target.as_uri(), tree["urdf_dir"], []) == target
    assert resolve_mesh_uri(str(target), tree["urdf_dir"], []) == target


def test_dotdot_escape_is_refused(tree: dict[str, Path]) -> None:
    uri = "../../secret/id_rsa.stl"
    assert (tree["urdf_dir"] / uri).resolve().is_file()  # the file exists, it is just outside
    with pytest.raises(MeshPathError) as info:
        resolve_mesh_uri(uri, tree["urdf_dir"], [str(tree["pkgs"])])
    err = info.value
    assert err.uri == uri
    assert tree["urdf_dir"].resolve() in err.roots and tree["pkgs"].resolve() in err.roots
    assert uri in str(err) and str(tree["urdf_dir"].resolve()) in str(err)
    assert "outside every allowed root" in str(err)


def test_package_dotdot_escape_is_refused(tree: dict[str, Path]) -> None:
    with pytest.raises(MeshPathError, match="outside"):
        resolve_mesh_uri("package://my_pkg/../../secret/id_rsa.stl", None, [str(tree["pkgs"])])
    with pytest.raises(MeshPathError):
        resolve_mesh_uri("package://../secret/id_rsa.stl", None, [str(tree["pkgs"])])


def test_absolute_path_outside_is_refused(tree: dict[str, Path]) -> None:
    outside = str(tree["secret"] / "id_rsa.stl")
    with pytest.raises(MeshPathError, match="outside every allowed root"):
        resolve_mesh_uri(outside, tree["urdf_dir"], [str(tree["pkgs"])])
    with pytest.raises(MeshPathError, match="outside every allowed root"):
        resolve_mesh_uri(Path(outside).as_uri(), tree["urdf_dir"], [])


def test_symlink_escape_is_refused(tree: dict[str, Path]) -> None:
    link = tree["urdf_dir"] / "meshes" / "sneaky.stl"
    os.symlink(tree["secret"] / "id_rsa.stl", link)
    with pytest.raises(MeshPathError, match="outside every allowed root"):
        resolve_mesh_uri("meshes/sneaky.stl", tree["urdf_dir"], [])
    folder_link = tree["pkgs"] / "my_pkg" / "linked"
    os.symlink(tree["secret"], folder_link)
    with pytest.raises(MeshPathError, match="outside"):
        resolve_mesh_uri("package://my_pkg/linked/id_rsa.stl", None, [str(tree["pkgs"])])


def test_symlinked_root_is_fine(tree: dict[str, Path]) -> None:
    alias = tree["tmp"] / "alias"
    os.symlink(tree["pkgs"], alias)
    got = resolve_mesh_uri("package://my_pkg/meshes/b.stl", None, [str(alias)])
    assert got == (tree["pkgs"] / "my_pkg" / "meshes" / "b.stl").resolve()


@pytest.mark.parametrize(
    ("uri", "message"),
    [
        ("https://example.com/a.stl", "scheme 'https' is not allowed"),
        ("", "empty"),
        ("meshes/a\x00.stl", "NUL"),
        ("meshes/missing.stl", "no such file"),
        ("package://my_pkg/notes.txt", "not a mesh file"),
        ("package://other_pkg/a.stl", "in none of the package roots"),
        ("package://my_pkg", "package://PKG/PATH"),
    ],
)
def test_other_refusals(tree: dict[str, Path], uri: str, message: str) -> None:
    with pytest.raises(MeshPathError, match=message):
        resolve_mesh_uri(uri, tree["urdf_dir"], [str(tree["pkgs"])])


def test_relative_path_without_urdf_folder_is_refused(tree: dict[str, Path]) -> None:
    with pytest.raises(MeshPathError, match="given as text"):
        resolve_mesh_uri("meshes/a.stl", None, [str(tree["pkgs"])])
    with pytest.raises(MeshPathError, match="no package root"):
        resolve_mesh_uri("package://my_pkg/meshes/b.stl", tree["urdf_dir"], [])


def test_filesystem_root_is_not_a_package_root(tree: dict[str, Path]) -> None:
    with pytest.raises(MeshPathError, match="filesystem root"):
        allowed_roots(None, [os.sep])


def test_error_class() -> None:
    assert issubclass(MeshPathError, ToolkitError) and issubclass(MeshPathError, ValueError)


def test_load_mesh_geometry_embeds_content(tmp_path: Path) -> None:
    stl = tmp_path / "a.stl"
    stl.write_bytes(STL)
    geom = load_mesh_geometry(stl)
    assert geom.mesh_format == "stl" and geom.contents.data == STL
    obj = tmp_path / "a.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert load_mesh_geometry(obj).contents.startswith("v 0 0 0")


def test_collada_images_are_stripped(tmp_path: Path) -> None:
    dae = tmp_path / "a.dae"
    dae.write_text(
        '<?xml version="1.0"?>'
        '<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">'
        '<library_images><image id="tex"><init_from>https://example.com/t.png</init_from>'
        "</image></library_images><library_geometries/></COLLADA>"
    )
    geom = load_mesh_geometry(dae)
    assert geom.mesh_format == "dae"
    assert "library_images" not in geom.contents and "example.com" not in geom.contents
    assert "library_geometries" in geom.contents


# ----------------------------------------------------------------------------- scenario roots


def _arm_with_mesh(uri: str) -> str:
    """The Table-2 follower_1 URDF with its pedestal drawn by the mesh ``uri``."""
    from toolkit.urdf_gen import TABLE2, arm_urdf_text

    text = arm_urdf_text(TABLE2[0]).split("?>", 1)[1]
    return text.replace('<box size="0.1 0.1 0.1"/>', f'<mesh filename="{uri}"/>', 1)


def _scenario(folder: Path, package_dirs: list[str], uri: str, common: bool = False) -> Path:
    """A one-follower scenario in ``folder`` whose arm shows the mesh ``uri``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "arm.urdf").write_text(_arm_with_mesh(uri))
    dirs = "[" + ", ".join(f"{d!r}" for d in package_dirs) + "]"
    text = (
        'name = "m"\n'
        + (f"package_dirs = {dirs}\n" if common else "")
        + '[sim]\nhorizon = 0.02\n[[followers]]\nname = "f1"\nurdf = "arm.urdf"\nq0 = [0.5, 0.3]\n'
        + ("" if common else f"package_dirs = {dirs}\n")
        + '[graph]\nedges = [["leader", "f1"]]\n'
        + "[leader.posture]\namplitude = 0.1\nomega = 0.5\n"
        + "[constraint]\nka = { offset = 0.2, amplitude = 0.5, rate = 0.5 }\n"
        + "kb = { offset = 0.2, amplitude = 0.5, rate = 0.5 }\n"
        + '[controller]\nlaws = ["algorithm1"]\n'
    )
    (folder / "s.toml").write_text(text)
    return folder / "s.toml"


CANARY = b"CANARY-mesh-of-a-stranger-0042"


@pytest.fixture
def victim(tmp_path: Path) -> Path:
    """A folder outside the scenario's holding a private mesh."""
    folder = tmp_path / "private"
    (folder / "pkg").mkdir(parents=True)
    (folder / "pkg" / "secret.stl").write_bytes(STL.replace(b"solid t", b"solid " + CANARY))
    return folder


@pytest.mark.parametrize("common", [False, True])
@pytest.mark.parametrize("how", ["absolute", "dotdot", "symlink"])
def test_a_scenario_may_not_name_package_roots_outside_its_folder(
    how, common, victim, tmp_path
) -> None:
    from toolkit.errors import ScenarioError
    from toolkit.scenario import load_scenario

    scen = tmp_path / "downloads" / "scen"
    scen.mkdir(parents=True)
    if how == "symlink":
        (scen / "pkgs").symlink_to(victim)
    name = {"absolute": str(victim), "dotdot": "../../private", "symlink": "pkgs"}[how]
    path = _scenario(scen, [name], "package://pkg/secret.stl", common=common)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert err.value.field == ("package_dirs" if common else "followers[0].package_dirs")
    assert "--package-dir" in str(err.value)
    load_scenario(path, trusted_dirs=[victim])  # named on the command line: allowed


def test_package_roots_inside_the_scenario_folder_are_allowed(tmp_path) -> None:
    from toolkit.scenario import load_scenario

    scen = tmp_path / "scen"
    (scen / "meshes" / "pkg").mkdir(parents=True)
    (scen / "meshes" / "pkg" / "a.stl").write_bytes(STL)
    sc = load_scenario(_scenario(scen, ["meshes"], "package://pkg/a.stl"))
    assert sc.followers[0].package_dirs == ("meshes",)


def test_elteam_run_does_not_embed_a_strangers_mesh(victim, tmp_path, capsys) -> None:
    from toolkit.cli import main

    path = _scenario(tmp_path / "scen", [str(victim)], "package://pkg/secret.stl")
    out = tmp_path / "out"
    rc = main(["run", str(path), "--out", str(out), "--no-figures", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "package_dirs" in err and "Traceback" not in err
    assert not out.exists()
    # named on the command line, the root is trusted and the mesh shown
    rc = main(
        [
            "run",
            str(path),
            "--out",
            str(out),
            "--no-figures",
            "--quiet",
            "--package-dir",
            str(victim),
        ]
    )
    assert rc == 0
    assert (out / "m_algorithm1" / "replay.html").is_file()


def test_a_refused_mesh_stops_the_run_before_it_simulates(tmp_path, monkeypatch) -> None:
    import toolkit.run
    from toolkit.scenario import load_scenario

    scen = tmp_path / "scen"
    (scen / "meshes" / "pkg").mkdir(parents=True)
    path = _scenario(scen, ["meshes"], "package://pkg/missing.stl")

    def never(*_a, **_k):
        raise AssertionError("simulated before the meshes were checked")

    monkeypatch.setattr(toolkit.run, "simulate", never)
    out = tmp_path / "out"
    with pytest.raises(MeshPathError, match=r"missing\.stl"):
        toolkit.run.run_scenario(load_scenario(path), toolkit.run.RunOptions(out, figures=False))
    assert not out.exists()


def test_replay_roots_keep_a_package_root_equal_to_the_urdf_folder(tmp_path: Path) -> None:
    """The pre-run check and the replay share this rule, so they cannot disagree."""
    from toolkit.viz.meshes import check_meshes, replay_roots

    pkg = tmp_path / "arm"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "meshes" / "a.stl").write_bytes(b"solid a\nendsolid a\n")
    folder, packages = replay_roots(str(pkg), [str(pkg)], ["/extra"])
    assert folder == str(pkg) and packages == [str(pkg), "/extra"]
    text = '<robot name="r"><link name="l"><visual><geometry><mesh filename="package://arm/meshes/a.stl"/></geometry></visual></link></robot>'
    assert check_meshes(text, folder, packages[:1]) == [(pkg / "meshes" / "a.stl").resolve()]
    # untrusted folders are dropped, the user's extra roots kept
    assert replay_roots(str(pkg), [str(pkg)], ["/extra"], keep=lambda p: False) == (
        None,
        ["/extra"],
    )
