"""The protocol byte stream on CAN frames (pure): segmentation, sequence checks, loss, the DBC."""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from idmbench.protocol import FrameDecoder, encode_frame
from idmbench.protocol.canmap import (
    CLASSIC_MAX_DATA,
    COUNTER_MASK,
    DEFAULT_IDS,
    FD_LENGTHS,
    FD_MAX_DATA,
    START_FLAG,
    CanIds,
    Gap,
    LinkErrorCode,
    LinkErrorReport,
    StreamReassembler,
    StreamSegmenter,
    segments_needed,
)

DBC = Path(__file__).resolve().parents[1] / "configs" / "idmbench.dbc"
FAST = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def frames_of(payloads, first_seq=0):
    return [encode_frame(0x85, (first_seq + i) & 0xFF, p) for i, p in enumerate(payloads)]


def decode_all(chunks) -> list[bytes]:
    """Wire bytes of every frame the protocol decoder accepts from the reassembled stream."""
    dec = FrameDecoder()
    for c in chunks:
        dec.receive_data(c)
    out = []
    while (f := dec.next_frame()) is not None:
        out.append(encode_frame(f.msg_type, f.seq, f.payload))
    return out


def test_classic_segments_carry_seven_bytes_with_counter_and_start_flag():
    seg = StreamSegmenter()
    data = bytes(range(1, 200)) + b"\x00"
    fields = seg.split(data)
    assert all(1 <= len(f) <= CLASSIC_MAX_DATA for f in fields)
    assert fields[0][0] == START_FLAG | 0 and [f[0] for f in fields[1:4]] == [1, 2, 3]
    assert b"".join(f[1:] for f in fields) == data
    assert len(fields) == segments_needed(len(data), fd=False) == 29
    more = seg.split(b"\x00" * 700)  # counter wraps at 128, no second start flag
    heads = [f[0] for f in fields + more]
    assert heads[128] == 0 and all(h & START_FLAG == 0 for h in heads[1:])
    assert all((b - a) & COUNTER_MASK == 1 for a, b in zip(heads[1:], heads[2:]))


@pytest.mark.parametrize("n", [0, 1, 6, 7, 8, 11, 12, 13, 46, 47, 48, 62, 63, 64, 200, 8051])
def test_fd_fields_have_fd_lengths_and_pad_only_after_a_delimiter(n):
    body = bytes((i % 255) + 1 for i in range(n))
    for data, may_pad in ((body + b"\x00", True), (body + b"\x07", False)):
        fields = StreamSegmenter().split(data, fd=True)
        assert all(len(f) in FD_LENGTHS and len(f) <= FD_MAX_DATA for f in fields)
        stream = b"".join(f[1:] for f in fields)
        if may_pad:
            assert stream.rstrip(b"\x00") == data.rstrip(b"\x00") and len(stream) - len(data) < 16
            assert len(fields) == segments_needed(len(data), fd=True)
        else:
            assert stream == data  # mid-frame: exact FD lengths, never a 0x00 that is not in the data


def test_reassembly_returns_the_stream_and_decodes_every_frame():
    wires = frames_of([bytes(range(256)) * 3, b"", b"\x00" * 40, b"abc"])
    for fd in (False, True):
        seg, rx = StreamSegmenter(), StreamReassembler()
        out = [rx.feed(f) for w in wires for f in seg.split(w, fd=fd)]
        assert decode_all(out) == wires
        assert rx.stats["gaps"] == 0 and rx.stats["discarded_bytes"] == 0


def test_a_lost_frame_kills_exactly_the_protocol_frame_it_touched():
    wires = frames_of([bytes([i]) * 60 for i in range(1, 6)])
    seg, rx = StreamSegmenter(), StreamReassembler()
    fields = [f for w in wires for f in seg.split(w)]
    lost = len(seg.split(wires[0])) + 3  # inside frame 1 (0-based)
    out = [rx.feed(f) for i, f in enumerate(fields) if i != lost]
    assert decode_all(out) == [wires[0]] + wires[2:]
    assert rx.stats["gaps"] == 1 and rx.last_gap == Gap(expected=lost & COUNTER_MASK, got=(lost + 1) & COUNTER_MASK)
    dec = FrameDecoder()
    for c in out:
        dec.receive_data(c)
    while dec.next_frame():
        pass
    assert dec.stats["cobs_errors"] == 1 and dec.stats["crc_errors"] == 0  # killed deterministically, not by luck


def test_duplicate_segment_is_ignored_and_a_restart_resynchronises():
    wires = frames_of([b"x" * 30, b"y" * 30])
    seg, rx = StreamSegmenter(), StreamReassembler()
    fields = [f for w in wires for f in seg.split(w)]
    out = []
    for f in fields:
        out.append(rx.feed(f))
        out.append(rx.feed(f))  # CAN's double reception
    assert decode_all(out) == wires and rx.stats["duplicates"] == len(fields) and rx.gaps == 0
    again = StreamSegmenter()  # the sender restarted: start flag, counter 0
    out = [rx.feed(f) for f in again.split(wires[0])]
    assert decode_all(out) == [wires[0]] and rx.stats["restarts"] == 1 and rx.gaps == 0


def test_joining_mid_stream_and_empty_fields_never_yield_partial_frames():
    wires = frames_of([b"p" * 50, b"q" * 50])
    seg = StreamSegmenter()
    fields = [f for w in wires for f in seg.split(w)]
    rx = StreamReassembler()
    out = [rx.feed(f) for f in fields[3:]]  # joined in the middle of frame 0
    assert decode_all(out) == [wires[1]]
    rx2 = StreamReassembler()
    out = [rx2.feed(f) for f in fields[:4]] + [rx2.feed(b"")] + [rx2.feed(f) for f in fields[4:]]
    assert decode_all(out) == [wires[1]] and rx2.stats["bad_segments"] == 1


@FAST
@given(payloads=st.lists(st.binary(max_size=300), min_size=1, max_size=12), fd=st.booleans(), data=st.data())
def test_property_losses_and_duplicates_never_splice_frames(payloads, fd, data):
    """A frame comes through iff no lost CAN frame overlapped it; nothing else ever comes through."""
    wires = frames_of(payloads)
    seg = StreamSegmenter()
    fields, ranges, pos = [], [], 0  # stream offsets of each field and each protocol frame
    starts = []
    for w in wires:
        starts.append(pos)
        for f in seg.split(w, fd=fd):
            ranges.append((pos, pos + len(f) - 1))
            fields.append(f)
            pos += len(f) - 1
    ops = data.draw(st.lists(st.sampled_from(["keep"] * 6 + ["drop", "dup"]), min_size=len(fields), max_size=len(fields)))
    rx, out = StreamReassembler(), []
    for f, op in zip(fields, ops):
        if op != "drop":
            out.append(rx.feed(f))
        if op == "dup":
            out.append(rx.feed(f))
    lost = [r for r, op in zip(ranges, ops) if op == "drop"]
    expected = [w for w, a in zip(wires, starts) if not any(lo < a + len(w) and a < hi for lo, hi in lost)]
    assert decode_all(out) == expected
    assert rx.gaps <= len(lost)


@FAST
@given(payloads=st.lists(st.binary(min_size=1, max_size=200), min_size=1, max_size=6), fd=st.booleans(), data=st.data())
def test_property_a_corrupted_byte_is_caught_by_the_protocol_never_delivered(payloads, fd, data):
    wires = frames_of(payloads)
    seg = StreamSegmenter()
    fields = [bytearray(f) for w in wires for f in seg.split(w, fd=fd)]
    k = data.draw(st.integers(0, len(fields) - 1))
    if len(fields[k]) > 1:
        i = data.draw(st.integers(1, len(fields[k]) - 1))
        fields[k][i] ^= 1 << data.draw(st.integers(0, 7))
    rx = StreamReassembler()
    got = decode_all([rx.feed(bytes(f)) for f in fields])
    assert all(g in wires for g in got) and len(got) >= len(wires) - 2


def test_link_error_report_round_trip_and_ids():
    r = LinkErrorReport(LinkErrorCode.SEGMENT_GAP, expected=5, got=9, total=3)
    assert len(r.encode()) == 8 and LinkErrorReport.decode(r.encode()) == r
    with pytest.raises(ValueError):
        LinkErrorReport.decode(b"\x01\x02")
    with pytest.raises(ValueError):
        CanIds(err=0x120, h2d=0x120, d2h=0x121)
    assert DEFAULT_IDS.err < DEFAULT_IDS.h2d < DEFAULT_IDS.d2h  # priorities: report, request, bulk data


def test_dbc_loads_and_decodes_the_frames_we_produce():
    db = cantools.database.load_file(str(DBC))
    by_id = {m.frame_id: m for m in db.messages}
    assert set(by_id) == {DEFAULT_IDS.err, DEFAULT_IDS.h2d, DEFAULT_IDS.d2h}
    assert by_id[DEFAULT_IDS.h2d].is_fd and by_id[DEFAULT_IDS.d2h].is_fd and not by_id[DEFAULT_IDS.err].is_fd
    wire = encode_frame(0x85, 0x2B, bytes(range(1, 120)))
    for fd in (False, True):
        for i, f in enumerate(StreamSegmenter().split(wire, fd=fd)):
            sig = db.decode_message(DEFAULT_IDS.d2h, f, allow_truncated=True)
            assert sig["SegCounter"] == i & COUNTER_MASK and sig["SegStart"] == (1 if i == 0 else 0)
            assert [sig[f"Byte{k:02d}"] for k in range(1, len(f))] == list(f[1:])
    rep = LinkErrorReport(LinkErrorCode.SEGMENT_GAP, expected=7, got=0x80 | 9, total=2).encode()
    sig = db.decode_message(DEFAULT_IDS.err, rep)
    assert sig == {"Code": "segment_gap", "Expected": 7, "GotCounter": 9, "GotStart": 1, "Total": 2}
