"""The 8-bit DA sawtooth the 1-D plant benchmarks drive, and its per-cycle steps.

Shared by plant_convergence.py, general_plant_convergence.py and plant_speed.py: one drive, one
definition of a cycle's step (the position at the first tick of each fast edge, slider at rest
after the slow ramp, differenced cycle to cycle, the first 3 cycles of start-up dropped).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from idmbench.model.constants import FS_HZ  # noqa: E402

START_CYCLES = 3
"""Cycles of start-up dropped before the per-cycle steps are compared."""


def sawtooth(n: int, f_hz: int, amp_v: float, duty: float) -> tuple[np.ndarray, np.ndarray]:
    """8-bit DA sawtooth, exact phase frac(i f / fs): (drive V, phase)."""
    phase = (np.arange(n, dtype=np.int64) * f_hz % FS_HZ) / FS_HZ
    v = np.where(phase < duty, amp_v * phase / duty, amp_v * (1.0 - phase) / (1.0 - duty))
    return np.clip(np.round(v / 100.0 * 255.0), 0, 255) * 100.0 / 255.0, phase


def fast_edges(phase: np.ndarray, duty: float) -> np.ndarray:
    """Index of the first tick of each fast edge (the short part of the cycle)."""
    fast = phase >= duty if duty > 0.5 else phase < duty
    return np.flatnonzero(fast[1:] & ~fast[:-1]) + 1


def convergence_args(doc: str) -> argparse.Namespace:
    """The options of a convergence benchmark: --cycles --amp (V) --freq (Hz) --duty."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=40)
    ap.add_argument("--amp", type=float, default=100.0)
    ap.add_argument("--freq", type=int, default=300)
    ap.add_argument("--duty", type=float, default=0.95)
    return ap.parse_args()


def cycle_drive(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    """(drive V, fast-edge ticks) of ``args.cycles`` cycles after the start-up, with margin."""
    n = int(np.ceil((args.cycles + 4) * FS_HZ / args.freq)) + 2
    drive, phase = sawtooth(n, args.freq, args.amp, args.duty)
    return drive, fast_edges(phase, args.duty)


def cycle_steps(x: np.ndarray, edges: np.ndarray, cycles: int) -> np.ndarray:
    """Per-cycle steps (m) of positions ``x`` (m): ``cycles`` of them after the start-up."""
    return np.diff(x[edges])[START_CYCLES:START_CYCLES + cycles]


def step_differences(steps: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """(difference of the mean step, largest per-cycle difference) of ``steps`` against ``ref``, nm."""
    return (steps.mean() - ref.mean()) * 1e9, float(np.max(np.abs(steps - ref)) * 1e9)
