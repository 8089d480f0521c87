"""Deployment: every agent of a team its own process, talking over Eclipse Zenoh.

A deployed team runs the laws the simulator runs, one OS process per agent
(followers, the leader, the plant, the recorder), over a real transport. The
transport layer every agent shares:

* :mod:`toolkit.deploy.wire`: the versioned binary message layout (:func:`encode`,
  :class:`Decoder`, which counts and drops bad bytes, :class:`Ordered`);
* :mod:`toolkit.deploy.keys`: the key expressions of a run (:class:`Keys`);
* :mod:`toolkit.deploy.session`: opening a Zenoh session safely (:class:`Transport`,
  :func:`open_session`), loopback by default;
* :mod:`toolkit.deploy.clock`: run time on a monotonic clock and absolute-deadline
  pacing (:class:`RunClock`, :class:`Pacer`);
* :mod:`toolkit.deploy.links`: the scenario's link models applied at the sender
  (:class:`EdgeSender`).

The names below are loaded lazily: importing :mod:`toolkit.deploy` loads neither
Zenoh nor any agent. Zenoh is the optional extra ``pip install -e ".[deploy]"``.
"""

from __future__ import annotations

from toolkit.lazy import lazy_exports

_EXPORTS = {
    "Decoder": "toolkit.deploy.wire",
    "EdgeSender": "toolkit.deploy.links",
    "Keys": "toolkit.deploy.keys",
    "Kind": "toolkit.deploy.wire",
    "Message": "toolkit.deploy.wire",
    "Ordered": "toolkit.deploy.wire",
    "Pacer": "toolkit.deploy.clock",
    "RunClock": "toolkit.deploy.clock",
    "Stop": "toolkit.deploy.wire",
    "Tick": "toolkit.deploy.clock",
    "TlsFiles": "toolkit.deploy.session",
    "Transport": "toolkit.deploy.session",
    "encode": "toolkit.deploy.wire",
    "free_port": "toolkit.deploy.session",
    "new_run_id": "toolkit.deploy.keys",
    "open_session": "toolkit.deploy.session",
    "require_zenoh": "toolkit.deploy.session",
    "write_auth_file": "toolkit.deploy.session",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
