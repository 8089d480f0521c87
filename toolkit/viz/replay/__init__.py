"""3-D replay of a team run with meshcat: a self-contained HTML file, or a live server.

The scene (built by :func:`build_scene`) holds

* ``/team/<follower>``: each follower's links at its base placement, in the
  colours of its URDF; a follower whose URDF has no colour of its own, or the
  same colour as an earlier follower, gets a distinct palette colour;
* ``/ghosts/<follower>``: the same arm, translucent grey, posed at the leader's
  reference for that follower (``q_leader``): the gap between arm and ghost is
  the tracking error;
* ``/graph``: the communication graph as purple segments between the bases,
  with a cone at the receiving end of each edge, and ``/graph/leader``: a marker
  above the team from which the leader's edges start.

Each URDF link is a meshcat node nested under its parent link's node, so only
the links moved by a joint are animated (a quaternion track per revolute joint,
a position track per prismatic one). Where the links are comes from the plant
side, :class:`toolkit.plant.kinematics.Kinematics` (Pinocchio's forward
kinematics over the model's BODY frames); this package only draws.
:func:`write_replay_html` writes the scene and a
:class:`meshcat.animation.Animation` sampled at a stated frame rate into one
HTML file that inlines meshcat's JavaScript and every mesh, carries a
Content-Security-Policy forbidding any network access, and is written without
starting any server. Open it with ``#t=SECONDS`` appended to the URL to start
paused at that time of the run.

:func:`serve_replay` plays the record on a meshcat server and :class:`LiveView`
shows a running simulation; both use a meshcat server whose web and ZeroMQ
sockets are bound to 127.0.0.1 only (meshcat's own server listens for HTTP on
every interface).

Mesh files are read only through :func:`toolkit.viz.meshes.resolve_mesh_uri`,
i.e. inside the URDF's folder and the named package roots.
"""

from __future__ import annotations

from toolkit.errors import ReplayError
from toolkit.viz.replay.animation import (
    DEFAULT_FPS,
    REPLAY_SIGNALS,
    build_animation,
    frame_indices,
)
from toolkit.viz.replay.html import StaticWindow, check_self_contained, write_replay_html
from toolkit.viz.replay.live import LiveView
from toolkit.viz.replay.scene import (
    BACKGROUND_BOTTOM,
    BACKGROUND_TOP,
    FLOOR_RGBA,
    GHOST_RGBA,
    GRAPH_RGBA,
    PALETTE,
    Scene,
    build_scene,
)
from toolkit.viz.replay.server import (
    LOOPBACK,
    ReplayServer,
    listening_sockets,
    running_servers,
    serve_replay,
    stop_servers,
)

__all__ = [
    "BACKGROUND_BOTTOM",
    "BACKGROUND_TOP",
    "DEFAULT_FPS",
    "FLOOR_RGBA",
    "GHOST_RGBA",
    "GRAPH_RGBA",
    "LOOPBACK",
    "PALETTE",
    "REPLAY_SIGNALS",
    "LiveView",
    "ReplayError",
    "ReplayServer",
    "Scene",
    "StaticWindow",
    "build_animation",
    "build_scene",
    "check_self_contained",
    "frame_indices",
    "listening_sockets",
    "running_servers",
    "serve_replay",
    "stop_servers",
    "write_replay_html",
]
