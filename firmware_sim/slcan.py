"""The emulator as a Lawicel SLCAN adapter (CANable 2.0 dialect) on a raw pty, device behind it.

``firmware-sim --can slcan-pty`` opens two ptys: the *adapter* (``READY <path>``), which the host
opens with python-can's stock ``slcan`` interface, and a listen-only *tap* (``TAP <path>``), a
second adapter on the same emulated bus for ``python -m can.logger`` / ``can.viewer``. Between
them sits one CAN bus with one device on it: the device's protocol byte stream is carried as
described in :mod:`idmbench.protocol.canmap` and docs/can.md.

Commands understood (each ends with CR; the answer is CR for OK, BEL for an error)::

    O  L  C          open, open listen-only, close the channel
    S0..S9  Y1/2/4/5 nominal bit rate (10k .. 1M, S9 = 83.3k), FD data bit rate (Mbit/s)
    sXXYY            BTR registers (accepted, ignored)
    V  v  N  F  E    versions, serial number, status flags, error register
    Z  M  A  m  Q    timestamps, mode, auto-retransmit, mask, autostart: accepted, no effect
    tIIIL..  TIIIIIIIIL..  rIIIL  RIIIIIIIIL        classic data / remote frames
    dIIIL..  DIIIIIIIIL..  bIIIL..  BIIIIIIIIL..     CAN FD frames (b/B: bit rate switch)

An empty command (python-can sends one for "no data bit rate") is a no-op answered with CR.
Frames are only transmitted and delivered while the channel is open (O); L delivers only, and
the tap never transmits (a frame sent to it is answered BEL).
The emulator does not model bus bit time: frames pass as fast as the host reads them.

The device answers in the frame format of the last segment the host sent (classic, FD, FD with
bit rate switch): a real firmware would be configured for its bus instead.

Test-only fault injection (environment variables, comma-separated 0-based indices; a warning is
printed on stderr when any is set)::

    FIRMWARE_SIM_TEST_CAN_DROP_TX     device -> host stream segments never put on the bus
    FIRMWARE_SIM_TEST_CAN_CORRUPT_TX  device -> host stream segments with one data bit flipped
                                      (corruption the CAN CRC would have caught on a real bus)
    FIRMWARE_SIM_TEST_CAN_DROP_RX     host -> device stream segments the device never sees
"""

from __future__ import annotations

import errno
import os
import select
import sys
import tty
from dataclasses import dataclass

from idmbench.protocol.canmap import DEFAULT_IDS, CanIds, LinkErrorCode, LinkErrorReport, StreamReassembler, StreamSegmenter

from firmware_sim.shell import FdLink, ShellError

BITRATES = {0: 10_000, 1: 20_000, 2: 50_000, 3: 100_000, 4: 125_000, 5: 250_000, 6: 500_000, 7: 750_000,
            8: 1_000_000, 9: 83_300}
DATA_BITRATES = {1: 1_000_000, 2: 2_000_000, 4: 4_000_000, 5: 5_000_000}
FD_DLC_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
OK, BELL = b"\r", b"\a"
MAX_LINE = 200  # longest SLCAN command (an FD extended frame is 139 chars); longer is garbage
HW_VERSION, SW_VERSION, SERIAL = "10", "13", "IDMB"
TEST_ENV = ("FIRMWARE_SIM_TEST_CAN_DROP_TX", "FIRMWARE_SIM_TEST_CAN_CORRUPT_TX", "FIRMWARE_SIM_TEST_CAN_DROP_RX")


@dataclass(frozen=True)
class CanFrame:
    """One frame on the emulated bus. ``data`` is empty for remote frames (``dlc`` then counts)."""

    arbitration_id: int
    data: bytes = b""
    extended: bool = False
    remote: bool = False
    fd: bool = False
    brs: bool = False
    dlc: int = 0


def parse_frame(line: bytes) -> CanFrame:
    """A transmit command (``t``, ``T``, ``r``, ``R``, ``d``, ``D``, ``b``, ``B``) -> frame; ValueError if malformed."""
    kind = chr(line[0])
    extended = kind.isupper()
    id_len = 8 if extended else 3
    fd = kind in "dDbB"
    if len(line) < 1 + id_len + 1:
        raise ValueError("frame command too short")
    ident = int(line[1 : 1 + id_len], 16)
    if ident > (0x1FFFFFFF if extended else 0x7FF):
        raise ValueError("identifier out of range")
    dlc = int(line[1 + id_len : 2 + id_len], 16)
    if dlc > (15 if fd else 8):
        raise ValueError("bad DLC")
    rest = line[2 + id_len :]
    if kind in "rR":
        if rest:
            raise ValueError("remote frame with data")
        return CanFrame(ident, b"", extended, remote=True, dlc=dlc)
    n = FD_DLC_LENGTHS[dlc] if fd else dlc
    if len(rest) != 2 * n:
        raise ValueError(f"DLC {dlc} needs {n} data bytes")
    return CanFrame(ident, bytes.fromhex(rest.decode("ascii")), extended, fd=fd, brs=kind in "bB", dlc=dlc)


def format_frame(frame: CanFrame) -> bytes:
    """The SLCAN line (with CR) an adapter sends the host for ``frame``."""
    if frame.remote:
        kind = "R" if frame.extended else "r"
    elif frame.fd:
        kind = ("B" if frame.extended else "b") if frame.brs else ("D" if frame.extended else "d")
    else:
        kind = "T" if frame.extended else "t"
    ident = f"{frame.arbitration_id:08X}" if frame.extended else f"{frame.arbitration_id:03X}"
    if frame.remote:
        return f"{kind}{ident}{frame.dlc:X}\r".encode()
    dlc = FD_DLC_LENGTHS.index(len(frame.data)) if frame.fd else len(frame.data)
    return f"{kind}{ident}{dlc:X}{frame.data.hex().upper()}\r".encode()


class SlcanPort:
    """One emulated adapter: command parser and channel state on one pty master.

    :meth:`feed` parses what the host wrote, answers the commands and returns the frames it
    asked to transmit; :meth:`deliver` passes bus frames (SLCAN lines) to the host while open.
    """

    def __init__(self, fd: int, monitor: bool = False):
        self.raw = FdLink(fd)
        self.fd = fd
        self.monitor = monitor  # the tap: never transmits, drops lines instead of stalling the device
        self.is_open = False
        self.listen_only = False
        self.bitrate = 500_000  # bit/s; stored and reported only: the emulated bus has no bit time
        self.data_bitrate = 2_000_000  # bit/s
        self.overruns = 0
        self._line = bytearray()
        self._out = bytearray()

    def feed(self, data: bytes) -> list[tuple[CanFrame, bytes]]:
        """Frames the host transmitted (with the line as it goes on the tap); answers queued."""
        frames = []
        buf = self._line
        buf += data.replace(b"\n", b"")
        while (i := buf.find(b"\r")) >= 0:
            line = bytes(buf[:i])
            del buf[: i + 1]
            frame = self._command(line)
            if frame is not None:
                frames.append((frame, line + b"\r"))
        if len(buf) > MAX_LINE:
            buf.clear()
            self._out += BELL
        return frames

    def _command(self, line: bytes) -> CanFrame | None:
        out = self._out
        if not line:
            out += OK  # python-can sends an empty command for "no data bit rate"
            return None
        c, arg = chr(line[0]), line[1:].decode("ascii", "replace")
        if c in "tTrRdDbB":
            try:
                frame = parse_frame(line)
            except ValueError:
                out += BELL
                return None
            if not self.is_open or self.listen_only or self.monitor:
                out += BELL
                return None
            out += OK
            return frame
        if c == "O" or c == "L":
            self.is_open, self.listen_only = True, c == "L"
            out += OK
        elif c == "C":
            self.is_open = False
            out += OK
        elif c == "S" and arg.isdigit() and int(arg) in BITRATES and not self.is_open:
            self.bitrate = BITRATES[int(arg)]
            out += OK
        elif c == "Y" and arg.isdigit() and int(arg) in DATA_BITRATES and not self.is_open:
            self.data_bitrate = DATA_BITRATES[int(arg)]
            out += OK
        elif c == "s" and len(arg) == 4 and not self.is_open:
            out += OK
        elif c == "V":
            out += f"V{HW_VERSION}{SW_VERSION}\r".encode()  # Lawicel format, as python-can's get_version parses it
        elif c == "v":
            out += f"v{SW_VERSION}\r".encode()
        elif c == "N":
            out += f"N{SERIAL}\r".encode()
        elif c == "F":
            out += f"F{0x08 if self.overruns else 0:02X}\r".encode()  # bit 3: data overrun
            self.overruns = 0
        elif c == "E":
            out += b"CANable Error Register: 0\r"
        elif c in "ZMAQm":
            out += OK  # timestamps, mode, auto-retransmit, autostart, mask: accepted, no effect here
        else:
            out += BELL
        return None

    def deliver(self, lines: bytes) -> None:
        """Bus frames (SLCAN lines) to the host, if the channel is open."""
        if self.is_open:
            self._out += lines

    def flush(self) -> None:
        """Write the queued answers and frames (the tap drops them rather than block the device)."""
        if not self._out:
            return
        data, self._out = bytes(self._out), bytearray()
        if not self.monitor:
            self.raw.send(data)
            return
        try:
            os.write(self.fd, data)
        except BlockingIOError:
            self.overruns += 1  # nobody reads the tap fast enough: like an adapter's FIFO overflow
        except OSError as exc:
            if exc.errno not in (errno.EIO, errno.EAGAIN):
                raise


def _indices(name: str) -> frozenset[int]:
    text = os.environ.get(name, "").strip()
    try:
        return frozenset(int(t) for t in text.replace(" ", "").split(",") if t)
    except ValueError:
        raise ShellError(f"{name}={text!r}: expected comma-separated integers") from None


class SlcanLink:
    """The device's end of the CAN link, in the shape ``serve_link`` needs.

    ``recv()`` returns the protocol bytes the host sent (reassembled from its CAN frames, b""
    when only adapter commands came), ``send(protocol bytes)`` puts the reply on the bus.
    ``fileno()`` is an epoll descriptor readable when the adapter or the tap has input, so the
    shell's one ``select`` serves both.
    """

    def __init__(self, host_fd: int, tap_fd: int | None = None, ids: CanIds = DEFAULT_IDS):
        self.ids = ids
        self.host = SlcanPort(host_fd)
        self.tap = SlcanPort(tap_fd, monitor=True) if tap_fd is not None else None
        self._rx = StreamReassembler()
        self._tx = StreamSegmenter()
        self._mode = (False, False)  # (fd, brs) of the last segment the host sent
        self._tx_index = 0
        self._rx_index = 0
        self._drop_tx = _indices(TEST_ENV[0])
        self._corrupt_tx = _indices(TEST_ENV[1])
        self._drop_rx = _indices(TEST_ENV[2])
        if self._drop_tx or self._corrupt_tx or self._drop_rx:
            print(f"firmware-sim: TEST fault injection active: drop tx {sorted(self._drop_tx)}, "
                  f"corrupt tx {sorted(self._corrupt_tx)}, drop rx {sorted(self._drop_rx)}", file=sys.stderr, flush=True)
        self._poll = None
        if self.tap is not None and hasattr(select, "epoll"):
            self._poll = select.epoll()
            self._poll.register(host_fd, select.EPOLLIN)
            self._poll.register(tap_fd, select.EPOLLIN)
            os.set_blocking(tap_fd, False)

    def fileno(self) -> int:
        return self._poll.fileno() if self._poll is not None else self.host.fd

    def recv(self) -> bytes:
        if self._poll is not None:
            ready = {fd for fd, _ in self._poll.poll(0)}
        else:
            ready = {self.host.fd}
        if self.tap is not None and self.tap.fd in ready:
            try:
                data = os.read(self.tap.fd, 1 << 16)
            except (BlockingIOError, OSError):
                data = b""
            self.tap.feed(data)  # a listen-only monitor: its own frames are refused (BEL)
            self.tap.flush()
        if self.host.fd not in ready:
            return b""
        data = self.host.raw.recv()
        if not data:
            return b""
        out = bytearray()
        tap_lines = bytearray()
        for frame, line in self.host.feed(data):
            tap_lines += line
            out += self._from_host(frame)
        self.host.flush()
        self._to_tap(bytes(tap_lines))
        return bytes(out)

    def _from_host(self, frame: CanFrame) -> bytes:
        if frame.extended or frame.arbitration_id != self.ids.h2d:
            return b""  # other traffic on the bus
        index, self._rx_index = self._rx_index, self._rx_index + 1
        if index in self._drop_rx:
            return b""
        rx = self._rx
        gaps, bad = rx.gaps, rx.stats["bad_segments"]
        if not frame.remote:
            self._mode = (frame.fd, frame.brs)
        data = rx.feed(b"" if frame.remote else frame.data)  # a remote frame has no header: like a loss
        total = rx.gaps + rx.stats["bad_segments"]
        if total != gaps + bad:  # tell the host (diagnostic only: its retransmission recovers)
            if rx.gaps != gaps:
                report = LinkErrorReport(LinkErrorCode.SEGMENT_GAP, rx.last_gap.expected, rx.last_gap.got, total)
            else:
                report = LinkErrorReport(LinkErrorCode.BAD_SEGMENT, total=total)
            self._put(format_frame(CanFrame(self.ids.err, report.encode())))
        return data

    def send(self, data: bytes) -> None:
        fd, brs = self._mode
        lines = bytearray()
        for field in self._tx.split(data, fd=fd):
            index, self._tx_index = self._tx_index, self._tx_index + 1
            if index in self._drop_tx:
                continue
            if index in self._corrupt_tx:
                field = field[:-1] + bytes((field[-1] ^ 0x01,))
            lines += format_frame(CanFrame(self.ids.d2h, field, fd=fd, brs=brs and fd))
        self._put(bytes(lines))

    def _put(self, lines: bytes) -> None:
        self.host.deliver(lines)
        self.host.flush()
        self._to_tap(lines)

    def _to_tap(self, lines: bytes) -> None:
        if self.tap is not None and lines:
            self.tap.deliver(lines)
            self.tap.flush()


def _raw_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)  # a fresh pty echoes and maps CR to LF: SLCAN needs raw bytes
    return master, slave, os.ttyname(slave)


def open_slcan_pty(kind: str) -> tuple[SlcanLink, str, str]:
    """``--can slcan-pty``: the adapter and tap ptys; returns (link, adapter path, tap path).

    We keep both slaves open ourselves, so a master never reads EIO between host connections.
    """
    if kind != "slcan-pty":
        raise ShellError(f"--can {kind}: expected slcan-pty")
    master, _slave, path = _raw_pty()
    tap_master, _tap_slave, tap_path = _raw_pty()
    return SlcanLink(master, tap_master), path, tap_path
