"""What a run did: net travel and the step per cycle (pure numerics)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmbench.model.drive import WaveSpec


@dataclass(frozen=True)
class RunSummary:
    """Summary of one recording (SI units).

    ``mean_step_m`` is net travel / cycles; ``step_std_m`` is the spread of the per-cycle steps,
    each measured between the samples at the starts of consecutive cycles (so a 300 Hz run at
    20 kHz shows its real 3-cycle pattern in the spread, not noise).
    """

    samples: int
    duration_s: float
    net_travel_m: float
    cycles: int
    mean_step_m: float
    step_std_m: float
    steps_m: tuple[float, ...]

    def as_dict(self) -> dict:
        return {
            "samples": self.samples,
            "duration_s": self.duration_s,
            "net_travel_m": self.net_travel_m,
            "cycles": self.cycles,
            "mean_step_m": self.mean_step_m,
            "step_std_m": self.step_std_m,
        }


def cycle_start_indices(spec: WaveSpec, n_samples: int, fs_hz: float) -> np.ndarray:
    """Tick index of the start of each cycle 0..cycles; the last one is clipped to the recording."""
    if spec.wave == "table":
        idx = np.arange(spec.cycles + 1) * len(spec.table)
    else:
        idx = np.rint(np.arange(spec.cycles + 1) * fs_hz / spec.freq_hz).astype(np.int64)
    idx = idx[idx < n_samples] if n_samples < spec.total_ticks(fs_hz) else idx  # a cut-short run: whole cycles only
    return np.minimum(idx, max(0, n_samples - 1))


def summarize(x_m: np.ndarray, spec: WaveSpec, fs_hz: float) -> RunSummary:
    """Summary of a run's positions (m); a run cut short by a fault counts only its whole cycles."""
    x = np.asarray(x_m, dtype=np.float64)
    n = len(x)
    net = float(x[-1] - x[0]) if n else 0.0
    starts = cycle_start_indices(spec, n, fs_hz) if n else np.zeros(1, np.int64)
    steps = np.diff(x[starts]) if n else np.zeros(0)
    cycles = int(spec.cycles) if n >= spec.total_ticks(fs_hz) else max(1, len(starts) - 1)
    return RunSummary(
        samples=n,
        duration_s=n / fs_hz,
        net_travel_m=net,
        cycles=cycles,
        mean_step_m=net / cycles,
        step_std_m=float(np.std(steps)) if len(steps) else 0.0,
        steps_m=tuple(float(s) for s in steps),
    )
