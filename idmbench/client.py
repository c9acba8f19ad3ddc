"""Blocking bench client: the protocol's host side over a transport, with retransmission.

A request is retransmitted (same sequence number, same bytes) when no valid reply arrives within
the retransmission timeout (RTO, adapted to the measured round trip, doubled on each retry);
the device answers a duplicate from its reply cache without executing it again. The client gives
up with :class:`LinkTimeout` when the device sent nothing at all for ``stall_s`` (a crashed or
hung device is noticed within 1 s by default), or after ``max_retransmissions`` for one request
(a link too noisy to recover).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from idmbench.errors import DeviceRefused, LinkNoisy, LinkTimeout
from idmbench.model.drive import WaveSpec
from idmbench.model.planar_drive import PlanarDriveSpec
from idmbench.protocol import (
    PLANAR_AXES,
    Ack,
    ChannelWave,
    ClearFault,
    Configure,
    ConfigurePlanar,
    Data,
    DataPlanar,
    GetStatus,
    Hello,
    HelloReply,
    HostConnection,
    Nak,
    Read,
    ReadPlanar,
    Reset,
    Setup,
    Stage,
    Start,
    Status,
    Stop,
    UploadChannelTable,
    UploadTable,
    Wave,
)
from idmbench.transport.base import Transport

WAVE_CODES = {w.name.lower(): w for w in Wave}
CHANNEL_WAVE_CODES = {w.name.lower(): w for w in ChannelWave}
SETUP_CODES = {s.name.lower(): s for s in Setup}

_GARBLED = object()
RTO_MIN_S = 0.05  # a Configure that builds a new plant takes a few ms; garbled replies are retried at once anyway
RTO_MAX_S = 0.2


@dataclass
class LinkStats:
    requests: int = 0
    retransmissions: int = 0


class BenchClient:
    """Talks to one device. ``info`` holds its HELLO reply once :meth:`hello` ran.

    Parameters
    ----------
    transport : the byte link
    stall_s : give up when the device sent no byte for this long while we wait, s
    max_retransmissions : give up on one request after this many retransmissions
    """

    def __init__(self, transport: Transport, stall_s: float = 1.0, max_retransmissions: int = 200):
        self.transport = transport
        self.stall_s = stall_s
        self.max_retransmissions = max_retransmissions
        self.conn = HostConnection()
        self.info: HelloReply | None = None
        self.stats = LinkStats()
        self.last_retransmissions = 0
        self._srtt = 0.005

    @property
    def rto_s(self) -> float:
        return min(RTO_MAX_S, max(RTO_MIN_S, 4 * self._srtt))

    # -- request/reply with retransmission -------------------------------------------------
    def request(self, msg, max_retransmissions: int | None = None):
        """Send one request and return the device's reply message; NAK raises DeviceRefused.

        A garbled frame from the device while we wait is taken as the lost reply and answered
        with an immediate retransmission (no timeout to sit out).
        """
        budget = self.max_retransmissions if max_retransmissions is None else max_retransmissions
        seq, wire = self.conn.send(msg)
        try:
            return self._exchange(msg, seq, wire, budget)
        except BaseException:
            # interrupted or failed mid-exchange: free the slot so Stop can still be sent
            if self.conn.outstanding is not None:
                self.conn.abandon(seq)
            raise

    def _exchange(self, msg, seq: int, wire: bytes, budget: int):
        self.stats.requests += 1
        t_sent = time.monotonic()
        self._last_rx = t_sent
        self.transport.write(wire)
        rto = self.rto_s
        attempts = 0
        while True:
            reply = self._await(seq, rto)
            now = time.monotonic()
            garbled = reply is _GARBLED
            if reply is not None and not garbled:
                if attempts == 0:  # Karn: only unambiguous samples update the round-trip estimate
                    self._srtt = 0.875 * self._srtt + 0.125 * (now - t_sent)
                self.last_retransmissions = attempts
                if isinstance(reply, Nak):
                    raise DeviceRefused(f"device refused {type(msg).__name__}: {reply.detail or reply.error.name}", int(reply.error))
                return reply
            if now - self._last_rx >= self.stall_s:
                raise LinkTimeout(f"no answer from the device on {self.transport.description} to "
                                  f"{type(msg).__name__} for {self.stall_s:.1f} s (stalled or gone)")
            if attempts >= budget:
                st = self.conn.stats
                raise LinkNoisy(f"gave up on {type(msg).__name__} after {attempts} retransmissions: link too noisy "
                                f"({st.get('crc_errors', 0)} CRC errors, {st.get('cobs_errors', 0)} framing errors)")
            attempts += 1
            self.stats.retransmissions += 1
            self.transport.write(self.conn.resend(seq))
            if not garbled:
                rto = min(RTO_MAX_S, rto * 2)

    @property
    def framing_errors(self) -> int:
        """Frames from the device that arrived damaged (CRC, COBS, size), so far."""
        st = self.conn.stats
        return st.get("crc_errors", 0) + st.get("cobs_errors", 0) + st.get("oversize", 0) + st.get("too_short", 0)

    def _await(self, seq: int, timeout_s: float):
        """The reply to ``seq``; None on timeout; _GARBLED when a damaged frame arrived instead."""
        deadline = time.monotonic() + timeout_s
        errors = self.framing_errors
        while True:
            ev = self.conn.next_event()
            while ev is not None:
                if ev.seq == seq:
                    return ev.message
                ev = self.conn.next_event()
            if self.framing_errors > errors:
                return _GARBLED
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            data = self.transport.read_some(left)
            if data:
                self._last_rx = time.monotonic()  # even corrupted bytes prove the device is alive
                self.conn.receive_data(data)

    # -- commands ------------------------------------------------------------------------------
    def hello(self) -> HelloReply:
        self.info = self.request(Hello())
        return self.info

    def status(self) -> Status:
        return self.request(GetStatus())

    @property
    def planar(self) -> bool:
        """True when the device's HELLO said it is the planar stage."""
        return self.info is not None and self.info.stage == Stage.PLANAR

    def configure(self, spec: WaveSpec | PlanarDriveSpec, setup: str, fs_hz: float) -> None:
        """Configure the next run: a WaveSpec (linear bench) or a PlanarDriveSpec (planar stage)."""
        if isinstance(spec, PlanarDriveSpec):
            self.configure_planar(spec, fs_hz)
            return
        if spec.wave == "table":
            self.upload_table(spec.table)
        self.request(
            Configure(
                wave=WAVE_CODES[spec.wave], amp_v=float(spec.amp_v), freq_hz=float(spec.freq_hz), duty=float(spec.duty),
                cycles=int(spec.cycles), hold_ticks=spec.hold_ticks(fs_hz), setup=SETUP_CODES[setup],
            )
        )

    def configure_planar(self, spec: PlanarDriveSpec, fs_hz: float) -> None:
        fields: dict = {}
        for ch, c in enumerate(spec.channels, 1):
            if c.wave == "table":
                self.upload_table(c.table, channel=ch)
            fields.update({f"wave{ch}": CHANNEL_WAVE_CODES[c.wave], f"amp{ch}_v": float(c.amp_v),
                           f"freq{ch}_hz": float(c.freq_hz), f"duty{ch}": float(c.duty), f"phase{ch}": float(c.phase)})
        self.request(ConfigurePlanar(cycles=int(spec.cycles), hold_ticks=spec.hold_ticks(fs_hz),
                                     align_edges=int(bool(spec.align_edges)), **fields))

    def upload_table(self, table: bytes, chunk: int = 4096, channel: int | None = None) -> None:
        """Upload a DA table: the linear bench's, or planar channel ``channel``'s (1..3)."""
        for off in range(0, len(table), chunk):
            codes = bytes(table[off : off + chunk])
            if channel is None:
                self.request(UploadTable(offset=off, codes=codes))
            else:
                self.request(UploadChannelTable(channel=channel, offset=off, codes=codes))

    def start(self) -> None:
        self.request(Start())

    def stop(self) -> None:
        self.request(Stop())

    def clear_fault(self) -> None:
        self.request(ClearFault())

    def reset(self) -> None:
        self.request(Reset())

    def read(self, start: int, max_count: int, max_retransmissions: int | None = None) -> Data | DataPlanar:
        """Samples from ``start``: Read on a linear device, ReadPlanar on a planar one."""
        req = ReadPlanar if self.planar else Read
        return self.request(req(start=start, max_count=max_count), max_retransmissions)


def data_arrays(data: Data | DataPlanar) -> tuple[np.ndarray, np.ndarray]:
    """A Data reply as (words uint32, codes uint8); a DataPlanar reply as ((n, 3), (n, 3))."""
    words = np.asarray(data.words, dtype=np.uint32)
    codes = np.frombuffer(bytes(data.codes), dtype=np.uint8)
    if isinstance(data, DataPlanar):
        return words.reshape(-1, PLANAR_AXES), codes.reshape(-1, PLANAR_AXES)
    return words, codes


__all__ = ["BenchClient", "LinkStats", "data_arrays", "Ack"]
