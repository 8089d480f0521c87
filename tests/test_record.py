"""Results files: round trip, atomic writes, and refusal of pickled content."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest

from toolkit.errors import RecordError
from toolkit.records import record as record_module
from toolkit.records.record import Record
from toolkit.viz.quicklook import plot_signal


def _record() -> Record:
    t = np.linspace(0, 1, 11)
    sig = {"t": t, "q": np.c_[np.sin(t), np.cos(t)], "W_norm": t[:, None] * 2}
    meta = {
        "followers": ["a"],
        "joint_offsets": [0, 2],
        "law": "algorithm1",
        "compensate": False,
        "status": "complete",
        "fault": None,
    }
    return Record(sig, meta)


def test_round_trip_keeps_signals_and_meta(tmp_path):
    rec = _record()
    path = rec.save(tmp_path / "r.npz")
    back = Record.load(path)
    assert back.meta == rec.meta
    for k, v in rec.signals.items():
        np.testing.assert_array_equal(back[k], v)
    assert back.follower_signal("q", 0).shape == (11, 2)
    assert back.complete


def test_results_file_is_a_deflated_npz_numpy_reads(tmp_path):
    rec = _record()
    path = rec.save(tmp_path / "r.npz")
    with zipfile.ZipFile(path) as zf:
        infos = zf.infolist()
    assert {i.filename for i in infos} == {f"signal_{k}.npy" for k in rec.signals} | {
        "meta_json.npy"
    }
    assert all(i.compress_type == zipfile.ZIP_DEFLATED for i in infos)
    with np.load(path, allow_pickle=False) as data:
        for k, v in rec.signals.items():
            np.testing.assert_array_equal(data[f"signal_{k}"], v)


def test_save_leaves_no_temporary_file(tmp_path):
    _record().save(tmp_path / "r.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npz"]


def test_failed_save_keeps_previous_file_intact(tmp_path, monkeypatch):
    path = _record().save(tmp_path / "r.npz")
    before = path.read_bytes()

    def torn(fh, arrays):
        fh.write(b"PK\x03\x04 half an archive")
        raise OSError("disk full")

    monkeypatch.setattr(record_module, "write_npz", torn)
    with pytest.raises(OSError):
        _record().save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npz"]


def test_pickled_object_is_refused_without_unpickling(tmp_path):
    path = tmp_path / "evil.npz"
    marker = tmp_path / "pwned"

    class Boom:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    meta = np.frombuffer(b'{"format": "elteam-record/1"}', dtype=np.uint8)
    np.savez(path, meta_json=meta, signal_q=np.array([Boom()], dtype=object))
    with pytest.raises(RecordError, match="non-numeric"):
        Record.load(path)
    assert not marker.exists()


def test_garbage_and_missing_files_are_refused(tmp_path):
    with pytest.raises(RecordError, match="no such"):
        Record.load(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(RecordError):
        Record.load(junk)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("other.npy", b"")
    nometa = tmp_path / "nometa.npz"
    np.savez(nometa, x=np.zeros(3))
    with pytest.raises(RecordError, match="metadata"):
        Record.load(nometa)


def test_wrong_format_tag_is_refused(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, meta_json=np.frombuffer(b'{"format": "x/9"}', dtype=np.uint8))
    with pytest.raises(RecordError, match="format"):
        Record.load(path)


def _team_record() -> Record:
    t = np.linspace(0, 1, 5)
    nv = 3  # follower a: 2 joints, b: 1
    q = t[:, None] + np.arange(nv)[None, :]
    sig = {"t": t, "q": q, "tau": 2 * q, "W_norm": np.c_[t, 10 * t], "v": np.c_[t, t]}
    meta = {
        "followers": ["a", "b"],
        "joint_offsets": [0, 2, 3],
        "joint_names": ["a/shoulder", "a/elbow", "b/joint_1"],
        "law": "algorithm1",
        "compensate": False,
        "status": "complete",
        "fault": None,
    }
    return Record(sig, meta)


def test_to_pandas_is_long_with_joint_names():
    pd = pytest.importorskip("pandas")
    df = _team_record().to_pandas()
    assert len(df) == 5 * 3
    assert list(df.columns) == ["t", "follower", "joint", "joint_index", "q", "tau", "W_norm"]
    row = df[(df.follower == "a") & (df.joint == "elbow")].iloc[-1]
    assert row.t == 1.0 and row.q == 2.0 and row.tau == 4.0 and row.joint_index == 2
    assert (df[df.follower == "b"].W_norm.to_numpy() == 10 * np.linspace(0, 1, 5)).all()
    wide = df.pivot_table(index="t", columns=["follower", "joint"], values="q", observed=True)
    assert wide.shape == (5, 3)
    assert isinstance(df.follower.dtype, pd.CategoricalDtype)
    with pytest.raises(KeyError, match="not per joint"):
        _team_record().to_pandas(["v"])


def test_plot_quick_look():
    fig = plot_signal(_team_record(), "q")
    assert [ax.get_title(loc="left") for ax in fig.axes if ax.get_visible()] == [
        "joint 1",
        "joint 2",
    ]
