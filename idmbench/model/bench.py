"""The bench as a model: DA codes in, position-register counts out (drive chain + plant + laser).

Used by the emulator's DSP core and by the host's ``sim``, so both give the same recording for
the same run, bit for bit.
"""

from __future__ import annotations

import numpy as np

from idmbench.model.constants import FS_HZ
from idmbench.model.drive import codes_to_volts
from idmbench.model.effects import EffectSet
from idmbench.model.profile import DeviceProfile
from idmbench.model.sensor import LaserSensor


DEFAULT_SUBSTEPS = 8
"""Plant sub-steps per tick of the linear bench (benchmarks/plant_convergence.py shows 4 already converge)."""


class BenchModel:
    """Stateful: :meth:`reset` puts the plant at rest and restarts the noise stream.

    The profile's effects act here: plant effects change the plant's parameters and slider
    forces; drive effects transform the commanded voltage before the amplifier.
    """

    def __init__(self, profile: DeviceProfile, setup: str, substeps: int = DEFAULT_SUBSTEPS, fs_hz: float = FS_HZ):
        self.profile = profile
        self.setup = setup
        # the exact plant, or the general one when an effect's law needs it (general_plant.py)
        self.plant = profile.effects.make_plant(profile.plant, setup, fs_hz=fs_hz, substeps=substeps)
        self.drive = profile.effects.drive_operator()  # amplifier slew, piezo hysteresis/creep/nonlinearity
        self.measure = profile.effects.sensor_operator()  # effects outside the mechanics (vibration)
        s = profile.sensor
        self.sensor = LaserSensor(s.optics_n, s.noise_m, s.seed)

    def reset(self) -> None:
        self.plant.reset()
        self.sensor.reset()
        for op in (self.drive, self.measure):
            if op is not None:
                op.reset()

    def step(self, codes: np.ndarray) -> np.ndarray:
        """Per tick: counts sampled at the tick's start, then the DA code held over the tick."""
        return self.step_volts(codes_to_volts(codes))

    def step_volts(self, drive_v: np.ndarray) -> np.ndarray:
        """As :meth:`step`, for a drive given in volts at the piezo (any resolution)."""
        return self.sense(self.move(drive_v))

    def move(self, drive_v: np.ndarray) -> np.ndarray:
        """:meth:`step_volts` up to the laser: the measured coordinate (m) at each tick's start."""
        v = np.asarray(drive_v, dtype=np.float64)
        # drive effects, then the plant (creep as the piezo's continuous extension)
        return EffectSet.drive_and_run(self.plant, self.drive, v)

    def sense(self, x_m: np.ndarray) -> np.ndarray:
        """The rest of :meth:`step_volts`: what the laser makes of :meth:`move`'s coordinates
        (counts). Its noise stream runs in tick order: sense each move once, in order (on
        another thread than the moves if wished: the plant does not depend on it)."""
        x = x_m if self.measure is None else self.measure(x_m)
        return self.sensor.counts(x)
