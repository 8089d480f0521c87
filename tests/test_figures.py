"""Figures drawn from synthetic records: files, PNG validity, partial runs (decimation and
the other drawing helpers: ``test_plotting.py``; quick looks: ``test_quicklook.py``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toolkit.claims import PAPER_THRESHOLDS
from toolkit.records.record import Record
from toolkit.viz import figures
from toolkit.viz.figures import (
    FIGURES,
    chatters,
    follower_file_names,
    plot_observer_error,
    plot_torques,
    plot_tracking,
    plot_weights,
    plot_z1,
    plot_z2,
    write_figures,
)
from toolkit.viz.plotting import color

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ROOT = Path(__file__).resolve().parents[1]


def make_record(
    joints: tuple[int, ...] = (2, 2, 3),
    T: int = 6001,
    horizon: float = 30.0,
    status: str = "complete",
    names: list[str] | None = None,
) -> Record:
    """Sinusoidal team record: followers with ``joints[i]`` joints each."""
    t = np.linspace(0.0, horizon, T)
    offsets = np.concatenate([[0], np.cumsum(joints)]).astype(int)
    nv = int(offsets[-1])
    col = np.arange(nv)
    # Leader output per joint index: followers of the same arm share it.
    joint_of_col = np.concatenate([np.arange(p) for p in joints])
    q_leader = np.pi / 2 + np.pi / 6 * np.sin(0.1 * np.pi * t[:, None] + joint_of_col)
    decay = np.exp(-(0.5 + 0.1 * col) * t[:, None])
    Z1 = 0.8 * decay * np.cos(2.0 * t[:, None] + col) + 0.01 * np.sin(5.0 * t[:, None])
    q_r = q_leader + 0.05 * decay
    q = q_r + Z1
    qd = np.gradient(q, t, axis=0)
    chatter = np.where(np.arange(T) % 2 == 0, 1.0, -1.0)[:, None]
    tau_cmd = 60.0 * decay + 5.0 * np.sin(t[:, None]) + 3.0 * chatter
    tau = np.clip(tau_cmd, -50.0, 50.0)
    k0 = 15.0 * np.exp(-(0.8 - 0.1 * col) * t[:, None])
    signals = {
        "t": t,
        "q": q,
        "qd": qd,
        "q_leader": q_leader,
        "q_r": q_r,
        "Z1": Z1,
        "Z2": qd - np.gradient(q_r, t, axis=0),
        "r": np.gradient(q_r, t, axis=0),
        "tau_cmd": tau_cmd,
        "tau": tau,
        "tau_tv": np.cumsum(np.abs(np.diff(tau, axis=0, prepend=tau[:1])), axis=0),
        "ka": q_r - (1.8 + k0),
        "kb": (2.2 + k0) - q_r,
        "W_norm": np.log1p(t)[:, None] * (1 + np.arange(len(joints)))[None, :],
        "v": np.c_[np.sin(t), np.cos(t), np.ones_like(t)],
    }
    signals["eta"] = signals["v"][:, None, :] + np.exp(-t)[:, None, None] * np.ones(
        (1, len(joints), 3)
    )
    # Make the envelope contain Z1 as in a run that satisfies the constraint.
    signals["ka"] = np.abs(signals["ka"]) + np.abs(Z1) + 0.1
    signals["kb"] = np.abs(signals["kb"]) + np.abs(Z1) + 0.1
    meta = {
        "followers": names or [f"f{i + 1}" for i in range(len(joints))],
        "joint_offsets": offsets.tolist(),
        "law": "algorithm2",
        "compensate": True,
        "status": status,
        "fault": None,
        "effort_limit": [50.0] * nv,
    }
    return Record(signals, meta)


def truncate(record: Record, T: int, status: str) -> Record:
    signals = {k: v[:T] for k, v in record.signals.items()}
    t_end = float(signals["t"][-1]) if T else 0.0
    fault = {"kind": "non_finite", "time": t_end, "message": "diverged"}
    return Record(signals, record.meta.replace(status=status, fault=fault))


def assert_pngs(paths: list[Path]) -> None:
    for p in paths:
        assert p.is_file(), p
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC, p
        assert len(data) > 5_000, (p, len(data))


# --------------------------------------------------------------------------- write_figures


def test_write_figures_heterogeneous_team(tmp_path: Path) -> None:
    rec = make_record((2, 2, 3))
    paths = write_figures(rec, tmp_path / "figs", prefix="run_")
    assert [p.name for p in paths] == [f"run_{s}.png" for s in FIGURES]
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == sorted(p.name for p in paths)
    assert_pngs(paths)


@pytest.mark.parametrize(("fmt", "magic"), [("svg", b"<?xml"), ("pdf", b"%PDF")])
def test_write_figures_in_paper_formats(tmp_path: Path, fmt: str, magic: bytes) -> None:
    paths = write_figures(make_record((2,), T=400), tmp_path, fmt=fmt)
    assert [p.suffix for p in paths] == [f".{fmt}"] * len(FIGURES)
    assert all(p.read_bytes().startswith(magic) for p in paths)


def test_unknown_format_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="png"):
        write_figures(make_record((2,), T=100), tmp_path, fmt="jpeg")


def test_write_figures_partial_record(tmp_path: Path) -> None:
    rec = truncate(make_record((2, 2, 3)), 1234, "fault")
    assert not rec.complete
    paths = write_figures(rec, tmp_path)
    assert len(paths) == len(FIGURES)
    assert_pngs(paths)
    assert "(partial: fault)" in plot_z1(rec).get_suptitle()


def test_record_without_samples_gives_no_figure(tmp_path: Path) -> None:
    assert write_figures(truncate(make_record((2,)), 0, "interrupted"), tmp_path) == []


def test_missing_signals_skip_their_figures(tmp_path: Path) -> None:
    rec = make_record((2,), T=300)
    del rec.signals["eta"], rec.signals["W_norm"]
    assert [p.stem for p in write_figures(rec, tmp_path)] == ["tracking", "z1", "z2", "torques"]


def test_follower_names_sanitised() -> None:
    rec = make_record((1, 1, 1), T=300, names=["arm/1", "arm 1", "ur5 (left)"])
    assert follower_file_names(rec) == ["arm_1", "arm_1_2", "ur5_left"]


# --------------------------------------------------------------------------- single figures


def _legend_labels(fig) -> list[str]:
    return [t.get_text() for lg in fig.legends for t in lg.get_texts()]


def test_every_figure_has_title_units_and_a_legend_outside_the_axes() -> None:
    rec = make_record((2, 3), T=2000)
    for stem in FIGURES:
        fig = figures.render(rec, stem)
        assert fig.get_suptitle()
        visible = [ax for ax in fig.axes if ax.get_visible()]
        assert all("[" in ax.get_ylabel() and "]" in ax.get_ylabel() for ax in visible)
        assert any(ax.get_xlabel() == "time [s]" for ax in visible)
        assert fig.legends and not any(ax.get_legend() for ax in visible)  # never over the data


def test_one_panel_per_joint_index_labelled_plainly() -> None:
    rec = make_record((2, 3), T=500)
    fig = plot_z1(rec)
    titles = [ax.get_title(loc="left") for ax in fig.axes if ax.get_visible()]
    assert titles == ["joint 1", "joint 2", "joint 3"]
    assert rec.joint_label(1, 0) == "f2, joint 1"


def test_leader_drawn_once_when_shared_and_in_the_follower_colour_otherwise() -> None:
    shared = make_record((2, 2), T=500)
    shared.signals["q_leader"][:, 2:4] = shared.signals["q_leader"][:, 0:2]
    ax = plot_tracking(shared).axes[0]
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert labels == ["f1", "f2", "leader"]
    own = make_record((2, 2), T=500)
    own.signals["q_leader"][:, 2:4] += 0.3  # f2 has its own leader curve
    ax = plot_tracking(own).axes[0]
    by_label = {ln.get_label(): ln for ln in ax.get_lines()}
    assert by_label["leader of f2"].get_color() == by_label["f2"].get_color() == color(1)
    assert by_label["leader of f1"].get_color() == color(0)


def test_z1_is_log_scale_with_barrier_and_thresholds() -> None:
    rec = make_record((2, 2), T=3000, horizon=20.0)
    fig = plot_z1(rec, PAPER_THRESHOLDS)
    ax1, ax2 = [ax for ax in fig.axes if ax.get_visible()]
    assert ax1.get_yscale() == "log"
    # the steady-state error is inside the axis range, not squashed by the transient
    lo, hi = ax1.get_ylim()
    z_end = np.abs(rec["Z1"][-300:, 0]).max()
    assert lo < z_end < hi

    # thresholds start at 3 s: 0.1 rad on every joint, 0.05 rad only on joint 2
    def levels(ax):
        return sorted(round(float(c.get_segments()[0][0][1]), 6) for c in ax.collections
                      if c.get_label().startswith("paper"))  # fmt: skip

    assert levels(ax1) == [0.1]
    assert levels(ax2) == [0.05, 0.1]
    assert "paper: |Z1| < 0.1 rad for t ≥ 3 s" in _legend_labels(fig)
    z2 = plot_z2(rec, PAPER_THRESHOLDS)
    assert next(c.get_label() for c in z2.axes[0].collections).startswith("paper: Z_i2 < 0.05")


def test_z1_envelope_is_an_upper_bound_of_the_samples() -> None:
    rec = make_record((2,), T=20001)
    line = plot_z1(rec).axes[0].get_lines()[0]
    t, y = line.get_xdata(), line.get_ydata()
    z = np.abs(rec["Z1"][:, 0])
    # every sample lies below its bucket's plotted maximum
    idx = np.searchsorted(t, rec.t, side="right") - 1
    assert np.all(z <= y[idx] + 1e-15)
    assert len(t) <= figures.plotting.BUCKETS


def test_chattering_torque_gets_bands_and_a_zoom_column() -> None:
    rec = make_record((2, 2), T=4000)  # tau_cmd alternates every sample: chatter
    assert chatters(rec)
    fig = plot_torques(rec)
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == 4  # 2 joints x (full run, zoom)
    assert "zoom" in visible[1].get_title(loc="left")
    lo, hi = visible[1].get_xlim()
    assert hi - lo == pytest.approx(figures.ZOOM_SPAN)
    assert len(visible[0].collections) >= 2  # one band per follower
    smooth = make_record((2, 2), T=4000)
    smooth.signals["tau"] = np.clip(60 * np.exp(-smooth.t)[:, None] * np.ones((1, 4)), -50, 50)
    assert not chatters(smooth)
    assert len([ax for ax in plot_torques(smooth).axes if ax.get_visible()]) == 2


def test_torques_show_saturation_limit() -> None:
    rec = make_record((2, 2), T=1000)
    ax = plot_torques(rec).axes[0]
    flat = [ln for ln in ax.get_lines() if np.ptp(ln.get_ydata()) == 0]
    assert sorted(float(ln.get_ydata()[0]) for ln in flat) == [-50.0, 50.0]


def test_weights_and_observer_figures() -> None:
    rec = make_record((2, 3), T=1000)
    ax = plot_weights(rec).axes[0]
    assert [ln.get_label() for ln in ax.get_lines()] == ["f1", "f2"]
    np.testing.assert_allclose(ax.get_lines()[1].get_ydata()[-1], rec["W_norm"][-1, 1])
    ax = plot_observer_error(rec).axes[0]
    assert ax.get_yscale() == "log"
    # ||eta_i - v|| = sqrt(3) e^{-t}
    y0 = ax.get_lines()[0].get_ydata()[0]
    assert y0 == pytest.approx(np.sqrt(3), rel=1e-9)


@pytest.mark.parametrize("joint", [3, -1])
def test_bad_indices_raise(joint) -> None:
    with pytest.raises(ValueError):
        make_record((2, 3), T=100).followers_with_joint(joint)


def test_import_does_not_load_matplotlib() -> None:
    code = "import sys, toolkit.viz.figures; print('matplotlib' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"
