"""What one step is on the 8-bit DA, and when its result can be read.

A **forward** step is one period of the duty-0.95 sawtooth from rest at 0 V: a slow ramp up to
the amplitude (the slider sticks, the counter-mass moves), then the fast fall (the slider slips
forward), then rest at 0 V. The fast edge sets the piezo ringing (about 2.5 kHz, damping ratio
0.15) and the ringing drags the slider for a millisecond or two: the result is read only after
``settle_ticks`` at 0 V, averaged over ``average_ticks``.

A **backward** step is one period of the duty-0.05 sawtooth with a rest of ``settle_ticks`` at
its peak: the fast rise (the slider slips backward), the rest while the ringing dies, then the
slow fall to 0 V. Without the rest the slow fall starts while the slider still slides and takes
most of the step back (nominal model, 500 Hz, 100 V: 0.41 um instead of 1.33 um).

A **coarse cycle** is one full-amplitude period of the same sawtooths, repeated without rests
(the ordinary ``idmbench run`` drive); the slider is never at rest between cycles.

Periods are whole ticks (``period_ticks = round(fs / f)``), so every step of one amplitude has the
same DA codes (no 3-cycle pattern as with 300 Hz at 20 kHz).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from idmbench.model.constants import FS_HZ, V_MAX
from idmbench.model.drive import WaveSpec, da_codes

FORWARD_DUTY = 0.95
BACKWARD_DUTY = 0.05
MIN_PERIOD_TICKS = 8


def period_ticks(freq_hz: float, fs_hz: float = FS_HZ) -> int:
    """Ticks of one step period at ``freq_hz`` (rounded; at least MIN_PERIOD_TICKS)."""
    if not (freq_hz > 0 and np.isfinite(freq_hz)):
        raise ValueError(f"step frequency {freq_hz!r} Hz must be > 0")
    p = int(round(fs_hz / freq_hz))
    if p < MIN_PERIOD_TICKS:
        raise ValueError(f"step frequency {freq_hz:g} Hz gives {p} ticks per step; at most {fs_hz / MIN_PERIOD_TICKS:g} Hz")
    return p


def code_volts(code: int) -> float:
    """Amplitude of DA code ``code``, V at the piezo."""
    return float(code) * V_MAX / 255.0


@lru_cache(maxsize=2048)
def _period(code: int, period: int, duty: float) -> bytes:
    spec = WaveSpec("sawtooth", code_volts(code), FS_HZ / period, duty, cycles=1)
    return da_codes(spec, 0, period, FS_HZ).tobytes()


def coarse_cycle(code: int, period: int, direction: int) -> np.ndarray:
    """One period of the sawtooth at amplitude ``code`` (forward: duty 0.95, backward: 0.05)."""
    return np.frombuffer(_period(int(code), int(period), FORWARD_DUTY if direction > 0 else BACKWARD_DUTY), np.uint8)


def forward_step(code: int, period: int) -> np.ndarray:
    """DA codes of one forward step (ends on the fast fall; the ticks after it are at 0 V)."""
    return coarse_cycle(code, period, +1)


def backward_step(code: int, period: int, top_ticks: int) -> np.ndarray:
    """DA codes of one backward step: fast rise, ``top_ticks`` at the peak, slow fall to 0 V."""
    c = coarse_cycle(code, period, -1)
    peak = int(np.argmax(c))
    return np.concatenate([c[: peak + 1], np.full(int(top_ticks), c[peak], np.uint8), c[peak + 1 :]])


def single_step(code: int, period: int, direction: int, settle_ticks: int) -> np.ndarray:
    """The DA codes of one single step and its settling wait at 0 V (the result is read after them)."""
    step = forward_step(code, period) if direction > 0 else backward_step(code, period, settle_ticks)
    return np.concatenate([step, np.zeros(int(settle_ticks), np.uint8)])
