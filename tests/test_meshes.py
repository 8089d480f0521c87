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
