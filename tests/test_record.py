"""Results files: round trip, atomic writes, and refusal of pickled content."""

from __future__ import annotations

import io
import itertools
import json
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


# ----------------------------------------------------------------------------- metadata bounds


def write_list_bomb(path, size: int = 127 * 2**20):
    """A results file of about 150 kB whose metadata is ``size`` bytes of ``[[],[],...]``
    (written in pieces: the text never sits in memory)."""
    from numpy.lib import format as npy_format

    head = b'{"format": "elteam-record/1", "followers": ["a"], "joint_offsets": [0, 2], "x": ['
    tail = b"[]]}"
    n = (size - len(head) - len(tail)) // 3
    piece = b"[]," * 2**16
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as zf:
        for name, value in (("signal_t", np.zeros(1)), ("signal_q", np.zeros((1, 2)))):
            with zf.open(f"{name}.npy", "w") as member:
                npy_format.write_array(member, value)
        header = {"descr": "|u1", "fortran_order": False, "shape": (len(head) + 3 * n + 4,)}
        with zf.open("meta_json.npy", "w", force_zip64=True) as member:
            npy_format.write_array_header_1_0(member, header)
            member.write(head)
            for _ in range(n // 2**16):
                member.write(piece)
            member.write(b"[]," * (n % 2**16) + tail)
    return path


BOMB_CHILD = """
import sys
from toolkit.errors import RecordError
from toolkit.records.record import Record

def peak():  # [kB]: this process's own high-water mark (ru_maxrss keeps the parent's at exec)
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:"))

before = peak()
try:
    Record.load(sys.argv[1])
except RecordError as exc:
    print(exc)
print((peak() - before) // 1024)
"""


def test_a_nested_list_bomb_is_refused_before_it_is_parsed(tmp_path):
    """150 kB of compressed ``[[],[],...]`` once made ``json.loads`` build 5 GB of lists."""
    import subprocess
    import sys

    path = write_list_bomb(tmp_path / "bomb.npz")
    assert path.stat().st_size < 400_000
    out = subprocess.run(
        [sys.executable, "-c", BOMB_CHILD, str(path)], capture_output=True, text=True, check=True
    )
    message, grown_mib = out.stdout.strip().splitlines()
    assert "refused" in message and "lists and objects (at most 1,000,000)" in message
    assert int(grown_mib) < 64  # peak RSS: nothing of the 127 MiB text was built


@pytest.mark.parametrize(
    ("text", "limit"),
    [
        (b"[" * 40 + b"]" * 40, "levels of nesting (at most 36)"),
        (b"[" + b"0," * 4_000_001 + b"0]", "JSON values (at most 4,000,000)"),
    ],
)
def test_metadata_too_deep_or_too_many_values_is_refused_naming_the_limit(tmp_path, text, limit):
    rec = _record()
    path = rec.save(tmp_path / "r.npz")
    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist() if n != "meta_json.npy"}
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.frombuffer(text, dtype=np.uint8))
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, data in {**members, "meta_json.npy": buf.getvalue()}.items():
            zf.writestr(name, data)
    with pytest.raises(RecordError, match=r"refused, its metadata holds at least [\d,]+ ") as err:
        Record.load(path)
    assert limit in str(err.value)


def table_delay_scenario(edges: int = 22, points: int = 300_000):
    """A team of 11 two-joint arms on 22 edges, all with one 300 000-point table delay."""
    from pathlib import Path

    from toolkit.scenario import parse_scenario

    urdf = str(Path(__file__).resolve().parents[1] / "urdf" / "follower_1.urdf")
    names = [f"f{i}" for i in range(11)]
    pairs = [["leader", f] for f in names] + [list(p) for p in itertools.pairwise(names)]
    pairs = [*pairs, ["f0", "f10"], ["f1", "f9"]][:edges]
    times = (np.arange(points) * 1e-3).tolist()
    delays = (0.01 + 1e-3 * (np.arange(points) % 7) / 7).tolist()
    data = {
        "name": "tables",
        "sim": {"horizon": 0.01, "step": 0.002},
        "followers": [{"name": f, "urdf": urdf, "q0": [0.5, 0.1]} for f in names],
        "graph": {"delay": {"kind": "table", "times": times, "delays": delays}, "edges": pairs},
        "leader": {"S": [[0, 1], [-1, 0]], "v0": [0, 1], "F": [[0, 0.5], [0.1, 0.0]]},
        "constraint": {
            "kind": "envelope",
            "ka": {"offset": 1.0, "amplitude": 2.0, "rate": 1.0},
            "kb": {"offset": 1.0, "amplitude": 2.0, "rate": 1.0},
        },
        "controller": {"laws": ["algorithm2"]},
    }
    return parse_scenario(data)


def test_a_long_table_delay_on_every_edge_is_written_once_and_loads_again(tmp_path):
    """Copied into each of 22 edges (twice), the table once made 244 MiB of metadata that
    ``Record.load`` refused."""
    from toolkit.sim.loop import run_once

    rec = run_once(table_delay_scenario())
    path = rec.save(tmp_path / "tables.npz")
    assert path.stat().st_size < 8 * 2**20
    with zipfile.ZipFile(path) as zf:
        tables = sorted(n for n in zf.namelist() if n.startswith("table_"))
        assert tables == ["table_0.npy", "table_1.npy"]  # times and delays, once each
        assert zf.getinfo("meta_json.npy").file_size < 2**20
    back = Record.load(path)
    edges = back.meta.extra["channel"]["edges"]
    assert len(edges) == 22 and len(edges[0]["delay"]["times"]) == 300_000
    assert edges[0]["delay"]["times"] is edges[21]["delay"]["times"]  # one list, shared
    graph = back.meta.scenario["graph"]["edges"]
    assert graph[3]["delay"]["delays"] == rec.meta.scenario["graph"]["edges"][3]["delay"]["delays"]
    assert back.meta == rec.meta


def _format_of(path) -> str:
    with zipfile.ZipFile(path) as zf, zf.open("meta_json.npy") as fh:
        return json.loads(np.lib.format.read_array(fh).tobytes())["format"]


def test_a_file_with_shared_tables_says_so_in_its_format(tmp_path):
    """A reader from before the tables refuses such a file instead of reading a reference
    ``{"elteam_table": k}`` as the table; a file without tables keeps the old format."""
    from toolkit.records.record import FORMAT, FORMAT_TABLES
    from toolkit.sim.loop import run_once

    with_tables = run_once(table_delay_scenario(points=2000)).save(tmp_path / "t.npz")
    assert _format_of(with_tables) == FORMAT_TABLES
    plain = _team_record().save(tmp_path / "plain.npz")
    assert _format_of(plain) == FORMAT
    assert Record.load(with_tables).meta.extra["channel"]["edges"][0]["delay"]["times"]
