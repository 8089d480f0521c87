"""Deployment: every agent of a team its own process, talking over Eclipse Zenoh.

The modules: the wire format and keys, the session and clocks, the link
emulation, the follower's telemetry (:mod:`toolkit.deploy.telemetry`), the
swappable plant (:mod:`toolkit.deploy.plant`) and the recorder
(:mod:`toolkit.deploy.recorder`).
"""

from __future__ import annotations

__all__: list[str] = []
