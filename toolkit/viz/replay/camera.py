"""Where the replay's camera looks from: the view that hides the fewest arms, fitted to the page."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

VIEWER_FOV_DEG = 75.0
"""Vertical field of view of meshcat's default perspective camera [deg]."""


def view_direction(clouds: Sequence[np.ndarray], aspect: float = 4.0 / 3.0) -> np.ndarray:
    """Viewing direction (camera towards scene) that shows every follower best.

    Candidate directions (:func:`candidate_directions`) are scored with a coarse
    z-buffer of the followers' skeleton points on a grid fitted to the page, for
    the least favoured follower: the fraction of its cells in front of every
    other arm (how little it is hidden) times the share of the page its motion
    sweeps over the sampled frames (how much of its motion shows, small for an
    edge-on view). The first candidate of the best score wins.

    Args:
        clouds: Per follower, world points over sampled frames. Each (F, P, 3).
        aspect: Assumed width / height of the page.

    Returns:
        Unit vector, shape (3,).
    """
    fwds = candidate_directions()
    points = sum(c.shape[0] * c.shape[1] for c in clouds)
    per_chunk = max(1, SCORED_POINTS // max(points, 1))  # bounds one chunk's arrays
    scores = np.concatenate(
        [
            view_scores(clouds, fwds[k : k + per_chunk], aspect)
            for k in range(0, len(fwds), per_chunk)
        ]
    )
    best, pick = -np.inf, None
    for k, score in enumerate(scores):
        if score > best + 1e-9:
            best, pick = float(score), k
    return np.array([0.0, 1.0, 0.0]) if pick is None else fwds[pick]


CELLS = 48
"""Cells of the scoring grid along the page height (four times as many across)."""

SCORED_POINTS = 100_000
"""Most projected points :func:`view_direction` scores at once (candidates × points)."""


def candidate_directions() -> np.ndarray:
    """The viewing directions :func:`view_direction` chooses from, in order, shape
    (72, 3): 20°, 35° and 50° below the horizon, each at azimuths -90° to 255° in 15° steps."""
    out = []
    for elev in (20.0, 35.0, 50.0):
        for az in np.arange(-90.0, 270.0, 15.0):
            e, a = math.radians(elev), math.radians(az)
            out.append(
                -np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
            )
    return np.array(out)


def view_scores(
    clouds: Sequence[np.ndarray], fwds: np.ndarray, aspect: float = 4.0 / 3.0
) -> np.ndarray:
    """The score :func:`view_direction` gives each direction, all directions at once.

    Every projected point gets one integer key, (direction, frame, cell, follower,
    point): one sort of the keys groups each cell's points, the nearest of which is
    the one seen there (the first point, of equal depths).

    Args:
        clouds: Per follower, world points over sampled frames. Each (F, P, 3).
        fwds: Unit viewing directions, none vertical, shape (D, 3).
        aspect: Assumed width / height of the page.

    Returns:
        Scores in [0, 1], shape (D,).
    """
    n, n_frames, d = len(clouds), min(c.shape[0] for c in clouds), len(fwds)
    side = 4 * CELLS
    area = side * side
    right, up = camera_axes(fwds)
    every = np.concatenate([c.reshape(-1, 3) for c in clouds]).T  # (3, K), every frame
    across, along = right @ every, up @ every  # (D, K)
    lo = np.stack([across.min(axis=1), along.min(axis=1)], axis=1)  # (D, 2)
    ext = np.stack([across.max(axis=1), along.max(axis=1)], axis=1) - lo
    size = np.maximum(np.maximum(ext[:, 0] / aspect, ext[:, 1]), 1e-9) / CELLS
    # the scored points, frame by frame, the followers' in order: (3, M)
    scored = np.concatenate([c[:n_frames] for c in clouds], axis=1).reshape(-1, 3).T
    m = scored.shape[1]
    col = np.minimum(
        np.floor(((right @ scored) - lo[:, :1]) / size[:, None]).astype(np.int64), side - 1
    )
    row = np.minimum(
        np.floor(((up @ scored) - lo[:, 1:]) / size[:, None]).astype(np.int64), side - 1
    )
    cell = col * side + row  # (D, M)
    frame = np.repeat(np.arange(n_frames), m // n_frames)
    owner = np.tile(
        np.concatenate([np.full(c.shape[1], i) for i, c in enumerate(clouds)]), n_frames
    )
    # (direction, frame, cell, follower) slot, then the point's index: one int64 key
    slot = ((np.arange(d)[:, None] * n_frames + frame) * area + cell) * n + owner
    index_bits = int(d * m - 1).bit_length()
    if int(slot.max()).bit_length() + index_bits > 62:  # too many to key at once: halve
        if d == 1:
            raise ValueError(f"view_scores: {m} points of {n} followers are too many to score")
        return np.concatenate(
            [view_scores(clouds, half, aspect) for half in np.array_split(fwds, 2)]
        )
    keys = np.sort(((slot << index_bits) | np.arange(d * m).reshape(d, m)).ravel())
    at = keys & ((1 << index_bits) - 1)  # point index, grouped by slot
    slot_of = keys >> index_bits
    new_slot = np.ones(at.size, dtype=bool)
    new_slot[1:] = slot_of[1:] != slot_of[:-1]
    block = slot_of // n  # (direction, frame, cell)
    starts = np.flatnonzero(np.r_[True, block[1:] != block[:-1]])
    # cells each follower covers per frame, seen or not
    total = np.bincount(
        (slot_of[new_slot] // (area * n)) * n + slot_of[new_slot] % n, minlength=d * n_frames * n
    )
    # the nearest point of each cell, the first of equal depths
    depth = (fwds @ scored).ravel()[at]
    nearest = np.minimum.reduceat(depth, starts)
    lengths = np.diff(np.r_[starts, at.size])
    ties = np.where(depth == np.repeat(nearest, lengths), at, d * m)
    front_at = np.minimum.reduceat(ties, starts)
    front_dir, front = front_at // m, owner[front_at % m]
    visible = np.bincount(
        (front_dir * n_frames + frame[front_at % m]) * n + front, minlength=d * n_frames * n
    )
    hidden = (visible / np.maximum(total, 1)).reshape(d, n_frames, n).transpose(0, 2, 1)
    # cells where a follower shows in some frame
    swept = np.sort((front_dir * n + front) * area + cell.ravel()[front_at])
    swept = swept[np.r_[True, swept[1:] != swept[:-1]]] // area
    motion = np.bincount(swept, minlength=d * n).reshape(d, n) / (CELLS * CELLS * aspect)
    return hidden.mean(axis=2).min(axis=1) * motion.min(axis=1)


def camera_axes(fwd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The page's right and up directions for a camera looking along ``fwd``.

    Args:
        fwd: Unit viewing direction, shape (3,), not vertical; or several, shape (D, 3).

    Returns:
        ``(right, up)``, unit vectors shaped like ``fwd``, with ``up`` towards +z.
    """
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.sqrt((right * right).sum(axis=-1, keepdims=True))
    return right, np.cross(right, fwd)


def fit_camera(
    points: np.ndarray, fwd: np.ndarray, aspect: float = 4.0 / 3.0
) -> tuple[np.ndarray, np.ndarray]:
    """Target and camera position [m] that keep ``points`` (K, 3) in the perspective view."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    target = (lo + hi) / 2.0
    right, up = camera_axes(fwd)
    rel = points - target
    # a point is in view when |lateral offset| <= tan(half field of view) * its depth
    tan_v = math.tan(math.radians(VIEWER_FOV_DEG) / 2.0)
    tan_h = tan_v * aspect
    depth = rel @ fwd
    need = np.maximum(np.abs(rel @ right) / tan_h, np.abs(rel @ up) / tan_v) - depth
    dist = max(1.1 * float(need.max()), float(np.abs(depth).max()) + 0.2, 0.5)
    return target, target - fwd * dist
