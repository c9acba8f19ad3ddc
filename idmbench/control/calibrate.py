"""Measuring the step-size map: one DA table of single steps, then the displacement of each.

The table (played once, like any ``--wave table`` run) starts with a reading at rest, then for
each amplitude a forward single step and a backward one, each followed by its settling wait and
a reading of ``average_ticks`` at rest (the same step shapes and waits the controller uses,
:mod:`idmbench.control.steps`). Alternating the directions keeps the slider near where it
started, so position-dependent forces (a cable) bias the map as little as possible.
A step's size is the mean reading after it minus the mean reading before it.

With shaped steps (``shaper_half_ticks`` > 0) the map is of shaped steps; their shaper comes
from the bench too: a short **ringing probe** run first (:func:`ringing_probe_table`: a plain
full-amplitude step each way), and :func:`analyse_ringing` reads the piezo ringing off the laser
words after the fast edges (the slider is dragged by it), giving the ZVD spacing.
"""

from __future__ import annotations

import numpy as np

from idmbench.control.stepmap import StepMap
from idmbench.control.steps import code_volts, period_ticks, single_step
from idmbench.model.constants import count_m

DEFAULT_CODES = tuple(range(2, 256, 2)) + (255,)


def calibration_table(freq_hz: float, settle_ticks: int = 40, average_ticks: int = 32,
                      codes=DEFAULT_CODES, shaper_half_ticks: int = 0) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """DA codes of the calibration run and, per reading, its tick range ``(start, end)``.

    Readings: index 0 is at rest before anything moves, then 2 per amplitude (after the forward
    step, after the backward step). ``shaper_half_ticks`` > 0: shaped steps (steps.single_step).
    """
    period = period_ticks(freq_hz)
    parts = [np.zeros(average_ticks, np.uint8)]
    readings = [(0, average_ticks)]
    t = average_ticks
    for code in codes:
        for direction in (+1, -1):
            step = single_step(int(code), period, direction, settle_ticks, shaper_half_ticks)
            parts += [step, np.zeros(average_ticks, np.uint8)]
            t += len(step)
            readings.append((t, t + average_ticks))
            t += average_ticks
    return np.concatenate(parts), readings


def step_sizes(counts: np.ndarray, readings: list[tuple[int, int]], optics_n: int) -> tuple[np.ndarray, np.ndarray]:
    """Forward and backward step sizes (m, signed) from the counts of a calibration run."""
    counts = np.asarray(counts, dtype=np.float64)
    if len(counts) < readings[-1][1]:
        raise ValueError(f"calibration run has {len(counts)} samples, needs {readings[-1][1]}")
    d = np.diff(np.array([counts[a:b].mean() for a, b in readings]) * count_m(optics_n))
    return d[0::2], d[1::2]


def analyse(counts: np.ndarray, readings: list[tuple[int, int]], freq_hz: float, optics_n: int, settle_ticks: int = 40,
            average_ticks: int = 32, codes=DEFAULT_CODES, meta: dict | None = None, shaped=None,
            shaper_half_ticks: int = 0) -> StepMap:
    """The step-size map from the counts of a calibration run (``calibration_table``'s layout);
    ``shaped``: the counts and readings of the run of shaped steps (spacing ``shaper_half_ticks``)."""
    fwd, bwd = step_sizes(counts, readings, optics_n)
    sf, sb = step_sizes(*shaped, optics_n) if shaped is not None else ((), ())
    meta = {"optics_n": optics_n, **(meta or {})}
    return StepMap(tuple(code_volts(c) for c in codes), tuple(fwd), tuple(bwd), freq_hz, settle_ticks,
                   average_ticks, meta, shaper_half_ticks if shaped is not None else 0, tuple(sf), tuple(sb))


PROBE_TICKS = 40  # ticks after a fast edge in which the ringing is read


def ringing_probe_table(freq_hz: float, settle_ticks: int = 40) -> tuple[np.ndarray, list[int]]:
    """DA codes of the ringing probe (a plain full-amplitude forward step, then a backward one, each
    with its wait and PROBE_TICKS more at rest) and the tick of each fast edge."""
    period = period_ticks(freq_hz)
    parts, edges, t = [], [], 0
    for direction in (+1, -1):
        step = single_step(255, period, direction, settle_ticks)
        jump = np.abs(np.diff(step.astype(np.int16)))
        edges.append(t + int(np.argmax(jump)) + 1)  # the first tick of the largest jump
        parts += [step, np.zeros(PROBE_TICKS, np.uint8)]
        t += len(step) + PROBE_TICKS
    return np.concatenate(parts), edges


def analyse_ringing(counts: np.ndarray, edges: list[int], fs_hz: float = 20000.0) -> tuple[float, float]:
    """(frequency Hz, damping ratio) of the ringing: the mean of what each probe edge shows
    (estimate_ringing); ValueError when no edge shows ringing (a blocked slider)."""
    found, errors = [], []
    for e in edges:
        try:
            found.append(estimate_ringing(counts, e - 1, fs_hz, PROBE_TICKS))
        except ValueError as exc:
            errors.append(str(exc))
    if not found:
        raise ValueError(f"ringing probe: {errors[0]}")
    zetas = [z for _, z in found if np.isfinite(z)]
    return float(np.mean([f for f, _ in found])), float(np.mean(zetas)) if zetas else float("nan")


def estimate_ringing(counts: np.ndarray, edge_tick: int, fs_hz: float = 20000.0, window_ticks: int = 40,
                     min_swing_counts: float = 3.0) -> tuple[float, float]:
    """The piezo ringing (frequency Hz, damping ratio) from the laser counts after a fast edge.

    After a full-amplitude fast edge the slider is dragged back and forth by the ringing; its
    extrema in the ``window_ticks`` after ``edge_tick`` (each refined by a parabola through three
    samples; swings below ``min_swing_counts`` are noise) are half a period apart. The frequency is
    from the median spacing, the damping ratio from the decay of the swings between them (log
    decrement per period over 2 pi; friction makes that decay faster than the piezo's own, so it is an
    upper estimate). Raises ValueError when fewer than three extrema are seen (no ringing visible).
    """
    x = np.asarray(counts, dtype=np.float64)[int(edge_tick): int(edge_tick) + int(window_ticks)]
    ext: list[tuple[float, float]] = []  # (tick, value) of alternating extrema
    for i in range(1, len(x) - 1):
        a, b, c = x[i - 1], x[i], x[i + 1]
        if (b - a) * (c - b) < 0 or (b == c and (b - a) * (x[min(i + 2, len(x) - 1)] - c) < 0):
            den = a - 2 * b + c
            off = 0.5 * (a - c) / den if den != 0 else 0.0
            val = b - 0.25 * (a - c) * off
            if ext and abs(val - ext[-1][1]) < min_swing_counts:
                continue
            if ext and len(ext) >= 2 and (val - ext[-1][1]) * (ext[-1][1] - ext[-2][1]) > 0:
                ext[-1] = (i + off, val)  # the same extremum, continued
                continue
            ext.append((i + off, val))
    if len(ext) < 3:
        raise ValueError(f"no ringing visible after the edge (only {len(ext)} extrema above {min_swing_counts:g} counts)")
    t = np.array([e[0] for e in ext])
    v = np.array([e[1] for e in ext])
    half = float(np.median(np.diff(t)))
    swings = np.abs(np.diff(v))
    ratios = swings[2:] / swings[:-2]  # one period apart
    ratios = ratios[(ratios > 0) & (ratios < 1)]
    zeta = float(-np.log(np.median(ratios)) / (2 * np.pi)) if ratios.size else float("nan")
    return fs_hz / (2 * half), zeta


def shaper_half_ticks(freq_hz: float, fs_hz: float = 20000.0) -> int:
    """Half a ringing period in whole ticks (the ZVD shaper's spacing; the DA updates once per tick)."""
    return max(1, int(round(fs_hz / (2.0 * freq_hz))))
