"""Measuring the planar step table: one three-channel DA-table run, then the pose change of each step.

The run (played once, like any planar ``table`` run) starts with a reading at rest, then a coarse
train of ``coarse_cycles`` of each kind, then for each amplitude (largest first) one single step of
each kind, every step followed by its settling wait and a reading of ``average_ticks`` at rest
(the controller's own step shapes and waits, :mod:`idmbench.control.planar_steps`). Kinds come in
opposite pairs (30 then 210 deg, ...; clockwise then counter-clockwise), so the plate stays near
where it started. A step's pose change is the pose of the mean reading after it minus the one
before it (the three axes' counts averaged, then turned into a pose with the laser geometry).
"""

from __future__ import annotations

import numpy as np

from idmbench.control.planar import STEP_KINDS
from idmbench.control.planar_stepmap import PlanarStepMap
from idmbench.control.planar_steps import planar_coarse_train, planar_single_step
from idmbench.control.steps import code_volts, period_ticks
from idmbench.model.planar_sensor import LaserGeometry, counts_to_pose

CALIBRATION_ORDER = ("pair30", "pair210", "pair90", "pair270", "pair150", "pair330", "rot_cw", "rot_ccw")
DEFAULT_CODES = (255, 204, 163, 128, 102, 82, 64, 51, 41, 32, 26, 20, 16, 13, 10, 8, 6)
"""Single-step amplitudes (DA codes, largest first): denser where steps are small and jagged."""
DEFAULT_COARSE_CYCLES = 10


def planar_calibration_table(freq_hz: float, settle_ticks: int = 40, average_ticks: int = 32, codes=DEFAULT_CODES,
                             coarse_cycles: int = DEFAULT_COARSE_CYCLES, coarse_code: int = 255
                             ) -> tuple[np.ndarray, list[tuple[str, str, int, int, int]]]:
    """DA codes (n, 3) of the calibration run and its readings ``(kind, mode, code, start, end)``
    (the first, ``("rest", ...)``, before anything moves)."""
    period = period_ticks(freq_hz)
    rest = np.zeros((average_ticks, 3), np.uint8)
    parts = [rest]
    readings = [("rest", "rest", 0, 0, average_ticks)]
    t = average_ticks

    def add(kind, mode, code, step):
        nonlocal t
        parts.extend([step, rest])
        t += len(step)
        readings.append((kind, mode, code, t, t + average_ticks))
        t += average_ticks

    for kind in CALIBRATION_ORDER:
        add(kind, "cycle", coarse_code, planar_coarse_train(kind, coarse_code, period, coarse_cycles, settle_ticks))
    for code in codes:
        for kind in CALIBRATION_ORDER:
            add(kind, "single", code, planar_single_step(kind, code, period, settle_ticks))
    return np.concatenate(parts), readings


def analyse_planar(counts: np.ndarray, readings, freq_hz: float, optics_n: int, geometry: LaserGeometry,
                   settle_ticks: int = 40, average_ticks: int = 32, coarse_cycles: int = DEFAULT_COARSE_CYCLES,
                   meta: dict | None = None) -> PlanarStepMap:
    """The planar step table from the counts (n, 3) of a calibration run (its layout in ``readings``)."""
    counts = np.asarray(counts, dtype=np.float64)
    if len(counts) < readings[-1][4]:
        raise ValueError(f"calibration run has {len(counts)} samples, needs {readings[-1][4]}")
    poses = counts_to_pose(np.array([counts[a:b].mean(axis=0) for *_, a, b in readings]), geometry, optics_n)
    deltas = np.diff(poses, axis=0)
    coarse = np.zeros((len(STEP_KINDS), 3))
    codes = sorted({r[2] for r in readings if r[1] == "single"})
    single = np.zeros((len(STEP_KINDS), len(codes), 3))
    coarse_code = 255
    for (kind, mode, code, _, _), d in zip(readings[1:], deltas):
        k = STEP_KINDS.index(kind)
        if mode == "cycle":
            coarse[k] = d / coarse_cycles
            coarse_code = code
        else:
            single[k, codes.index(code)] = d
    meta = {"optics_n": optics_n, **(meta or {})}
    return PlanarStepMap(code_volts(coarse_code), coarse, tuple(code_volts(c) for c in codes), single, freq_hz,
                         settle_ticks, average_ticks, coarse_cycles, meta)
