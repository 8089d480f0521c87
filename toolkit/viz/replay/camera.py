"""Where the replay's camera looks from: the view that hides the fewest arms, fitted to the page."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

VIEWER_FOV_DEG = 75.0
"""Vertical field of view of meshcat's default perspective camera [deg]."""


def view_direction(clouds: Sequence[np.ndarray], aspect: float = 4.0 / 3.0) -> np.ndarray:
    """Viewing direction (camera towards scene) that shows every follower best.

    Candidate directions (azimuth every 15°, elevation 20°, 35° or 50°) are
    scored with a coarse z-buffer of the followers' skeleton points on a grid
    fitted to the page, for the least favoured follower: the fraction of its
    cells in front of every other arm (how little it is hidden) times the share
    of the page its motion sweeps over the sampled frames (how much of its
    motion shows, small for an edge-on view).

    Args:
        clouds: Per follower, world points over sampled frames. Each (F, P, 3).
        aspect: Assumed width / height of the page.

    Returns:
        Unit vector, shape (3,).
    """
    n, n_frames = len(clouds), min(c.shape[0] for c in clouds)
    cells = 48  # along the page height
    side = 4 * cells
    owner = np.concatenate([np.full(c.shape[1], i) for i, c in enumerate(clouds)])
    # every sampled frame at once: a point's cell key is offset by its frame's block
    frame = np.repeat(np.arange(n_frames), owner.size)
    owner_all = np.tile(owner, n_frames)
    best = (-np.inf, np.array([0.0, 1.0, 0.0]))
    for elev in (20.0, 35.0, 50.0):
        for az in np.arange(-90.0, 270.0, 15.0):
            e, a = math.radians(elev), math.radians(az)
            fwd = -np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
            right, up = camera_axes(fwd)
            proj = [np.stack([c @ right, c @ up, c @ fwd], axis=-1) for c in clouds]
            allp = np.concatenate([p.reshape(-1, 3) for p in proj])
            plo, phi = allp[:, :2].min(axis=0), allp[:, :2].max(axis=0)
            ext = phi - plo
            size = max(ext[0] / aspect, ext[1], 1e-9) / cells
            pts = np.concatenate([p[:n_frames] for p in proj], axis=1).reshape(-1, 3)
            ij = np.minimum(np.floor((pts[:, :2] - plo) / size).astype(int), side - 1)
            key = ij[:, 0] * side + ij[:, 1]
            block = frame * (side * side) + key
            order = np.lexsort((pts[:, 2], block))  # by frame and cell, nearest first
            block_sorted = block[order]
            first = np.ones(block.size, dtype=bool)
            first[1:] = block_sorted[1:] != block_sorted[:-1]
            front = owner_all[order][first]
            front_frame = frame[order][first]
            visible = np.bincount(front_frame * n + front, minlength=n_frames * n)
            cells_of = np.unique((frame * n + owner_all) * (side * side) + key) // (side * side)
            total = np.bincount(cells_of, minlength=n_frames * n)
            hidden = (visible / np.maximum(total, 1)).reshape(n_frames, n).T
            seen = np.zeros((n, side * side), dtype=bool)
            seen[front, key[order][first]] = True
            motion = seen.sum(axis=1) / (cells * cells * aspect)
            score = float(hidden.mean(axis=1).min() * motion.min())
            if score > best[0] + 1e-9:
                best = (score, fwd)
    return best[1]


def camera_axes(fwd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The page's right and up directions for a camera looking along ``fwd``.

    Args:
        fwd: Unit viewing direction, shape (3,), not vertical.

    Returns:
        ``(right, up)``, unit vectors of shape (3,), with ``up`` towards +z.
    """
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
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
