"""The replay's keyframes: the samples shown, a quaternion or position track per joint."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from toolkit.errors import ReplayError
from toolkit.plant.kinematics import FIXED, PRISMATIC
from toolkit.viz.meshes import import_meshcat
from toolkit.viz.replay.arm import ArmModel
from toolkit.viz.replay.scene import Scene

DEFAULT_FPS = 30.0
"""Default frame rate of a replay animation [frames/s]."""

REPLAY_SIGNALS = ("t", "q", "q_leader")
"""The only signals a replay reads (``Record.load(path, signals=REPLAY_SIGNALS)``)."""


def frame_indices(t: np.ndarray, fps: float) -> np.ndarray:
    """Record samples to show when a run is replayed at ``fps`` frames per second.

    For every frame time ``t[0] + k / fps`` (k = 0, 1, … while inside the run) the
    nearest sample is taken; repeated samples are dropped, and the last sample
    is always included so the replay ends where the run ended.

    Args:
        t: Sample times [s]. Shape (T,), non-decreasing, finite, T ≥ 1.
        fps: Frame rate [frames/s], > 0.

    Returns:
        Strictly increasing sample indices, int64, shape (F,) with
        F ≤ min(floor((t[-1] - t[0]) · fps) + 2, T): when the frames would be
        at least as many as the samples, every sample is a frame (nothing is
        allocated per frame beyond the samples present).

    Raises:
        ReplayError: ``t`` is empty, not 1-D, non-finite or decreasing, or ``fps``
            is not a positive finite number.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ReplayError(f"time must be a non-empty 1-D array, got shape {t.shape}")
    if not np.isfinite(t).all():
        raise ReplayError("time holds non-finite values")
    if np.any(np.diff(t) < 0):
        raise ReplayError("time must be non-decreasing")
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise ReplayError(f"fps must be a positive number [frames/s], got {fps!r}")
    n = math.floor((t[-1] - t[0]) * fps + 1e-9) + 1
    if n >= t.size:  # frames at least as dense as the samples: show every sample
        return np.arange(t.size, dtype=np.int64)
    targets = t[0] + np.arange(n) / fps
    hi = np.clip(np.searchsorted(t, targets, side="left"), 0, t.size - 1)
    lo = np.clip(hi - 1, 0, t.size - 1)
    idx = np.where(np.abs(t[lo] - targets) <= np.abs(t[hi] - targets), lo, hi)
    idx = np.unique(idx)
    if idx[-1] != t.size - 1:
        idx = np.append(idx, t.size - 1)
    return idx.astype(np.int64)


def build_animation(scene: Scene, record: Any, fps: float = DEFAULT_FPS) -> Any:
    """Keyframes of the run for the scene's movable joints, at ``fps``.

    Frames are the samples chosen by :func:`frame_indices`, keyed at their true
    times, so the replay runs in real time; samples where any joint position is
    non-finite (a faulted run) are left out.

    Args:
        scene: From :func:`build_scene` on the same record.
        record: The record (``t``, ``q``, optionally ``q_leader``).
        fps: Frame rate [frames/s].

    Returns:
        A ``meshcat.animation.Animation``.
    """
    mc = import_meshcat()
    Animation, AnimationClip = mc.animation.Animation, mc.animation.AnimationClip
    AnimationTrack, McPath = mc.animation.AnimationTrack, mc.path.Path

    t = np.asarray(record.t, dtype=float)
    idx = frame_indices(t, fps)
    q = np.asarray(record["q"], dtype=float)
    ql = record.signals.get("q_leader")
    ok = np.isfinite(q[idx]).all(axis=1)
    if ql is not None:
        ok &= np.isfinite(np.asarray(ql, dtype=float)[idx]).all(axis=1)
    idx = idx[ok]
    if idx.size == 0:
        raise ReplayError("the record has no sample with finite joint positions")
    frames = ((t[idx] - t[0]) * fps).tolist()
    anim = Animation(default_framerate=fps)

    def add(paths: dict[str, str], model: ArmModel, qq: np.ndarray) -> None:
        xyzquat = model.kinematics.relative_xyzquat(qq)  # (F, L, 7), in each parent's frame
        for k, (link, motion) in enumerate(zip(model.tree.names, model.tree.motions, strict=True)):
            if motion == FIXED:
                continue
            path = McPath(tuple(p for p in paths[link].split("/") if p))
            if motion == PRISMATIC:
                values = xyzquat[:, k, :3].tolist()
                track = AnimationTrack("position", "vector3", list(frames), values)
            else:
                values = xyzquat[:, k, 3:].tolist()
                track = AnimationTrack("quaternion", "quaternion", list(frames), values)
            anim.clips[path] = AnimationClip(tracks={track.name: track}, fps=fps)

    off = scene.joint_offsets
    for i, (name, model) in enumerate(zip(scene.followers, scene.models, strict=True)):
        cols = slice(off[i], off[i + 1])
        add(scene.link_paths[name], model, q[idx, cols])
        if ql is not None and scene.ghost_paths.get(name):
            add(scene.ghost_paths[name], model, np.asarray(ql, dtype=float)[idx, cols])
    return anim
