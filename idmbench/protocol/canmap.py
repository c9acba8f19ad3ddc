"""The protocol byte stream carried in CAN frames (sans-I/O: no python-can, no clock).

CAN is a transport here, not a second protocol: each direction's byte stream of COBS/CRC-32
frames (docs/protocol.md) is cut into consecutive CAN data fields on one identifier per
direction. Every data field starts with a one-byte *segment header*::

    bit 7     START    set on the first segment a sender transmits after it (re)started
    bits 0-6  COUNTER  0..127, +1 per segment on this identifier, wraps (0 with START)

followed by 0..7 stream bytes (classic CAN, data field up to 8 bytes) or 0..63 (CAN FD, data
field up to 64 bytes; only the FD lengths 0-8, 12, 16, 20, 24, 32, 48, 64 exist).

A receiver checks the counter of every segment. When it jumps (a CAN frame was lost), the
receiver ends the protocol frame in flight with a deliberate COBS error and discards the
stream up to the next 0x00 delimiter: no protocol frame is ever spliced together from bytes on
both sides of a gap, a loss costs exactly the protocol frame(s) it touched, the frame decoder
counts it like a damaged frame on a serial line, and the host's retransmission (same seq,
device-side duplicate cache) recovers. Corruption that slips past the CAN CRC is caught by the
protocol's CRC-32.

FD padding: a data field whose length is not an FD length is padded with 0x00 only when the
stream bytes in it end with 0x00 (a frame boundary), because extra 0x00 there are idle fill the
protocol ignores. Otherwise the segmenter splits the bytes into exact FD lengths instead.

The full mapping (identifiers, the link error frame, the DBC) is documented in docs/can.md.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "CLASSIC_MAX_DATA",
    "FD_MAX_DATA",
    "FD_LENGTHS",
    "START_FLAG",
    "COUNTER_MASK",
    "CanIds",
    "DEFAULT_IDS",
    "StreamSegmenter",
    "StreamReassembler",
    "Gap",
    "LinkErrorCode",
    "LinkErrorReport",
    "REASSEMBLER_STAT_KEYS",
    "fd_length",
    "segments_needed",
]

CLASSIC_MAX_DATA = 8
"""Longest classic CAN data field, bytes (1 header + 7 stream bytes)."""

FD_MAX_DATA = 64
"""Longest CAN FD data field, bytes (1 header + 63 stream bytes)."""

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
"""The data field lengths a CAN FD frame can have (DLC 0..15), bytes."""

START_FLAG = 0x80
COUNTER_MASK = 0x7F


@dataclass(frozen=True)
class CanIds:
    """11-bit arbitration identifiers of the link. A lower ID wins arbitration: a host request
    (e.g. Stop) goes ahead of the device's bulk data; the device's error report ahead of both."""

    err: int = 0x110  # device -> host link error report (LinkErrorReport), 8 bytes
    h2d: int = 0x120  # host -> device stream segments
    d2h: int = 0x121  # device -> host stream segments

    def __post_init__(self) -> None:
        ids = (self.err, self.h2d, self.d2h)
        if len(set(ids)) != 3 or not all(0 <= i <= 0x7FF for i in ids):
            raise ValueError(f"CAN ids must be three different 11-bit ids, got {ids}")


DEFAULT_IDS = CanIds()


def fd_length(n: int) -> int:
    """Smallest CAN FD data field length >= ``n`` bytes (``n`` <= 64)."""
    for length in FD_LENGTHS:
        if length >= n:
            return length
    raise ValueError(f"{n} bytes do not fit a CAN FD frame")


def _fd_floor(n: int) -> int:
    return max(length for length in FD_LENGTHS if length <= n)


def segments_needed(n_bytes: int, fd: bool) -> int:
    """CAN frames that carry ``n_bytes`` of stream ending on a frame boundary (padding allowed)."""
    per = (FD_MAX_DATA if fd else CLASSIC_MAX_DATA) - 1
    return -(-n_bytes // per)


class StreamSegmenter:
    """Sender side: cuts one direction's byte stream into CAN data fields with segment headers.

    The first segment carries :data:`START_FLAG` and counter 0, so the receiver resynchronises
    without reporting a gap. ``fd`` selects 64-byte FD fields instead of 8-byte classic ones and
    may change from call to call (the emulator answers in the format the host used).
    """

    def __init__(self) -> None:
        self._counter = 0
        self._started = False
        self.segments_sent = 0

    def _header(self) -> int:
        head = self._counter | (0 if self._started else START_FLAG)
        self._started = True
        self._counter = (self._counter + 1) & COUNTER_MASK
        self.segments_sent += 1
        return head

    def split(self, data: bytes, fd: bool = False) -> list[bytes]:
        """The CAN data fields (header + stream bytes) that carry ``data``, in order."""
        data = bytes(data)
        out: list[bytes] = []
        n = len(data)
        pos = 0
        if not fd:
            while pos < n:
                chunk = data[pos : pos + CLASSIC_MAX_DATA - 1]
                out.append(bytes((self._header(),)) + chunk)
                pos += len(chunk)
            return out
        while pos < n:
            left = n - pos
            if left >= FD_MAX_DATA - 1:
                take, pad = FD_MAX_DATA - 1, 0
            else:
                want = fd_length(left + 1)
                if want == left + 1:
                    take, pad = left, 0
                elif data[-1] == 0:
                    take, pad = left, want - left - 1  # 0x00 after a delimiter is idle fill
                else:
                    take, pad = _fd_floor(left + 1) - 1, 0  # mid-frame: exact lengths, no fill
            out.append(bytes((self._header(),)) + data[pos : pos + take] + bytes(pad))
            pos += take
        return out


@dataclass(frozen=True)
class Gap:
    """A segment counter jump: ``expected`` counter, ``got`` the header byte received."""

    expected: int
    got: int


REASSEMBLER_STAT_KEYS = ("segments", "gaps", "duplicates", "restarts", "bad_segments", "discarded_bytes")


class StreamReassembler:
    """Receiver side: checks segment counters and returns the stream bytes to decode.

    :meth:`feed` takes one CAN data field and returns its stream bytes at once (a slow bus
    still shows progress). After a counter gap (lost frames), a missing header (empty data
    field) or a restart of the sender, the protocol frame in flight is killed with a COBS
    error (see :meth:`_poison`) and the stream is discarded up to the next 0x00, so the
    frame decoder drops it and counts it, exactly like a frame damaged on a serial line; no
    frame is ever assembled from bytes on both sides of a gap. Joining mid-stream (first
    segment seen) discards up to the first 0x00 too. A segment identical to the previous one
    (CAN's rare double reception) is ignored.
    """

    def __init__(self) -> None:
        self._expected: int | None = None
        self._discarding = True  # until the first 0x00: we may have joined in mid-frame
        self._last: bytes | None = None
        # COBS state of the frame in flight: bytes passed on since its 0x00, bytes left in its group
        self._in_frame = 0
        self._left = 0
        self.last_gap: Gap | None = None
        self._stats = dict.fromkeys(REASSEMBLER_STAT_KEYS, 0)

    @property
    def stats(self) -> dict[str, int]:
        """Counters (:data:`REASSEMBLER_STAT_KEYS`); ``gaps`` counts detected losses."""
        return dict(self._stats)

    @property
    def gaps(self) -> int:
        return self._stats["gaps"]

    def _poison(self) -> bytes:
        """Bytes that make the frame decoder drop the frame in flight (docs/protocol.md 3.4 step 3).

        Inside a COBS group, a 0x00 leaves the group short; at a group boundary a code byte 0xFF
        followed by 0x00 points past the end. Either way COBS decoding fails, deterministically
        (no reliance on the CRC).
        """
        if not self._in_frame:
            return b""
        out = b"\x00" if self._left else b"\xff\x00"
        self._in_frame = self._left = 0
        return out

    def _track(self, data: bytes) -> None:
        """Follow the COBS group structure of ``data`` (jumps from code byte to code byte)."""
        i, n = 0, len(data)
        left, in_frame = self._left, self._in_frame
        while i < n:
            if left == 0:
                code = data[i]
                i += 1
                if code == 0:
                    in_frame = 0  # delimiter: the next byte starts a new frame
                else:
                    left, in_frame = code - 1, in_frame + 1
                continue
            stop = min(n, i + left)
            z = data.find(0, i, stop)
            if z >= 0:  # a delimiter inside a group: that frame ends short (the decoder drops it)
                left, in_frame, i = 0, 0, z + 1
                continue
            in_frame += stop - i
            left -= stop - i
            i = stop
        self._left, self._in_frame = left, in_frame

    def _resync(self) -> bytes:
        self._discarding = True
        return self._poison()

    def feed(self, field: bytes) -> bytes:
        """One received data field (header + stream bytes) -> the stream bytes to decode (or b"")."""
        st = self._stats
        st["segments"] += 1
        if not field:
            st["bad_segments"] += 1
            self._expected = None  # no header: we cannot tell what comes next
            return self._resync()
        field = bytes(field)
        head = field[0]
        counter = head & COUNTER_MASK
        out = b""
        if field == self._last:  # same counter, same bytes: the same frame received twice
            st["duplicates"] += 1
            return b""
        if head & START_FLAG:
            if self._expected is not None:
                st["restarts"] += 1
            out = self._resync()
        elif self._expected is not None and counter != self._expected:
            st["gaps"] += 1
            self.last_gap = Gap(self._expected, head)
            out = self._resync()
        self._expected = (counter + 1) & COUNTER_MASK
        self._last = field
        payload = field[1:]
        if self._discarding:
            i = payload.find(0)
            if i < 0:
                st["discarded_bytes"] += len(payload)
                return out
            st["discarded_bytes"] += i
            payload = payload[i:]  # keep the 0x00: it ends the poisoned frame cleanly
            self._discarding = False
        self._track(payload)
        return out + payload


class LinkErrorCode(IntEnum):
    """Code byte of a :class:`LinkErrorReport`."""

    SEGMENT_GAP = 1  # the segment counter on the host -> device id jumped: frames were lost
    BAD_SEGMENT = 2  # a data field without header, or a remote frame, on the host -> device id


_REPORT = struct.Struct("<BBBBI")


@dataclass(frozen=True)
class LinkErrorReport:
    """Device -> host diagnostic (id ``CanIds.err``, 8 bytes): the device saw a broken host stream.

    Informative only: recovery is the host's retransmission. Layout: ``u8 code``, ``u8 expected``
    counter, ``u8 got`` (the header byte received), ``u8 reserved = 0``, ``u32 total`` gaps and
    bad segments the device has seen since it started (little-endian).
    """

    code: LinkErrorCode
    expected: int = 0
    got: int = 0
    total: int = 0

    def encode(self) -> bytes:
        return _REPORT.pack(int(self.code), self.expected & 0xFF, self.got & 0xFF, 0, self.total & 0xFFFFFFFF)

    @classmethod
    def decode(cls, data: bytes) -> "LinkErrorReport":
        """ValueError if ``data`` is not 8 bytes or has an unknown code."""
        if len(data) != _REPORT.size:
            raise ValueError(f"link error report of {len(data)} bytes, expected {_REPORT.size}")
        code, expected, got, _, total = _REPORT.unpack(bytes(data))
        return cls(LinkErrorCode(code), expected, got, total)
