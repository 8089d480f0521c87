"""The replay scene (toolkit.viz.replay.scene): layout, colours, refused records."""

from __future__ import annotations

import numpy as np
import pytest
from replay_fixtures import (
    COLOURS,
    static_scene,
    team_record,
    two_link_urdf,
)

from toolkit.viz.replay import (
    ReplayError,
)


def test_scene_layout_and_colours() -> None:
    rec = team_record()
    window, _, scene = static_scene(rec)
    assert scene.followers == rec.followers
    for name, rgba in zip(scene.followers, COLOURS, strict=True):
        assert np.allclose(scene.colors[name], rgba, atol=1e-6)
        assert scene.link_paths[name]["link_2"].startswith(f"/meshcat/team/{name}/")
        assert scene.ghost_paths[name]["link_2"].startswith(f"/meshcat/ghosts/{name}/")
    paths = {key[1] for key in window._commands}
    assert "/meshcat/graph/edges" in paths and "/meshcat/graph/leader" in paths
    assert sum(p.startswith("/meshcat/graph/arrows/") for p in paths) == len(rec.meta.edges)
    # ghosts are translucent
    ghost = next(
        v for k, v in window._commands.items() if k[0] == "set_object" and "/ghosts/" in k[1]
    )
    assert b"opacity" in ghost[0] and b"transparent" in ghost[0]


def test_followers_without_own_colour_get_distinct_colours() -> None:
    same = two_link_urdf("same", COLOURS[0])
    plain = two_link_urdf("plain", None)
    rec = team_record(urdfs=[same, same, plain, plain])
    _, _, scene = static_scene(rec)
    colours = [tuple(round(c, 3) for c in scene.colors[n]) for n in scene.followers]
    assert len(set(colours)) == 4
    assert np.allclose(scene.colors["follower_1"], COLOURS[0])


def test_bad_records_are_refused() -> None:
    rec = team_record(horizon=0.1)
    rec.meta = rec.meta.replace(joint_offsets=[0, 3, 4, 6, 8])
    with pytest.raises(ReplayError, match="joint columns"):
        static_scene(rec)
    evil = two_link_urdf("e", None).replace(
        "<robot", '<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/hostname">]><robot', 1
    )
    with pytest.raises(ReplayError, match="DOCTYPE"):
        static_scene(team_record(horizon=0.1, urdfs=[evil]))
    rec.meta = rec.meta.replace(urdf=None)
    with pytest.raises(ReplayError, match="urdf"):
        static_scene(rec)
