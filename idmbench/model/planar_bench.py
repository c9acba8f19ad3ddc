"""The planar stage as a model: three DA channels in, three laser axes' counts out.

The planar twin of :class:`idmbench.model.bench.BenchModel`, used by the emulator's DSP core and
by the host's ``sim --stage planar``, so both give the same recording, bit for bit. Each channel
has its own amplifier and its own copy of the profile's drive effects (slew limit, hysteresis,
creep, nonlinearity act per piezo); plant effects of the planar library change the plate's
friction law and external forces.
"""

from __future__ import annotations

import numpy as np

from idmbench.model.constants import FS_HZ
from idmbench.model.drive import codes_to_volts
from idmbench.model.planar_plant import PlanarPlant
from idmbench.model.planar_sensor import PlanarLaser
from idmbench.model.profile import DeviceProfile


class PlanarBenchModel:
    """Stateful: :meth:`reset` puts the plate at rest and restarts the noise stream.

    ``last_poses`` holds the true plate poses (n, 3) of the last :meth:`step` (for the camera).
    """

    setup = "planar"

    def __init__(self, profile: DeviceProfile, substeps: int | None = None, fs_hz: float = FS_HZ):
        self.profile = profile
        params, ext_force, ext_moment = profile.effects.planar_plant(profile.planar)
        self.plant = PlanarPlant(params, fs_hz=fs_hz, substeps=substeps, ext_force_n=ext_force, ext_moment_nm=ext_moment)
        self.drives = [profile.effects.drive_operator() for _ in range(3)]  # one state per piezo
        s = profile.sensor
        self.laser = PlanarLaser(profile.planar_laser, s.optics_n, s.noise_m, s.seed)
        self.last_poses = np.zeros((0, 3))

    def reset(self) -> None:
        self.plant.reset()
        self.laser.reset()
        for op in self.drives:
            if op is not None:
                op.reset()

    def step(self, codes: np.ndarray) -> np.ndarray:
        """Per tick: counts (n, 3) of axes x, y1, y2 sampled at the tick's start, then the DA codes
        (n, 3) of channels 1..3 held over the tick."""
        return self.step_volts(codes_to_volts(codes))

    def step_volts(self, drive_v: np.ndarray) -> np.ndarray:
        """As :meth:`step`, for drives given in volts at the piezos (n, 3), any resolution."""
        return self.sense(self.move(drive_v))

    def move(self, drive_v: np.ndarray) -> np.ndarray:
        """:meth:`step_volts` up to the lasers: the true plate poses (n, 3) at each tick's start."""
        v = np.array(drive_v, dtype=np.float64).reshape(-1, 3)
        for ch, op in enumerate(self.drives):
            if op is not None:
                v[:, ch] = op(v[:, ch])
        self.last_poses = self.plant.run(v)
        return self.last_poses

    def sense(self, poses: np.ndarray) -> np.ndarray:
        """The rest of :meth:`step_volts`: the three axes' counts (n, 3) of :meth:`move`'s poses;
        the noise stream runs in tick order (sense each move once, in order)."""
        return self.laser.counts(poses)
