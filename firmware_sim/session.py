"""The device side of the protocol: one request in, one reply out, no I/O.

The state machine (docs/protocol.md):

    IDLE --Configure--> CONFIGURED --Start--> RUNNING --(last tick)--> DONE
                                                 |--Stop--> DONE (fault ABORTED)
                                                 |--laser invalid--> FAULT --ClearFault--> DONE
                                                 '--host lost (watchdog)--> IDLE (fault HOST_LOST)
    Reset: any state -> IDLE.

Configure is refused (NAK) when a value is out of range, before anything moves.
"""

from __future__ import annotations

import dataclasses
import math

from idmbench.model.drive import WaveSpec
from idmbench.model.profile import DeviceProfile
from idmbench.protocol import (
    Ack,
    ClearFault,
    Configure,
    Data,
    DeviceState,
    ErrorCode,
    FaultCode,
    GetStatus,
    Hello,
    HelloReply,
    MalformedMessage,
    Nak,
    Read,
    Reset,
    Setup,
    Start,
    Status,
    Stop,
    UnknownMessage,
    UploadTable,
    Wave,
)
from idmbench.protocol.messages import MAX_DATA_SAMPLES, PROTOCOL_VERSION

from firmware_sim.dsp import DspCore

FIRMWARE_VERSION = "0.1.0"
TABLE_CAPACITY = 65536
_FAULTS = {"": FaultCode.NONE, "laser_invalid": FaultCode.LASER_INVALID, "aborted": FaultCode.ABORTED,
           "host_lost": FaultCode.HOST_LOST, "overrun": FaultCode.OVERRUN}


class DeviceSession:
    """Handles requests for one emulated device (state survives host reconnects)."""

    def __init__(self, profile: DeviceProfile, substeps: int = 8):
        self.profile = profile
        self.core = DspCore(profile, substeps)
        self.state = DeviceState.IDLE
        self.table = bytearray()

    # -- state seen by the shell -------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self.state == DeviceState.RUNNING

    def advance(self, max_ticks: int) -> int:
        """Run ticks (virtual time); updates the state when the run ends."""
        n = self.core.advance(max_ticks)
        self._sync_state()
        return n

    def host_lost(self) -> None:
        """The host vanished mid-run: 0 V, back to IDLE; Status keeps fault HOST_LOST and the samples."""
        if self.state == DeviceState.RUNNING:
            self.core.stop("host_lost")
            self.state = DeviceState.IDLE

    def _sync_state(self) -> None:
        if self.state == DeviceState.RUNNING and not self.core.running:
            self.state = DeviceState.FAULT if self.core.run.fault in ("laser_invalid", "overrun") else DeviceState.DONE

    # -- requests ----------------------------------------------------------------------------
    def handle(self, msg):
        """Reply to one request message."""
        handler = getattr(self, "_on_" + type(msg).__name__, None)
        if isinstance(msg, UnknownMessage) or handler is None:
            return Nak(ErrorCode.UNKNOWN_MESSAGE, f"unknown message type 0x{getattr(msg, 'type_byte', 0):02x}")
        return handler(msg)

    def _on_MalformedMessage(self, msg: MalformedMessage):
        return Nak(ErrorCode.MALFORMED, msg.reason[:200])

    def _on_Hello(self, msg: Hello):
        d = self.profile.device
        return HelloReply(protocol_version=PROTOCOL_VERSION, device_name=d.name, firmware_version=FIRMWARE_VERSION,
                          fs_hz=int(self.core.fs_hz), optics_n=self.profile.sensor.optics_n, buffer_capacity=d.buffer_capacity,
                          max_amp_v=float(d.max_amp_v), max_freq_hz=float(d.max_freq_hz), table_capacity=TABLE_CAPACITY)

    def _on_GetStatus(self, msg: GetStatus):
        self._sync_state()
        r = self.core.run
        return Status(state=self.state, tick=r.tick, total_ticks=r.total_ticks, samples_stored=self.core.buffer.stored,
                      oldest_sample=self.core.buffer.oldest, fault=_FAULTS[r.fault], fault_tick=r.fault_tick if r.fault else 0)

    def _on_Configure(self, msg: Configure):
        if self.state == DeviceState.RUNNING:
            return Nak(ErrorCode.BUSY, "running: Stop first")
        if self.state == DeviceState.FAULT:
            return Nak(ErrorCode.FAULT_ACTIVE, "fault active: ClearFault first")
        d = self.profile.device
        wave = Wave(msg.wave).name.lower()
        # a table wave is checked against the table uploaded so far; Start takes the final one
        table = (bytes(self.table) or b"\0") if msg.wave == Wave.TABLE else b""
        if msg.hold_ticks < 0:
            return Nak(ErrorCode.BAD_PARAMETER, f"hold_ticks {msg.hold_ticks} < 0")
        spec = WaveSpec(wave=wave, amp_v=msg.amp_v, freq_hz=msg.freq_hz, duty=msg.duty, cycles=msg.cycles,
                        hold_s=msg.hold_ticks / self.core.fs_hz, table=table)
        for name, value in (("amp_v", msg.amp_v), ("freq_hz", msg.freq_hz), ("duty", msg.duty)):
            if not math.isfinite(value):
                return Nak(ErrorCode.BAD_PARAMETER, f"{name} is not finite")
        if msg.amp_v > d.max_amp_v or (msg.wave != Wave.TABLE and msg.freq_hz > d.max_freq_hz):
            return Nak(ErrorCode.OUT_OF_RANGE, f"beyond the device limits ({d.max_amp_v:g} V, {d.max_freq_hz:g} Hz)")
        try:
            spec.validate(d.max_amp_v, d.max_freq_hz)
        except ValueError as exc:
            return Nak(ErrorCode.BAD_PARAMETER, str(exc))
        self.core.configure(spec, "idm" if msg.setup == Setup.IDM else "piezo")
        self.state = DeviceState.CONFIGURED
        return Ack()

    def _on_UploadTable(self, msg: UploadTable):
        if self.state == DeviceState.RUNNING:
            return Nak(ErrorCode.BUSY, "running: Stop first")
        if self.state == DeviceState.FAULT:
            return Nak(ErrorCode.FAULT_ACTIVE, "fault active: ClearFault first")
        if msg.offset == 0:
            self.table = bytearray()
        if msg.offset != len(self.table):
            return Nak(ErrorCode.BAD_PARAMETER, f"table chunk at offset {msg.offset}, expected {len(self.table)}")
        if len(self.table) + len(msg.codes) > TABLE_CAPACITY:
            return Nak(ErrorCode.TABLE_TOO_LONG, f"table longer than {TABLE_CAPACITY} codes")
        self.table += msg.codes
        return Ack()

    def _on_Start(self, msg: Start):
        if self.state == DeviceState.RUNNING:
            return Nak(ErrorCode.BUSY, "already running")
        if self.state == DeviceState.FAULT:
            return Nak(ErrorCode.FAULT_ACTIVE, "fault active: ClearFault first")
        if self.core.spec is None:
            return Nak(ErrorCode.NOT_CONFIGURED, "configure a run first")
        if self.core.spec.wave == "table" and not self.table:
            return Nak(ErrorCode.NOT_CONFIGURED, "wave table: no table uploaded")
        if self.core.spec.wave == "table":  # the table in force is the one uploaded last
            self.core.configure(dataclasses.replace(self.core.spec, table=bytes(self.table)), self.core.setup)
        self.core.start()
        self.state = DeviceState.RUNNING if self.core.running else DeviceState.DONE
        return Ack()

    def _on_Stop(self, msg: Stop):
        if self.state == DeviceState.RUNNING:
            self.core.stop("aborted")
            self.state = DeviceState.DONE
        return Ack()

    def _on_ClearFault(self, msg: ClearFault):
        if self.state != DeviceState.FAULT:
            return Nak(ErrorCode.BAD_STATE, "no fault to clear")
        self.state = DeviceState.DONE  # fault / fault_tick still tell how the last run ended
        return Ack()

    def _on_Reset(self, msg: Reset):
        self.core.stop("aborted")
        self.core = DspCore(self.profile, self.core.substeps)
        self.table = bytearray()
        self.state = DeviceState.IDLE
        return Ack()

    def _on_Read(self, msg: Read):
        buf = self.core.buffer
        if msg.start < buf.oldest or msg.start > buf.stored:
            return Nak(ErrorCode.OUT_OF_RANGE, f"samples {buf.oldest}..{buf.stored} held, asked from {msg.start}")
        buf.release_before(msg.start)
        words, codes = buf.read(msg.start, min(msg.max_count, MAX_DATA_SAMPLES))
        return Data(start=msg.start, words=tuple(words.tolist()), codes=codes.tobytes())
