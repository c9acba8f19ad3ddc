"""Measuring the step-size map: one DA table of single steps, then the displacement of each.

The table (played once, like any ``--wave table`` run) starts with a reading at rest, then for
each amplitude a forward single step and a backward one, each followed by its settling wait and
a reading of ``average_ticks`` at rest (the same step shapes and waits the controller uses,
:mod:`idmbench.control.steps`). Alternating the directions keeps the slider near where it
started, so position-dependent forces (a cable) bias the map as little as possible.
A step's size is the mean reading after it minus the mean reading before it.
"""

from __future__ import annotations

import numpy as np

from idmbench.control.stepmap import StepMap
from idmbench.control.steps import code_volts, period_ticks, single_step
from idmbench.model.constants import count_m

DEFAULT_CODES = tuple(range(2, 256, 2)) + (255,)


def calibration_table(freq_hz: float, settle_ticks: int = 40, average_ticks: int = 32,
                      codes=DEFAULT_CODES) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """DA codes of the calibration run and, per reading, its tick range ``(start, end)``.

    Readings: index 0 is at rest before anything moves, then 2 per amplitude (after the forward
    step, after the backward step).
    """
    period = period_ticks(freq_hz)
    parts = [np.zeros(average_ticks, np.uint8)]
    readings = [(0, average_ticks)]
    t = average_ticks
    for code in codes:
        for direction in (+1, -1):
            step = single_step(int(code), period, direction, settle_ticks)
            parts += [step, np.zeros(average_ticks, np.uint8)]
            t += len(step)
            readings.append((t, t + average_ticks))
            t += average_ticks
    return np.concatenate(parts), readings


def analyse(counts: np.ndarray, readings: list[tuple[int, int]], freq_hz: float, optics_n: int, settle_ticks: int = 40,
            average_ticks: int = 32, codes=DEFAULT_CODES, meta: dict | None = None) -> StepMap:
    """The step-size map from the counts of a calibration run (``calibration_table``'s layout)."""
    counts = np.asarray(counts, dtype=np.float64)
    if len(counts) < readings[-1][1]:
        raise ValueError(f"calibration run has {len(counts)} samples, needs {readings[-1][1]}")
    x = np.array([counts[a:b].mean() for a, b in readings]) * count_m(optics_n)
    d = np.diff(x)
    meta = {"optics_n": optics_n, **(meta or {})}
    return StepMap(tuple(code_volts(c) for c in codes), tuple(d[0::2]), tuple(d[1::2]), freq_hz, settle_ticks,
                   average_ticks, meta)
