"""What a run did: net travel and the step per cycle (pure numerics).

Steps are measured where the slider rests. In a stick-slip drive the slider sticks during the
slow part of the waveform and moves (rings) only after each fast edge, so the position sampled
just before a fast edge is a rest position; sampled at cycle starts instead, it is still
moving and the per-cycle "steps" spread by hundreds of nm that are only the sampling phase.
When the drive frequency is not a divisor of the sample rate (300 Hz at 20 kHz = 66.67 ticks
per cycle) the fast edge falls on a different tick phase each cycle and the steps repeat in a
short pattern (3 cycles there): :attr:`RunSummary.step_pattern_m` shows it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from idmbench.model.drive import WaveSpec

MAX_PATTERN_CYCLES = 12
"""Longest step pattern reported; a drive whose tick phase repeats more slowly gets one mean."""


@dataclass(frozen=True)
class RunSummary:
    """Summary of one recording (SI units).

    ``mean_step_m`` is net travel / cycles (first sample to last: it includes the first cycle
    and whatever the slider did after the last edge). ``steps_m`` are the rest-to-rest steps
    (see :func:`rest_indices`): step k from just before cycle k's fast edge to just before cycle
    k+1's. ``first_step_m`` is step 0 (the first cycle starts from rest, so it differs);
    ``step_pattern_m[j]`` the mean of steps k >= 1 with k mod p = j, p = the cycles after which
    the edge's tick phase repeats (:func:`pattern_cycles`: 3 for 300 Hz at 20 kHz); and
    ``step_std_m`` the spread of the steps k >= 1 about their pattern value (what the bench
    varies beyond the sampling pattern: noise, drift, quantisation of the position word).
    """

    samples: int
    duration_s: float
    net_travel_m: float
    cycles: int
    mean_step_m: float
    step_std_m: float
    steps_m: tuple[float, ...]
    first_step_m: float | None = None
    step_pattern_m: tuple[float, ...] = ()

    def as_dict(self) -> dict:
        return {
            "samples": self.samples,
            "duration_s": self.duration_s,
            "net_travel_m": self.net_travel_m,
            "cycles": self.cycles,
            "mean_step_m": self.mean_step_m,
            "step_std_m": self.step_std_m,
            "first_step_m": self.first_step_m,
            "step_pattern_m": list(self.step_pattern_m),
        }


def cycle_start_indices(spec: WaveSpec, n_samples: int, fs_hz: float) -> np.ndarray:
    """Tick index of the start of each cycle 0..cycles; the last one is clipped to the recording."""
    if spec.wave == "table":
        idx = np.arange(spec.cycles + 1) * len(spec.table)
    else:
        idx = np.rint(np.arange(spec.cycles + 1) * fs_hz / spec.freq_hz).astype(np.int64)
    idx = idx[idx < n_samples] if n_samples < spec.total_ticks(fs_hz) else idx  # a cut-short run: whole cycles only
    return np.minimum(idx, max(0, n_samples - 1))


def fast_edge_phase(spec: WaveSpec) -> float:
    """Phase (fraction of a cycle, 0..1) where the fast edge of each cycle begins.

    Sawtooth: the shorter of its two ramps is the fast one (duty 0.95: the fall at phase 0.95;
    duty 0.05: the rise at phase 0). Square: its edge at phase 0. Other waves have no fast edge;
    phase 0 (the cycle start) is used.
    """
    if spec.wave == "sawtooth" and spec.duty >= 0.5:
        return float(spec.duty)
    return 0.0


def rest_indices(spec: WaveSpec, n_samples: int, fs_hz: float, phase0: float = 0.0) -> np.ndarray:
    """Sample index where the slider rests in each cycle: just before that cycle's fast edge.

    The sample of tick i is taken before that tick's DA code is applied (ISR order word ->
    buffer -> DA), so the first tick of a fast edge still shows the rest position. Only indices
    inside the recording are returned (a run cut short keeps the edges it recorded). Steps are
    ``np.diff(x[rest_indices(...)])``: step k spans cycle k's fast edge and the slow part that
    follows it, so a run of C cycles gives C - 1 steps (after the last edge the drive holds or
    stops: that motion is not a cycle's step). Units: ticks (= sample indices). For a multi-axis
    drive call it per channel with that channel's spec; ``phase0`` (cycles) is a channel's phase
    offset (its wave is advanced by it, so its edges come ``phase0`` cycles earlier).
    """
    if spec.wave == "table":
        period = float(len(spec.table))
    else:
        period = fs_hz / spec.freq_hz
    phase = fast_edge_phase(spec)
    cycles = int(spec.cycles)
    # first tick whose phase frac(i / period) reaches the edge phase (1e-9: exact ticks count)
    edges = np.array([math.ceil((k + phase - phase0) * period - 1e-9) for k in range(cycles)], dtype=np.int64)
    return edges[(edges >= 0) & (edges < n_samples)]


def pattern_cycles(spec: WaveSpec, fs_hz: float) -> int:
    """Cycles after which the fast edge falls on the same tick phase again (3 for 300 Hz at
    20 kHz); 1 when that is longer than MAX_PATTERN_CYCLES (the steps are then averaged)."""
    if spec.wave == "table":
        return 1
    p = Fraction(fs_hz / spec.freq_hz).limit_denominator(10_000).denominator
    return p if p <= MAX_PATTERN_CYCLES else 1


def step_statistics(steps: np.ndarray, period: int):
    """(first step, pattern, spread) of rest-to-rest steps (k,) or (k, axes).

    The first step (from rest) stands apart; ``pattern[j]`` is the mean of the later steps k >= 1
    with k mod p = j (p = ``period`` cycles, at most their number); the spread is their standard
    deviation about their pattern value. None / () / None where there are too few steps.
    """
    if len(steps) == 0:
        return None, (), None
    later = steps[1:]
    if len(later) == 0:
        return steps[0], (), None
    p = min(period, len(later))
    k = np.arange(1, len(steps))
    pattern = tuple(np.mean(later[k % p == j], axis=0) for j in range(p))
    spread = np.std(later - np.asarray(pattern)[k % p], axis=0)
    return steps[0], pattern, spread


@dataclass(frozen=True)
class RestSamples:
    """What a run's summary reads of its positions: how many there are (``n``), the first and
    the last, and those at the rest ticks inside the recording (``at_rest``, in tick order; see
    :func:`rest_indices`): O(cycles) numbers, whatever the run's length. Linear positions are
    scalars, planar poses rows of 3."""

    n: int
    first: np.ndarray
    last: np.ndarray
    at_rest: np.ndarray

    @classmethod
    def of(cls, positions: np.ndarray, rest: np.ndarray) -> "RestSamples":
        """Those of a whole run's positions (n,) or (n, 3); ``rest``: its rest ticks."""
        p = np.asarray(positions, dtype=np.float64)
        zero = np.zeros(p.shape[1:])
        return cls(len(p), p[0] if len(p) else zero, p[-1] if len(p) else zero, p[rest])


class RestSampler:
    """:class:`RestSamples` gathered from chunks of positions as they stream by, so a run's
    summary needs no array of every position (8 bytes a tick, 24 planar).

    ``rest``: the rest ticks of the whole run, ascending (a run cut short keeps those it reached,
    as :func:`rest_indices` of its length would give)."""

    def __init__(self, rest: np.ndarray, width: tuple[int, ...] = ()):
        self.rest = np.asarray(rest, dtype=np.int64)
        self._at_rest = np.zeros((len(self.rest),) + width)
        self._first = self._last = np.zeros(width)
        self.n = 0

    def add(self, positions: np.ndarray) -> None:
        """The positions of the next ticks, (k,) or (k, 3)."""
        p = np.asarray(positions, dtype=np.float64)
        if len(p) == 0:
            return
        if self.n == 0:
            self._first = p[0].copy()
        lo, hi = np.searchsorted(self.rest, [self.n, self.n + len(p)])
        self._at_rest[lo:hi] = p[self.rest[lo:hi] - self.n]
        self._last = p[-1].copy()
        self.n += len(p)

    def samples(self) -> RestSamples:
        reached = int(np.searchsorted(self.rest, self.n))
        return RestSamples(self.n, self._first, self._last, self._at_rest[:reached].copy())


def summarize(x_m: np.ndarray, spec: WaveSpec, fs_hz: float) -> RunSummary:
    """Summary of a run's positions (m); a run cut short by a fault counts only its whole cycles."""
    x = np.asarray(x_m, dtype=np.float64)
    return summarize_rest(RestSamples.of(x, rest_indices(spec, len(x), fs_hz)), spec, fs_hz)


def summarize_rest(s: RestSamples, spec: WaveSpec, fs_hz: float) -> RunSummary:
    """:func:`summarize` from the samples it reads (:class:`RestSamples`, m)."""
    n = s.n
    net = float(s.last - s.first) if n else 0.0
    starts = cycle_start_indices(spec, n, fs_hz) if n else np.zeros(1, np.int64)
    cycles = int(spec.cycles) if n >= spec.total_ticks(fs_hz) else max(1, len(starts) - 1)
    steps = np.diff(s.at_rest) if len(s.at_rest) > 1 else np.zeros(0)
    first, pattern, spread = step_statistics(steps, pattern_cycles(spec, fs_hz))
    first = None if first is None else float(first)
    pattern = tuple(float(v) for v in pattern)
    spread = float(spread) if spread is not None else 0.0
    return RunSummary(
        samples=n,
        duration_s=n / fs_hz,
        net_travel_m=net,
        cycles=cycles,
        mean_step_m=net / cycles,
        step_std_m=spread,
        steps_m=tuple(float(s) for s in steps),
        first_step_m=first,
        step_pattern_m=pattern,
    )
