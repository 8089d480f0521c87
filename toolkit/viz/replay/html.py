"""The self-contained replay page: commands and meshes inlined, a CSP forbidding the network."""

from __future__ import annotations

import base64
import gzip
import json
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from toolkit.errors import ReplayError
from toolkit.files import write_bytes
from toolkit.viz.meshes import import_meshcat
from toolkit.viz.replay.animation import DEFAULT_FPS, build_animation
from toolkit.viz.replay.scene import build_scene, meta_of

#: Meshes larger than this [bytes, packed] are stored gzip-compressed in the page.
GZIP_MESH_BYTES = 64 * 1024
#: Most keyframes a replay holds: a run longer than ``MAX_KEYFRAMES / fps`` seconds is
#: shown at ``MAX_KEYFRAMES / duration`` frames per second instead of ``fps``.
MAX_KEYFRAMES = 3600

_CSP = (
    "default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; style-src 'unsafe-inline'; "
    "img-src data: blob:; connect-src data: blob:; worker-src blob:; font-src data:"
)

_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{csp}">
<title>{title}</title>
{info}
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{mainjs}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  // Each command: base64 msgpack pieces; odd pieces name a mesh stored once in meshes.
  var commands = {commands};
  var meshes = {meshes};
  function decode(b64) {{
    var s = atob(b64);
    var out = new Uint8Array(s.length);
    for (var j = 0; j < s.length; j++) out[j] = s.charCodeAt(j);
    return out;
  }}
  // Large meshes are gzip-compressed; the browser inflates them (DecompressionStream).
  var zipped = {zipped};
  function inflate(bytes) {{
    var stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
    return new Response(stream).arrayBuffer().then(function (b) {{ return new Uint8Array(b); }});
  }}
  var cache = {{}};
  var pending = Object.keys(meshes).map(function (key) {{
    var raw = decode(meshes[key]);
    if (zipped.indexOf(key) < 0) {{ cache[key] = raw; return Promise.resolve(); }}
    return inflate(raw).then(function (b) {{ cache[key] = b; }});
  }});
  function play() {{
  for (var i = 0; i < commands.length; i++) {{
    var parts = [], size = 0;
    for (var k = 0; k < commands[i].length; k++) {{
      var piece = commands[i][k];
      piece = (k % 2 === 1) ? cache[piece] : decode(piece);
      parts.push(piece);
      size += piece.length;
    }}
    var bytes = new Uint8Array(size), at = 0;
    for (var k = 0; k < parts.length; k++) {{ bytes.set(parts[k], at); at += parts[k].length; }}
    viewer.handle_command_bytearray(bytes);
  }}
  try {{
    viewer.gui.open();
    var folders = viewer.gui.__folders || {{}};
    if (folders["Scene"]) folders["Scene"].close();
  }} catch (e) {{}}
  // '#t=SECONDS' (or '?t=SECONDS') opens the replay paused at that time of the run.
  function seekFromUrl() {{
    var m = /(?:^|[#&?])t=([0-9.eE+-]+)/.exec(location.hash + "&" + location.search);
    if (!m) return;
    var t = parseFloat(m[1]);
    if (!isFinite(t)) return;
    viewer.animator.pause();
    viewer.animator.seek(t);
    viewer.animator.display_progress(t);
  }}
  seekFromUrl();
  window.addEventListener("hashchange", seekFromUrl);
  document.body.setAttribute("data-replay-ready", "1");
  }}
  Promise.all(pending).then(play);
}})();
</script>
</body>
</html>
"""


def _packb(obj: Any, single: bool = False) -> bytes:
    """msgpack bytes of a meshcat command, floats in single precision if ``single``.

    The compiled ``msgpack`` (installed with dask's distributed) when present, else
    meshcat's pure-Python ``umsgpack``: the same bytes (both write the shortest
    encodings), about thirty times faster on an animation.
    """
    try:
        import msgpack
    except ImportError:
        import umsgpack

        return umsgpack.packb(obj, **({"force_float_precision": "single"} if single else {}))
    import umsgpack

    def ext(o: Any) -> Any:
        if isinstance(o, umsgpack.Ext):  # meshcat's typed arrays
            return msgpack.ExtType(o.type, o.data)
        raise TypeError(f"cannot pack {type(o).__name__}")

    return msgpack.packb(obj, use_bin_type=True, use_single_float=single, default=ext)


class StaticWindow:
    """A meshcat window that keeps the commands instead of sending them to a server.

    ``Visualizer(window=StaticWindow())`` builds a scene without opening any
    socket; :meth:`get_scene` (what ``Visualizer.static_html`` calls) returns the
    self-contained page. Later commands on the same path replace earlier ones;
    floats are packed in single precision, and each mesh file's content is stored
    once however many visuals (followers, ghosts) show it: a command is kept as
    msgpack pieces around its mesh, which the page splices back together. A mesh
    larger than :data:`GZIP_MESH_BYTES` is stored gzip-compressed (COLLADA text
    shrinks about fourfold) and inflated by the browser.
    """

    web_url = None

    def __init__(self, title: str = "elteam replay") -> None:
        self.title = title
        self.info: dict[str, str] = {}  # written as <meta name="elteam:KEY" content="VALUE">
        self._commands: dict[tuple, list[bytes | str]] = {}
        self._meshes: dict[str, bytes] = {}
        self._zipped: set[str] = set()

    def send(self, command: Any) -> None:
        import hashlib

        data = command.lower()
        kind, path = data["type"], data.get("path", "")
        if kind == "delete":
            prefix = path.rstrip("/") + "/"
            for key in [k for k in self._commands if k[1] == path or k[1].startswith(prefix)]:
                del self._commands[key]
            return
        holes: dict[bytes, str] = {}
        if kind == "set_object":
            for geom in data.get("object", {}).get("geometries", []):
                if str(geom.get("type", "")).startswith("_meshfile") and "data" in geom:
                    packed = _packb(geom["data"])
                    digest = hashlib.sha256(packed).hexdigest()[:32]
                    if digest not in self._meshes and len(packed) > GZIP_MESH_BYTES:
                        self._zipped.add(digest)
                        packed = gzip.compress(packed, compresslevel=9, mtime=0)
                    self._meshes.setdefault(digest, packed)
                    hole = "\x00elteam-mesh:" + digest
                    holes[_packb(hole)] = digest
                    geom["data"] = hole
        packed = _packb(data, single=True)
        pieces: list[bytes | str] = [packed]
        for hole, digest in holes.items():
            head, found, tail = pieces.pop().partition(hole)
            if not found:  # pragma: no cover - msgpack keeps a string's bytes intact
                raise ReplayError("internal error: a mesh placeholder was lost in packing")
            pieces += [head, digest, tail]
        key = (kind, path, data["property"]) if kind == "set_property" else (kind, path)
        self._commands.pop(key, None)
        self._commands[key] = pieces

    def get_scene(self) -> str:
        VIEWER_ROOT = import_meshcat().servers.zmqserver.VIEWER_ROOT

        mainjs = (Path(VIEWER_ROOT) / "main.min.js").read_text(encoding="utf-8")
        mainjs = mainjs.replace("</script", "<\\/script")

        def b64(b: bytes) -> str:
            return base64.b64encode(b).decode("ascii")

        used = {p for pieces in self._commands.values() for p in pieces if isinstance(p, str)}
        meshes = {k: b64(v) for k, v in self._meshes.items() if k in used}
        commands = [
            [p if isinstance(p, str) else b64(p) for p in pieces]
            for pieces in self._commands.values()
        ]

        def esc(text: str) -> str:
            return (
                text.replace("&", "&amp;")
                .replace("<", "&lt;")
                .replace(">", "&gt;")
                .replace('"', "&quot;")
            )

        info = "\n".join(
            f'<meta name="elteam:{esc(k)}" content="{esc(str(v))}">' for k, v in self.info.items()
        )
        return _PAGE.format(
            csp=_CSP,
            title=esc(self.title),
            info=info,
            mainjs=mainjs,
            commands=json.dumps(commands),
            meshes=json.dumps(meshes),
            zipped=json.dumps(sorted(self._zipped & set(meshes))),
        )

    def close(self) -> None:  # Visualizer.close() calls it
        pass


_EXTERNAL_RE = re.compile(
    r"""(<script[^>]*\ssrc\s*=)|(<link[^>]*\shref\s*=)|(<iframe[^>]*\ssrc\s*=)"""
    r"""|((?:src|href)\s*=\s*["']?\s*(?:https?:)?//)|(url\(\s*["']?\s*(?:https?:)?//)"""
    r"""|(@import\s)""",
    re.IGNORECASE,
)


_EXTERNAL_START_RE = re.compile(r"<script|<link|<iframe|src|href|url\(|@import")
"""Where a match of :data:`_EXTERNAL_RE` can begin, in lower-case text."""


def _find_external(html: str) -> re.Match | None:
    """``_EXTERNAL_RE.search(html)``, fast: the full pattern is only tried where one
    of its alternatives can start (a dozen places in a page, not every character)."""
    if not html.isascii():  # Unicode case folding ("ſ" matches "s"): no shortcut
        return _EXTERNAL_RE.search(html)
    for start in _EXTERNAL_START_RE.finditer(html.lower()):
        m = _EXTERNAL_RE.match(html, start.start())
        if m:
            return m
    return None


def check_self_contained(html: str) -> None:
    """Refuse a page that would load anything from outside itself.

    Args:
        html: The page text.

    Raises:
        ReplayError: The page references an external script, stylesheet, frame
            or URL, lacks the Content-Security-Policy, or does not inline
            meshcat's viewer JavaScript.
    """
    VIEWER_ROOT = import_meshcat().servers.zmqserver.VIEWER_ROOT

    m = _find_external(html)
    if m:
        raise ReplayError(f"the replay page references external content: {m.group(0)!r}")
    if "default-src 'none'" not in html:
        raise ReplayError("the replay page lacks its Content-Security-Policy")
    mainjs = (Path(VIEWER_ROOT) / "main.min.js").read_text(encoding="utf-8")
    if mainjs.replace("</script", "<\\/script") not in html:
        raise ReplayError("the replay page does not inline meshcat's viewer JavaScript")


def _atomic_write(path: Path, data: bytes) -> None:
    write_bytes(path, data)


def write_replay_html(
    record: Any,
    out_path: str | os.PathLike[str],
    fps: float = DEFAULT_FPS,
    package_dirs: Sequence[str] = (),
    trust_record_paths: bool = False,
) -> Path:
    """Write the run as one self-contained, offline HTML replay.

    The page inlines meshcat's viewer and every mesh, needs no server and no
    network (its Content-Security-Policy forbids any fetch), plays in real time
    and has meshcat's play/pause/reset and time-scrub controls. The run is
    subsampled to ``fps`` (see :func:`frame_indices`), and at most
    :data:`MAX_KEYFRAMES` frames in all (a long run gets a lower frame rate).
    Append ``#t=SECONDS`` to the file's URL to open it paused at that time.

    Args:
        record: The run's :class:`~toolkit.records.record.Record`.
        out_path: Target ``.html`` file; written atomically (temporary file and
            rename), parent folders created.
        fps: Frame rate of the animation [frames/s].
        package_dirs: Package roots for ``package://`` meshes.

    Returns:
        The path written.

    Raises:
        ReplayError: The record cannot be replayed.
        MeshPathError: A mesh reference is outside the allowed roots.
    """
    meshcat = import_meshcat()
    out = Path(out_path)
    names = ", ".join(meta_of(record).followers)
    window = StaticWindow(title=f"elteam replay: {names}")
    vis = meshcat.Visualizer(window=window)
    scene = build_scene(vis, record, package_dirs, trust_record_paths=trust_record_paths)
    duration = float(record.t[-1] - record.t[0]) if len(record.t) else 0.0
    if isinstance(fps, int | float) and math.isfinite(duration) and duration * fps > MAX_KEYFRAMES:
        fps = MAX_KEYFRAMES / duration
    anim = build_animation(scene, record, fps)
    vis.set_animation(anim, play=True, repetitions=1)
    keys = anim.lower()[0]["clip"]["tracks"][0]["keys"] if anim.clips else []
    window.info = {
        "fps": f"{fps:g}",
        "frames": str(len(keys)),
        "duration_s": f"{float(record.t[-1] - record.t[0]):g}",
        "followers": names,
    }
    html = vis.static_html()
    check_self_contained(html)
    _atomic_write(out, html.encode("utf-8"))
    return out
