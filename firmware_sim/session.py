"""The device side of the protocol: one request in, one reply out, no I/O.

The state machine (docs/protocol.md):

    IDLE --Configure--> CONFIGURED --Start--> RUNNING --(last tick)--> DONE
                                                 |--Stop--> DONE (fault ABORTED)
                                                 |--laser invalid--> FAULT --ClearFault--> DONE
                                                 '--host lost (watchdog)--> IDLE (fault HOST_LOST)
    Reset: any state -> IDLE.

Configure is refused (NAK) when a value is out of range, before anything moves. A planar device
(profile ``[stage] kind = "planar"``) takes ConfigurePlanar / UploadChannelTable / ReadPlanar
instead of Configure / UploadTable / Read and refuses the linear ones (and the reverse).
"""

from __future__ import annotations

import dataclasses
import math

from idmbench.model.drive import WaveSpec
from idmbench.model.planar_drive import ChannelSpec, PlanarDriveSpec
from idmbench.model.profile import DeviceProfile
from idmbench.protocol import (
    PLANAR_AXES,
    PLANAR_CHANNELS,
    Ack,
    ChannelWave,
    ClearFault,
    Configure,
    ConfigureCamera,
    ConfigurePlanar,
    Data,
    DataPlanar,
    DeviceState,
    ErrorCode,
    FaultCode,
    GetStatus,
    Hello,
    HelloReply,
    MalformedMessage,
    Nak,
    Read,
    ReadPlanar,
    Reset,
    Setup,
    Stage,
    Start,
    Status,
    Stop,
    UnknownMessage,
    UploadChannelTable,
    UploadTable,
    Wave,
)
from idmbench.protocol.messages import MAX_DATA_SAMPLES, MAX_PLANAR_SAMPLES, PROTOCOL_VERSION

from firmware_sim.closed_loop import ClosedLoopCore, ClosedLoopRequests

FIRMWARE_VERSION = "0.1.0"
TABLE_CAPACITY = 65536
_FAULTS = {"": FaultCode.NONE, "laser_invalid": FaultCode.LASER_INVALID, "aborted": FaultCode.ABORTED,
           "host_lost": FaultCode.HOST_LOST, "overrun": FaultCode.OVERRUN}


class DeviceSession(ClosedLoopRequests):
    """Handles requests for one emulated device (state survives host reconnects).

    Closed-loop moves (UploadStepMap, ConfigureMove, GetMoveStatus): firmware_sim/closed_loop.py.
    """

    def __init__(self, profile: DeviceProfile, substeps: int | None = None, camera_store=None):
        self.profile = profile
        self.camera_store = camera_store
        self.core = ClosedLoopCore(profile, substeps, camera_store)
        self.state = DeviceState.IDLE
        self.table = bytearray()
        self.channel_tables = [bytearray() for _ in range(PLANAR_CHANNELS)]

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
    _LINEAR_ONLY = (Configure, UploadTable, Read)
    _PLANAR_ONLY = (ConfigurePlanar, UploadChannelTable, ReadPlanar, ConfigureCamera)

    def handle(self, msg):
        """Reply to one request message."""
        handler = getattr(self, "_on_" + type(msg).__name__, None)
        if isinstance(msg, UnknownMessage) or handler is None:
            return Nak(ErrorCode.UNKNOWN_MESSAGE, f"unknown message type 0x{getattr(msg, 'type_byte', 0):02x}")
        planar = self.profile.is_planar
        if planar and isinstance(msg, self._LINEAR_ONLY):
            return Nak(ErrorCode.BAD_STATE, f"planar device: {type(msg).__name__} is for a linear stage (use the planar requests)")
        if not planar and isinstance(msg, self._PLANAR_ONLY):
            return Nak(ErrorCode.BAD_STATE, f"linear device: {type(msg).__name__} is for a planar stage")
        return handler(msg)

    def _on_MalformedMessage(self, msg: MalformedMessage):
        return Nak(ErrorCode.MALFORMED, msg.reason[:200])

    def _on_Hello(self, msg: Hello):
        d = self.profile.device
        return HelloReply(protocol_version=PROTOCOL_VERSION, device_name=d.name, firmware_version=FIRMWARE_VERSION,
                          fs_hz=int(self.core.fs_hz), optics_n=self.profile.sensor.optics_n, buffer_capacity=d.buffer_capacity,
                          max_amp_v=float(d.max_amp_v), max_freq_hz=float(d.max_freq_hz), table_capacity=TABLE_CAPACITY,
                          **self._stage_fields())

    def _stage_fields(self) -> dict:
        if self.profile.is_planar:
            return {"stage": Stage.PLANAR, "axes": PLANAR_AXES, "channels": PLANAR_CHANNELS}
        return {"stage": Stage.LINEAR, "axes": 1, "channels": 1}

    def _on_GetStatus(self, msg: GetStatus):
        self._sync_state()
        r = self.core.run
        return Status(state=self.state, tick=r.tick, total_ticks=r.total_ticks, samples_stored=self.core.buffer.stored,
                      oldest_sample=self.core.buffer.oldest, fault=_FAULTS[r.fault], fault_tick=r.fault_tick if r.fault else 0)

    def _refuse_busy(self) -> Nak | None:
        if self.state == DeviceState.RUNNING:
            return Nak(ErrorCode.BUSY, "running: Stop first")
        if self.state == DeviceState.FAULT:
            return Nak(ErrorCode.FAULT_ACTIVE, "fault active: ClearFault first")
        return None

    def _on_Configure(self, msg: Configure):
        if (nak := self._refuse_busy()) is not None:
            return nak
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

    def _on_ConfigurePlanar(self, msg: ConfigurePlanar):
        if (nak := self._refuse_busy()) is not None:
            return nak
        d = self.profile.device
        if msg.hold_ticks < 0:
            return Nak(ErrorCode.BAD_PARAMETER, f"hold_ticks {msg.hold_ticks} < 0")
        channels = []
        for ch in range(1, PLANAR_CHANNELS + 1):
            wave = getattr(msg, f"wave{ch}")
            amp, freq, duty, phase = (getattr(msg, f"{k}{ch}{u}") for k, u in
                                      (("amp", "_v"), ("freq", "_hz"), ("duty", ""), ("phase", "")))
            if wave != ChannelWave.OFF:
                if amp > d.max_amp_v or (wave != ChannelWave.TABLE and freq > d.max_freq_hz):
                    return Nak(ErrorCode.OUT_OF_RANGE, f"channel {ch} beyond the device limits ({d.max_amp_v:g} V, {d.max_freq_hz:g} Hz)")
            # a table channel is checked against its table uploaded so far; Start takes the final one
            table = (bytes(self.channel_tables[ch - 1]) or b"\0") if wave == ChannelWave.TABLE else b""
            channels.append(ChannelSpec(wave=wave.name.lower(), amp_v=amp, freq_hz=freq, duty=duty, phase=phase, table=table))
        spec = PlanarDriveSpec(channels=tuple(channels), cycles=msg.cycles, hold_s=msg.hold_ticks / self.core.fs_hz,
                               align_edges=bool(msg.align_edges))
        try:
            spec.validate(d.max_amp_v, d.max_freq_hz)
        except ValueError as exc:
            return Nak(ErrorCode.BAD_PARAMETER, str(exc)[:200])
        self.core.configure(spec, "planar")
        self.core.camera_trigger = None  # a camera run sends ConfigureCamera after this
        self.state = DeviceState.CONFIGURED
        return Ack()

    def _on_ConfigureCamera(self, msg: ConfigureCamera):
        if (nak := self._refuse_busy()) is not None:
            return nak
        if msg.every_ticks == 0:
            self.core.camera_trigger = None
            return Ack()
        if self.camera_store is None:
            return Nak(ErrorCode.BAD_STATE, "no camera attached (start firmware-sim with --camera-dir DIR)")
        if msg.exposure_ticks < 1 or msg.exposure_ticks > msg.every_ticks:
            return Nak(ErrorCode.BAD_PARAMETER, f"exposure {msg.exposure_ticks} ticks outside 1..every_ticks ({msg.every_ticks})")
        self.core.camera_trigger = (msg.every_ticks, msg.exposure_ticks, msg.max_frames)
        return Ack()

    def _on_UploadTable(self, msg: UploadTable):
        return self._upload(self.table, msg.offset, msg.codes)

    def _on_UploadChannelTable(self, msg: UploadChannelTable):
        if not 1 <= msg.channel <= PLANAR_CHANNELS:
            return Nak(ErrorCode.BAD_PARAMETER, f"channel {msg.channel} outside 1..{PLANAR_CHANNELS}")
        return self._upload(self.channel_tables[msg.channel - 1], msg.offset, msg.codes)

    def _upload(self, table: bytearray, offset: int, codes: bytes):
        if (nak := self._refuse_busy()) is not None:
            return nak
        if offset == 0:
            del table[:]
        if offset != len(table):
            return Nak(ErrorCode.BAD_PARAMETER, f"table chunk at offset {offset}, expected {len(table)}")
        if len(table) + len(codes) > TABLE_CAPACITY:
            return Nak(ErrorCode.TABLE_TOO_LONG, f"table longer than {TABLE_CAPACITY} codes")
        table += codes
        return Ack()

    def _on_Start(self, msg: Start):
        if self.state == DeviceState.RUNNING:
            return Nak(ErrorCode.BUSY, "already running")
        if self.state == DeviceState.FAULT:
            return Nak(ErrorCode.FAULT_ACTIVE, "fault active: ClearFault first")
        if self.core.spec is None and self.core.move is None:
            return Nak(ErrorCode.NOT_CONFIGURED, "configure a run first")
        if self.profile.is_planar:
            return self._start_planar()
        is_table = self.core.spec is not None and self.core.spec.wave == "table"
        if is_table and not self.table:
            return Nak(ErrorCode.NOT_CONFIGURED, "wave table: no table uploaded")
        if is_table:  # the table in force is the one uploaded last
            self.core.configure(dataclasses.replace(self.core.spec, table=bytes(self.table)), self.core.setup)
        self.core.start()
        self.state = DeviceState.RUNNING if self.core.running else DeviceState.DONE
        return Ack()

    def _start_planar(self):
        if self.core.move is not None:  # a planar closed-loop move (firmware_sim/closed_loop.py)
            self.core.start()
            self.state = DeviceState.RUNNING if self.core.running else DeviceState.DONE
            return Ack()
        spec = self.core.spec
        channels = []
        for ch, c in enumerate(spec.channels):
            if c.wave == "table":  # the table in force is the one uploaded last
                if not self.channel_tables[ch]:
                    return Nak(ErrorCode.NOT_CONFIGURED, f"channel {ch + 1} wave table: no table uploaded")
                c = dataclasses.replace(c, table=bytes(self.channel_tables[ch]))
            channels.append(c)
        self.core.configure(dataclasses.replace(spec, channels=tuple(channels)), "planar")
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
        self.core = ClosedLoopCore(self.profile, self.core.substeps, self.camera_store)
        self.table = bytearray()
        self.channel_tables = [bytearray() for _ in range(PLANAR_CHANNELS)]
        self.step_map = None
        self.planar_step_map = None
        self.state = DeviceState.IDLE
        return Ack()

    def _on_Read(self, msg: Read):
        return self._read(msg, MAX_DATA_SAMPLES, Data)

    def _on_ReadPlanar(self, msg: ReadPlanar):
        return self._read(msg, MAX_PLANAR_SAMPLES, DataPlanar)

    def _read(self, msg, max_samples: int, reply: type):
        buf = self.core.buffer
        if msg.start < buf.oldest or msg.start > buf.stored:
            return Nak(ErrorCode.OUT_OF_RANGE, f"samples {buf.oldest}..{buf.stored} held, asked from {msg.start}")
        buf.release_before(msg.start)
        words, codes = buf.read(msg.start, min(msg.max_count, max_samples))
        return reply(start=msg.start, words=tuple(words.ravel().tolist()), codes=codes.tobytes())
