"""DSP waveform generation and the 8-bit DA (thesis Ch. 4.1).

Waveforms are generated on the device, tick by tick, from parameters; the host model uses the
same functions so both produce the same DA codes. Voltages are at the piezo (after the x50
amplifier): DA code 0..255 = 0..100 V.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from idmbench.model.constants import FS_HZ, V_MAX

WAVES = ("sawtooth", "triangle", "sine", "square", "hold", "table")
MAX_FREQ_HZ = 5_000.0


TIE_EPS = 1e-9
"""Half-code ties are common (100 V sawtooths hit x.5 exactly); they round up, like a DSP's
add-half-and-truncate, with a margin so float noise in V cannot flip them."""


def volts_to_codes(v: np.ndarray) -> np.ndarray:
    """Piezo voltage (V) -> 8-bit DA code: round(V / 100 V x 255), ties up, clipped to 0..255."""
    x = np.asarray(v, dtype=np.float64) / V_MAX * 255.0
    return np.clip(np.floor(x + 0.5 + TIE_EPS), 0, 255).astype(np.uint8)


def codes_to_volts(codes: np.ndarray) -> np.ndarray:
    """8-bit DA code -> commanded piezo voltage, V (code x 100 / 255)."""
    return np.asarray(codes, dtype=np.float64) * (V_MAX / 255.0)


@dataclass(frozen=True)
class WaveSpec:
    """One run's drive: a waveform repeated for ``cycles`` periods, then ``hold_s`` at 0 V.

    Attributes
    ----------
    wave : one of WAVES
    amp_v : amplitude at the piezo, V (0..100)
    freq_hz : waveform frequency, Hz (0 < f <= 5000; ignored for ``table``)
    duty : rise fraction of the period for sawtooth (0.95 = slow rise, fast fall = forward),
        high fraction for square; 0 < duty < 1
    cycles : number of periods (>= 1)
    hold_s : time at 0 V after the cycles, s
    table : DA codes for ``wave = "table"``, played one per tick, ``cycles`` times
    """

    wave: str = "sawtooth"
    amp_v: float = 100.0
    freq_hz: float = 300.0
    duty: float = 0.95
    cycles: int = 40
    hold_s: float = 0.0
    table: bytes = field(default=b"", repr=False)

    def validate(self, max_amp_v: float = V_MAX, max_freq_hz: float = MAX_FREQ_HZ) -> "WaveSpec":
        """Raise ValueError (one clear sentence) if anything is out of range."""
        if self.wave not in WAVES:
            raise ValueError(f"unknown wave {self.wave!r} (choose from {', '.join(WAVES)})")
        if not (math.isfinite(self.amp_v) and 0.0 <= self.amp_v <= max_amp_v):
            raise ValueError(f"amplitude {self.amp_v} V outside 0..{max_amp_v:g} V")
        if self.wave != "table" and not (math.isfinite(self.freq_hz) and 0.0 < self.freq_hz <= max_freq_hz):
            raise ValueError(f"frequency {self.freq_hz} Hz must be > 0 and <= {max_freq_hz:g} Hz")
        if not (math.isfinite(self.duty) and 0.0 < self.duty < 1.0):
            raise ValueError(f"duty {self.duty} outside (0, 1)")
        if int(self.cycles) != self.cycles or self.cycles < 1:
            raise ValueError(f"cycles must be an integer >= 1, got {self.cycles}")
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0.0):
            raise ValueError(f"hold {self.hold_s} s must be >= 0")
        if self.wave == "table":
            if not self.table:
                raise ValueError("wave 'table' needs a non-empty DA table")
            if max(self.table) > round(max_amp_v / V_MAX * 255):
                raise ValueError(f"DA table exceeds the {max_amp_v:g} V limit")
        return self

    def cycle_ticks(self, fs_hz: float = FS_HZ) -> int:
        """Ticks of the driven part (all cycles), rounded to whole ticks."""
        if self.wave == "table":
            return len(self.table) * int(self.cycles)
        return int(round(self.cycles * fs_hz / self.freq_hz))

    def hold_ticks(self, fs_hz: float = FS_HZ) -> int:
        return int(round(self.hold_s * fs_hz))

    def total_ticks(self, fs_hz: float = FS_HZ) -> int:
        return self.cycle_ticks(fs_hz) + self.hold_ticks(fs_hz)


def wave_volts(spec: WaveSpec, start: int, n: int, fs_hz: float = FS_HZ,
               phase0: float = 0.0) -> np.ndarray:
    """Ideal (unquantised) piezo voltage of ticks start..start+n-1, V.

    The phase accumulator of the DSP: phase_i = frac(i f / fs + phase0), phase0 in cycles
    (0 for the 1-D bench; the planar stage offsets its channels with it).
    """
    i = np.arange(start, start + n, dtype=np.float64)
    if spec.wave == "table":
        raise ValueError("table waves are defined by codes, not volts")
    # i*f is exact for integer f (< 2^53), so the phase is the correctly rounded frac(i f / fs):
    # cycles n and n+3 at 300 Hz get the same codes, as on a DSP's integer phase accumulator
    # (phase0 = 0 adds exactly 0.0: the 1-D phases are unchanged bit for bit)
    phase = np.mod(i * spec.freq_hz + phase0 * fs_hz, fs_hz) / fs_hz
    a, duty = spec.amp_v, spec.duty
    if spec.wave == "sawtooth":
        return np.where(phase < duty, a * phase / duty, a * (1.0 - phase) / (1.0 - duty))
    if spec.wave == "triangle":
        return np.where(phase < 0.5, a * phase / 0.5, a * (1.0 - phase) / 0.5)
    if spec.wave == "sine":
        # unipolar: the amplifier only gives 0..100 V
        return 0.5 * a * (1.0 - np.cos(2.0 * np.pi * phase))
    if spec.wave == "square":
        return np.where(phase < duty, a, 0.0)
    if spec.wave == "hold":
        return np.full(n, float(a))
    raise ValueError(f"unknown wave {spec.wave!r}")


def da_codes(spec: WaveSpec, start: int = 0, n: int | None = None, fs_hz: float = FS_HZ) -> np.ndarray:
    """DA codes of ticks start..start+n-1 of the run (cycles, then the 0 V hold), uint8."""
    total = spec.total_ticks(fs_hz)
    if n is None:
        n = total - start
    out = np.zeros(n, dtype=np.uint8)
    n_drive = max(0, min(start + n, spec.cycle_ticks(fs_hz)) - start)
    if n_drive > 0:
        if spec.wave == "table":
            table = np.frombuffer(spec.table, dtype=np.uint8)
            out[:n_drive] = table[np.arange(start, start + n_drive) % len(table)]
        else:
            out[:n_drive] = volts_to_codes(wave_volts(spec, start, n_drive, fs_hz))
    return out
