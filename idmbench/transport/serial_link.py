"""Serial transport over pyserial: a device path (``/dev/ttyUSB0``, a pty) or any pyserial URL
(``socket://127.0.0.1:PORT``, ``loop://``, ``spy://...`` for a hexdump of the traffic)."""

from __future__ import annotations

import select
import socket

import serial

from idmbench.errors import DeviceGone, LinkError
from idmbench.transport.base import Transport

DEFAULT_BAUD = 921_600  # ignored by ptys and sockets; a real UART needs a fast one


class SerialTransport(Transport):
    def __init__(self, url: str, baudrate: int = DEFAULT_BAUD):
        self.description = url
        try:
            # exclusive: a second host on the same port is refused instead of interleaving frames
            self._port = serial.serial_for_url(url, baudrate=baudrate, timeout=0, write_timeout=5, exclusive=True)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise LinkError(f"cannot open port {url}: {_reason(exc)}") from None
        sock = getattr(self._port, "_socket", None)
        if isinstance(sock, socket.socket):
            # without it Nagle holds a small request behind bulk data for ~40 ms
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            self._fileno = self._port.fileno()
        except (AttributeError, NotImplementedError, OSError, serial.SerialException):
            self._fileno = None

    def write(self, data: bytes) -> None:
        try:
            self._port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise DeviceGone(f"device on {self.description} is gone (lost while writing: {_reason(exc)})") from None

    def read_some(self, timeout_s: float) -> bytes:
        try:
            if self._fileno is not None:
                ready, _, _ = select.select([self._fileno], [], [], max(0.0, timeout_s))
                if not ready:
                    return b""
                data = self._port.read(1 << 16)
                if not data and getattr(self._port, "_socket", None) is None:
                    # a readable pty master-less slave that gives nothing: the device is gone
                    raise DeviceGone(f"device on {self.description} closed the link")
                return data
            self._port.timeout = max(0.0, timeout_s)
            first = self._port.read(1)
            return first + self._port.read(self._port.in_waiting) if first else b""
        except (serial.SerialException, OSError) as exc:
            raise DeviceGone(f"link to {self.description} lost: {_reason(exc)}") from None

    def close(self) -> None:
        try:
            self._port.close()
        except Exception:  # closing a dead port must not mask the error that brought us here
            pass


def _reason(exc: BaseException) -> str:
    text = str(exc).strip() or exc.__class__.__name__
    # pyserial wraps errno messages as "[Errno 2] could not open port ...: [Errno 2] No such file"
    return text.splitlines()[0]
