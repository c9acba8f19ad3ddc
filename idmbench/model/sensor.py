"""HP10885A laser position word and the interferometer as a sensor (thesis Ch. 4.1.2 steps 5-8).

Word layout (32 bits): bit 31 = valid (1 = data good), bit 30 = sign, bits 30..0 = the position
register, a 31-bit two's-complement integer. Position = register x lambda / N x compensation.
"""

from __future__ import annotations

import numpy as np

from idmbench.model.constants import DEFAULT_OPTICS_N, OPTICS_N, count_m

VALID_BIT = 1 << 31
REGISTER_MASK = (1 << 31) - 1
REGISTER_MIN = -(1 << 30)
REGISTER_MAX = (1 << 30) - 1


def encode_words(counts: np.ndarray, valid: bool | np.ndarray = True) -> np.ndarray:
    """Position-register counts (int) -> 32-bit words (uint32); raises on register overflow."""
    counts = np.asarray(counts, dtype=np.int64)
    if counts.size and (counts.min() < REGISTER_MIN or counts.max() > REGISTER_MAX):
        raise ValueError("position outside the 31-bit position register")
    words = (counts & REGISTER_MASK).astype(np.uint32)
    valid_arr = np.asarray(valid, dtype=bool)
    return np.where(valid_arr, words | np.uint32(VALID_BIT), words).astype(np.uint32)


def decode_words(words: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """32-bit words -> (counts int64, valid bool). The sign bit (30) selects the two's complement."""
    w = np.asarray(words, dtype=np.uint32).astype(np.int64)
    valid = (w & VALID_BIT) != 0
    reg = w & REGISTER_MASK
    counts = np.where(reg & (1 << 30), reg - (1 << 31), reg)
    return counts, valid


def counts_to_m(counts: np.ndarray, optics_n: int = DEFAULT_OPTICS_N) -> np.ndarray:
    """Position-register counts -> position, m."""
    return np.asarray(counts, dtype=np.float64) * count_m(optics_n)


def check_optics_n(optics_n: int) -> int:
    if optics_n not in OPTICS_N:
        raise ValueError(f"optics_n must be one of {OPTICS_N}, got {optics_n!r}")
    return int(optics_n)


class LaserSensor:
    """Interferometer: true position -> noisy -> rounded to counts, deterministic for a seed.

    The noise stream is drawn in tick order from one seeded generator, so measuring in chunks
    gives exactly the same counts as measuring all at once.

    Parameters
    ----------
    optics_n : 64, 128 or 256
    noise_m : rms position noise added before quantisation, m
    seed : seed of the noise generator
    """

    def __init__(self, optics_n: int = DEFAULT_OPTICS_N, noise_m: float = 0.0, seed: int = 0):
        self.optics_n = check_optics_n(optics_n)
        if not np.isfinite(noise_m) or noise_m < 0:
            raise ValueError(f"sensor.noise_m must be >= 0, got {noise_m!r}")
        self.noise_m = float(noise_m)
        self.seed = int(seed)
        self._count = count_m(self.optics_n)
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def counts(self, x_m: np.ndarray) -> np.ndarray:
        """True positions (m) -> position-register counts (int64)."""
        x = np.asarray(x_m, dtype=np.float64)
        if self.noise_m > 0:
            x = x + self.noise_m * self._rng.standard_normal(x.shape)
        return np.rint(x / self._count).astype(np.int64)
