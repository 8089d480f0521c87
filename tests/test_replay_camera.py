"""Where the replay's camera looks from (toolkit.viz.replay.camera)."""

from __future__ import annotations

import math

import numpy as np

from toolkit.viz.replay.camera import VIEWER_FOV_DEG, camera_axes, fit_camera, view_direction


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
