"""Where the replay's camera looks from (toolkit.viz.replay.camera)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit.viz.replay.camera import (
    CELLS,
    VIEWER_FOV_DEG,
    camera_axes,
    candidate_directions,
    fit_camera,
    view_direction,
    view_scores,
)


def test_camera_axes_are_orthonormal_and_right_handed() -> None:
    fwd = np.array([0.3, -0.8, -0.5])
    fwd /= np.linalg.norm(fwd)
    right, up = camera_axes(fwd)
    basis = np.stack([right, up, fwd])
    np.testing.assert_allclose(basis @ basis.T, np.eye(3), atol=1e-12)
    assert right[2] == 0.0 and up[2] > 0  # level horizon, up points up
    np.testing.assert_allclose(np.cross(right, up), -fwd, atol=1e-12)


def test_fitted_camera_keeps_every_point_in_view() -> None:
    rng = np.random.default_rng(1)
    points = rng.uniform(-1.0, 1.0, size=(200, 3)) * [2.0, 0.5, 1.0]
    fwd = np.array([0.0, 1.0, -1.0]) / math.sqrt(2.0)
    target, cam = fit_camera(points, fwd)
    np.testing.assert_allclose(target, (points.min(axis=0) + points.max(axis=0)) / 2)
    np.testing.assert_allclose((target - cam) / np.linalg.norm(target - cam), fwd, atol=1e-12)
    right, up = camera_axes(fwd)
    rel = points - cam
    depth = rel @ fwd
    tan_v = math.tan(math.radians(VIEWER_FOV_DEG) / 2)
    assert np.all(depth > 0)
    assert np.all(np.abs(rel @ up) <= tan_v * depth + 1e-9)
    assert np.all(np.abs(rel @ right) <= tan_v * 4 / 3 * depth + 1e-9)


def test_view_of_two_arms_in_a_row_is_not_along_the_row() -> None:
    # two vertical segments one behind the other along x: looking along x hides one
    z = np.linspace(0.0, 1.0, 30)
    arm = lambda x: np.stack([np.full_like(z, x), np.zeros_like(z), z], axis=-1)[None]  # noqa: E731
    fwd = view_direction([arm(0.0), arm(1.0)])
    assert abs(np.linalg.norm(fwd) - 1.0) < 1e-12 and fwd[2] < 0  # from above
    assert abs(fwd[0]) < 0.9 * math.hypot(fwd[0], fwd[1])  # not end-on along the row


def _scores_by_loops(clouds: list[np.ndarray], fwd: np.ndarray, aspect: float) -> float:
    """One direction's score, point by point: a z-buffer of dicts."""
    right, up = camera_axes(fwd)
    n, frames, side = len(clouds), min(c.shape[0] for c in clouds), 4 * CELLS
    every = np.concatenate([c.reshape(-1, 3) for c in clouds])
    x, y = every @ right, every @ up
    size = max((x.max() - x.min()) / aspect, y.max() - y.min(), 1e-9) / CELLS
    nearest: dict = {}  # (frame, cell) -> (depth, follower)
    covered: dict = {}  # (frame, follower) -> cells
    for f in range(frames):
        for i, c in enumerate(clouds):
            # projected as arrays, as the extents were: the extreme points' cells depend
            # on the last bit
            for px, py, depth in zip(c[f] @ right, c[f] @ up, c[f] @ fwd, strict=True):
                col = min(math.floor((px - x.min()) / size), side - 1)
                row = min(math.floor((py - y.min()) / size), side - 1)
                covered.setdefault((f, i), set()).add((col, row))
                if (f, (col, row)) not in nearest or depth < nearest[f, (col, row)][0]:
                    nearest[f, (col, row)] = (depth, i)
    shown = [[0] * n for _ in range(frames)]
    swept: list[set] = [set() for _ in range(n)]
    for (f, cell), (_, i) in nearest.items():
        shown[f][i] += 1
        swept[i].add(cell)
    hidden = [
        np.mean([shown[f][i] / max(len(covered.get((f, i), ())), 1) for f in range(frames)])
        for i in range(n)
    ]
    return min(hidden) * min(len(s) / (CELLS * CELLS * aspect) for s in swept)


@pytest.mark.parametrize("seed", range(6))
def test_view_scores_equal_a_z_buffer_built_point_by_point(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, frames = int(rng.integers(1, 4)), int(rng.integers(1, 4))
    clouds = [
        rng.normal(size=(frames + int(rng.integers(0, 2)), int(rng.integers(1, 7)), 3))
        + rng.normal(size=3) * 2
        for _ in range(n)
    ]
    fwds = candidate_directions()[:: 7 + seed]
    expected = [_scores_by_loops(clouds, fwd, 4 / 3) for fwd in fwds]
    np.testing.assert_allclose(view_scores(clouds, fwds), expected, rtol=1e-12, atol=1e-15)


def test_view_direction_picks_the_first_best_candidate() -> None:
    rng = np.random.default_rng(3)
    clouds = [rng.normal(size=(4, 5, 3)) + np.array([2.0 * i, 0.0, 0.0]) for i in range(3)]
    scores = view_scores(clouds, candidate_directions())
    first_best = candidate_directions()[int(np.flatnonzero(scores > scores.max() - 1e-9)[0])]
    np.testing.assert_array_equal(view_direction(clouds), first_best)


def test_candidate_directions_look_down_at_three_elevations() -> None:
    fwds = candidate_directions()
    np.testing.assert_allclose(np.linalg.norm(fwds, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(
        sorted(set(np.round(-fwds[:, 2], 12))), np.sin(np.radians([20, 35, 50]))
    )
    assert len(fwds) == 72
