"""Record metadata schema: RunMeta, Fault, their enums, and what Record.load refuses."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from toolkit.cli import main
from toolkit.errors import RecordError
from toolkit.records import meta as mf
from toolkit.records.meta import Fault, FaultKind, RobotEntry, RunMeta, Status
from toolkit.records.record import FORMAT, Record
from toolkit.urdf_gen import TABLE2, arm_urdf_text


def good_meta() -> dict:
    """Metadata of a two-follower, four-joint run, in the form the current code writes."""
    urdf = arm_urdf_text(TABLE2[0])
    return {
        "followers": ["f1", "f2"],
        "joint_offsets": [0, 2, 4],
        "joint_names": ["a", "b", "c", "d"],
        "effort_limit": [50.0] * 4,
        "base_placements": [np.eye(4).tolist(), np.eye(4).tolist()],
        "edges": [["leader", "f1", 0.0], ["f1", "f2", 0.5]],
        "urdf": [urdf, urdf],
        "robots": [
            {"name": "f1", "source": "<text>", "urdf_dir": None, "package_dirs": []},
            {"name": "f2", "source": "<text>", "urdf_dir": None, "package_dirs": []},
        ],
        "law": "algorithm1",
        "compensate": False,
        "status": "fault",
        "partial": True,
        "fault": {
            "kind": "barrier",
            "time": 0.05,
            "follower": "f2",
            "joint": 1,
            "message": "f2 joint 2: Z1 reached its barrier",
        },
        "faults": [],
        "interrupted_by": None,
        "steps_done": 50,
        "wall_time": 0.01,
        "step": 0.001,
        "record_every": 10,
        "scenario": {"sim": {"horizon": 0.1}},
        "versions": {"numpy": np.__version__},
    }


def good_signals(T: int = 6, nv: int = 4) -> dict[str, np.ndarray]:
    t = np.arange(T) * 0.01
    return {
        "t": t,
        "q": np.zeros((T, nv)),
        "q_leader": np.zeros((T, nv)),
        "W_norm": np.zeros((T, 2)),
        "eta": np.zeros((T, 2, 3)),
        "v": np.zeros((T, 3)),
    }


def write_raw(path, meta: dict, signals: dict[str, np.ndarray] | None = None):
    """A results file written without Record.save (whatever the metadata holds)."""
    text = json.dumps({"format": FORMAT, **meta})
    arrays = {f"signal_{k}": v for k, v in (signals or good_signals()).items()}
    np.savez_compressed(path, meta_json=np.frombuffer(text.encode(), dtype=np.uint8), **arrays)
    return path


def test_current_files_load_into_typed_fields(tmp_path):
    rec = Record.load(write_raw(tmp_path / "r.npz", good_meta()))
    meta = rec.meta
    assert isinstance(meta, RunMeta)
    assert meta.status is Status.FAULT and meta.partial is True
    assert isinstance(meta.fault, Fault) and meta.fault.kind is FaultKind.BARRIER
    assert meta.fault.follower == "f2" and meta.fault.joint == 1
    assert isinstance(meta.robots[0], RobotEntry) and meta.robots[0].package_dirs == ()
    assert meta.joint_offsets == (0, 2, 4) and meta.nv == 4
    assert np.array_equal(np.array(meta.base_placements[1]), np.eye(4))
    assert meta.status == "fault" and meta.law == "algorithm1"
    assert meta.fault.kind == "barrier" and set(meta.fault.to_dict()) >= {"kind", "time", "message"}


def test_round_trip_is_exact(tmp_path):
    rec = Record(good_signals(), good_meta())
    back = Record.load(rec.save(tmp_path / "r.npz"))
    assert back.meta == rec.meta
    assert json.loads(json.dumps(back.meta.to_dict())) == back.meta.to_dict()


def test_a_minimal_old_file_still_loads(tmp_path):
    """Files with only the keys the first versions wrote load, the rest empty."""
    meta = {"followers": ["a"], "joint_offsets": [0, 2], "law": "sign", "status": "complete"}
    rec = Record.load(
        write_raw(tmp_path / "old.npz", meta, {"t": np.zeros(3), "q": np.zeros((3, 2))})
    )
    assert rec.complete and rec.meta.fault is None and rec.meta.faults == ()
    assert rec.meta.base_placements is None and rec.meta.extra == {}


def test_the_dynamics_note_is_optional_and_checked(tmp_path):
    """Why a run left the native block: absent in older files, a string when present."""
    assert Record.load(write_raw(tmp_path / "old.npz", good_meta())).meta.dynamics_note is None
    note = "sampled-data control runs on the Python path"
    meta = {**good_meta(), "dynamics": "python-aba", "dynamics_note": note}
    assert Record.load(write_raw(tmp_path / "new.npz", meta)).meta.dynamics_note == note
    with pytest.raises(RecordError, match="dynamics_note"):
        Record.load(write_raw(tmp_path / "bad.npz", {**meta, "dynamics_note": 3}))


def test_unknown_keys_are_kept_in_extra_and_written_back(tmp_path):
    """A field of a newer version (e.g. a law's declared signals) survives a round trip."""
    meta = {**good_meta(), "future_flag": True, "diagnostics": ["s_hat", "theta"]}
    rec = Record.load(write_raw(tmp_path / "new.npz", meta))
    assert rec.meta.extra == {"future_flag": True, "diagnostics": ["s_hat", "theta"]}
    assert rec.meta.extra["diagnostics"] == ["s_hat", "theta"]
    back = Record.load(rec.save(tmp_path / "again.npz"))
    assert back.meta.extra == rec.meta.extra


def test_the_law_fields_are_checked(tmp_path):
    signals = [{"name": "sat", "unit": "-", "doc": "share of the switching gain"}]
    meta = {**good_meta(), "model_based": True, "barrier": False, "law_signals": signals}
    meta["nominal"] = [{"follower": "f1", "model": "own description"}]
    rec = Record.load(write_raw(tmp_path / "law.npz", meta))
    assert rec.meta.model_based is True and rec.meta.law_signals[0]["name"] == "sat"
    for key, bad in (("model_based", "yes"), ("law_signals", [{"name": 1}]), ("barrier", 2)):
        with pytest.raises(RecordError, match=key):
            Record.load(write_raw(tmp_path / f"bad_{key}.npz", {**good_meta(), key: bad}))


def _bad_meta(key, value):
    meta = good_meta()
    if "." in key:
        outer, inner = key.split(".")
        if isinstance(meta[outer], list):  # the first entry's field
            meta[outer] = [{**meta[outer][0], inner: value}, *meta[outer][1:]]
        else:
            meta[outer] = {**meta[outer], inner: value}
    else:
        meta[key] = value
    return meta


BAD = [
    ("base_placements", "strings", [["1", "0", "0", "0"]] * 4, "base_placements"),
    ("base_placements", "nan", [[[math.nan] * 4] * 4] * 2, "base_placements[0][0][0]"),
    ("base_placements", "3x3", [np.eye(3).tolist()] * 2, "base_placements[0]"),
    ("base_placements", "one", [np.eye(4).tolist()], "base_placements"),
    ("joint_offsets", "strings", ["0", "2", "4"], "joint_offsets[0]"),
    ("joint_offsets", "decreasing", [0, 3, 2], "joint_offsets"),
    ("joint_offsets", "short", [0, 4], "joint_offsets"),
    ("robots", "string", "ur5", "robots"),
    ("robots", "list of strings", ["ur5", "ur5"], "robots[0]"),
    ("robots.package_dirs", "string", "/etc", "robots[0].package_dirs"),
    ("urdf", "number", 5, "urdf"),
    ("followers", "numbers", [1, 2], "followers[0]"),
    ("status", "unknown", "exploded", "status"),
    ("fault.kind", "unknown", "meltdown", "fault.kind"),
    ("fault.time", "nan", math.nan, "fault.time"),
    ("fault", "string", "diverged", "fault"),
    ("faults", "object", {"kind": "plant"}, "faults"),
    ("edges", "pairs", [["leader", "f1"]], "edges[0]"),
    ("step", "negative", -0.001, "step"),
    ("compensate", "string", "yes", "compensate"),
    ("effort_limit", "short", [1.0], "effort_limit"),
]


@pytest.mark.parametrize(
    ("key", "what", "value", "field"), BAD, ids=[f"{b[0]}-{b[1]}" for b in BAD]
)
def test_mistyped_metadata_is_refused_naming_the_field(key, what, value, field, tmp_path):
    meta = _bad_meta(key, value)
    path = write_raw(tmp_path / "bad.npz", meta)
    with pytest.raises(RecordError) as err:
        Record.load(path)
    assert repr(field)[1:-1] in str(err.value), str(err.value)


@pytest.mark.parametrize(
    ("signal", "shape", "match"),
    [
        ("q", (6, 3), "'q' has shape"),  # narrower than the followers' joints
        ("q_leader", (6, 5), "'q_leader' has shape"),
        ("W_norm", (6, 3), "'W_norm'"),
        ("q", (5, 4), "expected 6 samples"),
        ("t", (6, 2), "'t' must be 1-D"),
    ],
)
def test_signals_that_disagree_with_the_metadata_are_refused(signal, shape, match, tmp_path):
    sig = good_signals()
    sig[signal] = np.zeros(shape)
    with pytest.raises(RecordError, match=match):
        Record.load(write_raw(tmp_path / "bad.npz", good_meta(), sig))


def test_event_tables_are_1d_of_any_length(tmp_path):
    """``packet_*`` and ``tick_*`` signals are per packet / per tick, not per sample."""
    sig = good_signals()
    sig["packet_send"] = np.arange(11) * 0.1
    sig["packet_recv"] = np.full(11, np.nan)
    sig["packet_edge"] = np.zeros(11, dtype=np.int64)
    sig["tick_missed"] = np.zeros(3)
    sig["tick_release"] = np.zeros(0)
    rec = Record.load(Record(sig, good_meta()).save(tmp_path / "ev.npz"))
    assert rec["packet_send"].shape == (11,) and rec["tick_release"].shape == (0,)
    assert rec["packet_edge"].dtype.kind == "i"
    for name in ("packet_send", "tick_start"):
        bad = {**good_signals(), name: np.zeros((6, 2))}
        with pytest.raises(RecordError, match=f"'{name}'.*event table is 1-D"):
            Record(bad, good_meta())
    with pytest.raises(RecordError, match="expected 6 samples"):  # other names stay time-major
        Record({**good_signals(), "packets": np.zeros(11)}, good_meta())


def test_non_finite_time_is_refused(tmp_path):
    sig = good_signals()
    sig["t"] = np.array([0.0, 0.01, np.nan, 0.03, 0.04, 0.05])
    with pytest.raises(RecordError, match="finite"):
        Record.load(write_raw(tmp_path / "bad.npz", good_meta(), sig))


@pytest.mark.parametrize(
    ("key", "value"),
    [("base_placements", [["a"] * 4] * 4), ("robots", "ur5"), ("joint_offsets", ["0", "4"])],
)
def test_replay_of_mistyped_metadata_is_a_one_line_error(key, value, tmp_path, capsys):
    path = write_raw(tmp_path / "bad.npz", {**good_meta(), key: value})
    rc = main(["replay", str(path), "--html", str(tmp_path / "r.html")])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and key in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r.html").exists()


def test_records_built_in_memory_are_checked_too():
    with pytest.raises(RecordError, match="joint_offsets"):
        Record(good_signals(), {**good_meta(), "joint_offsets": [0, 2]})
    with pytest.raises(RecordError, match="extra"):
        Record(good_signals(), {**good_meta(), "mystery": object()})


# ------------------------------------------------------------- the field checkers


def test_scalars_are_checked_and_named():
    assert mf._str("a", "law") == "a"
    assert mf._bool(True, "sampled") is True
    assert mf._int(3, "steps_done") == 3
    assert mf._float(2, "step") == 2.0
    for check, value in ((mf._str, 1), (mf._bool, 1), (mf._int, True), (mf._int, -1)):
        with pytest.raises(RecordError, match="metadata field 'x'"):
            check(value, "x")
    with pytest.raises(RecordError):
        mf._float(math.nan, "x")
    with pytest.raises(RecordError):
        mf._positive_step(0.0, "step")


def test_nullable_checkers_pass_none():
    check = mf._check(mf._bool)["check"]
    assert check(None, "x") is None
    strict = mf._check(mf._bool, nullable=False)["check"]
    with pytest.raises(RecordError):
        strict(None, "x")


def test_offsets_and_placements():
    assert mf._offsets([0, 2, 5], "joint_offsets") == (0, 2, 5)
    with pytest.raises(RecordError):
        mf._offsets([0, 3, 2], "joint_offsets")
    eye = [[1.0 if i == j else 0.0 for j in range(4)] for i in range(4)]
    assert mf._placements([eye], "base_placements")[0][0] == (1.0, 0.0, 0.0, 0.0)
    with pytest.raises(RecordError):
        mf._placements([[["a"] * 4] * 4], "base_placements")


def test_free_form_json_is_bounded_in_depth():
    assert mf._json({"a": [1, 2.0, None, "s"]}, "extra") == {"a": [1, 2.0, None, "s"]}
    deep: object = 0
    for _ in range(mf.MAX_EXTRA_DEPTH + 2):
        deep = [deep]
    with pytest.raises(RecordError, match="nested more than"):
        mf._json(deep, "extra")


# ----------------------------------------------------------------------------- bounds, tables


def _scan(text: bytes, size: int) -> mf.JsonScan:
    scan = mf.JsonScan("doc")
    for i in range(0, len(text), size):
        scan.feed(text[i : i + size])
    return scan


@pytest.mark.parametrize("size", [1, 2, 3, 5, 1 << 20])
def test_the_scan_counts_outside_strings_whatever_the_chunks(size):
    doc = {"a\\": ['[{,"', "\\", '\\"]', [[], {}]], "b": [1, 2.5, None, {"c": "}}],,"}]}
    text = json.dumps(doc).encode()
    scan = _scan(text, size)
    # containers: the object, a, its [[], {}] and the two inside, b, {"c"}
    assert (scan.max_seen, scan.containers, scan.depth, scan.in_string) == (4, 7, 0, False)
    same = {"s": ["s", "s", "s", [[], {}]], "t": [1, 2.5, None, {"u": "s"}]}  # no string commas
    assert scan.commas == json.dumps(same).count(",")


@pytest.mark.parametrize(
    ("text", "what"),
    [
        (b"[" * (mf.MAX_META_DEPTH + 1), "levels of nesting"),
        (b"[" + b"[]," * mf.MAX_META_CONTAINERS, "lists and objects"),
        (b"[" + b"1," * mf.MAX_META_VALUES, "JSON values"),
    ],
)
def test_the_scan_refuses_naming_the_limit_and_the_figure(text, what):
    with pytest.raises(
        RecordError, match=rf"doc: refused, its metadata holds at least [\d,]+ {what}"
    ):
        _scan(text, 1 << 18)


def test_unknown_keys_are_capped():
    meta = {"followers": ["a"], "joint_offsets": [0, 2]}
    meta |= {f"k{i}": i for i in range(mf.MAX_EXTRA_KEYS + 1)}
    with pytest.raises(RecordError, match=rf"{mf.MAX_EXTRA_KEYS + 1} keys the schema"):
        RunMeta.from_dict(meta)


def test_a_shared_table_is_checked_once_written_once_and_shared_after_loading():
    table = [0.5 + i for i in range(mf.TABLE_MIN_LENGTH)]
    edges = [{"from": "leader", "to": "a", "delay": {"times": table}} for _ in range(5)]
    meta = RunMeta.from_dict(
        {"followers": ["a"], "joint_offsets": [0, 2], "channel": {"edges": edges}}
    )
    checked = meta.extra["channel"]["edges"]
    assert checked[0]["delay"]["times"] is checked[4]["delay"]["times"]
    plain = meta.to_dict()
    written, tables = mf.extract_tables(plain)
    assert len(tables) == 1 and tables[0].tolist() == table
    assert written["channel"]["edges"][2]["delay"]["times"] == {mf.TABLE_REF: 0}
    back = mf.restore_tables(json.loads(json.dumps(written)), {0: tables[0]}.get)
    assert (
        back["channel"]["edges"][1]["delay"]["times"]
        is back["channel"]["edges"][3]["delay"]["times"]
    )
    assert RunMeta.from_dict(back) == meta
    # equal content in distinct lists is written once too; short or integer lists stay
    twice, tables = mf.extract_tables({"a": list(table), "b": list(table), "c": [1] * 2000})
    assert len(tables) == 1 and twice["c"] == [1] * 2000
    with pytest.raises(RecordError, match="names a table the file does not hold"):
        mf.restore_tables({"x": {mf.TABLE_REF: 3}}, {0: tables[0]}.get)
