"""CAN transport over python-can: any python-can bus as the project's byte pipe to the device.

The protocol byte stream is carried as described in :mod:`idmbench.protocol.canmap` (segment
header with a counter, one identifier per direction, classic 8-byte or FD 64-byte frames);
docs/can.md has the mapping and how to watch the traffic. Any python-can interface works
(``socketcan`` on ``can0``, ``pcan``, ``kvaser``, ``slcan`` for CANable-type adapters and for the
emulator's ``--can slcan-pty``); settings missing from the command line come from python-can's
own configuration (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``, ``CAN_CONFIG``, ~/.canrc).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Iterable, Iterator

import can

from idmbench.errors import ConfigError, DeviceGone, LinkError
from idmbench.protocol import FrameDecoder, ProtocolError, decode_message
from idmbench.protocol.canmap import DEFAULT_IDS, CanIds, LinkErrorReport, StreamReassembler, StreamSegmenter
from idmbench.transport.base import Transport

log = logging.getLogger(__name__)

DEFAULT_INTERFACE = "slcan"
DEFAULT_BITRATE = 500_000  # bit/s, nominal (arbitration) rate
DEFAULT_DATA_BITRATE = 2_000_000  # bit/s, CAN FD data phase
SLCAN_FD_CLOCK_HZ = 80_000_000  # only used to build a BitTimingFd; slcan sends just S<n> and Y<n>
DRAIN_LIMIT = 4096  # frames taken in one read_some() before handing bytes to the protocol

_OWN_KEYS = ("interface", "channel", "bitrate", "fd", "data_bitrate")


@dataclass(frozen=True)
class CanSettings:
    """Where and how to open the bus. ``channel`` None means: start the emulator (slcan).

    ``bitrate`` (nominal) and ``data_bitrate`` (CAN FD data phase) are in bit/s.
    """

    interface: str = DEFAULT_INTERFACE
    channel: str | None = None
    bitrate: int = DEFAULT_BITRATE
    fd: bool = False
    data_bitrate: int = DEFAULT_DATA_BITRATE
    extra: dict[str, Any] = field(default_factory=dict)  # other python-can config keys, passed through

    def describe(self) -> str:
        mode = f"FD {self.bitrate // 1000}k/{self.data_bitrate // 1000}k" if self.fd else f"{self.bitrate // 1000}k"
        return f"CAN {self.interface}:{self.channel} ({mode})"


def resolve_settings(interface: str | None = None, channel: str | None = None, bitrate: int | None = None,
                     fd: bool | None = None, data_bitrate: int | None = None) -> CanSettings:
    """Command-line values, else python-can's configuration (environment, then config files), else defaults.

    ConfigError for values that do not parse (``CAN_BITRATE=fast``).
    """
    given = {k: v for k, v in zip(_OWN_KEYS, (interface, channel, bitrate, fd, data_bitrate)) if v is not None}
    merged: dict[str, Any] = {}
    # python-can's order of precedence (can.util.load_config): given > environment > config file
    for source in (given, can.util.load_environment_config(), can.util.load_file_config()):
        for key, val in source.items():
            if key == "bustype":
                key = "interface"
            merged.setdefault(key, can.util.cast_from_string(val) if isinstance(val, str) else val)
    try:
        iface = str(merged.pop("interface", None) or DEFAULT_INTERFACE)
        chan = merged.pop("channel", None)
        rate = int(merged.pop("bitrate", None) or DEFAULT_BITRATE)
        use_fd = merged.pop("fd", False) not in (0, False, "0", "false", "False", None)
        drate = int(merged.pop("data_bitrate", None) or DEFAULT_DATA_BITRATE)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"CAN settings: {exc}") from None
    if rate <= 0 or drate <= 0:
        raise ConfigError(f"CAN bit rates must be > 0, got {rate} and {drate}")
    if iface not in can.VALID_INTERFACES:
        raise ConfigError(f"CAN interface {iface!r} is not known to python-can (one of: {', '.join(sorted(can.VALID_INTERFACES))})")
    return CanSettings(iface, None if chan in (None, "") else str(chan), rate, use_fd, drate, merged)


def bus_kwargs(settings: CanSettings) -> dict[str, Any]:
    """Keyword arguments for ``can.Bus`` (python-can 4.6) for these settings."""
    kw: dict[str, Any] = {**settings.extra, "interface": settings.interface, "channel": settings.channel}
    ids = DEFAULT_IDS
    # kernel / driver side filtering where the interface has it; python-can filters in software otherwise
    kw.setdefault("can_filters", [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in (ids.d2h, ids.err)])
    if settings.interface == "slcan":
        kw.setdefault("sleep_after_open", 0)  # a CANable or the emulator needs no 2 s reset pause
        if settings.fd:
            # python-can's slcan takes the FD data rate only through a BitTimingFd (sends S<n>, Y<n>)
            kw.setdefault("timing", can.BitTimingFd.from_sample_point(
                f_clock=SLCAN_FD_CLOCK_HZ, nom_bitrate=settings.bitrate, nom_sample_point=80.0,
                data_bitrate=settings.data_bitrate, data_sample_point=80.0))
        else:
            kw["bitrate"] = settings.bitrate
    else:
        kw["bitrate"] = settings.bitrate
        if settings.fd:
            kw["fd"] = True
            kw["data_bitrate"] = settings.data_bitrate
    return kw


class CanTransport(Transport):
    """The byte pipe over a python-can bus: writes are segmented, reads reassembled and checked.

    ``stats`` counts segments, gaps (lost device -> host frames: the protocol frame they touched
    is dropped and retransmitted), ``peer_reports`` (the device saw a gap in our frames),
    ``foreign`` (other traffic on the bus, ignored) and ``garbled`` (frames the interface
    could not parse).
    """

    def __init__(self, bus: can.BusABC, fd: bool = False, ids: CanIds = DEFAULT_IDS, description: str = "CAN"):
        self.bus = bus
        self.fd = fd
        self.ids = ids
        self.description = description
        self._tx = StreamSegmenter()
        self._rx = StreamReassembler()
        self._closed = False
        self._counters = {"peer_reports": 0, "foreign": 0, "garbled": 0, "error_frames": 0}
        self.last_peer_report: LinkErrorReport | None = None

    @classmethod
    def open(cls, settings: CanSettings, ids: CanIds = DEFAULT_IDS) -> "CanTransport":
        """``can.Bus(...)`` for ``settings``; LinkError (one line) when the bus cannot be opened."""
        if settings.channel is None:
            raise ConfigError(f"CAN interface {settings.interface} needs a channel (--channel or CAN_CHANNEL)")
        kw = bus_kwargs(settings)
        try:
            bus = can.Bus(**kw)
        except can.CanInterfaceNotImplementedError as exc:
            raise LinkError(f"cannot open {settings.describe()}: interface not available here: {_reason(exc)}") from None
        except (can.CanError, ValueError, TypeError, OSError) as exc:
            raise LinkError(f"cannot open {settings.describe()}: {_reason(exc)}") from None
        return cls(bus, fd=settings.fd, ids=ids, description=settings.describe())

    @property
    def stats(self) -> dict[str, int]:
        return {**self._rx.stats, "segments_sent": self._tx.segments_sent, **self._counters}

    # -- Transport -------------------------------------------------------------------------------
    def write(self, data: bytes) -> None:
        ids = self.ids
        try:
            for seg in self._tx.split(data, fd=self.fd):
                self.bus.send(can.Message(arbitration_id=ids.h2d, data=seg, is_extended_id=False,
                                          is_fd=self.fd, bitrate_switch=self.fd), timeout=1.0)
        except can.CanError as exc:
            raise DeviceGone(f"device on {self.description} is gone (lost while writing: {_reason(exc)})") from None

    def read_some(self, timeout_s: float) -> bytes:
        """Stream bytes of the device's frames that arrived within ``timeout_s`` seconds (b"" if none)."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        out = bytearray()
        taken = 0
        while taken < DRAIN_LIMIT:
            # block only until the first frame; then take what is already waiting
            wait = 0.0 if out else max(0.0, deadline - time.monotonic())
            msg = self._recv(wait)
            if msg is None:
                if out or time.monotonic() >= deadline:
                    break
                continue
            taken += 1
            out += self._accept(msg)
        return bytes(out)

    def _recv(self, timeout_s: float) -> can.Message | None:
        try:
            return self.bus.recv(timeout=timeout_s)
        except can.CanError as exc:
            raise DeviceGone(f"device on {self.description} is gone: {_reason(exc)}") from None
        except ValueError:
            # a line the interface could not parse (slcan: bad hex after noise on the serial
            # side); the next segment's counter shows the loss
            self._counters["garbled"] += 1
            return None

    def _accept(self, msg: can.Message) -> bytes:
        if msg.is_error_frame:
            self._counters["error_frames"] += 1
            return b""
        if msg.is_extended_id or msg.is_remote_frame:
            self._counters["foreign"] += 1
            return b""
        if msg.arbitration_id == self.ids.d2h:
            return self._rx.feed(bytes(msg.data))
        if msg.arbitration_id == self.ids.err:
            self._counters["peer_reports"] += 1
            try:
                self.last_peer_report = LinkErrorReport.decode(bytes(msg.data))
                log.debug("device reports %s", self.last_peer_report)
            except ValueError:
                pass
            return b""
        self._counters["foreign"] += 1
        return b""

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.bus.shutdown()
        except Exception:  # shutting down a dead port must not mask the error that brought us here
            port = getattr(self.bus, "serialPortOrig", None)  # slcan: shutdown() stops before closing it
            try:
                if port is not None:
                    port.close()
            except Exception:
                pass


def decode_capture(messages: Iterable[can.Message], ids: CanIds = DEFAULT_IDS) -> Iterator[tuple[float, str, object]]:
    """Protocol messages in a CAN capture: ``(timestamp s, "host->device" | "device->host", message)``.

    ``messages`` is any iterable of python-can messages, e.g. ``can.LogReader("run.asc")`` of a
    file written by ``python -m can.logger``. Each direction is reassembled and checked as the
    ends of the link do; link error reports come out as :class:`LinkErrorReport`.
    """
    streams = {ids.h2d: ("host->device", StreamReassembler(), FrameDecoder()),
               ids.d2h: ("device->host", StreamReassembler(), FrameDecoder())}
    for m in messages:
        if m.is_extended_id or m.is_remote_frame or m.is_error_frame:
            continue
        if m.arbitration_id == ids.err:
            try:
                yield m.timestamp, "device->host", LinkErrorReport.decode(bytes(m.data))
            except ValueError:
                pass
            continue
        if m.arbitration_id not in streams:
            continue
        direction, rx, dec = streams[m.arbitration_id]
        dec.receive_data(rx.feed(bytes(m.data)))
        while (f := dec.next_frame()) is not None:
            try:
                msg = decode_message(f.msg_type, f.payload)
            except ProtocolError as exc:
                msg = f"undecodable frame type 0x{f.msg_type:02x}: {exc}"
            yield m.timestamp, direction, msg


def _reason(exc: BaseException) -> str:
    """One line: python-can's message plus the first line of its cause (the OS error)."""
    text = (str(exc).strip() or exc.__class__.__name__).splitlines()[0]
    cause = exc.__cause__ or exc.__context__
    if cause is not None:
        more = (str(cause).strip() or cause.__class__.__name__).splitlines()[0]
        if more and more not in text:
            text = f"{text} ({more})"
    return text
