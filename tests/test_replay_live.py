"""The live view of a running simulation (toolkit.viz.replay.live)."""

from __future__ import annotations

import numpy as np
from replay_fixtures import (
    team_record,
)

from toolkit.viz.replay import (
    LiveView,
    ReplayServer,
)


def test_live_view_updates_and_throttles(server: ReplayServer, monkeypatch) -> None:
    # The throttle reads the wall clock; a frozen clock keeps a loaded machine (slow ZeroMQ round
    # trips between the updates) from turning "within 1/30 s" into a timing race.
    monkeypatch.setattr("toolkit.viz.replay.live._clock", lambda: 100.0)
    rec = team_record(horizon=0.5)
    view = LiveView(rec.meta, server=server, max_fps=30.0)
    assert view.url == server.web_url
    assert view.scene.ghost_paths["follower_1"]  # ghosts drawn, posed at zero
    assert view.update(0.0, rec["q"][0], rec["q_leader"][0]) is True
    assert view.update(0.001, rec["q"][1]) is False  # within 1/30 s of the last one
    assert view.update(0.002, rec["q"][2], force=True) is True
    assert view.update(0.003, np.full(8, np.nan), force=True) is False
    view.close()
    assert server.running  # a view does not stop a server it did not start
