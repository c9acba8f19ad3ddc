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
MAX_SHAPER_HALF_TICKS = 64  # half a ringing period of 156 Hz at 20 kHz: far below any piezo's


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


def single_step(code: int, period: int, direction: int, settle_ticks: int, shaper_half_ticks: int = 0) -> np.ndarray:
    """The DA codes of one single step and its settling wait at 0 V (the result is read after them).

    ``shaper_half_ticks`` > 0: the shaped step with that ZVD spacing (:func:`shaped_step`); 0: the plain one."""
    if shaper_half_ticks:
        step = shaped_step(code, period, direction, shaper_half_ticks, settle_ticks)
    else:
        step = forward_step(code, period) if direction > 0 else backward_step(code, period, settle_ticks)
    return np.concatenate([step, np.zeros(int(settle_ticks), np.uint8)])


# ------------------------------------------------------------------------------- shaped steps
# A plain step wastes its push where a force opposes the motion (a cable near the end of its reach):
# the slider sticks only while the piezo's reaction force stays inside the friction band, and that
# band is narrow on one side (cable 0.6 N against 0.88 N of friction leaves 0.28 N). The linear
# ramp's corners and the ringing after the fast edge (about 2.5 kHz) exceed it and drag the slider
# back. A shaped step (docs/closed-loop.md "Shaped steps"):
#
# * moves the counter-mass slowly with a bounded acceleration (parabolas, not a linear ramp with
#   corners), so the slow part never leaves the friction band and the counter-mass arrives at the
#   fast edge with its largest speed (momentum the edge then turns into slider motion);
# * the whole waveform is convolved with a ZVD shaper (1/4, 1/2, 1/4 spaced half a ringing period):
#   the fast edge becomes three parts and leaves no ringing behind, the corners ring no more.
#
# Forward: parabola 0 -> A (slow start, fastest at the top), the fast fall. Backward: up to A with a
# soft stop, down with a soft start (fastest at 0 V), the fast rise, a rest at A, down with a soft
# start. Each parabola lasts one period; the shaper half-period comes from the bench (the ringing
# measured on the laser, idmbench/control/calibrate.py: estimate_ringing).


def zvd_shaper(half_ticks: int) -> np.ndarray:
    """The ZVD input shaper as taps per tick: 1/4, 1/2, 1/4 at 0, ``half_ticks``, 2 ``half_ticks``."""
    h = int(half_ticks)
    if not 1 <= h <= MAX_SHAPER_HALF_TICKS:
        raise ValueError(f"shaper half-period {half_ticks!r} ticks outside 1..{MAX_SHAPER_HALF_TICKS}")
    taps = np.zeros(2 * h + 1)
    taps[0], taps[h], taps[2 * h] = 0.25, 0.5, 0.25
    return taps


def _shaped_codes(volts_codes: np.ndarray, half_ticks: int) -> np.ndarray:
    """Convolve a waveform in (fractional) DA codes with the ZVD shaper and quantise it (round, ties up)."""
    taps = zvd_shaper(half_ticks)
    v = np.convolve(np.concatenate([volts_codes, np.full(len(taps) - 1, volts_codes[-1])]), taps)[: len(volts_codes) + len(taps) - 1]
    return np.clip(np.floor(v + 0.5 + 1e-9), 0, 255).astype(np.uint8)


@lru_cache(maxsize=2048)
def _shaped(code: int, period: int, direction: int, top_ticks: int, half_ticks: int) -> bytes:
    a = float(code)
    t = np.arange(1, period + 1) / period
    if direction > 0:
        raw = np.concatenate([[0.0], a * t**2, [0.0]])
    else:
        raw = np.concatenate([[0.0], a * (1 - (1 - t) ** 2), a * (1 - t**2), np.full(max(1, int(top_ticks)), a),
                              a * (1 - t**2), [0.0]])
    return _shaped_codes(raw, half_ticks).tobytes()


def shaped_step(code: int, period: int, direction: int, half_ticks: int, top_ticks: int = 40) -> np.ndarray:
    """DA codes of one shaped single step (forward or backward), ending at 0 V; ``top_ticks``: the
    rest at the peak of a backward step; ``half_ticks``: half the ringing period, ticks."""
    return np.frombuffer(_shaped(int(code), int(period), 1 if direction > 0 else -1, int(top_ticks), int(half_ticks)),
                         np.uint8)
