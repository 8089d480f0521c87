"""Replay keyframes (toolkit.viz.replay.animation): frame subsampling, tracks at true times."""

from __future__ import annotations

import numpy as np
import pytest
from replay_fixtures import (
    static_scene,
    team_record,
)

from toolkit.viz.replay import (
    ReplayError,
    build_animation,
    frame_indices,
)


def test_frame_indices_subsample_a_long_run_to_the_frame_rate() -> None:
    t = np.arange(20001) / 1000.0  # 20 s at 1 kHz
    idx = frame_indices(t, 30.0)
    assert idx.dtype == np.int64 and len(idx) == 601
    assert idx[0] == 0 and idx[-1] == t.size - 1
    np.testing.assert_allclose(np.diff(t[idx]), 1 / 30, atol=1e-3)


def test_frame_indices_keep_every_sample_of_a_coarse_run() -> None:
    t = np.arange(0.0, 5.0001, 0.1)
    np.testing.assert_array_equal(frame_indices(t, 30.0), np.arange(t.size))


def test_frame_indices_pick_the_nearest_sample_of_irregular_times() -> None:
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.001, 0.02, size=2000))
    fps = 25.0
    idx = frame_indices(t, fps)
    assert np.all(np.diff(idx) > 0) and idx[-1] == t.size - 1
    targets = t[0] + np.arange(int((t[-1] - t[0]) * fps) + 1) / fps
    nearest = np.abs(t[None, :] - targets[:, None]).argmin(axis=1)
    assert set(np.unique(nearest)) <= set(idx.tolist())
    assert np.diff(t[idx]).max() <= 1 / fps + 0.02 + 1e-12


@pytest.mark.parametrize(
    ("t", "fps"),
    [
        (np.array([]), 30.0),
        (np.zeros((3, 2)), 30.0),
        (np.array([0.0, np.nan]), 30.0),
        (np.array([0.0, 1.0, 0.5]), 30.0),
        (np.arange(3.0), 0.0),
        (np.arange(3.0), -5.0),
        (np.arange(3.0), float("nan")),
        (np.arange(3.0), float("inf")),
    ],
)
def test_frame_indices_refuse_bad_input(t: np.ndarray, fps: float) -> None:
    with pytest.raises(ReplayError):
        frame_indices(t, fps)


def test_animation_is_keyed_at_true_times() -> None:
    rec = team_record(horizon=3.0)
    _, _, scene = static_scene(rec)
    anim = build_animation(scene, rec, fps=30.0).lower()
    idx = frame_indices(rec.t, 30.0)
    # one track per movable joint, for every follower and every ghost
    assert len(anim) == 4 * 2 * 2
    for clip in anim:
        assert clip["clip"]["fps"] == 30.0
        (track,) = clip["clip"]["tracks"]
        assert track["name"] == ".quaternion"
        times = np.array([k["time"] for k in track["keys"]]) / 30.0
        np.testing.assert_allclose(times, rec.t[idx] - rec.t[0], atol=1e-9)


def test_faulted_samples_are_left_out() -> None:
    rec = team_record(horizon=2.0)
    rec.signals["q"][1500:] = np.nan
    _, _, scene = static_scene(rec)
    track = build_animation(scene, rec).lower()[0]["clip"]["tracks"][0]
    assert max(k["time"] for k in track["keys"]) / 30.0 <= 1.5
