"""Safe resolution of URDF mesh references, and loading them as meshcat geometry.

A URDF names its mesh files by URI (``package://pkg/meshes/a.dae``,
``file:///abs/a.stl``, ``meshes/a.obj``). A replay embeds those files in an HTML
page that may be shared, so a URI must never reach a file the user did not mean
to publish. :func:`resolve_mesh_uri` therefore resolves a reference only inside
the *allowed roots*: the URDF's own folder and the package roots the user named.

* ``package://pkg/rel`` is looked up as ``ROOT/pkg/rel`` for every package root,
  or as ``ROOT/rel`` when the root itself is named ``pkg``.
* ``file://`` URIs and plain paths are taken as they are (relative ones from the
  URDF's folder).
* Symbolic links are resolved (:meth:`pathlib.Path.resolve`) *before* the
  containment check, so neither ``..`` nor a symlink can lead outside the roots.
* Any other scheme (``http://`` …), an empty reference, a NUL byte, a file
  outside every root, a missing file, or a file that is not a known mesh format
  (``.dae``, ``.stl``, ``.obj``, ``.ply``) is refused with :class:`MeshPathError`,
  whose message names the URI and the allowed roots.

:func:`load_mesh_geometry` reads a resolved file as meshcat geometry with its
content embedded (no file reference survives into the page). COLLADA image
libraries are stripped, so a page never fetches a texture from anywhere.

What a replay reads is capped (:class:`MeshBudget`): a mesh file may take
:data:`MAX_MESH_BYTES`, all of a replay's together :data:`MAX_MESH_TOTAL`, checked
with ``os.stat`` before anything is read. A file over a cap costs only its visual,
with one warning naming the file, its size and the cap; the replay draws the rest.
The caps grow with the memory budget when ``ELTEAM_MEMORY_BUDGET`` is set
(:func:`mesh_caps`).
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from urllib.parse import unquote, urlsplit

from toolkit.errors import ToolkitError
from toolkit.files import InputFileError, check_regular_file, read_regular_file
from toolkit.limits import ENV_BUDGET, format_bytes, memory_budget

__all__ = [
    "MAX_MESH_BYTES",
    "MAX_MESH_TOTAL",
    "MESH_SUFFIXES",
    "MeshBudget",
    "MeshPathError",
    "allowed_roots",
    "check_meshes",
    "import_meshcat",
    "load_mesh_geometry",
    "mesh_caps",
    "mesh_references",
    "replay_roots",
    "resolve_mesh_uri",
]

MESH_SUFFIXES: frozenset[str] = frozenset({".dae", ".stl", ".obj", ".ply"})
"""File suffixes (lower case) accepted as mesh files."""

MAX_MESH_BYTES = 64 * 2**20
"""Largest mesh file a replay reads [bytes]. A UR5's meshes take a few MiB in all;
a page holds each mesh about four times over (bytes, geometry, base64, HTML)."""

MAX_MESH_TOTAL = 512 * 2**20
"""Most bytes of mesh files one replay reads, all followers together (each distinct
file counted once)."""

MESH_BUDGET_SHARE = 4
"""With ``ELTEAM_MEMORY_BUDGET`` set, the replay's meshes may take this share of it
(1/4: 512 MiB of a 2 GiB budget), one mesh file an eighth of that."""


def mesh_caps() -> tuple[int, int]:
    """``(per file, per replay)`` [bytes]: :data:`MAX_MESH_BYTES` and :data:`MAX_MESH_TOTAL`,
    or, when ``ELTEAM_MEMORY_BUDGET`` is set, a quarter of the budget for the replay
    and an eighth of that for one file (the same caps at a 2 GiB budget)."""
    if os.environ.get(ENV_BUDGET):
        total = memory_budget() // MESH_BUDGET_SHARE
        return total // 8, total
    return MAX_MESH_BYTES, MAX_MESH_TOTAL


class MeshBudget:
    """What one replay may read of mesh files: per file and in total.

    Args:
        per_file, total: The caps [bytes] (default :func:`mesh_caps`).
        say: Where the warnings go (default: a line on stderr).

    Attributes:
        used: Bytes of the files admitted so far.
        skipped: The files refused, each warned about once.
    """

    def __init__(self, per_file: int | None = None, total: int | None = None, say=None) -> None:
        caps = mesh_caps()
        self.per_file = caps[0] if per_file is None else per_file
        self.total = caps[1] if total is None else total
        self.say = say or (lambda line: print(line, file=sys.stderr, flush=True))
        self.used = 0
        self.skipped: list[Path] = []
        self._admitted: set[Path] = set()

    def admit(self, path: Path) -> bool:
        """True if ``path`` may be read (its size is then counted); else False, after one
        warning naming the file, its size and the cap it passes."""
        if path in self._admitted:
            return True
        if path in self.skipped:
            return False
        size = os.stat(path).st_size
        if size > self.per_file:
            why = f"larger than the {format_bytes(self.per_file)} a mesh file may take"
        elif self.used + size > self.total:
            why = (
                f"the replay's meshes would pass the {format_bytes(self.total)} they may take "
                f"together ({format_bytes(self.used)} read)"
            )
        else:
            self.used += size
            self._admitted.add(path)
            return True
        self.skipped.append(path)
        self.say(
            f"elteam: warning: mesh {path} ({format_bytes(size)}) not drawn: {why}; "
            f"raise {ENV_BUDGET} to draw it"
        )
        return False


class MeshPathError(ToolkitError, ValueError):
    """A URDF mesh reference is refused or cannot be found inside the allowed roots.

    Attributes:
        uri: The mesh reference as written in the URDF.
        roots: The allowed roots (resolved absolute paths) it was checked against.
    """

    def __init__(self, uri: str, roots: Sequence[Path], reason: str) -> None:
        self.uri = uri
        self.roots = tuple(roots)
        self.reason = reason
        shown = ", ".join(str(r) for r in self.roots) or "(none)"
        super().__init__(
            f"mesh {uri!r} refused: {reason}. Allowed roots: {shown}. Meshes are read only "
            "inside the URDF's folder and the package roots you name (e.g. --package-dir)"
        )


def allowed_roots(
    urdf_dir: str | os.PathLike[str] | None, package_dirs: Sequence[str]
) -> list[Path]:
    """The resolved folders inside which mesh files may be read.

    Args:
        urdf_dir: Folder of the URDF file, or ``None`` for a URDF given as text.
        package_dirs: Package roots named by the user.

    Returns:
        Absolute, symlink-free paths without duplicates, ``urdf_dir`` first.

    Raises:
        MeshPathError: A root is the filesystem root (it would allow every file).
    """
    roots: list[Path] = []
    for raw in ([urdf_dir] if urdf_dir is not None else []) + list(package_dirs):
        if raw is None or str(raw) == "":
            continue
        root = Path(raw).expanduser().resolve()
        if root == Path(root.anchor):
            raise MeshPathError(
                str(raw),
                roots,
                f"the root {str(raw)!r} is the filesystem root, which would "
                "allow reading any file; name the package folder itself",
            )
        if root not in roots:
            roots.append(root)
    return roots


def replay_roots(
    urdf_dir: str | None,
    named_packages: Sequence[str],
    extra_packages: Sequence[str] = (),
    keep: Callable[[str], bool] | None = None,
) -> tuple[str | None, list[str]]:
    """The URDF folder and package roots a replay reads meshes from: ONE rule, used
    by the check before a run and by the replay itself.

    Args:
        urdf_dir: The robot's URDF folder (``None``: given as text).
        named_packages: The package roots the robot (or its record entry) names.
        extra_packages: Package roots the user named (``--package-dir``), always kept.
        keep: Which named folders to use (default: all); the replay of a record
            keeps only trusted ones.

    Returns:
        ``(urdf_dir or None, package roots)``: a package root equal to the URDF
        folder stays a package root (``package://`` URIs only look in package roots).
    """

    def kept(p: str | None) -> bool:
        return bool(p) and (keep is None or keep(str(p)))

    folder = str(urdf_dir) if kept(urdf_dir) else None
    packages = [str(p) for p in named_packages if kept(p)] + [str(p) for p in extra_packages]
    return folder, list(dict.fromkeys(packages))


def _inside(path: Path, roots: Sequence[Path]) -> bool:
    return any(path == root or path.is_relative_to(root) for root in roots)


def resolve_mesh_uri(
    uri: str, urdf_dir: str | os.PathLike[str] | None, package_dirs: Sequence[str] = ()
) -> Path:
    """Resolve a URDF mesh reference to a file inside the allowed roots.

    Args:
        uri: ``package://pkg/rel``, ``file://...``, or a relative or absolute path.
        urdf_dir: Folder of the URDF (base of relative paths); ``None`` when the
            URDF came as text, in which case only package roots are allowed.
        package_dirs: Package roots named by the user.

    Returns:
        The resolved absolute path of an existing mesh file inside a root.

    Raises:
        MeshPathError: The reference uses another scheme, escapes the roots (by
            ``..``, an absolute path or a symlink), does not exist, or is not a
            mesh file. The message names ``uri`` and the allowed roots.
    """
    roots = allowed_roots(urdf_dir, package_dirs)
    if not isinstance(uri, str) or not uri.strip():
        raise MeshPathError(str(uri), roots, "the mesh filename is empty")
    if "\x00" in uri:
        raise MeshPathError(uri, roots, "the mesh filename contains a NUL byte")
    if uri.startswith("package://"):
        candidates = _package_candidates(uri, roots, package_dirs)
    else:
        candidates = [_path_candidate(uri, roots, urdf_dir)]
    return _first_inside(uri, roots, candidates)


def _package_candidates(uri: str, roots: list[Path], package_dirs: Sequence[str]) -> list[Path]:
    """Where ``package://PKG/REL`` may be: ``ROOT/PKG/REL``, or ``ROOT/REL`` for a root PKG."""
    pkg, _, rel = uri[len("package://") :].partition("/")
    if not pkg or not rel:
        raise MeshPathError(uri, roots, "a package URI needs the form package://PKG/PATH")
    package_roots = allowed_roots(None, package_dirs)
    if not package_roots:
        raise MeshPathError(
            uri, roots, f"no package root is named, so package {pkg!r} cannot be found"
        )
    candidates = []
    for root in package_roots:
        if (root / pkg).is_dir():
            candidates.append(root / pkg / rel)
        if root.name == pkg:
            candidates.append(root / rel)
    if not candidates:
        raise MeshPathError(uri, roots, f"package {pkg!r} is in none of the package roots")
    return candidates


def _path_candidate(uri: str, roots: list[Path], urdf_dir: str | os.PathLike[str] | None) -> Path:
    """A ``file://`` URI or a plain path, relative ones taken from the URDF's folder."""
    parts = urlsplit(uri)
    if parts.scheme == "file":
        raw = unquote(parts.path)
        if parts.netloc not in ("", "localhost"):  # file://meshes/a.stl: relative
            raw = unquote(parts.netloc) + raw
    elif parts.scheme and len(parts.scheme) > 1:  # a one-letter scheme is a drive
        raise MeshPathError(
            uri,
            roots,
            f"scheme {parts.scheme!r} is not allowed (only package://, file:// and plain paths)",
        )
    else:
        raw = uri
    path = Path(raw).expanduser()
    if path.is_absolute():
        return path
    if urdf_dir is None:
        raise MeshPathError(
            uri,
            roots,
            "a relative mesh path needs the URDF's folder, but the URDF was "
            "given as text; use package:// or give the URDF as a file",
        )
    return Path(urdf_dir).expanduser().resolve() / path


def _first_inside(uri: str, roots: list[Path], candidates: list[Path]) -> Path:
    """The first candidate that, symlinks resolved, is a mesh file inside a root."""
    escaped = None
    for candidate in candidates:
        resolved = candidate.resolve()  # follows symlinks and removes '..'
        if not _inside(resolved, roots):
            escaped = resolved
            continue
        try:
            check_regular_file(resolved)
        except FileNotFoundError:
            continue
        except InputFileError as exc:
            raise MeshPathError(uri, roots, f"{resolved} {exc.problem}") from None
        if resolved.suffix.lower() not in MESH_SUFFIXES:
            raise MeshPathError(
                uri,
                roots,
                f"{resolved.name!r} is not a mesh file (accepted suffixes: "
                f"{', '.join(sorted(MESH_SUFFIXES))})",
            )
        return resolved
    if escaped is not None:
        raise MeshPathError(uri, roots, f"it resolves to {escaped}, outside every allowed root")
    raise MeshPathError(uri, roots, "no such file inside the allowed roots")


def mesh_references(urdf_text: str) -> list[str]:
    """The ``filename`` of every ``<visual>`` mesh of a URDF, in document order.

    The text is parsed without entity expansion, DTD loading or network access.

    Raises:
        ToolkitError: the text is not readable XML.
    """
    from toolkit import xmlsafe

    try:
        root = xmlsafe.parse(urdf_text)
    except (xmlsafe.XMLSyntaxError, ValueError) as exc:
        raise ToolkitError(f"cannot read the URDF for its meshes ({exc})") from exc
    return [str(m.get("filename", "")) for m in root.iterfind("link/visual/geometry/mesh")]


def check_meshes(
    urdf_text: str, urdf_dir: str | os.PathLike[str] | None, package_dirs: Sequence[str] = ()
) -> list[Path]:
    """Resolve every visual mesh of a URDF inside the allowed roots, reading none of them.

    Meant to run before a simulation whose replay will embed the meshes, so a
    refused mesh fails the run before it starts rather than after.

    Returns:
        The resolved files, one per distinct reference.

    Raises:
        MeshPathError: for the first mesh refused (see :func:`resolve_mesh_uri`).
    """
    out: list[Path] = []
    for uri in dict.fromkeys(mesh_references(urdf_text)):
        path = resolve_mesh_uri(uri, urdf_dir, package_dirs)
        if path not in out:
            out.append(path)
    return out


def _strip_collada_images(data: bytes, path: Path) -> str:
    """COLLADA text without ``library_images`` (no texture can be fetched)."""
    from toolkit import xmlsafe

    try:
        root = xmlsafe.parse(data, huge_tree=True)
    except xmlsafe.XMLSyntaxError as exc:
        raise ToolkitError(f"{path}: not a readable COLLADA file ({exc})") from exc
    for element in list(root.iter("{*}library_images", "library_images")):
        element.getparent().remove(element)
    return xmlsafe.to_text(root)


def import_meshcat():
    """Import meshcat (and its submodules) without pyzmq's deprecation warning."""
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore", message="zmq.eventloop.ioloop is deprecated", category=DeprecationWarning
        )
        import meshcat
        import meshcat.animation
        import meshcat.servers.zmqserver
        import meshcat.visualizer
    return meshcat


def load_mesh_geometry(path: Path, max_bytes: int = MAX_MESH_BYTES):
    """Read a resolved mesh file as meshcat geometry with its content embedded.

    Args:
        path: A path returned by :func:`resolve_mesh_uri`.
        max_bytes: Read no more than this (:class:`MeshBudget` checks the size first).

    Returns:
        A ``meshcat.geometry.MeshGeometry`` (``dae``, ``stl`` or ``obj``); a
        ``.ply`` file is converted to STL through trimesh.
    """
    import numpy as np
    import umsgpack

    mg = import_meshcat().geometry
    suffix = path.suffix.lower()
    try:
        data = read_regular_file(path, max_bytes)
    except InputFileError as exc:
        raise MeshPathError(str(path), [], exc.problem) from None
    if suffix == ".dae":
        return mg.MeshGeometry(_strip_collada_images(data, path), "dae")
    if suffix == ".obj":
        return mg.MeshGeometry(data.decode("utf-8", errors="replace"), "obj")
    if suffix == ".ply":
        import io

        import trimesh

        mesh = trimesh.load(io.BytesIO(data), file_type="ply", force="mesh")
        data = mesh.export(file_type="stl")
    _, extcode = mg.threejs_type(np.uint8)
    return mg.MeshGeometry(umsgpack.Ext(extcode, bytes(data)), "stl")
