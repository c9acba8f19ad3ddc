"""What a planar run did: net motion, the per-cycle dx, dy, dtheta and the direction of travel.

Steps are measured where the plate rests: at the sample just before the fast edge of the
reference channel (the first enabled sawtooth channel, else the first enabled one) in each cycle,
so consecutive rest samples are exactly one drive period apart and the plate is still between
them. The first step (the plate starts from rest, the counter-masses too) is reported apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from idmbench.model.planar_drive import ChannelSpec, PlanarDriveSpec

PATTERN_MAX = 12
"""Longest repeat (cycles) of the tick pattern shown as a step pattern (300 Hz at 20 kHz: 3)."""


def reference_channel(spec: PlanarDriveSpec) -> ChannelSpec:
    """The channel whose fast edges define the cycles: the first enabled sawtooth, else the first enabled."""
    enabled = [c for c in spec.channels if c.enabled]
    if not enabled:
        raise ValueError("no channel is enabled")
    saws = [c for c in enabled if c.wave == "sawtooth"]
    return (saws or enabled)[0]


def rest_indices(spec: PlanarDriveSpec, n_samples: int, fs_hz: float) -> np.ndarray:
    """Sample index just before the reference channel's fast edge in each cycle that lies in the recording."""
    ch = reference_channel(spec)
    period = ch.period_ticks(fs_hz)
    if ch.wave == "sawtooth":
        backward = ch.duty < 0.5
        # forward: the fast fall starts at phase duty; backward: the fast rise starts at phase 0,
        # or (edges aligned: the mirror of the forward wave of duty 1 - duty) at 1 - duty
        edge = (1.0 - ch.duty if spec.align_edges else 0.0) if backward else ch.duty
    else:
        edge = 0.0
    k = np.arange(int(spec.cycles))  # edges inside the driven part: the hold's 0 V step is not a cycle
    idx = np.ceil((k + edge - ch.phase) * period - 1e-9).astype(np.int64)
    idx = idx[(idx >= 0) & (idx < n_samples)]
    return idx


def pattern_length(spec: PlanarDriveSpec, fs_hz: float) -> int:
    """Cycles after which the reference channel's tick pattern repeats (1 if longer than PATTERN_MAX)."""
    ch = reference_channel(spec)
    if ch.wave == "table":
        return 1
    q = Fraction(fs_hz / ch.freq_hz).limit_denominator(1000).denominator
    return q if q <= PATTERN_MAX else 1


@dataclass(frozen=True)
class PlanarSummary:
    """Summary of one planar recording (SI units; angles also in degrees where named so).

    ``cycles`` is the run's number of drive cycles (the whole ones, for a run cut short);
    ``steps`` is (k, 3): dx_m, dy_m, dtheta_rad of each cycle between rest samples; ``first_step``
    the first of them (from rest); the per-cycle mean and spread are over the others.
    """

    samples: int
    duration_s: float
    cycles: int
    net: tuple[float, float, float]
    first_step: tuple[float, float, float]
    step_mean: tuple[float, float, float]
    step_std: tuple[float, float, float]
    pattern: tuple[tuple[float, float, float], ...]
    steps: np.ndarray

    @property
    def direction_deg(self) -> float | None:
        """Direction of travel per cycle, degrees counter-clockwise from +x (None if it did not move)."""
        dx, dy = self.step_mean[0], self.step_mean[1]
        if math.hypot(dx, dy) == 0.0:
            return None
        return math.degrees(math.atan2(dy, dx)) % 360.0

    def as_dict(self) -> dict:
        def triple(t):
            return {"dx_m": t[0], "dy_m": t[1], "dtheta_rad": t[2], "dtheta_deg": math.degrees(t[2])}

        return {
            "stage": "planar",
            "samples": self.samples,
            "duration_s": self.duration_s,
            "cycles": self.cycles,
            "steps_measured": len(self.steps),
            "net": {"x_m": self.net[0], "y_m": self.net[1], "theta_rad": self.net[2], "theta_deg": math.degrees(self.net[2])},
            "per_cycle": {"mean": triple(self.step_mean), "std": triple(self.step_std),
                          "step_m": math.hypot(self.step_mean[0], self.step_mean[1])},
            "first_cycle": triple(self.first_step),
            "pattern": [triple(p) for p in self.pattern],
            "direction_deg": self.direction_deg,
        }


def summarize_planar(pose: np.ndarray, spec: PlanarDriveSpec, fs_hz: float) -> PlanarSummary:
    """Summary of a planar run's poses (n, 3) [x_m, y_m, theta_rad]; a run cut short counts its whole cycles."""
    p = np.asarray(pose, dtype=np.float64).reshape(-1, 3)
    n = len(p)
    net = tuple(float(v) for v in (p[-1] - p[0])) if n else (0.0, 0.0, 0.0)
    idx = rest_indices(spec, n, fs_hz) if n else np.zeros(0, np.int64)
    steps = np.diff(p[idx], axis=0) if len(idx) > 1 else np.zeros((0, 3))
    zero = (0.0, 0.0, 0.0)
    first = tuple(float(v) for v in steps[0]) if len(steps) else zero
    rest = steps[1:]
    mean = tuple(float(v) for v in rest.mean(axis=0)) if len(rest) else first
    std = tuple(float(v) for v in rest.std(axis=0)) if len(rest) > 1 else zero
    q = pattern_length(spec, fs_hz)
    pattern = tuple(tuple(float(v) for v in rest[j::q].mean(axis=0)) for j in range(q) if len(rest[j::q])) if q > 1 else ()
    cycles = int(spec.cycles) if n >= spec.total_ticks(fs_hz) else max(0, len(idx) - 1)
    return PlanarSummary(samples=n, duration_s=n / fs_hz, cycles=cycles, net=net, first_step=first,
                         step_mean=mean, step_std=std, pattern=pattern, steps=steps)
