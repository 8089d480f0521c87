"""Hostile input: URDFs with entities, poisoned results files, absurd scenarios.

A secret file is stood in for by a named pipe (:class:`ReadWatch`) that notices
any attempt to open it for reading, from Python or from C (libxml2, urdfdom).
Every path that reads a URDF must refuse the hostile ones without opening it and
without handing the text to Pinocchio. See also ``test_meshes.py`` (mesh paths
outside the allowed roots), ``test_record.py`` (a pickled signal) and
``test_replay_server.py`` and ``test_replay_scene.py`` (loopback-only servers, a plain DOCTYPE
in a replayed URDF).
"""

from __future__ import annotations

import base64
import copy
import errno
import io
import json
import os
import threading
import time
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pinocchio
import pytest
from numpy.lib import format as npy_format

from toolkit.cli import main
from toolkit.errors import RecordError, RobotModelError, ScenarioError, ToolkitError
from toolkit.plant.robot import load_robot
from toolkit.plant.sources import resolve_robot
from toolkit.records.record import Record
from toolkit.scenario import load_scenario, parse_scenario
from toolkit.sim.loop import build, run_once
from toolkit.urdf_gen import TABLE2, arm_urdf_text
from toolkit.viz.meshes import MeshPathError, resolve_mesh_uri

SECRET = b"CANARY-7f3a-do-not-leak"


class ReadWatch:
    """A named pipe standing in for a secret file; notes whoever opens it to read.

    A reader blocks in ``open`` until a writer comes; the watcher thread is that
    writer: it hands over :data:`SECRET` and notes the access, so nothing hangs.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        os.mkfifo(path)
        self.opened = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_NONBLOCK)
            except OSError as exc:  # ENXIO: nobody has it open for reading
                if exc.errno != errno.ENXIO:
                    raise
                time.sleep(0.002)
                continue
            self.opened.set()
            try:
                os.write(fd, SECRET)
            except BrokenPipeError:
                pass
            finally:
                os.close(fd)
            time.sleep(0.01)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


@pytest.fixture
def watch(tmp_path):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no named pipes on this platform")
    w = ReadWatch(tmp_path / "secret.txt")
    yield w
    w.close()


@pytest.fixture
def pinocchio_calls(monkeypatch):
    """Every text handed to Pinocchio's URDF parsers (the calls still go through)."""
    calls: list[str] = []
    for name in ("buildModelFromXML", "buildModelFromUrdf"):
        original = getattr(pinocchio, name)

        def spy(arg, *rest, _original=original, **kw):
            calls.append(str(arg))
            return _original(arg, *rest, **kw)

        monkeypatch.setattr(pinocchio, name, spy)
    return calls


def _utf7(text: str) -> str:
    """``text`` with every ``<!`` written in UTF-7 base64: ``+ADwAIQ-``."""
    chunk = base64.b64encode("<!".encode("utf-16-be")).decode().rstrip("=")
    return text.replace("+", "+-").replace("<!", f"+{chunk}-")


def _laughs(levels: int = 9) -> tuple[str, str]:
    decls = ['<!ENTITY lol0 "lol">']
    for k in range(1, levels + 1):
        decls.append(f'<!ENTITY lol{k} "{f"&lol{k - 1};" * 10}">')
    return "<!DOCTYPE robot [" + "".join(decls) + "]>", f"&lol{levels};"


def hostile(kind: str, secret: Path) -> str:
    """A valid follower URDF carrying one kind of entity attack on ``secret``."""
    body = arm_urdf_text(TABLE2[0]).split("?>", 1)[1]  # without the XML declaration
    uri = secret.as_uri()
    if kind == "external_entity":
        dtd, ref = f'<!DOCTYPE robot [<!ENTITY x SYSTEM "{uri}">]>', "&x;"
    elif kind == "parameter_entity":
        dtd, ref = f'<!DOCTYPE robot [<!ENTITY % p SYSTEM "{uri}"> %p;]>', ""
    elif kind == "external_dtd":
        dtd, ref = f'<!DOCTYPE robot SYSTEM "{uri}">', ""
    elif kind in ("billion_laughs", "utf7_billion_laughs"):
        dtd, ref = _laughs()
    elif kind == "utf7_external_entity":
        dtd, ref = f'<!DOCTYPE robot [<!ENTITY x SYSTEM "{uri}">]>', "&x;"
    else:
        raise ValueError(kind)
    body = body.replace("<link ", f"{ref}<link ", 1)
    if kind.startswith("utf7"):
        return '<?xml version="1.0" encoding="UTF-7"?>' + _utf7(dtd + body)
    return '<?xml version="1.0"?>' + dtd + body


KINDS = [
    "external_entity",
    "parameter_entity",
    "external_dtd",
    "billion_laughs",
    "utf7_external_entity",
    "utf7_billion_laughs",
]


def test_utf7_payload_really_hides_a_doctype(tmp_path):
    """The disguised payloads are what they claim: an XML parser sees the DOCTYPE."""
    from lxml import etree

    text = hostile("utf7_external_entity", tmp_path / "s")
    assert "<!DOCTYPE" not in text and "<!ENTITY" not in text
    parser = etree.XMLParser(resolve_entities=False, load_dtd=False, no_network=True)
    root = etree.fromstring(text.encode(), parser)
    assert root.getroottree().docinfo.internalDTD is not None


def refusal(exc: BaseException) -> bool:
    """The error names the DOCTYPE, or libxml2's entity-amplification guard fired."""
    return "DOCTYPE" in str(exc) or "entity amplification" in str(exc)


def refused_without_reading(exc: BaseException, watch: ReadWatch, calls: list[str]) -> None:
    assert not watch.opened.is_set(), "the secret file was opened"
    assert SECRET.decode() not in str(exc)
    assert calls == [], "the hostile text reached Pinocchio"


# ------------------------------------------------------------------ URDF: plant side


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("source", ["file", "text"])
def test_load_robot_refuses_entities_before_pinocchio(
    kind, source, watch, pinocchio_calls, tmp_path
):
    text = hostile(kind, watch.path)
    if source == "file":
        path = tmp_path / "evil.urdf"
        path.write_text(text)
        arg = str(path)
    else:
        arg = text
    tracemalloc.start()
    with pytest.raises(RobotModelError) as info:
        load_robot(arg)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert refusal(info.value)
    assert peak < 50 * 2**20  # no expansion happened
    refused_without_reading(info.value, watch, pinocchio_calls)


def test_benign_urdf_does_reach_pinocchio(pinocchio_calls):
    """The spy is wired where load_robot calls Pinocchio (else the tests above prove nothing)."""
    load_robot(arm_urdf_text(TABLE2[0]))
    assert pinocchio_calls


@pytest.mark.parametrize("kind", ["external_entity", "utf7_external_entity", "billion_laughs"])
@pytest.mark.parametrize("field", ["urdf", "urdf_text"])
def test_scenario_follower_with_hostile_urdf_is_refused(
    kind, field, watch, pinocchio_calls, tmp_path
):
    text = hostile(kind, watch.path)
    data = load_scenario().to_dict()
    follower = data["followers"][0]
    follower.pop("robot")
    if field == "urdf":
        (tmp_path / "evil.urdf").write_text(text)
        follower["urdf"] = "evil.urdf"
    else:
        follower["urdf_text"] = text
    with pytest.raises(ToolkitError) as info:
        build(parse_scenario(data, base_dir=str(tmp_path)))
    assert refusal(info.value)
    refused_without_reading(info.value, watch, pinocchio_calls)
    with pytest.raises(RobotModelError):
        resolve_robot(text, "urdf_text")


def test_validate_command_refuses_hostile_urdf(watch, pinocchio_calls, tmp_path, capsys):
    path = tmp_path / "evil.urdf"
    path.write_text(hostile("external_entity", watch.path))
    rc = main(["validate", str(path)])
    captured = capsys.readouterr()
    assert rc == 2
    assert "DOCTYPE" in captured.err and "Traceback" not in captured.err
    assert SECRET.decode() not in captured.out + captured.err
    assert not watch.opened.is_set() and pinocchio_calls == []


# ------------------------------------------------------------------ URDF: replay side


@pytest.fixture(scope="module")
def small_record() -> Record:
    data = load_scenario().to_dict()
    data["followers"] = data["followers"][:1]
    data["graph"]["edges"] = [{"from": "leader", "to": "f1", "delay": 0.0}]
    data["constraint"]["ka"]["rate"] = data["constraint"]["kb"]["rate"] = 0.8
    data["observer"]["eta0"] = 0.0
    data["sim"].update(horizon=0.02, record_every=10)
    return run_once(parse_scenario(data))


@pytest.fixture
def permissive_yourdfpy(monkeypatch):
    """yourdfpy parsing as an old lxml would: entities expanded, external DTDs loaded.

    With lxml >= 5 yourdfpy's own parser does not read external entities; this
    makes the replay's protection, not the library default, what the tests check.
    Only yourdfpy's view of ``lxml.etree`` is changed.
    """
    import types

    import yourdfpy.urdf
    from lxml import etree

    def parser(**kw):
        return etree.XMLParser(
            **{**kw, "resolve_entities": True, "load_dtd": True, "no_network": False}
        )

    proxy = types.SimpleNamespace(
        **{k: getattr(etree, k) for k in dir(etree) if not k.startswith("__")}
    )
    proxy.XMLParser = parser
    monkeypatch.setattr(yourdfpy.urdf, "etree", proxy)


def poisoned(record: Record, text: str) -> Record:
    return Record(record.signals, record.meta.replace(urdf=[text]))


@pytest.mark.parametrize("kind", KINDS)
def test_replay_refuses_hostile_urdf_without_reading(
    kind, small_record, watch, pinocchio_calls, permissive_yourdfpy, tmp_path
):
    from toolkit.viz.replay import ReplayError, write_replay_html

    rec = poisoned(small_record, hostile(kind, watch.path))
    out = tmp_path / "replay.html"
    with pytest.raises(ReplayError) as info:
        write_replay_html(rec, out)
    assert refusal(info.value)
    refused_without_reading(info.value, watch, pinocchio_calls)
    assert not out.exists() and not list(tmp_path.glob(".replay*"))


def test_replay_command_refuses_a_poisoned_results_file(small_record, watch, tmp_path, capsys):
    path = poisoned(small_record, hostile("utf7_external_entity", watch.path)).save(
        tmp_path / "evil.npz"
    )
    rc = main(["replay", str(path), "--html", str(tmp_path / "r.html")])
    captured = capsys.readouterr()
    assert rc == 2 and "DOCTYPE" in captured.err and "Traceback" not in captured.err
    assert SECRET.decode() not in captured.out + captured.err
    assert not watch.opened.is_set() and not (tmp_path / "r.html").exists()


def test_replay_of_a_benign_record_still_works(small_record, tmp_path, permissive_yourdfpy):
    from toolkit.viz.replay import write_replay_html

    out = write_replay_html(small_record, tmp_path / "ok.html")
    assert out.stat().st_size > 10_000


@pytest.mark.parametrize("urdf", [None, 5, [1], {"a": 1}])
def test_replay_refuses_mistyped_metadata(small_record, urdf):
    from toolkit.viz.replay import ReplayError, write_replay_html

    meta = {**small_record.meta.to_dict(), "urdf": urdf}
    with pytest.raises((ReplayError, RecordError)):
        write_replay_html(Record(small_record.signals, meta), "/nonexistent/never.html")


# ------------------------------------------------------------------ mesh paths


@pytest.mark.parametrize(
    "uri",
    [
        "file://{root}/meshes/%2e%2e/%2e%2e/secret.stl",  # percent-encoded '..'
        "file://localhost{outside}",
        "~/secret.stl",  # home expansion lands outside the roots
        "meshes/../../secret.stl",
    ],
)
def test_more_mesh_escapes_are_refused(uri, tmp_path, monkeypatch):
    """Escapes not in test_meshes.py: encoded '..', file://localhost, '~'."""
    root = tmp_path / "robot"
    (root / "meshes").mkdir(parents=True)
    secret = tmp_path / "secret.stl"
    secret.write_bytes(b"solid s\nendsolid s\n")
    monkeypatch.setenv("HOME", str(tmp_path))
    uri = uri.format(root=root.as_posix(), outside=secret.as_posix())
    with pytest.raises(MeshPathError, match="outside every allowed root"):
        resolve_mesh_uri(uri, root, [])


# ------------------------------------------------------------------ results files


def _meta_bytes(meta=None) -> np.ndarray:
    meta = {"format": "elteam-record/1", "followers": ["a"]} if meta is None else meta
    return np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)


class _Boom:
    marker: Path

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_object_array_as_metadata_is_refused_without_unpickling(tmp_path):
    """The variant of test_record's pickled signal where meta_json itself is pickled."""
    marker = tmp_path / "pwned"
    _Boom.marker = marker
    path = tmp_path / "evil.npz"
    np.savez(path, meta_json=np.array([_Boom()], dtype=object), signal_t=np.zeros(3))
    with pytest.raises(RecordError, match="non-numeric"):
        Record.load(path)
    assert not marker.exists()


def _npy(shape, descr="<f8", payload=b"\0" * 80) -> bytes:
    buf = io.BytesIO()
    npy_format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue() + payload


@pytest.mark.parametrize("shape", [(10**9,), (10**12,), (2**40, 2**40)])
def test_huge_declared_array_is_refused_before_allocation(shape, tmp_path):
    path = tmp_path / "bomb.npz"
    meta = io.BytesIO()
    np.save(meta, _meta_bytes())
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("meta_json.npy", meta.getvalue())
        z.writestr("signal_q.npy", _npy(shape))
    tracemalloc.start()
    with pytest.raises(RecordError, match="declares"):
        Record.load(path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20 * 2**20


@pytest.mark.parametrize(
    ("members", "match"),
    [
        ({"meta_json.npy": b"not an array at all"}, "not a plain array"),
        ({"meta_json.npy": _npy((3,), "|O", b"")}, "non-numeric"),
        ({f"signal_{k}.npy": _npy((0,), payload=b"") for k in range(5000)}, "members"),
    ],
    ids=["raw-bytes", "object-header", "too-many-members"],
)
def test_malformed_members_are_refused(members, match, tmp_path):
    path = tmp_path / "bad.npz"
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    with pytest.raises(RecordError, match=match):
        Record.load(path)


@pytest.mark.parametrize(
    "text",
    [b"[1, 2]", b'"a string"', b"[" * 100_000 + b"]" * 100_000, b"\xff\xfe"],
    ids=["list", "string", "deep-nesting", "not-utf8"],
)
def test_metadata_that_is_not_a_json_object_is_refused(text, tmp_path):
    path = tmp_path / "m.npz"
    np.savez(path, meta_json=np.frombuffer(text, dtype=np.uint8))
    with pytest.raises(RecordError):
        Record.load(path)


# ------------------------------------------------------------------ scenarios


def _quick_refusal(data, field: str, limit_mb: float = 200.0) -> ScenarioError:
    """parse_scenario refuses ``data`` naming ``field`` without a large allocation."""
    tracemalloc.start()
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert info.value.field.startswith(field), info.value
    assert peak < limit_mb * 2**20, peak
    assert len(str(info.value)) < 1000  # the offending value is abbreviated
    return info.value


@pytest.fixture(scope="module")
def paper_dict() -> dict:
    return load_scenario().to_dict()


def test_a_million_followers_are_refused_quickly(paper_dict):
    d = dict(paper_dict)
    one = {"name": "f", "robot": "follower_1", "q0": [0.0, 0.0]}
    d["followers"] = [one] * 10**6
    err = _quick_refusal(d, "followers")
    assert "4096" in str(err)


def test_a_billion_steps_are_refused_quickly(paper_dict):
    d = copy.deepcopy(paper_dict)
    d["sim"]["horizon"] = 1e6  # 10^9 steps of 1 ms
    assert "steps" in str(_quick_refusal(d, "sim.horizon"))


def many_followers(n: int) -> dict:
    return {
        "name": "big",
        "sim": {"horizon": 1.0, "step": 1e-3},
        "followers": [{"name": f"f{i}", "robot": "follower_1", "q0": [0.0, 0.0]} for i in range(n)],
        "graph": {"edges": [["leader", f"f{i}"] for i in range(n)]},
        "leader": {"S": [[0, 1], [-1, 0]], "v0": [0, 1], "F": [[1, 0], [0, 1]]},
        "constraint": {"ka": {"offset": 1.0}, "kb": {"offset": 1.0}},
        "controller": {"laws": ["algorithm1"]},
    }


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d["graph"].__setitem__("edges", [["leader", "f1"]] * 10**6), "graph.edges"),
        (
            lambda d: d["controller"].__setitem__("laws", ["algorithm1"] * 10**6),
            "controller.laws[1]",
        ),
        (lambda d: d["observer"].__setitem__("eta0", [[0.0, 0.0, 0.0]] * 10**6), "observer.eta0"),
        (lambda d: d["constraint"]["ka"].__setitem__("rate", [0.5] * 10**6), "constraint.ka.rate"),
        (
            lambda d: d["controller"]["gains"]["algorithm1"].__setitem__("K2", [1.0] * 10**6),
            "controller.gains.algorithm1.K2",
        ),
        (lambda d: d["leader"].update(S=[[0.0] * 10**4] * 10**4, v0=[0.0] * 10**4), "leader.v0"),
        (lambda d: d["leader"].update(S=[[0.0] * 3] * 10**6), "leader.S"),
    ],
    ids=["edges", "laws", "eta0", "curve", "K2", "leader-state", "S-rows"],
)
def test_huge_lists_are_refused_quickly(paper_dict, mutate, field):
    d = copy.deepcopy(paper_dict)
    mutate(d)
    _quick_refusal(d, field)


def test_too_many_rbf_weights_and_too_big_a_record_are_refused():
    d = many_followers(600)  # 1200 joints
    d["controller"]["network"] = {"nodes": 10_000}
    assert "weights" in str(_quick_refusal(d, "controller.network.nodes"))
    d = many_followers(600)
    d["sim"] = {"horizon": 5e4, "step": 1e-3, "record_every": 1}
    assert "GiB" in str(_quick_refusal(d, "sim.record_every"))


def test_posture_leader_with_too_many_frequencies_is_refused():
    d = many_followers(200)
    d["leader"] = {"posture": {"amplitude": 0.1, "omega": [[0.1 + i, 0.2 + i] for i in range(200)]}}
    _quick_refusal(d, "leader.posture.omega")


TOML_BASE = """
name = "t"
[sim]
horizon = 0.1
step = 0.001
[[followers]]
name = "f1"
robot = "follower_1"
q0 = [0.5, 0.1]
[graph]
delay = 0.01
edges = [["leader", "f1"]]
[leader]
S = [[0, 1], [-1, 0]]
v0 = [0, 1]
F = [[0, 0.5], [0.1, 0.0]]
[constraint]
ka = { offset = 1.0, amplitude = 2.0, rate = 1.0 }
kb = { offset = 1.0, amplitude = 2.0, rate = 1.0 }
[controller]
laws = ["algorithm2"]
"""


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("horizon = 0.1", "horizon = nan", "sim.horizon"),
        ("horizon = 0.1", "horizon = inf", "sim.horizon"),
        ("step = 0.001", "step = -inf", "sim.step"),
        ("horizon = 0.1", 'horizon = "0.1 s"', "sim.horizon"),
        ("horizon = 0.1", "horizon = [0.1]", "sim.horizon"),
        ("horizon = 0.1", "horizon = 1979-05-27", "sim.horizon"),
        ("delay = 0.01", "delay = -0.01", "graph.delay"),
        ("delay = 0.01", "delay = 0.0005", "graph.delay"),  # the common delay itself is named
        ('edges = [["leader", "f1"]]', 'edges = [["leader", "f1", nan]]', "graph.edges[0].delay"),
        ("q0 = [0.5, 0.1]", "q0 = [0.5, inf]", "followers[0].q0[1]"),
        ("q0 = [0.5, 0.1]", 'q0 = "0.5, 0.1"', "followers[0].q0"),
        ("v0 = [0, 1]", "v0 = [0, nan]", "leader.v0[1]"),
        ("offset = 1.0, amplitude", "offset = -inf, amplitude", "constraint.ka.offset"),
        ('laws = ["algorithm2"]', "laws = algorithm2", "t.toml"),  # not TOML at all
        (
            'laws = ["algorithm2"]',
            'laws = ["algorithm2"]\n[controller.gains.algorithm2]\nk1 = nan',
            "controller.gains.algorithm2.k1",
        ),
        (
            'laws = ["algorithm2"]',
            'laws = ["algorithm2"]\n[controller.gains.algorithm2]\nK2 = -20',
            "controller.gains.algorithm2.K2",
        ),
        ("[leader]", "[leader]\nS = 1", "t.toml"),  # duplicate key: invalid TOML
        ("[constraint]", "[constraintt]", "constraintt"),
        ('[[followers]]\nname = "f1"\nrobot = "follower_1"\nq0 = [0.5, 0.1]', "", "followers"),
        ("[leader]\nS = [[0, 1], [-1, 0]]\nv0 = [0, 1]\nF = [[0, 0.5], [0.1, 0.0]]", "", "leader"),
    ],
)
def test_bad_toml_files_are_clear_scenario_errors(old, new, field, tmp_path):
    text = TOML_BASE.replace(old, new, 1)
    assert text != TOML_BASE
    path = tmp_path / "t.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.field.endswith(field) or info.value.field.startswith(field), info.value


def test_cli_reports_bad_toml_without_a_traceback(tmp_path, capsys):
    path = tmp_path / "t.toml"
    path.write_text(TOML_BASE + "z = " + "[" * 5000 + "]" * 5000)
    rc = main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "nested too deeply" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_a_huge_scenario_file_is_refused_before_it_is_parsed(tmp_path):
    path = tmp_path / "big.toml"
    with path.open("w") as fh:
        fh.write(TOML_BASE)
        fh.write("[observer]\neta0 = [" + "0.0, " * 4_000_000 + "0.0]\n")
    tracemalloc.start()
    with pytest.raises(ScenarioError, match="larger than a scenario file"):
        load_scenario(path)
    assert tracemalloc.get_traced_memory()[1] < 10 * 2**20
    tracemalloc.stop()


def test_a_hundred_thousand_follower_file_under_the_size_cap_is_refused_at_the_count(tmp_path):
    """The whole file path: a 4 MB scenario passes the size cap, is parsed, and its
    follower count is refused before any follower is built (10^6 followers would be
    over the size cap, refused unread above)."""
    rest = TOML_BASE.replace(
        '[[followers]]\nname = "f1"\nrobot = "follower_1"\nq0 = [0.5, 0.1]', ""
    )
    table = ",".join(f'{{name="f{i}",robot="follower_1",q0=[0,0]}}' for i in range(10**5))
    path = tmp_path / "crowd.toml"
    path.write_text(f"followers = [{table}]\n" + rest)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.field.startswith("followers"), info.value
    assert "4096" in str(info.value) and len(str(info.value)) < 1000
