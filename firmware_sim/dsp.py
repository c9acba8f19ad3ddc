"""The DSP core: the 20 kHz timer interrupt in virtual time.

Each tick, in this order (thesis Ch. 4.1.2): sample-and-hold and read the 32-bit position word;
check its valid bit (MSB); store it in the run buffer; write the next 8-bit DA code; advance the
plant by one tick (50 us). Ticks are counted, not timed, so a run is fully deterministic; the
I/O shell decides when to run them (as fast as the host reads, or paced to the wall clock).

The planar stage runs the same interrupt with three laser axes and three DA channels: a sample
is then three words and three codes, and an invalid word on any axis stops the run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmbench.model.bench import DEFAULT_SUBSTEPS, BenchModel
from idmbench.model.constants import FS_HZ
from idmbench.model.drive import WaveSpec, da_codes
from idmbench.model.planar_drive import PlanarDriveSpec, planar_da_codes
from idmbench.model.planar_sensor import AXES
from idmbench.model.profile import DeviceProfile
from idmbench.model.sensor import encode_words


class SampleBuffer:
    """Run buffer: absolute sample indices, released by the host's reads (streaming).

    Holds at most ``capacity`` samples that the host has not yet acknowledged, so a run of any
    length needs only this much memory: the tick loop waits (virtual time) when it is full.
    A sample is one word and one code (``width`` 1), or ``width`` of each (the planar stage).
    """

    def __init__(self, capacity: int, width: int = 1):
        self.capacity = int(capacity)
        self.width = int(width)
        shape = (self.capacity,) if self.width == 1 else (self.capacity, self.width)
        self.words = np.zeros(shape, dtype=np.uint32)
        self.codes = np.zeros(shape, dtype=np.uint8)
        self.clear()

    def clear(self) -> None:
        self.oldest = 0  # absolute index of the oldest sample still held
        self.stored = 0  # absolute index one past the newest sample

    @property
    def free(self) -> int:
        return self.capacity - (self.stored - self.oldest)

    def append(self, words: np.ndarray, codes: np.ndarray) -> None:
        n = len(words)
        if n > self.free:
            raise OverflowError("run buffer full")
        idx = (self.stored + np.arange(n)) % self.capacity
        self.words[idx] = words
        self.codes[idx] = codes
        self.stored += n

    def release_before(self, index: int) -> None:
        """The host has what precedes ``index``: free it."""
        self.oldest = max(self.oldest, min(int(index), self.stored))

    def read(self, start: int, max_count: int) -> tuple[np.ndarray, np.ndarray]:
        """Samples start..start+max_count-1 that are stored (fewer if not yet there)."""
        if start < self.oldest:
            raise IndexError(f"sample {start} already released (oldest held is {self.oldest})")
        end = min(self.stored, start + max(0, int(max_count)))
        if end <= start:
            return np.zeros((0,) + self.words.shape[1:], np.uint32), np.zeros((0,) + self.codes.shape[1:], np.uint8)
        idx = np.arange(start, end) % self.capacity
        return self.words[idx].copy(), self.codes[idx].copy()


@dataclass
class RunState:
    tick: int = 0
    total_ticks: int = 0
    fault_tick: int = -1
    fault: str = ""  # "" | "laser_invalid" | "aborted" | "host_lost" | "overrun"


class DspCore:
    """One configured run on the emulated bench (linear or planar, as the profile says).

    Parameters
    ----------
    profile : the device profile (plant, sensor, limits, faults)
    substeps : plant sub-steps per tick (accuracy; see the plant's convergence benchmark); the
        planar plant chooses its own when None
    """

    def __init__(self, profile: DeviceProfile, substeps: int | None = None, camera_store=None):
        self.profile = profile
        self.planar = profile.is_planar
        self.substeps = substeps
        self.fs_hz = FS_HZ
        self.buffer = SampleBuffer(profile.device.buffer_capacity, len(AXES) if self.planar else 1)
        self.spec: WaveSpec | PlanarDriveSpec | None = None
        self.setup = "planar" if self.planar else "idm"
        self._bench = None
        self.run = RunState()
        self.running = False
        self.last_code = 0
        block = profile.faults.beam_block_at_s
        self._block_tick = None if block is None else int(round(block * self.fs_hz))
        self._block_axis = AXES.index(profile.faults.beam_block_axis) if self.planar else 0
        self.camera_store = camera_store  # firmware_sim.camera_store.FrameStore, or None: no camera attached
        self.camera_trigger: tuple[int, int, int] | None = None  # (every_ticks, exposure_ticks, max_frames)
        self._camera = None

    def configure(self, spec: WaveSpec | PlanarDriveSpec, setup: str) -> None:
        """A WaveSpec and setup ``idm``/``piezo`` on a linear bench, a PlanarDriveSpec on a planar one."""
        self.spec = spec
        self.setup = setup
        if self._bench is None or self._bench.setup != setup:
            if self.planar:
                from idmbench.model.planar_bench import PlanarBenchModel

                self._bench = PlanarBenchModel(self.profile, self.substeps, self.fs_hz)
            else:
                self._bench = BenchModel(self.profile, setup, self.substeps or DEFAULT_SUBSTEPS, self.fs_hz)

    @property
    def bench(self):
        """The bench model of the configured run (None before the first Configure)."""
        return self._bench

    def _codes(self, start: int, n: int) -> np.ndarray:
        if self.planar:
            return planar_da_codes(self.spec, start, n, self.fs_hz)
        return da_codes(self.spec, start, n, self.fs_hz)

    def start(self) -> None:
        """Begin the configured run from rest: same configuration, same recording."""
        assert self.spec is not None and self._bench is not None
        self._bench.reset()
        self.buffer.clear()
        self._camera = self._start_camera()
        self.run = RunState(total_ticks=self.spec.total_ticks(self.fs_hz))
        self.running = self.run.total_ticks > 0

    def _start_camera(self):
        """The camera's frame collector for this run (None without a trigger or a store)."""
        if self.camera_trigger is None or self.camera_store is None:
            return None
        import dataclasses

        from idmbench.model.camera import CameraConfig, FrameCollector

        every, exposure, max_frames = self.camera_trigger
        config = dataclasses.replace(self.profile.camera or CameraConfig(), every_ticks=every, trigger_ticks=(),
                                     exposure_s=exposure / self.fs_hz)
        self.camera_store.clear()
        return FrameCollector(config, self.fs_hz, max_frames=max_frames or None)

    def _expose(self, start: int, n: int) -> None:
        """The camera sees the plate's true poses of the ticks just run."""
        if self._camera is not None and n > 0:
            for exposure in self._camera.feed_exposures(start, self._bench.last_poses[:n]):
                self.camera_store.submit(self._camera, exposure)

    def stop(self, reason: str = "aborted") -> None:
        """End the run now; the drive goes to 0 V. Samples already stored stay readable."""
        if self.running:
            self.running = False
            self.run.fault = reason
            self.run.fault_tick = self.run.tick
        self.last_code = 0

    def advance(self, max_ticks: int) -> int:
        """Run up to ``max_ticks`` ticks (fewer if the buffer is full or the run ends); return how many."""
        if not self.running:
            return 0
        run = self.run
        n = min(int(max_ticks), run.total_ticks - run.tick, self.buffer.free)
        if n <= 0:
            return 0
        start = run.tick
        codes = self._codes(start, n)
        counts = self._bench.step(codes)
        valid = np.ones(counts.shape, dtype=bool)
        if self._block_tick is not None and self._block_tick < start + n:
            if self.planar:
                valid[max(0, self._block_tick - start):, self._block_axis] = False
            else:
                valid[max(0, self._block_tick - start):] = False
        words = encode_words(counts, valid)
        # the MSB check of the ISR: the first invalid word (on any axis) stops the run before it is stored
        invalid = (words >> np.uint32(31)) == 0
        bad = np.flatnonzero(invalid.any(axis=1) if self.planar else invalid)
        if bad.size:
            n_ok = int(bad[0])
            self.buffer.append(words[:n_ok], codes[:n_ok])
            self._expose(start, n_ok)
            run.tick = start + n_ok
            self.running = False
            run.fault = "laser_invalid"
            run.fault_tick = run.tick
            self.last_code = 0  # drive to 0 V
            return n_ok
        self.buffer.append(words, codes)
        self._expose(start, n)
        run.tick = start + n
        self.last_code = codes[-1].tolist()
        if run.tick >= run.total_ticks:
            self.running = False
            self.last_code = 0
        return n
