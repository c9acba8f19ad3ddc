"""The transport interface: a byte pipe to the device. Framing lives in :mod:`idmbench.protocol`."""

from __future__ import annotations

import abc


class Transport(abc.ABC):
    """Bytes out, bytes in; raises :class:`idmbench.errors.DeviceGone` when the peer vanished."""

    description: str = ""

    @abc.abstractmethod
    def write(self, data: bytes) -> None: ...

    @abc.abstractmethod
    def read_some(self, timeout_s: float) -> bytes:
        """Wait up to ``timeout_s`` for data and return what arrived (b"" on timeout)."""

    @abc.abstractmethod
    def close(self) -> None: ...

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
