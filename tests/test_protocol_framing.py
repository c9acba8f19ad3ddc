"""Framing: COBS, CRC-32, frame layout, the never-raising decoder, resynchronisation, corruption."""

from __future__ import annotations

import random
import struct
import zlib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from idmbench.protocol import (
    FRAME_STAT_KEYS,
    MAX_BODY,
    MAX_ENCODED,
    MAX_PAYLOAD,
    MAX_WIRE_FRAME,
    Frame,
    FrameDecoder,
    LocalProtocolError,
    RemoteProtocolError,
    cobs_decode,
    cobs_encode,
    crc32,
    decode_body,
    encode_body,
    encode_frame,
)

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def feed_whole(data: bytes) -> tuple[list[Frame], FrameDecoder]:
    dec = FrameDecoder()
    dec.receive_data(data)
    return drain(dec), dec


def feed_bytewise(data: bytes) -> tuple[list[Frame], FrameDecoder]:
    dec = FrameDecoder()
    out: list[Frame] = []
    for i in range(len(data)):
        dec.receive_data(data[i : i + 1])
        out += drain(dec)
    return out, dec


def drain(dec: FrameDecoder) -> list[Frame]:
    out = []
    while (f := dec.next_frame()) is not None:
        out.append(f)
    return out


FEEDERS = pytest.mark.parametrize("feed", [feed_whole, feed_bytewise], ids=["whole", "bytewise"])


# ---------------------------------------------------------------------------------------------
# COBS


COBS_VECTORS = [  # Wikipedia "Consistent Overhead Byte Stuffing" examples
    (b"", b"\x01"),
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255))),
    (bytes(range(0, 255)), b"\x01\xff" + bytes(range(1, 255))),
    (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
    (bytes(range(2, 256)) + b"\x00", b"\xff" + bytes(range(2, 256)) + b"\x01\x01"),
    (bytes(range(3, 256)) + b"\x00\x01", b"\xfe" + bytes(range(3, 256)) + b"\x02\x01"),
]


@pytest.mark.parametrize("raw,encoded", COBS_VECTORS)
def test_cobs_vectors(raw: bytes, encoded: bytes) -> None:
    assert cobs_encode(raw) == encoded
    assert cobs_decode(encoded) == raw


@given(st.binary(max_size=2000))
@FAST
def test_cobs_roundtrip_and_overhead(raw: bytes) -> None:
    enc = cobs_encode(raw)
    assert 0 not in enc
    assert len(enc) <= len(raw) + len(raw) // 254 + 1
    assert cobs_decode(enc) == raw


@pytest.mark.parametrize("n", [253, 254, 255, 508, 509, MAX_BODY])
def test_cobs_block_boundaries(n: int) -> None:
    for raw in (b"\x01" * n, b"\x01" * n + b"\x00", b"\x00" + b"\x01" * n, b"\x00" * n):
        enc = cobs_encode(raw)
        assert 0 not in enc and cobs_decode(enc) == raw
        assert len(enc) <= n + 1 + n // 254 + 1


def test_cobs_worst_case_fits_max_encoded() -> None:
    assert len(cobs_encode(b"\x01" * MAX_BODY)) == MAX_ENCODED == 8233
    assert MAX_WIRE_FRAME == 8235


def test_cobs_decode_accepts_noncanonical_trailing_01() -> None:
    raw = bytes(range(1, 255))
    assert cobs_decode(b"\xff" + raw + b"\x01") == raw


@pytest.mark.parametrize("bad", [b"\x05\x11\x22", b"\x02", b"\xff\x01", b"\x03\x00\x01"])
def test_cobs_decode_errors(bad: bytes) -> None:
    with pytest.raises(RemoteProtocolError):
        cobs_decode(bad)


# ---------------------------------------------------------------------------------------------
# CRC and frame layout


def crc32_bitwise(data: bytes) -> int:
    """The table-free reference of docs/protocol.md (what the DSP firmware implements)."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc ^ 0xFFFFFFFF


def test_crc_is_zlib_crc32() -> None:
    assert crc32(b"123456789") == 0xCBF43926 == crc32_bitwise(b"123456789")
    assert crc32(b"") == 0


@given(st.binary(max_size=300))
@FAST
def test_crc_matches_bitwise_reference(data: bytes) -> None:
    assert crc32(data) == crc32_bitwise(data) == zlib.crc32(data)


def test_frame_layout_worked_example() -> None:
    # the example of docs/protocol.md: GetStatus (type 0x06), seq 0x012A, empty payload
    body = encode_body(0x06, 0x012A, b"")
    assert body[:4] == b"\x02\x06\x2a\x01"  # version 2, type, seq u16 little-endian
    assert struct.unpack("<I", body[4:])[0] == zlib.crc32(b"\x02\x06\x2a\x01")
    wire = encode_frame(0x06, 0x012A)
    assert wire == b"\x00" + cobs_encode(body) + b"\x00"
    assert crc32_bitwise(b"\x02\x06\x2a\x01") == 0x97AC979B
    assert wire.hex(" ") == "00 09 02 06 2a 01 9b 97 ac 97 00"


def test_frame_layout_worked_example_with_zeros() -> None:
    # docs/protocol.md: Read(start=4096, max_count=1600), type 0x09, seq 0x2B
    payload = bytes.fromhex("00 10 00 00 00 00 00 00 40 06 00 00")
    body = encode_body(0x09, 0x2B, payload)
    assert body.hex(" ") == "02 09 2b 00 00 10 00 00 00 00 00 00 40 06 00 00 28 da 5a ae"
    wire = encode_frame(0x09, 0x2B, payload)
    assert wire.hex(" ") == "00 04 02 09 2b 01 02 10 01 01 01 01 01 03 40 06 01 05 28 da 5a ae 00"
    assert feed_whole(wire)[0] == [Frame(0x09, 0x2B, payload)]


def test_frame_with_zeros_in_payload() -> None:
    wire = encode_frame(0x09, 0, bytes(12))
    assert wire.count(0) == 2 and wire[0] == 0 and wire[-1] == 0
    frames, _ = feed_whole(wire)
    assert frames == [Frame(0x09, 0, bytes(12))]


def test_decode_body_checks() -> None:
    good = encode_body(0x82, 7, b"abc")
    assert decode_body(good) == Frame(0x82, 7, b"abc")
    with pytest.raises(RemoteProtocolError):
        decode_body(good[:-1] + bytes([good[-1] ^ 1]))
    with pytest.raises(RemoteProtocolError):
        decode_body(good[:6])
    with pytest.raises(RemoteProtocolError):
        decode_body(encode_body(0x82, 7, b"abc", version=1))  # a version-1 frame


@pytest.mark.parametrize(
    "args",
    [(256, 0, b""), (-1, 0, b""), (1, 65536, b""), (1, -1, b""), (1, True, b""), (1, 0, bytes(MAX_PAYLOAD + 1))],
)
def test_encode_frame_rejects_bad_values(args) -> None:
    with pytest.raises(LocalProtocolError):
        encode_frame(*args)


def test_max_payload_frame_is_accepted() -> None:
    payload = bytes(random.Random(1).randrange(256) for _ in range(MAX_PAYLOAD))
    frames, dec = feed_whole(encode_frame(0x85, 255, payload))
    assert frames == [Frame(0x85, 255, payload)]
    assert dec.stats["frames_ok"] == 1


# ---------------------------------------------------------------------------------------------
# decoder behaviour


SAMPLE_FRAMES = [
    Frame(0x01, 0, b""),
    Frame(0x02, 1, bytes(range(34))),
    Frame(0x85, 2, b"\x00" * 300 + b"\xff" * 300),
    Frame(0x83, 255, "détail".encode()),
]


def wire_of(frames: list[Frame]) -> bytes:
    return b"".join(encode_frame(f.msg_type, f.seq, f.payload) for f in frames)


@FEEDERS
def test_decoder_stream_of_frames(feed) -> None:
    frames, dec = feed(wire_of(SAMPLE_FRAMES))
    assert frames == SAMPLE_FRAMES
    stats = dec.stats
    assert set(stats) == set(FRAME_STAT_KEYS)
    assert stats["frames_ok"] == len(SAMPLE_FRAMES)
    assert all(stats[k] == 0 for k in ("crc_errors", "cobs_errors", "oversize", "too_short", "bad_version"))
    assert dec.buffered == 0


@FEEDERS
def test_decoder_counts_each_kind_of_bad_frame(feed) -> None:
    good = encode_frame(0x82, 3, b"x")
    body = encode_body(0x82, 3, b"x")
    bad_crc = b"\x00" + cobs_encode(body[:-1] + bytes([body[-1] ^ 0x80])) + b"\x00"
    bad_cobs = b"\x00\x09\x01\x02\x00"
    too_short = b"\x00" + cobs_encode(b"\x01\x82\x03") + b"\x00"
    bad_version = b"\x00" + cobs_encode(encode_body(0x82, 3, b"x", version=9)) + b"\x00"
    oversize = b"\x00" + b"\x01" * (MAX_ENCODED + 1) + b"\x00"
    stream = bad_crc + good + bad_cobs + good + too_short + bad_version + oversize + good + b"\x00\x00\x00"
    frames, dec = feed(stream)
    assert frames == [Frame(0x82, 3, b"x")] * 3
    s = dec.stats
    assert (s["frames_ok"], s["crc_errors"], s["cobs_errors"], s["too_short"], s["bad_version"], s["oversize"]) == (
        3,
        1,
        1,
        1,
        1,
        1,
    )
    assert s["bytes_received"] == len(stream)


def test_oversize_payload_within_encoded_limit_is_dropped() -> None:
    # a body of MAX_BODY + 20 bytes with many zeros still COBS-encodes below MAX_ENCODED
    head = b"\x01\x85\x00" + bytes(MAX_PAYLOAD + 20)
    body = head + struct.pack("<I", crc32(head))
    enc = cobs_encode(body)
    assert len(enc) <= MAX_ENCODED
    frames, dec = feed_whole(b"\x00" + enc + b"\x00" + encode_frame(0x82, 1, b""))
    assert frames == [Frame(0x82, 1, b"")]
    assert dec.stats["oversize"] == 1


def test_decoder_memory_is_bounded_without_delimiters() -> None:
    dec = FrameDecoder()
    chunk = b"\x55" * 1000
    for _ in range(50):
        dec.receive_data(chunk)
        assert dec.next_frame() is None
        assert dec.buffered <= MAX_ENCODED + len(chunk)
    assert dec.stats["oversize"] == 1  # one runaway frame counted once
    dec.receive_data(b"\x00" + encode_frame(0x82, 9, b"ok"))
    assert drain(dec) == [Frame(0x82, 9, b"ok")]
    assert dec.stats["oversize"] == 1


def test_frame_split_over_calls_is_not_lost() -> None:
    wire = wire_of(SAMPLE_FRAMES)
    rng = random.Random(5)
    for _ in range(20):
        cuts = sorted(rng.sample(range(1, len(wire)), 8))
        dec = FrameDecoder()
        got = []
        for a, b in zip([0] + cuts, cuts + [len(wire)]):
            dec.receive_data(wire[a:b])
            got += drain(dec)
        assert got == SAMPLE_FRAMES


def test_receive_accepts_bytearray_and_memoryview() -> None:
    wire = encode_frame(0x82, 1, b"")
    dec = FrameDecoder()
    dec.receive_data(bytearray(wire[:4]))
    dec.receive_data(memoryview(wire)[4:])
    dec.receive_data(b"")
    assert drain(dec) == [Frame(0x82, 1, b"")]


# ---------------------------------------------------------------------------------------------
# resynchronisation and corruption properties


frames_st = st.builds(
    Frame,
    msg_type=st.integers(0, 255),
    seq=st.integers(0, 65535),
    payload=st.binary(max_size=600),
)


@given(garbage=st.binary(max_size=3000), frame=frames_st)
@settings(max_examples=150, deadline=None)
def test_resync_after_random_garbage(garbage: bytes, frame: Frame) -> None:
    wire = encode_frame(frame.msg_type, frame.seq, frame.payload)
    got, _ = feed_whole(garbage + wire)
    assert got and got[-1] == frame
    # what came out of the garbage (if anything) passed a CRC-32: it is a real frame by chance only
    # if the garbage itself contains an encoded frame, which random bytes essentially never do


@given(garbage=st.binary(min_size=1, max_size=400), frame=frames_st)
@FAST
def test_resync_after_random_garbage_bytewise(garbage: bytes, frame: Frame) -> None:
    wire = encode_frame(frame.msg_type, frame.seq, frame.payload)
    got, _ = feed_bytewise(garbage + wire)
    assert got and got[-1] == frame


def test_resync_after_long_garbage_without_zero() -> None:
    frame = Frame(0x84, 17, bytes(range(50)))
    garbage = bytes(random.Random(2).randrange(1, 256) for _ in range(20000))
    got, dec = feed_whole(garbage + encode_frame(frame.msg_type, frame.seq, frame.payload))
    assert got == [frame]
    assert dec.stats["oversize"] == 1


@st.composite
def corrupted_streams(draw):
    frames = draw(st.lists(frames_st, min_size=1, max_size=6))
    stream = bytearray(wire_of(frames))
    n_ops = draw(st.integers(1, 8))
    for _ in range(n_ops):
        if not stream:
            break
        op = draw(st.sampled_from(["flip", "drop", "insert", "truncate", "replace_run", "dup_run"]))
        i = draw(st.integers(0, len(stream) - 1))
        if op == "flip":
            stream[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "drop":
            del stream[i : i + draw(st.integers(1, 4))]
        elif op == "insert":
            stream[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "truncate":
            del stream[i:]
        elif op == "replace_run":
            run = draw(st.binary(min_size=1, max_size=16))
            stream[i : i + len(run)] = run
        else:  # duplicate a run of bytes (a retransmitted fragment)
            j = min(len(stream), i + draw(st.integers(1, 64)))
            stream[j:j] = stream[i:j]
    chunking = draw(st.lists(st.integers(1, 97), max_size=30))
    return frames, bytes(stream), chunking


@given(corrupted_streams())
@settings(max_examples=250, deadline=None)
def test_corruption_never_yields_a_frame_that_was_not_sent(case) -> None:
    sent, stream, chunking = case
    sent_set = set(sent)
    # whole
    got, dec = feed_whole(stream)
    assert all(f in sent_set for f in got)
    assert dec.stats["frames_ok"] == len(got)
    # in arbitrary chunks: identical result
    dec2 = FrameDecoder()
    got2: list[Frame] = []
    pos = 0
    for size in chunking:
        dec2.receive_data(stream[pos : pos + size])
        got2 += drain(dec2)
        pos += size
    dec2.receive_data(stream[pos:])
    got2 += drain(dec2)
    assert got2 == got
    assert dec2.stats == dec.stats
    # and the decoder still works afterwards
    dec.receive_data(encode_frame(0x82, 1, b"after"))
    assert drain(dec)[-1] == Frame(0x82, 1, b"after")


@given(st.binary(max_size=5000), st.lists(st.integers(1, 300), max_size=40))
@FAST
def test_decoder_never_raises_on_random_bytes(data: bytes, chunking: list[int]) -> None:
    dec = FrameDecoder()
    pos = 0
    for size in chunking + [len(data)]:
        dec.receive_data(data[pos : pos + size])
        drain(dec)
        pos += size
    assert dec.stats["bytes_received"] == len(data)


def test_single_bit_flips_of_a_frame_are_all_rejected() -> None:
    frame = Frame(0x02, 5, bytes(range(34)))
    wire = encode_frame(frame.msg_type, frame.seq, frame.payload)
    for i in range(1, len(wire) - 1):
        for bit in range(8):
            bad = bytearray(wire)
            bad[i] ^= 1 << bit
            got, _ = feed_whole(bytes(bad))
            assert all(f == frame for f in got)
            assert not got  # CRC-32 detects every single-bit error
