"""Drive of the planar stage: three 8-bit DA channels, one per actuator (thesis Ch. 3-4).

Each channel has its own waveform, generated tick by tick by the same phase accumulator and DA
quantisation as the 1-D bench (:mod:`idmbench.model.drive`), with a phase offset in cycles.
All three channels are updated in the same 20 kHz interrupt.

Edge alignment. A forward sawtooth (duty 0.95: slow rise, fast fall at phase 0.95..1) and a
backward one (duty 0.05: fast rise at phase 0..0.05, slow fall) started in phase have their fast
edges 0.05 cycle apart, and the backward wave is then not the mirror A - V of the forward one.
With ``align_edges`` (the default) every backward sawtooth channel (duty < 0.5) is generated as
the exact mirror, at the DA-code level, of the forward sawtooth of duty 1 - duty at the same
phase: ``code = code(A) - code_forward``. Its fast rise then coincides with the forward fast
fall, V_back = A - V_fwd exactly, and the rotations of a pair move cancel exactly. Note that the
mirror starts at A: its first tick is a 0 -> A jump (a start-up transient of the first cycle).
With ``align_edges=False`` every channel is generated on its own from its raw phase.

Direction shortcuts (checked against the plant in tests/test_planar_plant.py). With the
Table 3.1 angles phi = 90 / 210 / 330 deg, t_1 = (1, 0), t_2 = (-1/2, sqrt3/2),
t_3 = (-1/2, -sqrt3/2). A forward channel i pushes the plate along +t_i, a backward channel j
along -t_j, so actuator i forward with j backward moves along t_i - t_j:

===========  ==================  ==============
direction    forward / backward  t_i - t_j
===========  ==================  ==============
30 deg       1 / 3               (3/2, sqrt3/2)
90 deg, +y   2 / 3               (0, sqrt3)
150 deg      2 / 1               (-3/2, sqrt3/2)
210 deg      3 / 1               (-3/2, -sqrt3/2)
270 deg, -y  3 / 2               (0, -sqrt3)
330 deg      1 / 2               (3/2, -sqrt3/2)
===========  ==================  ==============

Pure +-x is not a pair move (it needs all three actuators with balanced voltages). All three
forward turn the plate clockwise (``cw``), all three backward counter-clockwise (``ccw``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from idmbench.model.constants import FS_HZ, V_MAX
from idmbench.model.drive import MAX_FREQ_HZ, WAVES, WaveSpec, volts_to_codes, wave_volts

CHANNEL_WAVES = WAVES + ("off",)
N_CHANNELS = 3

PAIR_DIRECTIONS: dict[int, tuple[int, int]] = {
    30: (1, 3), 90: (2, 3), 150: (2, 1), 210: (3, 1), 270: (3, 2), 330: (1, 2)}
"""Direction of travel (deg, CCW from +x) -> (forward actuator, backward actuator), 1-based."""

DIRECTION_ALIASES = {"+y": 90, "-y": 270}


@dataclass(frozen=True)
class ChannelSpec:
    """One DA channel's waveform.

    Attributes
    ----------
    wave : one of drive.WAVES or ``"off"`` (0 V throughout)
    amp_v : amplitude at the piezo, V
    freq_hz : waveform frequency, Hz (ignored for ``table`` and ``off``)
    duty : sawtooth rise fraction (0.95 forward, 0.05 backward) or square high fraction
    phase : phase offset in cycles, [0, 1): the wave is advanced by it,
        phase_i = frac(i f / fs + phase) (``table``: rounded to whole ticks of the table)
    table : DA codes for ``wave = "table"``, one per tick, repeated
    """

    wave: str = "sawtooth"
    amp_v: float = 100.0
    freq_hz: float = 300.0
    duty: float = 0.95
    phase: float = 0.0
    table: bytes = field(default=b"", repr=False)

    @property
    def enabled(self) -> bool:
        return self.wave != "off"

    @property
    def is_backward_sawtooth(self) -> bool:
        return self.wave == "sawtooth" and self.duty < 0.5

    def wave_spec(self, cycles: int = 1) -> WaveSpec:
        """The 1-D WaveSpec of this channel (for validation and generation)."""
        return WaveSpec(wave=self.wave, amp_v=self.amp_v, freq_hz=self.freq_hz, duty=self.duty,
                        cycles=cycles, hold_s=0.0, table=self.table)

    def period_ticks(self, fs_hz: float = FS_HZ) -> float:
        """Ticks per period of this channel (table: its length)."""
        if self.wave == "table":
            return float(len(self.table))
        return fs_hz / self.freq_hz


@dataclass(frozen=True)
class PlanarDriveSpec:
    """A planar run: three channels driven together, then ``hold_s`` at 0 V on all channels.

    Attributes
    ----------
    channels : three ChannelSpec (actuators 1, 2, 3)
    cycles : number of periods of the slowest enabled channel (the run length)
    hold_s : time at 0 V after the driven part, s
    align_edges : generate backward sawtooth channels as exact DA-code mirrors of the forward
        sawtooth (see the module docstring); False uses the raw phases
    """

    channels: tuple[ChannelSpec, ChannelSpec, ChannelSpec]
    cycles: int = 40
    hold_s: float = 0.0
    align_edges: bool = True

    def validate(self, max_amp_v: float = V_MAX, max_freq_hz: float = MAX_FREQ_HZ) -> "PlanarDriveSpec":
        """Raise ValueError (one clear sentence) if anything is out of range."""
        if not isinstance(self.channels, tuple) or len(self.channels) != N_CHANNELS:
            raise ValueError(f"a planar drive needs exactly {N_CHANNELS} channels")
        for i, ch in enumerate(self.channels, start=1):
            if not isinstance(ch, ChannelSpec):
                raise ValueError(f"channel {i} must be a ChannelSpec")
            if ch.wave not in CHANNEL_WAVES:
                raise ValueError(f"channel {i}: unknown wave {ch.wave!r} (choose from {', '.join(CHANNEL_WAVES)})")
            if not (isinstance(ch.phase, (int, float)) and math.isfinite(ch.phase)
                    and 0.0 <= ch.phase < 1.0):
                raise ValueError(f"channel {i}: phase {ch.phase} outside [0, 1) cycles")
            if ch.enabled:
                try:
                    ch.wave_spec().validate(max_amp_v, max_freq_hz)
                except ValueError as exc:
                    raise ValueError(f"channel {i}: {exc}") from None
        if not any(ch.enabled for ch in self.channels):
            raise ValueError("all three channels are off")
        if int(self.cycles) != self.cycles or self.cycles < 1:
            raise ValueError(f"cycles must be an integer >= 1, got {self.cycles}")
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0.0):
            raise ValueError(f"hold {self.hold_s} s must be >= 0")
        return self

    def cycle_ticks(self, fs_hz: float = FS_HZ) -> int:
        """Ticks of the driven part: ``cycles`` periods of the lowest enabled channel frequency
        (the longest period; a table's period is its length), rounded to whole ticks."""
        longest = max(ch.period_ticks(fs_hz) for ch in self.channels if ch.enabled)
        return int(round(self.cycles * longest))

    def hold_ticks(self, fs_hz: float = FS_HZ) -> int:
        return int(round(self.hold_s * fs_hz))

    def total_ticks(self, fs_hz: float = FS_HZ) -> int:
        """Run length in ticks: ``cycles`` of the lowest enabled channel frequency, plus the hold."""
        return self.cycle_ticks(fs_hz) + self.hold_ticks(fs_hz)


def _channel_codes(ch: ChannelSpec, start: int, n: int, align: bool, fs_hz: float) -> np.ndarray:
    if not ch.enabled:
        return np.zeros(n, dtype=np.uint8)
    if ch.wave == "table":
        table = np.frombuffer(ch.table, dtype=np.uint8)
        shift = int(round(ch.phase * len(table)))
        return table[(np.arange(start, start + n) + shift) % len(table)]
    if align and ch.is_backward_sawtooth:
        fwd = WaveSpec(wave="sawtooth", amp_v=ch.amp_v, freq_hz=ch.freq_hz, duty=1.0 - ch.duty)
        top = volts_to_codes(np.array([ch.amp_v]))[0]
        return (top - volts_to_codes(wave_volts(fwd, start, n, fs_hz, ch.phase))).astype(np.uint8)
    return volts_to_codes(wave_volts(ch.wave_spec(), start, n, fs_hz, ch.phase))


def planar_da_codes(spec: PlanarDriveSpec, start: int = 0, n: int | None = None,
                    fs_hz: float = FS_HZ) -> np.ndarray:
    """DA codes of ticks start..start+n-1 (driven part, then the 0 V hold), shape (n, 3), uint8.

    Deterministic and chunk invariant: each code depends only on its tick index.
    """
    if n is None:
        n = spec.total_ticks(fs_hz) - start
    out = np.zeros((n, N_CHANNELS), dtype=np.uint8)
    n_drive = max(0, min(start + n, spec.cycle_ticks(fs_hz)) - start)
    if n_drive > 0:
        for i, ch in enumerate(spec.channels):
            out[:n_drive, i] = _channel_codes(ch, start, n_drive, spec.align_edges, fs_hz)
    return out


# ----------------------------------------------------------------------- direction shortcuts
def pair_direction_deg(direction: str | int | float) -> int:
    """'+y', '-y', 90, '90', '90deg' -> 90 (one of 30, 90, ..., 330); ValueError otherwise."""
    if isinstance(direction, str):
        key = direction.strip().lower()
        if key in DIRECTION_ALIASES:
            return DIRECTION_ALIASES[key]
        if key in ("+x", "-x", "x"):
            raise ValueError(f"{direction!r} is not a pair direction: pure x needs all three "
                             "actuators with balanced voltages")
        key = key.removesuffix("deg").removesuffix("°").strip()
        try:
            angle = float(key)
        except ValueError:
            raise ValueError(f"unknown direction {direction!r} (choose +y, -y or one of "
                             f"{', '.join(str(a) for a in PAIR_DIRECTIONS)} deg)") from None
    elif isinstance(direction, (int, float)) and not isinstance(direction, bool):
        angle = float(direction)
    else:
        raise ValueError(f"unknown direction {direction!r}")
    a = angle % 360.0
    if not (a.is_integer() and int(a) in PAIR_DIRECTIONS):
        raise ValueError(f"direction {angle:g} deg is not one of the six pair directions "
                         f"({', '.join(str(a) for a in PAIR_DIRECTIONS)} deg)")
    return int(a)


def pair_move(direction: str | int | float, *, amp_v: float = 100.0, freq_hz: float = 300.0,
              duty: float = 0.95, cycles: int = 40, hold_s: float = 0.0,
              align_edges: bool = True) -> PlanarDriveSpec:
    """Two-actuator move: one actuator forward (sawtooth duty ``duty``), one backward (duty
    1 - duty), the third off; ``direction`` as in :func:`pair_direction_deg`."""
    fwd, bwd = PAIR_DIRECTIONS[pair_direction_deg(direction)]
    chans = []
    for i in (1, 2, 3):
        if i == fwd:
            chans.append(ChannelSpec("sawtooth", amp_v, freq_hz, duty))
        elif i == bwd:
            chans.append(ChannelSpec("sawtooth", amp_v, freq_hz, 1.0 - duty))
        else:
            chans.append(ChannelSpec("off", 0.0, freq_hz, duty))
    return PlanarDriveSpec(tuple(chans), cycles, hold_s, align_edges)  # type: ignore[arg-type]


def rotation(sense: str, lag_cycles: float = 0.0, *, amp_v: float = 100.0, freq_hz: float = 300.0,
             duty: float = 0.95, cycles: int = 40, hold_s: float = 0.0,
             align_edges: bool = True) -> PlanarDriveSpec:
    """Pure rotation: ``cw`` all three forward, ``ccw`` all three backward; channel 2 lags
    channel 1 by lag_cycles and channel 3 by twice that (phase offsets -(i - 1) lag mod 1)."""
    if sense not in ("cw", "ccw"):
        raise ValueError(f"rotation sense must be 'cw' or 'ccw', got {sense!r}")
    if not (isinstance(lag_cycles, (int, float)) and math.isfinite(lag_cycles)
            and 0.0 <= lag_cycles < 1.0):
        raise ValueError(f"phase lag {lag_cycles} outside [0, 1) cycles")
    d = duty if sense == "cw" else 1.0 - duty
    phases = [(-i * lag_cycles) % 1.0 for i in range(3)]
    phases = [0.0 if p >= 1.0 else p for p in phases]  # (-1e-17) % 1.0 rounds to 1.0
    chans = tuple(ChannelSpec("sawtooth", amp_v, freq_hz, d, p) for p in phases)
    return PlanarDriveSpec(chans, cycles, hold_s, align_edges)  # type: ignore[arg-type]
