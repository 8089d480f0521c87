"""The offline HTML replay (toolkit.viz.replay.html): self-contained, small, and rendered by
headless Chromium."""

from __future__ import annotations

import base64
import colorsys
import os
import shutil
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from replay_fixtures import (
    STL,
    mesh_urdf,
    static_scene,
    team_record,
)

from toolkit.viz import replay
from toolkit.viz.meshes import import_meshcat, load_mesh_geometry
from toolkit.viz.replay import (
    ReplayError,
    check_self_contained,
    write_replay_html,
)


def test_html_replay_is_self_contained_and_small(tmp_path: Path, record_property) -> None:
    rec = team_record(horizon=20.0, rate=1000.0)  # 20 s, 4 arms, 1 kHz samples
    out = write_replay_html(rec, tmp_path / "sub" / "replay.html", fps=30.0)
    size = out.stat().st_size
    record_property("html_bytes_20s_4arms_30fps", size)
    print(f"replay HTML, 20 s, 4 two-link arms, 30 fps: {size / 1e6:.2f} MB")
    assert size < 4_000_000
    assert sorted(p.name for p in out.parent.iterdir()) == ["replay.html"]  # no temp left
    html = out.read_text(encoding="utf-8")
    check_self_contained(html)
    assert "<script src" not in html.lower() and "<link" not in html.lower()
    assert "default-src 'none'" in html
    viewer_root = import_meshcat().servers.zmqserver.VIEWER_ROOT
    assert (Path(viewer_root) / "main.min.js").read_text(encoding="utf-8")[:5000] in html


@pytest.mark.parametrize(
    "snippet",
    [
        '<script src="https://cdn.example.com/three.js"></script>',
        '<img src="//example.com/x.png">',
        '<link rel="stylesheet" href="style.css">',
        "<style>body { background: url(https://example.com/b.png) }</style>",
    ],
)
def test_check_self_contained_refuses_external_references(tmp_path: Path, snippet: str) -> None:
    html = write_replay_html(team_record(horizon=0.2), tmp_path / "r.html").read_text()
    with pytest.raises(ReplayError, match="external"):
        check_self_contained(html.replace("<body>", "<body>" + snippet, 1))


def test_meshes_are_embedded_once(tmp_path: Path) -> None:
    pkg = tmp_path / "pkgs" / "arm_description" / "meshes"
    pkg.mkdir(parents=True)
    (pkg / "joint.stl").write_bytes(STL)
    text = mesh_urdf("package://arm_description/meshes/joint.stl")
    rec = team_record(horizon=0.5, urdfs=[text] * 4)
    out = write_replay_html(rec, tmp_path / "m.html", package_dirs=[str(tmp_path / "pkgs")])
    import umsgpack

    packed = umsgpack.packb(load_mesh_geometry(pkg / "joint.stl").contents)
    html = out.read_text()
    assert html.count(base64.b64encode(packed).decode()) == 1  # 4 followers + 4 ghosts share it


def _chromium() -> str | None:
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found:
        return found
    return "/usr/bin/chromium" if os.access("/usr/bin/chromium", os.X_OK) else None


def _offline_prefix() -> list[str]:
    """``unshare -n`` (a network namespace with no interface up) when it works."""
    unshare = shutil.which("unshare")
    if unshare and subprocess.run([unshare, "-n", "true"], capture_output=True).returncode == 0:
        return [unshare, "-n"]
    return []


def _screenshot(chromium: str, url: str, png: Path, size: tuple[int, int]) -> None:
    with tempfile.TemporaryDirectory(prefix="chromium-profile-") as profile:
        cmd = [
            *_offline_prefix(),
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--enable-unsafe-swiftshader",
            "--disable-background-networking",
            "--disable-component-update",
            "--no-first-run",
            "--disable-sync",
            "--disable-quic",
            "--host-resolver-rules=MAP * ~NOTFOUND",
            "--proxy-server=socks5://127.0.0.1:9",
            f"--user-data-dir={profile}",
            f"--window-size={size[0]},{size[1]}",
            "--virtual-time-budget=3000",
            f"--screenshot={png}",
            url,
        ]
        done = subprocess.run(cmd, capture_output=True, timeout=90)
    assert png.is_file() and png.stat().st_size > 0, done.stderr.decode(errors="replace")[-2000:]


def _hue_mask(img: np.ndarray, rgba: tuple[float, ...], tol: float = 12.0) -> np.ndarray:
    """Pixels of the same hue as ``rgba`` and clearly saturated. img (H, W, 3) uint8."""
    rgb = img[..., :3].astype(float) / 255.0
    mx, mn = rgb.max(axis=-1), rgb.min(axis=-1)
    delta = np.where(mx - mn > 1e-9, mx - mn, 1.0)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    hue = (
        np.where(
            mx == r,
            ((g - b) / delta) % 6.0,
            np.where(mx == g, (b - r) / delta + 2.0, (r - g) / delta + 4.0),
        )
        * 60.0
    )
    sat = (mx - mn) / np.where(mx > 0, mx, 1.0)
    target = colorsys.rgb_to_hsv(*rgba[:3])[0] * 360.0
    dh = np.abs((hue - target + 180.0) % 360.0 - 180.0)
    return (dh < tol) & (sat > 0.45) & (mx > 0.25)


def test_html_replay_renders_offline_in_headless_chromium(tmp_path: Path) -> None:
    chromium = _chromium()
    if chromium is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install -y chromium)")
    from PIL import Image

    rec = team_record(horizon=4.0)
    out = write_replay_html(rec, tmp_path / "replay.html")
    _, _, scene = static_scene(rec)
    size = (1024, 768)
    shots = {t: tmp_path / f"t{t}.png" for t in (0.5, 2.5)}
    with ThreadPoolExecutor(max_workers=2) as pool:
        list(
            pool.map(
                lambda t: _screenshot(chromium, f"{out.as_uri()}#t={t}", shots[t], size), shots
            )
        )
    frames = {}
    for t, png in shots.items():
        img = np.asarray(Image.open(png).convert("RGB"))
        assert img.shape[:2] == (size[1], size[0])
        frames[t] = img[:, : size[0] - 260]  # leave out meshcat's control panel
    for name in scene.followers:
        a, b = (_hue_mask(frames[t], scene.colors[name]) for t in shots)
        assert a.sum() > 150 and b.sum() > 150, f"{name}: {a.sum()} / {b.sum()} pixels"
        moved = (a ^ b).sum() / max((a | b).sum(), 1)
        assert moved > 0.25, f"{name} barely moved between the two times ({moved:.2f})"
    graph = _hue_mask(frames[0.5], replay.GRAPH_RGBA)
    assert graph.sum() > 50, "no pixel of the communication graph"


def _box_stl(copies: int) -> bytes:
    """An ASCII STL box 1 x 0.05 x 0.05 m from x = -0.5 to 0.5, its facets repeated."""
    import itertools

    corners = np.array(list(itertools.product((-0.5, 0.5), (-0.025, 0.025), (-0.025, 0.025))))
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
             (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]  # fmt: skip
    facet = "".join(
        "facet normal 0 0 0\nouter loop\n"
        + "".join(f"vertex {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in corners[list(f)])
        + "endloop\nendfacet\n"
        for f in faces
    )
    return ("solid box\n" + facet * copies + "endsolid box\n").encode()


def test_a_large_mesh_is_stored_compressed_and_still_rendered(tmp_path: Path, monkeypatch) -> None:
    """Meshes over GZIP_MESH_BYTES are gzip-compressed in the page, which inflates them:
    the page draws exactly what the uncompressed page draws."""
    import json

    from replay_fixtures import COLOURS, two_link_urdf

    from toolkit.viz.replay import html as page

    stl = _box_stl(80)
    assert len(stl) > page.GZIP_MESH_BYTES
    (tmp_path / "box.stl").write_bytes(stl)
    text = two_link_urdf("m", COLOURS[2]).replace(
        '<box size="1.0 0.05 0.05"/>', '<mesh filename="box.stl"/>', 1
    )
    robots = [{"name": "m", "source": "x", "urdf_dir": str(tmp_path), "package_dirs": []}]
    rec = team_record(horizon=1.0, urdfs=[text], robots=robots)
    out = write_replay_html(rec, tmp_path / "z.html", trust_record_paths=True)
    html = out.read_text()
    assert 'var zipped = ["' in html
    start = html.index("var meshes = ") + len("var meshes = ")
    stored = json.loads(html[start : html.index(";\n", start)])
    assert sum(map(len, stored.values())) < len(stl) / 4  # base64 of the gzip, not of the STL
    monkeypatch.setattr(page, "GZIP_MESH_BYTES", 1 << 40)
    raw = write_replay_html(rec, tmp_path / "raw.html", trust_record_paths=True)
    assert "var zipped = [];" in raw.read_text()
    chromium = _chromium()
    if chromium is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install -y chromium)")
    from PIL import Image

    imgs = []
    for f in (out, raw):
        png = tmp_path / f"{f.stem}.png"
        _screenshot(chromium, f"{f.as_uri()}#t=0.5", png, (800, 600))
        imgs.append(np.asarray(Image.open(png).convert("RGB"))[:, : 800 - 260])
    assert (imgs[0].max(axis=-1) < 60).sum() > 150  # the (unlit, black) mesh box is drawn
    np.testing.assert_array_equal(imgs[0], imgs[1])


def test_a_long_run_holds_at_most_max_keyframes(tmp_path: Path) -> None:
    from toolkit.viz.replay.html import MAX_KEYFRAMES

    rec = team_record(horizon=200.0, rate=50.0)  # 200 s: 6000 frames at 30 fps
    html = write_replay_html(rec, tmp_path / "long.html", fps=30.0).read_text()
    frames = int(html.split('name="elteam:frames" content="')[1].split('"')[0])
    assert MAX_KEYFRAMES - 2 <= frames <= MAX_KEYFRAMES + 2
