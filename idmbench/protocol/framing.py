"""Framing layer of the idmbench wire protocol (sans-I/O).

On the wire every frame is ``0x00 || COBS(body) || 0x00`` where::

    body = version:u8 | msg_type:u8 | seq:u16 LE | payload[0..MAX_PAYLOAD] | crc32:u32 LE

and the CRC-32 is ``zlib.crc32(version | msg_type | seq | payload)`` (CRC-32/ISO-HDLC). The
leading 0x00 terminates whatever garbage a receiver may have buffered, so the frame that follows
it is always decoded on its own (resynchronisation). Empty frames (two consecutive 0x00) carry
nothing and are ignored.

:class:`FrameDecoder` accepts arbitrary bytes and never raises because of them: a frame that is
oversize, fails COBS decoding, is too short, fails the CRC or has an unknown protocol version is
dropped and counted in :attr:`FrameDecoder.stats`. See docs/protocol.md for the full rules.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

from idmbench.protocol.errors import LocalProtocolError, RemoteProtocolError

__all__ = [
    "PROTOCOL_VERSION",
    "HEADER_SIZE",
    "SEQ_MODULUS",
    "CRC_SIZE",
    "MAX_PAYLOAD",
    "MAX_BODY",
    "MAX_ENCODED",
    "MAX_WIRE_FRAME",
    "FRAME_STAT_KEYS",
    "Frame",
    "FrameDecoder",
    "cobs_encode",
    "cobs_decode",
    "crc32",
    "encode_body",
    "decode_body",
    "encode_frame",
]

PROTOCOL_VERSION = 2
"""Value of the first header byte. Frames with any other value are dropped (``bad_version``).
Version 2 widened seq from 8 to 16 bits (docs/protocol.md, section 6)."""

HEADER_SIZE = 4
"""version u8, msg_type u8, seq u16 little-endian."""

SEQ_MODULUS = 1 << 16
"""Sequence numbers count 0 .. SEQ_MODULUS - 1 and wrap."""

CRC_SIZE = 4

MAX_PAYLOAD = 8192
"""Largest payload (bytes between header and CRC) a frame may carry."""

MAX_BODY = HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE
"""8200: largest decoded frame body."""

MAX_ENCODED = MAX_BODY + MAX_BODY // 254 + 1
"""8233: largest COBS encoding of a body (worst-case COBS overhead is 1 + n // 254 bytes)."""

MAX_WIRE_FRAME = MAX_ENCODED + 2
"""8235: largest frame on the wire, both 0x00 delimiters included."""

_MIN_BODY = HEADER_SIZE + CRC_SIZE
_CRC = struct.Struct("<I")
_HEADER = struct.Struct("<BBH")

FRAME_STAT_KEYS = (
    "frames_ok",
    "crc_errors",
    "cobs_errors",
    "oversize",
    "too_short",
    "bad_version",
    "bytes_received",
)
"""Counters of :attr:`FrameDecoder.stats` (all start at 0 and only grow)."""


def crc32(data: bytes) -> int:
    """CRC-32/ISO-HDLC (the zlib / Ethernet CRC) of ``data``: poly 0x04C11DB7 reflected,
    init 0xFFFFFFFF, final xor 0xFFFFFFFF. ``crc32(b"123456789") == 0xCBF43926``."""
    return zlib.crc32(data) & 0xFFFFFFFF


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing (Cheshire & Baker 1999) of ``data``.

    The result contains no 0x00 byte and is at most ``len(data) + len(data) // 254 + 1`` bytes
    long. The encoding is canonical: a final run of exactly 254 non-zero bytes is not followed
    by a ``0x01`` code byte.
    """
    data = bytes(data)
    out = bytearray()
    pieces = data.split(b"\x00")
    last_index = len(pieces) - 1
    for index, piece in enumerate(pieces):
        length = len(piece)
        pos = 0
        while length - pos >= 254:
            out.append(0xFF)
            out += piece[pos : pos + 254]
            pos += 254
        if index == last_index and length > 0 and pos == length:
            break  # canonical: the data ends right after a full 254-byte block
        out.append(length - pos + 1)
        out += piece[pos:]
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode` (``data`` without the 0x00 delimiters).

    Raises :class:`RemoteProtocolError` if ``data`` contains 0x00 or a code byte points past the
    end. Also accepts the non-canonical trailing ``0x01`` after a full block.
    """
    data = bytes(data)
    n = len(data)
    if data.find(0) >= 0:
        raise RemoteProtocolError("COBS data contains a 0x00 byte")
    out = bytearray()
    i = 0
    while i < n:
        code = data[i]
        i += 1
        end = i + code - 1
        if end > n:
            raise RemoteProtocolError(f"COBS code byte 0x{code:02X} runs past the end of the frame")
        out += data[i:end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def encode_body(msg_type: int, seq: int, payload: bytes, version: int = PROTOCOL_VERSION) -> bytes:
    """``version | msg_type | seq (u16 LE) | payload | crc32 LE`` (the frame body before COBS)."""
    for name, value, top in (("version", version, 255), ("msg_type", msg_type, 255), ("seq", seq, SEQ_MODULUS - 1)):
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= top:
            raise LocalProtocolError(f"frame {name} must be an int in 0..{top}, got {value!r}")
    payload = bytes(payload)
    if len(payload) > MAX_PAYLOAD:
        raise LocalProtocolError(f"payload of {len(payload)} bytes exceeds MAX_PAYLOAD={MAX_PAYLOAD}")
    head = _HEADER.pack(version, msg_type, seq) + payload
    return head + _CRC.pack(crc32(head))


def encode_frame(msg_type: int, seq: int, payload: bytes = b"") -> bytes:
    """The complete wire bytes of one frame: ``0x00 || COBS(body) || 0x00``.

    Raises :class:`LocalProtocolError` if ``msg_type`` is not in 0..255, ``seq`` not in 0..65535, or the payload
    is longer than :data:`MAX_PAYLOAD`.
    """
    return b"\x00" + cobs_encode(encode_body(msg_type, seq, payload)) + b"\x00"


@dataclass(frozen=True)
class Frame:
    """One accepted frame: CRC verified, ``version == PROTOCOL_VERSION``."""

    msg_type: int
    seq: int
    payload: bytes
    version: int = PROTOCOL_VERSION


_DROP_REASONS = {
    "too_short": "frame body shorter than header + CRC",
    "oversize": "frame body longer than MAX_BODY",
    "crc_errors": "CRC mismatch",
    "bad_version": "unknown protocol version",
}


def _parse_body(body: bytes) -> Frame | str:
    """The frame, or the name of the counter under which the body is dropped."""
    n = len(body)
    if n < _MIN_BODY:
        return "too_short"
    if n > MAX_BODY:
        return "oversize"
    (received,) = _CRC.unpack_from(body, n - CRC_SIZE)
    if crc32(body[: n - CRC_SIZE]) != received:
        return "crc_errors"
    if body[0] != PROTOCOL_VERSION:
        return "bad_version"
    _, msg_type, seq = _HEADER.unpack_from(body)
    return Frame(msg_type=msg_type, seq=seq, payload=bytes(body[HEADER_SIZE : n - CRC_SIZE]))


def decode_body(body: bytes) -> Frame:
    """Check and split a COBS-decoded body (length, CRC, version).

    Raises :class:`RemoteProtocolError` if the body must be dropped.
    """
    result = _parse_body(bytes(body))
    if isinstance(result, str):
        raise RemoteProtocolError(_DROP_REASONS[result])
    return result


class FrameDecoder:
    """Incremental, never-raising frame decoder.

    Feed any bytes with :meth:`receive_data`; pull accepted frames with :meth:`next_frame` until
    it returns ``None`` (= need more data). Bad frames are dropped and counted in :attr:`stats`.
    Memory is bounded: at most ``MAX_ENCODED`` bytes of an unterminated frame are buffered; a
    longer run without 0x00 is discarded up to the next 0x00 and counted once as ``oversize``.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._scan = 0  # bytes of _buf already known to contain no 0x00
        self._discarding = False  # inside an oversize frame, dropping until the next 0x00
        self._stats = dict.fromkeys(FRAME_STAT_KEYS, 0)

    @property
    def stats(self) -> dict[str, int]:
        """A copy of the counters (see :data:`FRAME_STAT_KEYS`)."""
        return dict(self._stats)

    @property
    def buffered(self) -> int:
        """Bytes received and not yet consumed (part of an unterminated frame)."""
        return len(self._buf)

    def receive_data(self, data: bytes) -> None:
        """Append received bytes (any length, including empty). Never raises on content."""
        self._stats["bytes_received"] += len(data)
        self._buf += data

    def next_frame(self) -> Frame | None:
        """The next accepted frame, or ``None`` if the buffered bytes hold no complete frame."""
        buf = self._buf
        stats = self._stats
        while True:
            idx = buf.find(0, self._scan)
            if idx < 0:
                if len(buf) > MAX_ENCODED:
                    if not self._discarding:
                        stats["oversize"] += 1
                        self._discarding = True
                    buf.clear()
                self._scan = len(buf)
                return None
            chunk = bytes(buf[:idx])
            del buf[: idx + 1]
            self._scan = 0
            if self._discarding:
                self._discarding = False  # the tail of an oversize frame, already counted
                continue
            if not chunk:
                continue  # empty frame: a delimiter pair / sync byte
            if len(chunk) > MAX_ENCODED:
                stats["oversize"] += 1
                continue
            try:
                body = cobs_decode(chunk)
            except RemoteProtocolError:
                stats["cobs_errors"] += 1
                continue
            result = _parse_body(body)
            if isinstance(result, str):
                stats[result] += 1
                continue
            stats["frames_ok"] += 1
            return result
