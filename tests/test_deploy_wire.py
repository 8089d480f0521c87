"""toolkit.deploy.wire: the layout round-trips; bad bytes are dropped, counted, never raised."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from isolation import loaded_by

from toolkit.deploy import wire
from toolkit.deploy.wire import (
    HEADER,
    HEADER_BYTES,
    LEADER,
    MAX_FLOATS,
    Decoder,
    Kind,
    Message,
    Ordered,
    Stop,
    encode,
)
from toolkit.errors import DeployError

RUN = "0123456789abcdef0123456789abcdef"
OTHER = "f" * 32


def _msg(n=5, kind=Kind.OBSERVER, sender=3, seq=7, t=1.25):
    return Message(kind, sender, seq, t, np.arange(n, dtype=float) * 0.5 - 1.0)


def test_a_message_round_trips_with_every_field():
    data = np.array([[1.0, -2.5], [np.pi, 1e-300]])
    msg = Message(Kind.LEADER, LEADER, 2**64 - 1, 123.456789, data)
    buf = encode(RUN, msg)
    assert len(buf) == HEADER_BYTES + 8 * 4 == 76
    back = Decoder(RUN).decode(buf, Kind.LEADER)
    assert back.kind is Kind.LEADER
    assert (back.sender, back.seq, back.send_time) == (LEADER, 2**64 - 1, 123.456789)
    np.testing.assert_array_equal(back.data, data.ravel())
    assert back.data.dtype == np.float64 and back.data.flags.writeable


def test_the_header_is_the_documented_layout():
    buf = encode(RUN, _msg(n=2, kind=Kind.STATE, sender=0x0102, seq=9, t=0.5))
    assert buf[:4] == b"ELT1" and buf[4] == 1 and buf[5] == Kind.STATE
    assert buf[6:8] == b"\x02\x01"  # little-endian u16
    assert buf[8:24] == bytes.fromhex(RUN)
    assert struct.unpack_from("<QdI", buf, 24) == (9, 0.5, 2)
    assert struct.unpack_from("<2d", buf, 44) == (-1.0, -0.5)
    assert HEADER.format == "<4sBBH16sQdI" and HEADER_BYTES == 44


def test_an_empty_payload_round_trips():
    msg = Message(Kind.CONTROL, wire.RECORDER, 0, 0.0, np.empty(0))
    back = Decoder(bytes.fromhex(RUN)).decode(encode(RUN, msg))
    assert back.data.shape == (0,) and back.kind is Kind.CONTROL


@pytest.mark.parametrize(
    "bad",
    [
        dict(sender=-1),
        dict(sender=0x10000),
        dict(seq=-1),
        dict(seq=2**64),
        dict(t=float("nan")),
        dict(t=float("inf")),
        dict(kind=99),
    ],
)
def test_encode_refuses_fields_out_of_range(bad):
    with pytest.raises(DeployError):
        encode(RUN, _msg(**bad))


def test_encode_refuses_an_oversized_payload_and_a_bad_run_id():
    with pytest.raises(DeployError, match="at most 65536"):
        encode(RUN, _msg(n=MAX_FLOATS + 1))
    for run in ("abc", RUN.upper(), "z" * 32, b"short"):
        with pytest.raises(DeployError, match="32 lowercase hex"):
            encode(run, _msg())


def _with(buf: bytes, **fields) -> bytes:
    names = ("magic", "version", "kind", "sender", "run", "seq", "send_time", "count")
    values = dict(zip(names, HEADER.unpack_from(buf), strict=True))
    values.update(fields)
    return HEADER.pack(*(values[n] for n in names)) + buf[HEADER_BYTES:]


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (dict(run=bytes.fromhex(OTHER)), "other_run"),
        (dict(version=2), "version"),
        (dict(magic=b"ELT2"), "malformed"),
        (dict(kind=0), "malformed"),
        (dict(kind=200), "malformed"),
        (dict(count=MAX_FLOATS + 1), "oversized"),
        (dict(count=2**32 - 1), "oversized"),
        (dict(count=4), "malformed"),
        (dict(count=6), "malformed"),
        (dict(send_time=float("nan")), "malformed"),
    ],
)
def test_each_bad_header_is_dropped_under_its_reason(change, reason):
    dec = Decoder(RUN)
    assert dec.decode(_with(encode(RUN, _msg()), **change)) is None
    assert dec.dropped == {reason: 1} and dec.accepted == 0


def test_a_wrong_kind_is_dropped_when_a_kind_is_expected():
    dec = Decoder(RUN)
    buf = encode(RUN, _msg(kind=Kind.COMMAND))
    assert dec.decode(buf, Kind.STATE) is None
    assert dec.decode(buf, Kind.COMMAND) is not None
    assert dec.decode(buf) is not None
    assert dec.dropped == {"wrong_kind": 1} and dec.accepted == 2


def test_a_message_of_another_run_is_dropped():
    dec = Decoder(RUN)
    assert dec.decode(encode(OTHER, _msg())) is None
    assert dec.dropped == {"other_run": 1}


def test_a_lower_cap_is_checked_before_allocating():
    dec = Decoder(RUN, max_floats=4)
    assert dec.decode(encode(RUN, _msg(n=5))) is None
    assert dec.decode(encode(RUN, _msg(n=4))) is not None
    assert dec.dropped == {"oversized": 1}
    # a header alone declaring 2**32-1 floats is refused as oversized, not read as short
    huge = HEADER.pack(b"ELT1", 1, 1, 0, bytes.fromhex(RUN), 0, 0.0, 2**32 - 1)
    assert dec.decode(huge) is None and dec.dropped["oversized"] == 2


@pytest.mark.parametrize("thing", [None, "text", 12, 3.5, [1, 2], object(), b"", bytearray(10)])
def test_what_is_not_a_message_is_malformed(thing):
    dec = Decoder(RUN)
    assert dec.decode(thing) is None
    assert dec.dropped == {"malformed": 1}


def test_bytearray_and_memoryview_are_read():
    buf = encode(RUN, _msg())
    dec = Decoder(RUN)
    assert dec.decode(bytearray(buf)) is not None
    assert dec.decode(memoryview(buf)) is not None


GOOD = encode(RUN, _msg(n=6))


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_never_raise_and_are_counted(buf):
    dec = Decoder(RUN)
    out = dec.decode(buf)
    assert out is None or isinstance(out, Message)
    assert sum(dec.dropped.values()) + dec.accepted == 1
    assert set(dec.dropped) <= set(wire.REASONS)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, len(GOOD) - 1))
def test_a_truncated_message_is_malformed(n):
    dec = Decoder(RUN)
    assert dec.decode(GOOD[:n]) is None
    assert dec.dropped == {"malformed": 1}


@settings(max_examples=400, deadline=None)
@given(st.integers(0, len(GOOD) - 1), st.integers(1, 255))
def test_a_flipped_byte_is_dropped_under_its_field_or_read_as_other_data(pos, xor):
    buf = bytearray(GOOD)
    buf[pos] ^= xor
    dec = Decoder(RUN)
    out = dec.decode(bytes(buf))
    if pos < 4:
        expected = "malformed"
    elif pos == 4:
        expected = "version"
    elif pos == 5:
        expected = None if buf[5] in {int(k) for k in Kind} else "malformed"
    elif 8 <= pos < 24:
        expected = "other_run"
    elif 40 <= pos < 44:
        count = struct.unpack_from("<I", buf, 40)[0]
        expected = "oversized" if count > MAX_FLOATS else "malformed"
    else:  # sender, seq, send time or data: still a message (unless the time turned non-finite)
        t = struct.unpack_from("<d", buf, 32)[0]
        expected = None if np.isfinite(t) else "malformed"
    if expected is None:
        assert out is not None and dec.dropped == {}
    else:
        assert out is None and dec.dropped == {expected: 1}


@settings(max_examples=100, deadline=None)
@given(
    st.sampled_from(list(Kind)),
    st.integers(0, 0xFFFF),
    st.integers(0, 2**64 - 1),
    st.floats(allow_nan=False, allow_infinity=False),
    st.lists(st.floats(allow_nan=False), max_size=40),
)
def test_any_valid_message_round_trips(kind, sender, seq, t, values):
    back = Decoder(RUN).decode(encode(RUN, Message(kind, sender, seq, t, np.array(values))), kind)
    assert (back.kind, back.sender, back.seq, back.send_time) == (kind, sender, seq, t)
    np.testing.assert_array_equal(back.data, np.array(values, dtype=float))


def test_the_seeded_random_mutations_never_raise():
    rng = np.random.default_rng(5)
    dec = Decoder(RUN)
    for _ in range(3000):
        buf = bytearray(GOOD)
        for pos in rng.integers(0, len(buf), rng.integers(1, 6)):
            buf[pos] = rng.integers(0, 256)
        buf = bytes(buf[: rng.integers(0, len(buf) + 1)]) if rng.random() < 0.3 else bytes(buf)
        dec.decode(buf, Kind.OBSERVER)
    assert sum(dec.dropped.values()) + dec.accepted == 3000


def test_ordered_drops_duplicates_and_older_messages_per_stream():
    o = Ordered()
    a, b = (Kind.OBSERVER, 0, "k"), (Kind.OBSERVER, 1, "k")
    assert o.accept(a, 0) and o.accept(a, 1)
    assert not o.accept(a, 1)  # duplicate
    assert o.accept(b, 0)  # another stream has its own numbering
    assert o.accept(a, 4)  # 2 and 3 skipped
    assert not o.accept(a, 3) and not o.accept(a, 0)  # out of order
    assert not o.accept(a, 4)
    assert o.dropped == {"duplicate": 2, "out_of_order": 2}
    assert o.skipped == 2 and o.last == {a: 4, b: 0}


def test_a_stream_may_start_late():
    o = Ordered()
    assert o.accept("s", 10) and o.skipped == 10


def test_the_start_payload_carries_the_epoch_exactly():
    epoch = 1_766_529_123_456_789_012
    data = wire.start_data(epoch, 30.0)
    assert data.dtype == np.float64 and data.shape == (3,)
    back = Decoder(RUN).decode(encode(RUN, Message(Kind.CONTROL, 0, 0, 0.0, data)))
    assert wire.read_start(back.data) == (epoch, 30.0)
    for bad in ([1.0, 2.0], [0.5, 0.0, 1.0], [0.0, 2.0**32, 1.0], [0.0, 0.0, -1.0], [np.nan] * 3):
        assert wire.read_start(np.array(bad)) is None
    with pytest.raises(DeployError):
        wire.start_data(-1, 1.0)
    assert [int(s) for s in Stop] == [0, 1, 2, 3, 4]


def test_importing_the_format_loads_no_plant_and_no_transport():
    assert loaded_by("toolkit.deploy.wire,toolkit.deploy.keys", ("zenoh",)) == []


def test_a_zenoh_payload_is_read_and_its_size_checked_before_copying():
    zenoh = pytest.importorskip("zenoh")
    dec = Decoder(RUN, max_floats=8)
    assert dec.decode(zenoh.ZBytes(encode(RUN, _msg(n=8)))) is not None
    assert dec.decode(zenoh.ZBytes(encode(RUN, _msg(n=9)))) is None
    assert dec.decode(zenoh.ZBytes(b"junk")) is None
    assert dec.dropped == {"oversized": 1, "malformed": 1}


def test_an_object_whose_to_bytes_raises_is_malformed():
    class Weird:
        def __len__(self):
            return 50

        def to_bytes(self):
            raise RuntimeError("no")

    dec = Decoder(RUN)
    assert dec.decode(Weird()) is None and dec.dropped == {"malformed": 1}
