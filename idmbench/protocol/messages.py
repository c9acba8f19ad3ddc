"""Messages of the idmbench wire protocol and their payload layouts.

Every message is a frozen dataclass. The single table :data:`MESSAGE_SPECS` maps each message
type byte to its class and its payload layout (an ordered list of wire fields, in the same order
as the dataclass fields). All multi-byte values are little-endian and unaligned; floats are IEEE
754 binary64 so host and device use bit-identical values; strings are ``u8 length + UTF-8``.

Type bytes with bit 7 clear (0x01..0x7F) are host -> device requests, bit 7 set (0x81..0xFF)
are device -> host replies.

:func:`encode_message` raises :class:`LocalProtocolError` for values that cannot be put on the
wire (negative or too large integers, NaN/inf floats, strings longer than 255 UTF-8 bytes, ...).
:func:`decode_message` raises :class:`RemoteProtocolError` for payloads that do not decode
(unknown type, wrong length, bad enum value, bad UTF-8, non-finite float).
"""

from __future__ import annotations

import functools
import math
import numbers
import operator
import struct
from dataclasses import dataclass, fields
from enum import IntEnum
from typing import Any

from idmbench.protocol.errors import LocalProtocolError, RemoteProtocolError
from idmbench.protocol.framing import MAX_PAYLOAD, PROTOCOL_VERSION  # noqa: F401  (re-exported)

__all__ = [
    "PROTOCOL_VERSION",
    "MAX_STRING_BYTES",
    "MAX_DATA_SAMPLES",
    "MAX_TABLE_CHUNK",
    "HOST_WATCHDOG_MS",
    "REPLY_BIT",
    "Wave",
    "Setup",
    "ErrorCode",
    "DeviceState",
    "FaultCode",
    "Message",
    "RequestMessage",
    "ReplyMessage",
    "Hello",
    "Configure",
    "UploadTable",
    "Start",
    "Stop",
    "GetStatus",
    "ClearFault",
    "Reset",
    "Read",
    "HelloReply",
    "Ack",
    "Nak",
    "Status",
    "Data",
    "Stage",
    "ChannelWave",
    "ConfigurePlanar",
    "UploadChannelTable",
    "ReadPlanar",
    "DataPlanar",
    "ConfigureCamera",
    "MAX_PLANAR_SAMPLES",
    "PLANAR_AXES",
    "PLANAR_CHANNELS",
    "MoveState",
    "MoveFail",
    "UploadStepMap",
    "SetStepShape",
    "ConfigureMove",
    "GetMoveStatus",
    "MoveStatus",
    "MAX_STEP_MAP_POINTS",
    "UploadPlanarStepMap",
    "ConfigurePlanarMove",
    "GetPlanarMoveStatus",
    "PlanarMoveStatus",
    "PLANAR_STEP_KINDS",
    "MAX_PLANAR_STEP_AMPLITUDES",
    "UnknownMessage",
    "MalformedMessage",
    "MessageSpec",
    "MESSAGE_SPECS",
    "encode_message",
    "decode_message",
    "message_type",
    "is_request_type",
    "is_known_type",
    "expected_reply",
    "clip_utf8",
]

MAX_STRING_BYTES = 255
"""Longest string (UTF-8 bytes) a message may carry (u8 length prefix)."""

MAX_DATA_SAMPLES = 1600
"""Most samples in one :class:`Data` reply (payload 10 + 5 * 1600 = 8010 bytes)."""

MAX_TABLE_CHUNK = MAX_PAYLOAD - 6
"""8186: most DA codes in one :class:`UploadTable` (offset u32 + count u16 + codes)."""

HOST_WATCHDOG_MS = 2000
"""Device-side watchdog (docs/protocol.md, "Host watchdog"): a RUNNING device that receives no
valid frame for this long sets 0 V and faults with ``FaultCode.HOST_LOST``. The host keeps the
gaps between its frames during a run well below it (poll every <= 250 ms)."""

REPLY_BIT = 0x80
"""Set in the type byte of every device -> host message."""

PLANAR_AXES = 3
"""Laser axes of the planar stage: x, y1, y2 (docs/planar.md)."""

PLANAR_CHANNELS = 3
"""DA channels of the planar stage, one per actuator."""

MAX_PLANAR_SAMPLES = 512
"""Most samples in one :class:`DataPlanar` reply (payload 10 + 15 * 512 = 7690 bytes)."""
MAX_STEP_MAP_POINTS = 256
PLANAR_STEP_KINDS = 8
"""The planar step kinds: six actuator pairs and two rotations (docs/closed-loop.md)."""
MAX_PLANAR_STEP_AMPLITUDES = 32
"""Most amplitudes in one :class:`UploadStepMap` (3 x 256 f64 = 6144 bytes of arrays)."""


# --------------------------------------------------------------------------------------------
# enums


class Wave(IntEnum):
    SAWTOOTH = 1
    TRIANGLE = 2
    SINE = 3
    SQUARE = 4
    HOLD = 5
    TABLE = 6


class Setup(IntEnum):
    IDM = 1
    PIEZO = 2


class Stage(IntEnum):
    """What the device drives (HelloReply.stage)."""

    LINEAR = 1
    """The 1-D bench: one DA channel, one laser axis."""
    PLANAR = 2
    """The 2-D three-actuator stage: three DA channels, three laser axes (x, y1, y2)."""


class ChannelWave(IntEnum):
    """Waveform of one planar DA channel: a :class:`Wave`, or OFF (0 V)."""

    OFF = 0
    SAWTOOTH = 1
    TRIANGLE = 2
    SINE = 3
    SQUARE = 4
    HOLD = 5
    TABLE = 6


class ErrorCode(IntEnum):
    """Reason of a :class:`Nak`."""

    UNKNOWN_MESSAGE = 1
    """The request type byte is not known to the device."""
    BAD_PARAMETER = 2
    """A parameter is invalid in itself or inconsistent with the others (detail names it)."""
    BAD_STATE = 3
    """The request is not valid in the current device state (no more specific code applies)."""
    FAULT_ACTIVE = 4
    """Refused because the device is in FAULT; send ClearFault (or Reset) first."""
    OUT_OF_RANGE = 5
    """A value beyond the device limits (HelloReply), or a Read start outside the stored samples."""
    NOT_CONFIGURED = 6
    """Start without a valid configuration (or Wave.TABLE with an empty table)."""
    TABLE_TOO_LONG = 7
    """UploadTable would write past table_capacity."""
    BUSY = 8
    """Refused while RUNNING (Configure, UploadTable, Start); Stop first."""
    MALFORMED = 9
    """Known request type, but its payload does not decode (wrong length, bad enum, bad UTF-8)."""


class DeviceState(IntEnum):
    IDLE = 0
    CONFIGURED = 1
    RUNNING = 2
    DONE = 3
    FAULT = 4


class FaultCode(IntEnum):
    NONE = 0
    LASER_INVALID = 1
    OVERRUN = 2
    HOST_LOST = 3
    ABORTED = 4


class MoveState(IntEnum):
    """State of the closed-loop move (docs/closed-loop.md); NONE: no move since the last Reset."""

    NONE = 0
    MOVING = 1
    IN_WINDOW = 2
    SETTLED = 3
    HOLDING = 4
    FAILED = 5


class MoveFail(IntEnum):
    """Why a move failed (MoveState.FAILED); NONE otherwise."""

    NONE = 0
    TIMEOUT = 1
    NO_MOTION = 2
    LASER_FAULT = 3
    ABORTED = 4


# --------------------------------------------------------------------------------------------
# message classes


@dataclass(frozen=True)
class Message:
    """Base of every message.

    Its array fields take any sequence and keep a tuple (``tuple[...]`` fields: lists, numpy
    arrays, ...), its ``bytes`` fields any bytes-like value or sequence of ints, so messages
    compare and hash by value whatever they were built from."""

    def __post_init__(self) -> None:
        for name, coerce in _coercions(type(self)):
            object.__setattr__(self, name, coerce(getattr(self, name)))


@dataclass(frozen=True)
class RequestMessage(Message):
    """Base of host -> device messages."""


@dataclass(frozen=True)
class ReplyMessage(Message):
    """Base of device -> host messages."""


def _as_tuple(value: Any) -> Any:
    """Best-effort coercion of a sequence (list, numpy array, ...) to a tuple; else unchanged."""
    if isinstance(value, tuple):
        return value
    try:
        tolist = getattr(value, "tolist", None)
        return tuple(tolist() if callable(tolist) else value)
    except Exception:
        return value


def _as_bytes(value: Any) -> Any:
    """Best-effort coercion of bytes-like values / int sequences to bytes; else unchanged."""
    if isinstance(value, bytes):
        return value
    if isinstance(value, (bytearray, memoryview)):
        return bytes(value)
    try:
        tolist = getattr(value, "tolist", None)
        return bytes(tolist() if callable(tolist) else value)
    except Exception:
        return value


_COERCE_BY_TYPE = {"tuple[int, ...]": _as_tuple, "tuple[float, ...]": _as_tuple, "bytes": _as_bytes}


@functools.cache
def _coercions(cls: type) -> tuple:
    """(field name, coercion) of each array field of a message class (its annotation says which)."""
    return tuple((f.name, _COERCE_BY_TYPE[f.type]) for f in fields(cls) if f.type in _COERCE_BY_TYPE)


@dataclass(frozen=True)
class Hello(RequestMessage):
    """Ask for the device identity and limits. Reply: HelloReply. Idempotent; start every host
    session with it."""


@dataclass(frozen=True)
class Configure(RequestMessage):
    """Set the waveform of the next run. Reply: Ack or Nak."""

    wave: Wave
    amp_v: float
    freq_hz: float
    duty: float
    cycles: int
    hold_ticks: int
    setup: Setup


@dataclass(frozen=True)
class UploadTable(RequestMessage):
    """Write ``codes`` into the DA table at ``offset`` (used with Wave.TABLE). Reply: Ack or Nak."""

    offset: int
    codes: bytes


@dataclass(frozen=True)
class Start(RequestMessage):
    """Start the configured run. Reply: Ack or Nak."""


@dataclass(frozen=True)
class Stop(RequestMessage):
    """Abort: 0 V now, end the run, keep the samples. Always acknowledged."""


@dataclass(frozen=True)
class GetStatus(RequestMessage):
    """Reply: Status."""


@dataclass(frozen=True)
class ClearFault(RequestMessage):
    """Leave FAULT (to DONE, samples kept). Reply: Ack or Nak(BAD_STATE)."""


@dataclass(frozen=True)
class Reset(RequestMessage):
    """Back to IDLE: 0 V, configuration, table, samples and fault cleared. Reply: Ack."""


@dataclass(frozen=True)
class Read(RequestMessage):
    """Read up to ``max_count`` samples from absolute index ``start``; frees every sample before
    ``start``. Reply: Data (at most MAX_DATA_SAMPLES samples) or Nak(OUT_OF_RANGE)."""

    start: int
    max_count: int


@dataclass(frozen=True)
class HelloReply(ReplyMessage):
    protocol_version: int
    device_name: str
    firmware_version: str
    fs_hz: int
    optics_n: int
    buffer_capacity: int
    max_amp_v: float
    max_freq_hz: float
    table_capacity: int
    stage: Stage = Stage.LINEAR
    axes: int = 1
    channels: int = 1


@dataclass(frozen=True)
class Ack(ReplyMessage):
    pass


@dataclass(frozen=True)
class Nak(ReplyMessage):
    error: ErrorCode
    detail: str = ""


@dataclass(frozen=True)
class Status(ReplyMessage):
    state: DeviceState
    tick: int
    total_ticks: int
    samples_stored: int
    oldest_sample: int
    fault: FaultCode
    fault_tick: int


@dataclass(frozen=True)
class Data(ReplyMessage):
    """Samples ``start .. start + len(words) - 1``: laser position word and DA code of each tick."""

    start: int
    words: tuple[int, ...]
    codes: bytes


@dataclass(frozen=True)
class ConfigurePlanar(RequestMessage):
    """Set the three channels' waveforms of the next planar run. Reply: Ack or Nak.

    The run lasts ``cycles`` periods of the slowest enabled channel, then ``hold_ticks`` at 0 V.
    ``phaseN`` is the channel's phase offset in cycles, [0, 1). With ``align_edges`` a backward
    sawtooth (duty < 0.5) is generated as the exact DA-code mirror of the forward one, so its fast
    edge falls with the forward channels' (docs/planar.md, "Drive").
    """

    cycles: int
    hold_ticks: int
    align_edges: int
    wave1: ChannelWave
    amp1_v: float
    freq1_hz: float
    duty1: float
    phase1: float
    wave2: ChannelWave
    amp2_v: float
    freq2_hz: float
    duty2: float
    phase2: float
    wave3: ChannelWave
    amp3_v: float
    freq3_hz: float
    duty3: float
    phase3: float


@dataclass(frozen=True)
class UploadChannelTable(RequestMessage):
    """Write ``codes`` into planar channel ``channel``'s DA table (1..3) at ``offset``. Reply: Ack or Nak."""

    channel: int
    offset: int
    codes: bytes


@dataclass(frozen=True)
class ReadPlanar(RequestMessage):
    """As :class:`Read`, for a planar device. Reply: DataPlanar (at most MAX_PLANAR_SAMPLES samples)."""

    start: int
    max_count: int


@dataclass(frozen=True)
class ConfigureCamera(RequestMessage):
    """Trigger the planar stage's camera from the tick counter in the next run. Reply: Ack or Nak.

    A frame every ``every_ticks`` ticks from tick 0 (0: no camera in the next run), each exposed
    for ``exposure_ticks``, at most ``max_frames`` (0: no limit). Send it after ConfigurePlanar
    (which clears it) and before Start. Where the frames go is the camera's business, beside the
    link (docs/camera.md, "Frames beside the link")."""

    every_ticks: int
    exposure_ticks: int
    max_frames: int


@dataclass(frozen=True)
class DataPlanar(ReplyMessage):
    """Samples ``start ..``: per sample the three laser words (x, y1, y2) and three DA codes (1, 2, 3),
    interleaved: ``words[3 i + a]`` is axis a of sample i, ``codes[3 i + c]`` channel c + 1."""

    start: int
    words: tuple[int, ...]
    codes: bytes


@dataclass(frozen=True)
class UploadStepMap(RequestMessage):
    """The step-size map the next moves use (replaces the previous one). Reply: Ack or Nak.

    ``amp_v`` (V, increasing), ``forward_m`` / ``backward_m`` (signed single-step displacement, m)
    at ``freq_hz``, measured with ``settle_ticks`` of rest after each step and readings averaged
    over ``average_ticks`` (docs/closed-loop.md)."""

    freq_hz: float
    settle_ticks: int
    average_ticks: int
    amp_v: tuple[float, ...]
    forward_m: tuple[float, ...]
    backward_m: tuple[float, ...]


@dataclass(frozen=True)
class SetStepShape(RequestMessage):
    """The shaped steps of the uploaded step map: their ZVD spacing (half the ringing period,
    ticks) and their signed sizes (m) at the map's amplitudes. UploadStepMap clears them, so a map
    has plain steps only unless this follows it. Reply: Ack or Nak (docs/closed-loop.md "Shaped steps")."""

    shaper_half_ticks: int
    forward_m: tuple[float, ...]
    backward_m: tuple[float, ...]


@dataclass(frozen=True)
class ConfigureMove(RequestMessage):
    """Configure a closed-loop move as the next run (Start starts it). Reply: Ack or Nak.

    Target and window in laser counts; times in ticks; ``freq_hz`` must be the step map's."""

    target_counts: float
    tol_counts: float
    dwell_ticks: int
    timeout_ticks: int
    hold_ticks: int
    max_amp_v: float
    freq_hz: float


@dataclass(frozen=True)
class GetMoveStatus(RequestMessage):
    """Reply: MoveStatus."""


@dataclass(frozen=True)
class MoveStatus(ReplyMessage):
    """The last (or current) move: its state and the tick it began, why it failed, ticks run,
    steps taken (single steps and coarse cycles), the last averaged error (counts, target minus
    position; 0 before the first reading), whether and when it first settled, and the largest
    averaged error after that (counts)."""

    state: MoveState
    reason: MoveFail
    state_tick: int
    tick: int
    steps: int
    last_error_counts: float
    settled: int
    settled_tick: int
    max_hold_error_counts: float


@dataclass(frozen=True)
class UploadPlanarStepMap(RequestMessage):
    """The planar step table the next planar moves use (replaces the previous one). Reply: Ack or Nak.

    ``coarse``: 8 x 3 values, one coarse cycle of each kind (pair30 .. pair330, rot_cw, rot_ccw) at
    ``coarse_amp_v``: dx_m, dy_m, dtheta_rad, kind-major; ``single``: 8 x n x 3, one single step of
    each kind at each of the n amplitudes ``amp_v`` (V, increasing), kind-major, then amplitude."""

    freq_hz: float
    settle_ticks: int
    average_ticks: int
    coarse_cycles: int
    coarse_amp_v: float
    amp_v: tuple[float, ...]
    coarse: tuple[float, ...]
    single: tuple[float, ...]


@dataclass(frozen=True)
class ConfigurePlanarMove(RequestMessage):
    """Configure a planar closed-loop move as the next run (Start starts it). Reply: Ack or Nak.

    Target pose in m and rad (the device turns its three laser axes into the pose with its own
    laser geometry); window radius ``tol_m`` in x, y and half-width ``tol_rad`` in theta."""

    target_x_m: float
    target_y_m: float
    target_theta_rad: float
    tol_m: float
    tol_rad: float
    dwell_ticks: int
    timeout_ticks: int
    hold_ticks: int
    max_amp_v: float
    freq_hz: float


@dataclass(frozen=True)
class GetPlanarMoveStatus(RequestMessage):
    """Reply: PlanarMoveStatus."""


@dataclass(frozen=True)
class PlanarMoveStatus(ReplyMessage):
    """The last (or current) planar move: as MoveStatus, with the last error as a pose (target
    minus pose: m, m, rad; 0 before the first reading) and the largest errors after settling
    (hypot(ex, ey) in m, |etheta| in rad)."""

    state: MoveState
    reason: MoveFail
    state_tick: int
    tick: int
    steps: int
    error_x_m: float
    error_y_m: float
    error_theta_rad: float
    settled: int
    settled_tick: int
    max_hold_error_m: float
    max_hold_error_rad: float


@dataclass(frozen=True)
class UnknownMessage(Message):
    """Stand-in for a frame whose type byte is not in :data:`MESSAGE_SPECS` (never encodable).

    The device answers it with ``Nak(ErrorCode.UNKNOWN_MESSAGE, ...)``."""

    type_byte: int
    payload: bytes = b""


@dataclass(frozen=True)
class MalformedMessage(Message):
    """Stand-in for a frame of a known type whose payload does not decode (never encodable).

    The device answers it with ``Nak(ErrorCode.MALFORMED, reason)``."""

    type_byte: int
    payload: bytes
    reason: str


# --------------------------------------------------------------------------------------------
# wire field codecs


class _Codec:
    """Packs the values of one or more dataclass fields; unpacks them from a payload."""

    arity = 1

    def pack(self, values: tuple, where: str, out: bytearray) -> None:  # pragma: no cover
        raise NotImplementedError

    def unpack(self, buf: bytes, pos: int, where: str) -> tuple[tuple, int]:  # pragma: no cover
        raise NotImplementedError

    @staticmethod
    def _need(buf: bytes, pos: int, size: int, where: str) -> None:
        if pos + size > len(buf):
            raise RemoteProtocolError(f"{where}: payload too short")


def _check_int(value: Any, lo: int, hi: int, where: str) -> int:
    if isinstance(value, bool):
        raise LocalProtocolError(f"{where}: expected an int, got {value!r}")
    try:
        v = operator.index(value)
    except TypeError:
        raise LocalProtocolError(f"{where}: expected an int, got {value!r}") from None
    if not lo <= v <= hi:
        raise LocalProtocolError(f"{where}: {v} outside {lo}..{hi}")
    return v


class _UInt(_Codec):
    def __init__(self, fmt: str) -> None:
        self.struct = struct.Struct("<" + fmt)
        self.max = (1 << (8 * self.struct.size)) - 1
        self.c_type = f"u{8 * self.struct.size}"

    def pack(self, values, where, out):
        out += self.struct.pack(_check_int(values[0], 0, self.max, where))

    def unpack(self, buf, pos, where):
        self._need(buf, pos, self.struct.size, where)
        return self.struct.unpack_from(buf, pos), pos + self.struct.size


class _F64(_Codec):
    struct = struct.Struct("<d")
    c_type = "f64"

    def pack(self, values, where, out):
        v = values[0]
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise LocalProtocolError(f"{where}: expected a float, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise LocalProtocolError(f"{where}: {v} is not a finite number")
        out += self.struct.pack(v)

    def unpack(self, buf, pos, where):
        self._need(buf, pos, 8, where)
        (v,) = self.struct.unpack_from(buf, pos)
        if not math.isfinite(v):
            raise RemoteProtocolError(f"{where}: non-finite float {v}")
        return (v,), pos + 8


class _Enum8(_Codec):
    c_type = "u8"

    def __init__(self, enum: type[IntEnum]) -> None:
        self.enum = enum

    def pack(self, values, where, out):
        v = values[0]
        try:
            member = self.enum(_check_int(v, 0, 255, where))
        except ValueError:
            raise LocalProtocolError(f"{where}: {v!r} is not a {self.enum.__name__}") from None
        out.append(member)

    def unpack(self, buf, pos, where):
        self._need(buf, pos, 1, where)
        try:
            return (self.enum(buf[pos]),), pos + 1
        except ValueError:
            raise RemoteProtocolError(f"{where}: {buf[pos]} is not a {self.enum.__name__}") from None


class _Str8(_Codec):
    c_type = "str8"

    def pack(self, values, where, out):
        v = values[0]
        if not isinstance(v, str):
            raise LocalProtocolError(f"{where}: expected a str, got {v!r}")
        try:
            raw = v.encode("utf-8")
        except UnicodeEncodeError as exc:
            raise LocalProtocolError(f"{where}: not encodable as UTF-8 ({exc.reason})") from None
        if len(raw) > MAX_STRING_BYTES:
            raise LocalProtocolError(f"{where}: {len(raw)} UTF-8 bytes exceed {MAX_STRING_BYTES}")
        out.append(len(raw))
        out += raw

    def unpack(self, buf, pos, where):
        self._need(buf, pos, 1, where)
        n = buf[pos]
        self._need(buf, pos + 1, n, where)
        try:
            text = bytes(buf[pos + 1 : pos + 1 + n]).decode("utf-8")
        except UnicodeDecodeError:
            raise RemoteProtocolError(f"{where}: invalid UTF-8") from None
        return (text,), pos + 1 + n


class _Bytes16(_Codec):
    """u16 count, then count bytes."""

    c_type = "u16 n, u8[n]"

    def __init__(self, max_len: int) -> None:
        self.max_len = max_len

    def pack(self, values, where, out):
        v = values[0]
        if not isinstance(v, (bytes, bytearray, memoryview)):
            raise LocalProtocolError(f"{where}: expected bytes, got {type(v).__name__}")
        if len(v) > self.max_len:
            raise LocalProtocolError(f"{where}: {len(v)} bytes exceed {self.max_len}")
        out += struct.pack("<H", len(v))
        out += v

    def unpack(self, buf, pos, where):
        self._need(buf, pos, 2, where)
        (n,) = struct.unpack_from("<H", buf, pos)
        if n > self.max_len:
            raise RemoteProtocolError(f"{where}: count {n} exceeds {self.max_len}")
        self._need(buf, pos + 2, n, where)
        return (bytes(buf[pos + 2 : pos + 2 + n]),), pos + 2 + n


class _Samples(_Codec):
    """Two parallel arrays with one count: u16 n, u32[w n] words, u8[w n] codes (w values per sample)."""

    arity = 2

    def __init__(self, max_len: int, width: int = 1) -> None:
        self.max_len = max_len
        self.width = width
        self.c_type = "u16 n, u32[n], u8[n]" if width == 1 else f"u16 n, u32[{width} n], u8[{width} n]"

    def pack(self, values, where, out):
        words, codes = values
        if not isinstance(codes, (bytes, bytearray, memoryview)):
            raise LocalProtocolError(f"{where}: codes must be bytes, got {type(codes).__name__}")
        try:
            n = len(words)
        except TypeError:
            raise LocalProtocolError(f"{where}: words must be a sequence of ints") from None
        if n != len(codes):
            raise LocalProtocolError(f"{where}: {n} words but {len(codes)} codes")
        if n % self.width:
            raise LocalProtocolError(f"{where}: {n} words is not a multiple of {self.width} per sample")
        if n // self.width > self.max_len:
            raise LocalProtocolError(f"{where}: {n // self.width} samples exceed {self.max_len}")
        if any(isinstance(w, bool) for w in words):
            raise LocalProtocolError(f"{where}: words must be ints, not bools")
        out += struct.pack("<H", n // self.width)
        try:
            out += struct.pack(f"<{n}I", *words)
        except struct.error as exc:
            raise LocalProtocolError(f"{where}: words must be ints in 0..2**32-1 ({exc})") from None
        out += codes

    def unpack(self, buf, pos, where):
        self._need(buf, pos, 2, where)
        (n,) = struct.unpack_from("<H", buf, pos)
        if n > self.max_len:
            raise RemoteProtocolError(f"{where}: count {n} exceeds {self.max_len}")
        pos += 2
        n *= self.width
        self._need(buf, pos, 5 * n, where)
        words = struct.unpack_from(f"<{n}I", buf, pos)
        pos += 4 * n
        codes = bytes(buf[pos : pos + n])
        return (words, codes), pos + n


class _F64Array(_Codec):
    """u16 n, then n f64."""

    c_type = "u16 n, f64[n]"

    def __init__(self, max_len: int) -> None:
        self.max_len = max_len

    def pack(self, values, where, out):
        v = values[0]
        if not isinstance(v, tuple) or len(v) > self.max_len:
            raise LocalProtocolError(f"{where}: expected a sequence of at most {self.max_len} floats")
        out += struct.pack("<H", len(v))
        for i, x in enumerate(v):
            F64.pack((x,), f"{where}[{i}]", out)

    def unpack(self, buf, pos, where):
        self._need(buf, pos, 2, where)
        (n,) = struct.unpack_from("<H", buf, pos)
        if n > self.max_len:
            raise RemoteProtocolError(f"{where}: count {n} exceeds {self.max_len}")
        self._need(buf, pos + 2, 8 * n, where)
        vals = struct.unpack_from(f"<{n}d", buf, pos + 2)
        if not all(math.isfinite(x) for x in vals):
            raise RemoteProtocolError(f"{where}: non-finite float")
        return (vals,), pos + 2 + 8 * n


U8 = _UInt("B")
U16 = _UInt("H")
U32 = _UInt("I")
U64 = _UInt("Q")
F64 = _F64()
STR8 = _Str8()


# --------------------------------------------------------------------------------------------
# the message table


@dataclass(frozen=True)
class MessageSpec:
    """One row of the message table: type byte, class, payload layout and (for requests) the
    class of the successful reply (a Nak is always possible too)."""

    type_byte: int
    cls: type[Message]
    layout: tuple[tuple[tuple[str, ...], _Codec], ...]
    reply: type[ReplyMessage] | None = None

    @property
    def is_request(self) -> bool:
        return not self.type_byte & REPLY_BIT


def _f(names: str, codec: _Codec) -> tuple[tuple[str, ...], _Codec]:
    return tuple(names.split()), codec


MESSAGE_SPECS: tuple[MessageSpec, ...] = (
    # host -> device
    MessageSpec(0x01, Hello, (), reply=HelloReply),
    MessageSpec(
        0x02,
        Configure,
        (
            _f("wave", _Enum8(Wave)),
            _f("amp_v", F64),
            _f("freq_hz", F64),
            _f("duty", F64),
            _f("cycles", U32),
            _f("hold_ticks", U32),
            _f("setup", _Enum8(Setup)),
        ),
        reply=Ack,
    ),
    MessageSpec(0x03, UploadTable, (_f("offset", U32), _f("codes", _Bytes16(MAX_TABLE_CHUNK))), reply=Ack),
    MessageSpec(0x04, Start, (), reply=Ack),
    MessageSpec(0x05, Stop, (), reply=Ack),
    MessageSpec(0x06, GetStatus, (), reply=Status),
    MessageSpec(0x07, ClearFault, (), reply=Ack),
    MessageSpec(0x08, Reset, (), reply=Ack),
    MessageSpec(0x09, Read, (_f("start", U64), _f("max_count", U32)), reply=Data),
    MessageSpec(
        0x0A,
        ConfigurePlanar,
        (_f("cycles", U32), _f("hold_ticks", U32), _f("align_edges", U8))
        + tuple(
            layout
            for ch in "123"
            for layout in (
                _f(f"wave{ch}", _Enum8(ChannelWave)),
                _f(f"amp{ch}_v", F64),
                _f(f"freq{ch}_hz", F64),
                _f(f"duty{ch}", F64),
                _f(f"phase{ch}", F64),
            )
        ),
        reply=Ack,
    ),
    MessageSpec(0x0B, UploadChannelTable, (_f("channel", U8), _f("offset", U32), _f("codes", _Bytes16(MAX_TABLE_CHUNK - 1))),
                reply=Ack),
    MessageSpec(0x0C, ReadPlanar, (_f("start", U64), _f("max_count", U32)), reply=DataPlanar),
    MessageSpec(0x0D, ConfigureCamera, (_f("every_ticks", U32), _f("exposure_ticks", U32), _f("max_frames", U32)),
                reply=Ack),
    # device -> host
    MessageSpec(
        0x81,
        HelloReply,
        (
            _f("protocol_version", U8),
            _f("device_name", STR8),
            _f("firmware_version", STR8),
            _f("fs_hz", U32),
            _f("optics_n", U16),
            _f("buffer_capacity", U32),
            _f("max_amp_v", F64),
            _f("max_freq_hz", F64),
            _f("table_capacity", U32),
            _f("stage", _Enum8(Stage)),
            _f("axes", U8),
            _f("channels", U8),
        ),
    ),
    MessageSpec(0x82, Ack, ()),
    MessageSpec(0x83, Nak, (_f("error", _Enum8(ErrorCode)), _f("detail", STR8))),
    MessageSpec(
        0x84,
        Status,
        (
            _f("state", _Enum8(DeviceState)),
            _f("tick", U64),
            _f("total_ticks", U64),
            _f("samples_stored", U64),
            _f("oldest_sample", U64),
            _f("fault", _Enum8(FaultCode)),
            _f("fault_tick", U64),
        ),
    ),
    MessageSpec(0x85, Data, (_f("start", U64), _f("words codes", _Samples(MAX_DATA_SAMPLES)))),
    MessageSpec(0x86, DataPlanar, (_f("start", U64), _f("words codes", _Samples(MAX_PLANAR_SAMPLES, width=PLANAR_AXES)))),
    # closed-loop positioning (docs/protocol.md section 12, docs/closed-loop.md)
    MessageSpec(
        0x10,
        UploadStepMap,
        (
            _f("freq_hz", F64),
            _f("settle_ticks", U16),
            _f("average_ticks", U16),
            _f("amp_v", _F64Array(MAX_STEP_MAP_POINTS)),
            _f("forward_m", _F64Array(MAX_STEP_MAP_POINTS)),
            _f("backward_m", _F64Array(MAX_STEP_MAP_POINTS)),
        ),
        reply=Ack,
    ),
    MessageSpec(
        0x11,
        ConfigureMove,
        (
            _f("target_counts", F64),
            _f("tol_counts", F64),
            _f("dwell_ticks", U32),
            _f("timeout_ticks", U32),
            _f("hold_ticks", U32),
            _f("max_amp_v", F64),
            _f("freq_hz", F64),
        ),
        reply=Ack,
    ),
    MessageSpec(0x12, GetMoveStatus, (), reply=MoveStatus),
    MessageSpec(
        0x16,
        SetStepShape,
        (
            _f("shaper_half_ticks", U16),
            _f("forward_m", _F64Array(MAX_STEP_MAP_POINTS)),
            _f("backward_m", _F64Array(MAX_STEP_MAP_POINTS)),
        ),
        reply=Ack,
    ),
    MessageSpec(
        0x90,
        MoveStatus,
        (
            _f("state", _Enum8(MoveState)),
            _f("reason", _Enum8(MoveFail)),
            _f("state_tick", U64),
            _f("tick", U64),
            _f("steps", U32),
            _f("last_error_counts", F64),
            _f("settled", U8),
            _f("settled_tick", U64),
            _f("max_hold_error_counts", F64),
        ),
    ),
    # planar closed-loop moves (docs/protocol.md section 12)
    MessageSpec(
        0x13,
        UploadPlanarStepMap,
        (
            _f("freq_hz", F64),
            _f("settle_ticks", U16),
            _f("average_ticks", U16),
            _f("coarse_cycles", U16),
            _f("coarse_amp_v", F64),
            _f("amp_v", _F64Array(MAX_PLANAR_STEP_AMPLITUDES)),
            _f("coarse", _F64Array(PLANAR_STEP_KINDS * 3)),
            _f("single", _F64Array(PLANAR_STEP_KINDS * MAX_PLANAR_STEP_AMPLITUDES * 3)),
        ),
        reply=Ack,
    ),
    MessageSpec(
        0x14,
        ConfigurePlanarMove,
        (
            _f("target_x_m", F64),
            _f("target_y_m", F64),
            _f("target_theta_rad", F64),
            _f("tol_m", F64),
            _f("tol_rad", F64),
            _f("dwell_ticks", U32),
            _f("timeout_ticks", U32),
            _f("hold_ticks", U32),
            _f("max_amp_v", F64),
            _f("freq_hz", F64),
        ),
        reply=Ack,
    ),
    MessageSpec(0x15, GetPlanarMoveStatus, (), reply=PlanarMoveStatus),
    MessageSpec(
        0x91,
        PlanarMoveStatus,
        (
            _f("state", _Enum8(MoveState)),
            _f("reason", _Enum8(MoveFail)),
            _f("state_tick", U64),
            _f("tick", U64),
            _f("steps", U32),
            _f("error_x_m", F64),
            _f("error_y_m", F64),
            _f("error_theta_rad", F64),
            _f("settled", U8),
            _f("settled_tick", U64),
            _f("max_hold_error_m", F64),
            _f("max_hold_error_rad", F64),
        ),
    ),
)

_BY_TYPE: dict[int, MessageSpec] = {}
_BY_CLASS: dict[type, MessageSpec] = {}


def _build_index() -> None:
    for spec in MESSAGE_SPECS:
        assert spec.type_byte not in _BY_TYPE and spec.cls not in _BY_CLASS, spec
        assert issubclass(spec.cls, RequestMessage if spec.is_request else ReplyMessage), spec
        names = tuple(n for group, _ in spec.layout for n in group)
        assert names == tuple(f.name for f in fields(spec.cls)), (spec.cls, names)
        assert all(len(group) == codec.arity for group, codec in spec.layout), spec
        _BY_TYPE[spec.type_byte] = spec
        _BY_CLASS[spec.cls] = spec


_build_index()


# --------------------------------------------------------------------------------------------
# encode / decode


def message_type(msg: Message | type[Message]) -> int:
    """Type byte of a message (instance or class). LocalProtocolError if not in the table."""
    cls = msg if isinstance(msg, type) else type(msg)
    spec = _BY_CLASS.get(cls)
    if spec is None:
        raise LocalProtocolError(f"{cls.__name__} is not an encodable message")
    return spec.type_byte


def is_known_type(type_byte: int) -> bool:
    return type_byte in _BY_TYPE


def is_request_type(type_byte: int) -> bool:
    """True for host -> device type bytes (bit 7 clear), known or not."""
    return not type_byte & REPLY_BIT


def expected_reply(request: RequestMessage | type[RequestMessage]) -> type[ReplyMessage]:
    """The reply class a request gets when it succeeds (Nak is the only other valid reply)."""
    cls = request if isinstance(request, type) else type(request)
    spec = _BY_CLASS.get(cls)
    if spec is None or spec.reply is None:
        raise LocalProtocolError(f"{cls.__name__} is not a request")
    return spec.reply


def encode_message(msg: Message) -> tuple[int, bytes]:
    """``(type_byte, payload)`` of a message. LocalProtocolError if it cannot be encoded."""
    spec = _BY_CLASS.get(type(msg))
    if spec is None:
        raise LocalProtocolError(f"{type(msg).__name__} is not an encodable message")
    out = bytearray()
    for names, codec in spec.layout:
        where = f"{spec.cls.__name__}.{'/'.join(names)}"
        codec.pack(tuple(getattr(msg, n) for n in names), where, out)
    if len(out) > MAX_PAYLOAD:  # pragma: no cover - every layout is bounded below the limit
        raise LocalProtocolError(f"{spec.cls.__name__}: payload of {len(out)} bytes exceeds {MAX_PAYLOAD}")
    return spec.type_byte, bytes(out)


def decode_message(type_byte: int, payload: bytes) -> Message:
    """Message of a given type byte and payload. RemoteProtocolError if it does not decode."""
    spec = _BY_TYPE.get(type_byte)
    if spec is None:
        raise RemoteProtocolError(f"unknown message type 0x{type_byte:02X}")
    buf = bytes(payload)
    pos = 0
    values: dict[str, Any] = {}
    for names, codec in spec.layout:
        where = f"{spec.cls.__name__}.{'/'.join(names)}"
        got, pos = codec.unpack(buf, pos, where)
        values.update(zip(names, got))
    if pos != len(buf):
        raise RemoteProtocolError(
            f"{spec.cls.__name__}: payload is {len(buf)} bytes, expected {pos} ({len(buf) - pos} extra)"
        )
    return spec.cls(**values)


def clip_utf8(text: str, max_bytes: int = MAX_STRING_BYTES) -> str:
    """``text`` shortened (on a character boundary) to at most ``max_bytes`` UTF-8 bytes, e.g. for
    a Nak detail built from user input."""
    raw = text.encode("utf-8", errors="replace")
    if len(raw) <= max_bytes:
        return raw.decode("utf-8")
    return raw[:max_bytes].decode("utf-8", errors="ignore")
