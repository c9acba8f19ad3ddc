"""One run on the bench, PyMeasure style: startup, execute, shutdown (always runs).

Samples are streamed while the device runs and handed to a sink (usually a RecordingWriter)
as they arrive, so a fault, a crash or Ctrl-C never loses what was already taken.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from idmbench.client import BenchClient, data_arrays
from idmbench.errors import BenchFault, IdmbenchError, LinkNoisy
from idmbench.model.drive import WaveSpec, codes_to_volts
from idmbench.model.planar_drive import PlanarDriveSpec
from idmbench.model.planar_sensor import LaserGeometry, counts_to_pose
from idmbench.model.sensor import counts_to_m, decode_words
from idmbench.recording import raw_columns
from idmbench.protocol import DeviceState, FaultCode

READ_CHUNK_MAX = 1600  # samples: what one Data reply carries (MAX_DATA_SAMPLES)
READ_CHUNK_MIN = 4  # on a noisy link long replies rarely arrive whole: shrink down to this
READ_RETRIES_BEFORE_SHRINK = 3


class ReadChunk:
    """Read size that halves when a reply needed retransmission and grows back on clean reads."""

    def __init__(self) -> None:
        self.size = READ_CHUNK_MAX
        self._clean = 0

    @property
    def at_minimum(self) -> bool:
        return self.size <= READ_CHUNK_MIN

    def update(self, retransmissions: int) -> None:
        if retransmissions:
            self.size = max(READ_CHUNK_MIN, self.size // 2)
            self._clean = 0
        else:
            self._clean += 1
            if self._clean >= 8:
                self.size = min(READ_CHUNK_MAX, self.size * 2)
                self._clean = 0


class SampleSink(Protocol):
    def append(self, drive_v: np.ndarray, x_m: np.ndarray, **extra: np.ndarray) -> None: ...

    def append_planar(self, drive_v: np.ndarray, pose: np.ndarray, **extra: np.ndarray) -> None: ...


@dataclass
class RunOutcome:
    """What came back from the device: all samples taken, and the fault that ended the run, if any.

    Linear: ``words``, ``codes``, ``x_m``, ``drive_v`` are (n,). Planar: ``words`` and ``codes``
    (n, 3), ``drive_v`` (n, 3) V, ``pose`` (n, 3) [x_m, y_m, theta_rad] and ``x_m`` its x column.
    When the samples were streamed to a sink, the DA codes are not kept (``codes`` and
    ``drive_v`` are None): memory grows by the words' 4 bytes a tick (12 planar). The positions
    are made from the words when first asked for (``x_m``, ``pose``): 8 bytes a tick (24
    planar) and a multiple of that while they are made, which a caller whose sink saw every
    position (``run``'s summary) never pays.
    """

    words: np.ndarray
    codes: np.ndarray | None
    drive_v: np.ndarray | None
    faults: list[dict] = field(default_factory=list)
    device: dict = field(default_factory=dict)
    samples: int = 0
    planar: bool = False
    positions_of: Callable[[np.ndarray], np.ndarray] | None = field(default=None, repr=False)

    @functools.cached_property
    def _positions(self) -> np.ndarray:
        return self.positions_of(self.words)

    @property
    def x_m(self) -> np.ndarray:
        p = self._positions
        return p[:, 0] if self.planar else p

    @property
    def pose(self) -> np.ndarray | None:
        return self._positions if self.planar else None


FAULT_TEXT = {
    FaultCode.LASER_INVALID: "laser position word invalid (MSB = 0)",
    FaultCode.OVERRUN: "device buffer overrun",
    FaultCode.HOST_LOST: "device lost the host",
    FaultCode.ABORTED: "run aborted",
}


def run_on_bench(
    client: BenchClient,
    spec: WaveSpec | PlanarDriveSpec,
    setup: str,
    sink: SampleSink | None = None,
    progress: Callable[[int, int], None] | None = None,
    geometry: LaserGeometry | None = None,
    before_start: Callable[[], None] | None = None,
) -> RunOutcome:
    """Configure, start, stream every sample to ``sink``; stop the device on any exit.

    A PlanarDriveSpec runs on a planar device; its three laser axes are turned into plate poses
    with ``geometry`` (the bench's, from its profile). Raises :class:`BenchFault` (after all
    samples before the fault are delivered) when the device stopped the run on a fault.
    ``before_start`` runs between Configure and Start (e.g. to arm the camera's trigger).
    """
    info = client.info or client.hello()
    fs = float(info.fs_hz)
    # startup
    make_ready(client)
    client.configure(spec, setup, fs)
    if before_start is not None:
        before_start()
    return start_and_stream(client, spec.total_ticks(fs), sink, progress, isinstance(spec, PlanarDriveSpec), geometry)


def make_ready(client: BenchClient) -> None:
    """Leave the device ready to be configured: stop a run in progress, clear a fault."""
    st = client.status()
    if st.state == DeviceState.RUNNING:
        client.stop()
    if st.state == DeviceState.FAULT:
        client.clear_fault()


def start_and_stream(
    client: BenchClient,
    total: int,
    sink: SampleSink | None = None,
    progress: Callable[[int, int], None] | None = None,
    planar: bool = False,
    geometry: LaserGeometry | None = None,
) -> RunOutcome:
    """Start the configured run (a waveform, or a closed-loop move) and stream every sample to
    ``sink`` until it ends; stop the device on any exit. Raises :class:`BenchFault` as
    :func:`run_on_bench` does."""
    info = client.info or client.hello()
    fs = float(info.fs_hz)
    optics_n = int(info.optics_n)
    geometry = geometry or LaserGeometry()

    def positions(words: np.ndarray) -> np.ndarray:
        counts, _ = decode_words(words)
        return counts_to_pose(counts, geometry, optics_n) if planar else counts_to_m(counts, optics_n)

    width = (3,) if planar else ()
    # the words filled into one array of the run's length: no concatenation at the end (a
    # second copy of them at the peak)
    words_all = np.empty((max(0, int(total)),) + width, np.uint32)
    codes_parts: list[np.ndarray] = []
    n_samples = 0
    finished = False
    client.start()
    try:
        # execute: stream
        next_index = 0
        chunk = ReadChunk()
        while True:
            try:
                # a short retry budget while the chunk can still shrink; the full one after that
                data = client.read(next_index, chunk.size, None if chunk.at_minimum else READ_RETRIES_BEFORE_SHRINK)
            except LinkNoisy:
                if chunk.at_minimum:
                    raise
                chunk.update(1)
                continue
            chunk.update(client.last_retransmissions)
            words, codes = data_arrays(data)
            if len(words):
                next_index += len(words)
                n_samples += len(words)
                if sink is not None:
                    if planar:
                        sink.append_planar(codes_to_volts(codes), positions(words), **raw_columns(words, codes))
                    else:
                        sink.append(codes_to_volts(codes), positions(words), **raw_columns(words, codes))
                else:
                    codes_parts.append(codes)  # the sink has them; kept only without one
                if n_samples > len(words_all):  # more than asked for: grow (never from our emulator)
                    words_all = np.concatenate([words_all[:n_samples - len(words)],
                                                np.empty((n_samples,) + width, np.uint32)])
                words_all[n_samples - len(words):n_samples] = words
                if progress:
                    progress(next_index, total)
                continue
            st = client.status()
            if st.state in (DeviceState.DONE, DeviceState.FAULT, DeviceState.IDLE) and next_index >= st.samples_stored:
                break
        finished = True
    finally:
        # shutdown: whatever happened, leave the drive at 0 V
        if not finished:
            try:
                client.stop()
            except IdmbenchError:
                pass
    words = words_all[:n_samples]
    if sink is not None:
        codes = drive = None
    else:
        codes = np.concatenate(codes_parts) if codes_parts else np.zeros((0,) + width, np.uint8)
        drive = codes_to_volts(codes)
    outcome = RunOutcome(words, codes, drive, device=device_dict(info), samples=n_samples, planar=planar,
                         positions_of=positions)
    if st.fault not in (FaultCode.NONE,) and st.fault_tick >= 0:
        fault = {"code": st.fault.name.lower(), "tick": int(st.fault_tick), "t_s": st.fault_tick / fs,
                 "what": FAULT_TEXT.get(st.fault, st.fault.name)}
        outcome.faults.append(fault)
        if st.fault != FaultCode.ABORTED:
            err = BenchFault(f"{fault['what']} at tick {fault['tick']} (t = {fault['t_s']:.5f} s); "
                             f"{n_samples} samples before it kept", tick=fault["tick"])
            err.outcome = outcome
            raise err
    return outcome


def device_dict(info) -> dict:
    return {
        "name": info.device_name, "firmware": info.firmware_version, "protocol": info.protocol_version,
        "fs_hz": info.fs_hz, "optics_n": info.optics_n, "buffer_capacity": info.buffer_capacity,
        "max_amp_v": info.max_amp_v, "max_freq_hz": info.max_freq_hz,
        "stage": info.stage.name.lower(), "axes": info.axes, "channels": info.channels,
    }
