"""Blocking bench client: the protocol's host side over a transport, with retransmission.

A request is retransmitted (same sequence number, same bytes) when no valid reply arrives within
the retransmission timeout (RTO, adapted to the measured round trip, doubled on each retry);
the device answers a duplicate from its reply cache without executing it again. While the bytes
of a reply are arriving (a long Data reply over a slow link) the timer restarts with each
chunk, so a reply in flight is not retransmitted for nothing.

The client gives up with :class:`LinkTimeout` when the device sent nothing at all for
``stall_s`` *and* so many attempts in a row went unanswered that a live device would have
answered one of them with probability ``1 - STALL_FALSE_ALARM``: on a clean link a crashed or
hung device is noticed after ``stall_s`` (1 s by default); on a noisy link, where a fraction of
our requests reaches the device damaged and is rightly ignored by it, a few more silent attempts
are needed (the fraction is measured as the session goes). It gives up with :class:`LinkNoisy`
after ``max_retransmissions`` for one request (a link too noisy to recover).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from idmbench.errors import DeviceRefused, LinkError, LinkNoisy, LinkTimeout
from idmbench.model.drive import WaveSpec
from idmbench.model.planar_drive import PlanarDriveSpec
from idmbench.protocol import (
    MAX_WIRE_FRAME,
    PLANAR_AXES,
    Ack,
    ChannelWave,
    ClearFault,
    Configure,
    ConfigureCamera,
    ConfigureMove,
    ConfigurePlanar,
    ConfigurePlanarMove,
    Data,
    DataPlanar,
    GetMoveStatus,
    GetPlanarMoveStatus,
    GetStatus,
    Hello,
    HelloReply,
    HostConnection,
    MoveStatus,
    Nak,
    PlanarMoveStatus,
    Read,
    ReadPlanar,
    Reset,
    SetStepShape,
    Setup,
    Stage,
    Start,
    Status,
    Stop,
    UploadChannelTable,
    UploadPlanarStepMap,
    UploadStepMap,
    UploadTable,
    Wave,
    expected_reply,
)
from idmbench.transport.base import Transport

WAVE_CODES = {w.name.lower(): w for w in Wave}
CHANNEL_WAVE_CODES = {w.name.lower(): w for w in ChannelWave}
SETUP_CODES = {s.name.lower(): s for s in Setup}

_GARBLED = object()
RTO_MIN_S = 0.05  # a Configure that builds a new plant takes a few ms; garbled replies are retried at once anyway
RTO_MAX_S = 0.2
STALL_FALSE_ALARM = 1e-9  # chance that a live device on this link is declared stalled, per request
SILENT_PRIOR = (1, 50)  # silent attempts / attempts assumed before any were measured (2 %)
MAX_STALL_PROBES = 50  # on a hopeless link give up after this many silent attempts anyway
MAX_RETRANSMISSIONS = 50
"""Per request. With a chance p that one attempt gets its reply through, a live link gives up
with probability (1 - p) ** 51: 1e-18 at 1 % of bytes corrupted both ways (p ~ 0.55 for a
4-sample read), but 12 % per request at 5 % (p ~ 0.04): such a link is reported as too noisy
within seconds instead of crawling for hours."""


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
    clock : monotonic time in s (a simulated link passes its virtual clock)
    """

    def __init__(self, transport: Transport, stall_s: float = 1.0, max_retransmissions: int = MAX_RETRANSMISSIONS,
                 clock: Callable[[], float] = time.monotonic):
        self.transport = transport
        self._clock = clock
        self.stall_s = stall_s
        self.max_retransmissions = max_retransmissions
        self.conn = HostConnection()
        self.info: HelloReply | None = None
        self.stats = LinkStats()
        self.last_retransmissions = 0
        self._srtt = 0.005
        self._attempts = 0  # transmissions of requests (first sends and retransmissions)
        self._silent = 0  # ... after which not one byte came back before the next one
        self._rx_bytes = 0

    @property
    def rto_s(self) -> float:
        return min(RTO_MAX_S, max(RTO_MIN_S, 4 * self._srtt))

    @property
    def silent_fraction(self) -> float:
        """Measured fraction of our transmissions that got no byte back (damaged or lost on the
        way to the device), with a 2 % prior worth 50 transmissions."""
        return (self._silent + SILENT_PRIOR[0]) / (self._attempts + SILENT_PRIOR[1])

    @property
    def stall_probes(self) -> int:
        """Silent attempts in a row after which a device is taken for stalled: the smallest n
        with ``silent_fraction ** n < STALL_FALSE_ALARM`` (1 on a clean link, 13 at 20 %)."""
        p = self.silent_fraction
        return max(1, min(MAX_STALL_PROBES, math.ceil(math.log(STALL_FALSE_ALARM) / math.log(p))))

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
        t_sent = self._clock()
        self._last_rx = t_sent
        self.transport.write(wire)
        rto = self.rto_s
        attempts = 0
        silent_run = 0  # attempts in a row that got no byte back
        # the stall threshold uses the link as measured before this request: a streak must not
        # raise its own estimate (a dead device would then never be declared dead)
        probes = self.stall_probes
        while True:
            rx_before = self._rx_bytes
            reply = self._await(seq, rto)
            now = self._clock()
            self._attempts += 1
            if self._rx_bytes > rx_before:
                silent_run = 0
            else:
                self._silent += 1
                silent_run += 1
            garbled = reply is _GARBLED
            if reply is not None and not garbled:
                if attempts == 0:  # Karn: only unambiguous samples update the round-trip estimate
                    self._srtt = 0.875 * self._srtt + 0.125 * (now - t_sent)
                self.last_retransmissions = attempts
                if isinstance(reply, Nak):
                    raise DeviceRefused(f"device refused {type(msg).__name__}: {reply.detail or reply.error.name}", int(reply.error))
                self._check_answers(msg, reply)
                return reply
            if now - self._last_rx >= self.stall_s and silent_run >= probes:
                raise LinkTimeout(f"no answer from the device on {self.transport.description} to "
                                  f"{type(msg).__name__} for {now - self._last_rx:.1f} s, {silent_run} attempts "
                                  f"(stalled or gone)")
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

    @staticmethod
    def _check_answers(msg, reply) -> None:
        """Defence in depth: the reply must be of the request's reply type, and a Data reply the
        samples asked for (never a wrong row)."""
        want = expected_reply(msg)
        if not isinstance(reply, want):
            raise LinkError(f"device answered {type(msg).__name__} with {type(reply).__name__}, expected "
                            f"{want.__name__}: protocol error")
        if isinstance(msg, Read) and isinstance(reply, Data) and (reply.start != msg.start or len(reply.words) > msg.max_count):
            raise LinkError(f"device answered Read(start={msg.start}, max_count={msg.max_count}) with "
                            f"{len(reply.words)} samples from {reply.start}: protocol error")

    def _await(self, seq: int, timeout_s: float):
        """The reply to ``seq``; None on timeout; _GARBLED when a damaged frame arrived instead.

        The timeout restarts whenever bytes arrive while a frame is incomplete (a long reply in
        flight), for at most one maximal frame's worth of bytes per wait."""
        deadline = self._clock() + timeout_s
        errors = self.framing_errors
        received = 0
        while True:
            ev = self.conn.next_event()
            while ev is not None:
                if ev.seq == seq:
                    return ev.message
                ev = self.conn.next_event()
            if self.framing_errors > errors:
                return _GARBLED
            if received and self.conn.receiving and received <= MAX_WIRE_FRAME:
                deadline = max(deadline, self._last_rx + timeout_s)  # part of a frame is in: wait for the rest
            left = deadline - self._clock()
            if left <= 0:
                return None
            data = self.transport.read_some(left)
            if data:
                self._last_rx = self._clock()  # even corrupted bytes prove the device is alive
                self.conn.receive_data(data)
                received += len(data)
                self._rx_bytes += len(data)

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

    def configure_camera(self, every_ticks: int, exposure_ticks: int, max_frames: int = 0) -> None:
        """Trigger the planar stage's camera every ``every_ticks`` in the next run (0: none)."""
        self.request(ConfigureCamera(every_ticks=int(every_ticks), exposure_ticks=int(exposure_ticks),
                                     max_frames=int(max_frames)))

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

    # -- closed-loop moves (docs/closed-loop.md) --------------------------------------------------
    def upload_step_map(self, step_map) -> None:
        """Send a :class:`~idmbench.control.stepmap.StepMap` to the device (used by the next moves)."""
        m = step_map
        self.request(UploadStepMap(freq_hz=float(m.freq_hz), settle_ticks=int(m.settle_ticks),
                                   average_ticks=int(m.average_ticks), amp_v=m.amp_v, forward_m=m.forward_m,
                                   backward_m=m.backward_m))
        if m.shaper_half_ticks:  # only then: a device that predates shaped steps still takes plain maps
            self.request(SetStepShape(shaper_half_ticks=int(m.shaper_half_ticks), forward_m=m.shaped_forward_m,
                                      backward_m=m.shaped_backward_m))

    def configure_move(self, msg: ConfigureMove) -> None:
        self.request(msg)

    def move_status(self) -> MoveStatus:
        return self.request(GetMoveStatus())

    def upload_planar_step_map(self, step_map) -> None:
        """Send a :class:`~idmbench.control.planar_stepmap.PlanarStepMap` (used by the next planar moves)."""
        m = step_map
        self.request(UploadPlanarStepMap(freq_hz=float(m.freq_hz), settle_ticks=int(m.settle_ticks),
                                         average_ticks=int(m.average_ticks), coarse_cycles=int(m.coarse_cycles),
                                         coarse_amp_v=float(m.coarse_amp_v), amp_v=m.amp_v,
                                         coarse=tuple(m.coarse.ravel().tolist()), single=tuple(m.single.ravel().tolist())))

    def configure_planar_move(self, msg: ConfigurePlanarMove) -> None:
        self.request(msg)

    def planar_move_status(self) -> PlanarMoveStatus:
        return self.request(GetPlanarMoveStatus())


def data_arrays(data: Data | DataPlanar) -> tuple[np.ndarray, np.ndarray]:
    """A Data reply as (words uint32, codes uint8); a DataPlanar reply as ((n, 3), (n, 3))."""
    words = np.asarray(data.words, dtype=np.uint32)
    codes = np.frombuffer(bytes(data.codes), dtype=np.uint8)
    if isinstance(data, DataPlanar):
        return words.reshape(-1, PLANAR_AXES), codes.reshape(-1, PLANAR_AXES)
    return words, codes


__all__ = ["BenchClient", "LinkStats", "data_arrays", "Ack"]
