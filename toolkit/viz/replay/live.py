"""The live view of a running simulation (``elteam run --view``)."""

from __future__ import annotations

import math
import webbrowser
from collections.abc import Mapping, Sequence
from time import monotonic as _clock  # the throttle's wall clock (a test freezes it)
from typing import Any

import numpy as np

from toolkit.plant.kinematics import FIXED
from toolkit.viz.replay.animation import DEFAULT_FPS
from toolkit.viz.replay.scene import build_scene
from toolkit.viz.replay.server import ReplayServer


class LiveView:
    """Shows a team while it is simulated (``elteam run --view``).

    Args:
        meta: The metadata the run's record will carry (``followers``, ``urdf``,
            ``robots``, ``base_placements``, ``edges``, ``joint_offsets``).
        package_dirs: Package roots for ``package://`` meshes.
        max_fps: Most updates per second of wall-clock time [1/s].
        open_browser: Open the viewer URL in the default browser.
        server: A running server to use; default, start one (and stop it on
            :meth:`close`).

    Attributes:
        url: The viewer URL (``http://127.0.0.1:PORT/static/``).
        scene: The scene's node paths and colours.
    """

    def __init__(
        self,
        meta: Mapping[str, Any],
        package_dirs: Sequence[str] = (),
        max_fps: float = DEFAULT_FPS,
        open_browser: bool = False,
        server: ReplayServer | None = None,
        trust_record_paths: bool = True,
    ) -> None:
        self._own = server is None
        self._server = server or ReplayServer.start()
        try:
            self._vis = self._server.visualizer()
            self.scene = build_scene(
                self._vis,
                meta,
                package_dirs,
                ghosts=True,
                trust_record_paths=trust_record_paths,
            )
        except BaseException:
            if self._own:
                self._server.stop()
            raise
        self.url = self._server.web_url
        self._period = 1.0 / max_fps if max_fps > 0 else 0.0
        self._last = -math.inf
        if open_browser:
            webbrowser.open(self.url, new=2)

    def update(
        self, t: float, q: np.ndarray, q_leader: np.ndarray | None = None, force: bool = False
    ) -> bool:
        """Pose the team at ``q`` unless the last update was too recent.

        Args:
            t: Simulation time [s] (for the caller's bookkeeping; the view shows
                the latest state, throttled in wall-clock time).
            q: Flat joint positions of the team. Shape (nv,).
            q_leader: Leader reference per follower for the ghosts. Shape (nv,).
            force: Update even if the last update was less than 1 / max_fps ago.

        Returns:
            True when the view was updated.
        """
        now = _clock()
        if not force and now - self._last < self._period:
            return False
        q = np.asarray(q, dtype=float).reshape(-1)
        if not np.isfinite(q).all():
            return False
        self._last = now
        off = self.scene.joint_offsets
        scene = self.scene
        for i, (name, model) in enumerate(zip(scene.followers, scene.models, strict=True)):
            cols = slice(off[i], off[i + 1])
            for paths, qq in ((scene.link_paths[name], q), (scene.ghost_paths[name], q_leader)):
                if qq is None or not paths:
                    continue
                qq = np.asarray(qq, dtype=float).reshape(1, -1)[:, cols]
                relative = model.kinematics.relative(qq)[0]
                for k, link in enumerate(model.tree.names):
                    if model.tree.motions[k] != FIXED:
                        self._vis[paths[link]].set_transform(relative[k])
        return True

    def close(self) -> None:
        """Stop the server if this view started it."""
        if self._own:
            self._server.stop()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
