"""Blocking bench client: the protocol's host side over a transport, with retransmission.

Every request is retransmitted (same sequence number, same bytes) when no valid reply arrives
within ``timeout_s``; the device answers a duplicate from its reply cache without executing it
again. After ``retries`` retransmissions the client gives up with :class:`LinkTimeout`, so a
stalled device is noticed within ``timeout_s * (retries + 1)`` (1 s by default).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from idmbench.errors import DeviceRefused, LinkTimeout
from idmbench.model.drive import WaveSpec
from idmbench.protocol import (
    Ack,
    ClearFault,
    Configure,
    Data,
    GetStatus,
    Hello,
    HelloReply,
    HostConnection,
    Nak,
    Read,
    Reset,
    Setup,
    Start,
    Status,
    Stop,
    UploadTable,
    Wave,
)
from idmbench.transport.base import Transport

WAVE_CODES = {w.name.lower(): w for w in Wave}
SETUP_CODES = {s.name.lower(): s for s in Setup}


@dataclass
class LinkStats:
    requests: int = 0
    retransmissions: int = 0


class BenchClient:
    """Talks to one device. ``info`` holds its HELLO reply once :meth:`hello` ran."""

    def __init__(self, transport: Transport, timeout_s: float = 0.25, retries: int = 3):
        self.transport = transport
        self.timeout_s = timeout_s
        self.retries = retries
        self.conn = HostConnection()
        self.info: HelloReply | None = None
        self.stats = LinkStats()

    # -- request/reply with retransmission -------------------------------------------------
    def request(self, msg, timeout_s: float | None = None):
        """Send one request and return the device's reply message; NAK raises DeviceRefused."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        seq, wire = self.conn.send(msg)
        self.stats.requests += 1
        self.transport.write(wire)
        for attempt in range(self.retries + 1):
            if attempt:
                self.stats.retransmissions += 1
                self.transport.write(self.conn.resend(seq))
            reply = self._await(seq, timeout)
            if reply is not None:
                if isinstance(reply, Nak):
                    raise DeviceRefused(f"device refused {type(msg).__name__}: {reply.detail or reply.error.name}", int(reply.error))
                return reply
        self.conn.abandon(seq)
        raise LinkTimeout(
            f"no answer from the device on {self.transport.description} to {type(msg).__name__} "
            f"within {timeout * (self.retries + 1):.1f} s"
        )

    def _await(self, seq: int, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while True:
            ev = self.conn.next_event()
            while ev is not None:
                if ev.seq == seq:
                    return ev.message
                ev = self.conn.next_event()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            data = self.transport.read_some(left)
            if data:
                self.conn.receive_data(data)

    # -- commands ------------------------------------------------------------------------------
    def hello(self) -> HelloReply:
        self.info = self.request(Hello())
        return self.info

    def status(self) -> Status:
        return self.request(GetStatus())

    def configure(self, spec: WaveSpec, setup: str, fs_hz: float) -> None:
        if spec.wave == "table":
            self.upload_table(spec.table)
        self.request(
            Configure(
                wave=WAVE_CODES[spec.wave], amp_v=float(spec.amp_v), freq_hz=float(spec.freq_hz), duty=float(spec.duty),
                cycles=int(spec.cycles), hold_ticks=spec.hold_ticks(fs_hz), setup=SETUP_CODES[setup],
            )
        )

    def upload_table(self, table: bytes, chunk: int = 4096) -> None:
        for off in range(0, len(table), chunk):
            self.request(UploadTable(offset=off, codes=bytes(table[off : off + chunk])))

    def start(self) -> None:
        self.request(Start())

    def stop(self) -> None:
        self.request(Stop())

    def clear_fault(self) -> None:
        self.request(ClearFault())

    def reset(self) -> None:
        self.request(Reset())

    def read(self, start: int, max_count: int) -> Data:
        return self.request(Read(start=start, max_count=max_count))


def data_arrays(data: Data) -> tuple[np.ndarray, np.ndarray]:
    """A Data reply as (words uint32, codes uint8)."""
    return np.asarray(data.words, dtype=np.uint32), np.frombuffer(bytes(data.codes), dtype=np.uint8)


__all__ = ["BenchClient", "LinkStats", "data_arrays", "Ack"]
