"""What a planar run did: net motion, the per-cycle dx, dy, dtheta and the direction of travel.

Steps are measured where the plate rests: at the sample just before the fast edge of the
reference channel (the first enabled sawtooth channel, else the first enabled one) in each cycle,
so consecutive rest samples are exactly one drive period apart and the plate is still between
them. The first step (the plate starts from rest, the counter-masses too) is reported apart.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from idmbench.experiment.summary import RestSamples, pattern_cycles, step_statistics
from idmbench.experiment.summary import rest_indices as linear_rest_indices
from idmbench.model.drive import WaveSpec
from idmbench.model.planar_drive import ChannelSpec, PlanarDriveSpec


def reference_channel(spec: PlanarDriveSpec) -> ChannelSpec:
    """The channel whose fast edges define the cycles: the first enabled sawtooth, else the first enabled."""
    enabled = [c for c in spec.channels if c.enabled]
    if not enabled:
        raise ValueError("no channel is enabled")
    saws = [c for c in enabled if c.wave == "sawtooth"]
    return (saws or enabled)[0]


def reference_wave(spec: PlanarDriveSpec) -> WaveSpec:
    """The reference channel as a 1-D WaveSpec with the same fast edges.

    An edge-aligned backward sawtooth is the mirror of the forward one of duty 1 - duty, so its
    fast edge falls where that one's does."""
    ch = reference_channel(spec)
    wave = ch.wave_spec(int(spec.cycles))
    if spec.align_edges and ch.is_backward_sawtooth:
        wave = dataclasses.replace(wave, duty=1.0 - ch.duty)
    return wave


def rest_indices(spec: PlanarDriveSpec, n_samples: int, fs_hz: float) -> np.ndarray:
    """Sample index just before the reference channel's fast edge in each cycle inside the recording."""
    return linear_rest_indices(reference_wave(spec), n_samples, fs_hz, phase0=reference_channel(spec).phase)


@dataclass(frozen=True)
class PlanarSummary:
    """Summary of one planar recording (SI units; angles also in degrees where named so).

    ``cycles`` is the run's number of drive cycles (the whole ones, for a run cut short);
    ``steps`` is (k, 3): dx_m, dy_m, dtheta_rad of each cycle between rest samples; ``first_step``
    the first of them (from rest); the per-cycle mean is over the others, ``pattern`` their mean
    by position in the tick-phase pattern (:func:`~idmbench.experiment.summary.pattern_cycles`),
    and the spread their standard deviation about it.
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
    idx = rest_indices(spec, len(p), fs_hz) if len(p) else np.zeros(0, np.int64)
    return summarize_planar_rest(RestSamples.of(p, idx), spec, fs_hz)


def summarize_planar_rest(s: RestSamples, spec: PlanarDriveSpec, fs_hz: float) -> PlanarSummary:
    """:func:`summarize_planar` from the samples it reads (:class:`RestSamples` of poses)."""
    n = s.n
    net = tuple(float(v) for v in (s.last - s.first)) if n else (0.0, 0.0, 0.0)
    rest = s.at_rest.reshape(-1, 3)
    steps = np.diff(rest, axis=0) if len(rest) > 1 else np.zeros((0, 3))
    zero = (0.0, 0.0, 0.0)
    first, pattern_arr, spread = step_statistics(steps, pattern_cycles(reference_wave(spec), fs_hz))
    first = zero if first is None else tuple(float(v) for v in first)
    mean = tuple(float(v) for v in steps[1:].mean(axis=0)) if len(steps) > 1 else first
    std = zero if spread is None else tuple(float(v) for v in spread)
    pattern = tuple(tuple(float(v) for v in row) for row in pattern_arr) if len(pattern_arr) > 1 else ()
    cycles = int(spec.cycles) if n >= spec.total_ticks(fs_hz) else max(0, len(rest) - 1)
    return PlanarSummary(samples=n, duration_s=n / fs_hz, cycles=cycles, net=net, first_step=first,
                         step_mean=mean, step_std=std, pattern=pattern, steps=steps)
