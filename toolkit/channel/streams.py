"""Seeded random streams: one per edge (or follower) and purpose, independent of run order.

Every random draw of a run comes from a numpy ``Generator`` seeded with
``SeedSequence(seed, spawn_key=(key(name), purpose))``, where ``name`` is the
edge (``"f1->f2"``) or follower and ``key`` a stable hash of it. So a stream
depends only on the scenario's seed and on what it is for: not on the process,
the sweep engine, the order of the edges or which other edges exist.
"""

from __future__ import annotations

import hashlib

import numpy as np

DELAY, LOSS, SENSOR, SENSOR_RATE = 0, 1, 2, 3
"""Purposes: an edge's delay draws, its loss draws, a follower's ``q`` and ``q'`` sensor noise."""


def name_key(name: str) -> int:
    """A stable 32-bit key of ``name`` (SHA-256; Python's ``hash`` is salted per process)."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "little")


def stream(seed: int, name: str, purpose: int) -> np.random.Generator:
    """The generator of ``name``'s draws for ``purpose`` under ``seed``."""
    return np.random.Generator(
        np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(name_key(name), purpose)))
    )


def edge_name(source: str, target: str) -> str:
    """``"source->target"``, the name an edge's streams are keyed by."""
    return f"{source}->{target}"
