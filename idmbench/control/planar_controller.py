"""The planar closed-loop move: per tick three laser words in, three DA codes out (pure, deterministic).

The same interrupt and the same segments as the 1-D controller (:mod:`idmbench.control.controller`,
whose :class:`~idmbench.control.controller.SegmentedMove` this is): read the three words (an invalid
one on any axis: 0 V, FAILED laser fault), write the codes decided before this tick, give the
controller the words. At each segment's end the mean counts of its reading turn into the plate pose
(the laser geometry of the device's profile, :func:`~idmbench.model.planar_sensor.counts_to_pose`),
and the error (target minus pose) chooses the next step:

* the error is weighted ``(ex, ey, lever x etheta)`` with ``lever = tol_m / tol_rad``, so both
  windows count alike, and written as a non-negative combination of the step kinds' moves by the
  NNLS of :mod:`idmbench.control.planar`; the kind with the most steps in it goes next;
* **coarse**: while that plan asks for at least COARSE_ENTRY_CYCLES coarse cycles of a kind, a train
  of COARSE_FRACTION of them (at most MAX_TRAIN_CYCLES), ramped in and out, then settle and read;
* **fine**: single steps; the plan over full-amplitude single steps gives the kind and its
  distance, split into ``ceil(distance / largest step)`` equal steps, and the DA code whose
  predicted step (the table interpolated onto every code, along the full step's direction, times
  the kind's gain) is closest to that;
* after each step or train its measured move adapts that kind's gain (a step that fell short or
  went the wrong way halves it; otherwise it moves halfway to the measured ratio), and steps that
  moved the plate by almost nothing of what the table predicts, DEAD_STEPS in a row, fail the move
  (NO_MOTION);
* the window: ``hypot(ex, ey) <= tol_m`` and ``|etheta| <= tol_rad``, the dwell, the hold and the
  states are the 1-D controller's (``SegmentedMove._arrive``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from idmbench.control.controller import (
    MIN_ADAPT_COUNTS,
    MIN_PREDICTED_COUNTS,
    FailReason,
    SegmentedMove,
    adapted_gain,
    check_ticks_and_code,
)
from idmbench.control.planar import STEP_KINDS, nnls
from idmbench.control.planar_stepmap import PlanarStepTables
from idmbench.control.planar_steps import planar_coarse_train, planar_single_step
from idmbench.model.constants import count_m
from idmbench.model.planar_sensor import LaserGeometry, counts_to_pose

COARSE_ENTRY_CYCLES = 5.0  # coarse trains while the plan asks at least this many cycles of one kind
COARSE_FRACTION = 0.8  # ... a train of this fraction of them (a train's ends move it a little more)
MAX_TRAIN_CYCLES = 25  # ... at most (a reading every 1,000 ticks or so at 500 Hz)
MAX_TARGET_THETA_RAD = 0.1
"""Largest target angle the host and the device accept, rad (the mirrors must stay in the beams)."""


def theta_count_rad(optics_n: int, geometry: LaserGeometry) -> float:
    """One laser count across the two y beams: the theta resolution, rad."""
    return count_m(optics_n) / geometry.baseline_m


@dataclass(frozen=True)
class PlanarMoveConfig:
    """One planar closed-loop move (SI units for the pose, ticks, DA codes).

    Attributes
    ----------
    target : (x_m, y_m, theta_rad) target pose of the plate (the laser's zero is (0, 0, 0))
    tol_m : window radius in x, y, m (>= one laser count)
    tol_rad : window half-width in theta, rad (>= one theta count: a count over the baseline)
    dwell_ticks, timeout_ticks, hold_ticks, max_code, period_ticks, settle_ticks, average_ticks :
        as for the 1-D :class:`~idmbench.control.controller.MoveConfig`
    optics_n : the laser's N (counts -> m)
    geometry : the three laser axes' geometry (counts -> pose)
    """

    target: tuple[float, float, float]
    tol_m: float
    tol_rad: float
    dwell_ticks: int
    timeout_ticks: int
    hold_ticks: int = 0
    max_code: int = 255
    period_ticks: int = 40
    settle_ticks: int = 40
    average_ticks: int = 32
    optics_n: int = 128
    geometry: LaserGeometry = field(default_factory=LaserGeometry)

    def validate(self) -> "PlanarMoveConfig":
        """Raise ValueError (one sentence) for a move that cannot be run."""
        if len(self.target) != 3 or not all(math.isfinite(v) for v in self.target):
            raise ValueError("target pose is not three finite numbers")
        one = count_m(self.optics_n)
        if not (math.isfinite(self.tol_m) and self.tol_m >= one):
            raise ValueError(f"tolerance {self.tol_m * 1e9:.4g} nm is below one laser count ({one * 1e9:.4g} nm)")
        one_rad = theta_count_rad(self.optics_n, self.geometry)
        if not (math.isfinite(self.tol_rad) and self.tol_rad >= one_rad):
            raise ValueError(f"theta tolerance {self.tol_rad * 1e6:.4g} urad is below one theta count "
                             f"({one_rad * 1e6:.4g} urad)")
        check_ticks_and_code(self)
        return self


class PlanarMoveController(SegmentedMove):
    """Closed-loop planar move toward ``cfg.target`` with the steps of ``tables``."""

    width = 3

    def __init__(self, cfg: PlanarMoveConfig, tables: PlanarStepTables):
        super().__init__(cfg)
        self.tables = tables
        self.target = np.asarray(cfg.target, dtype=np.float64)
        self.weights = np.array([1.0, 1.0, cfg.tol_m / cfg.tol_rad])
        self.pose = np.full(3, math.nan)  # the last reading's pose (x_m, y_m, theta_rad)
        self.last_error = np.full(3, math.nan)  # target - pose
        self.max_hold_error_m = 0.0  # largest hypot(ex, ey) of the readings after the first settle
        self.max_hold_error_rad = 0.0
        self.gain = np.ones(len(STEP_KINDS))  # single steps, per kind
        self.coarse_gain = np.ones(len(STEP_KINDS))
        self.coarse_allowed = tables.coarse_code <= cfg.max_code
        self._count_m = count_m(cfg.optics_n)
        self._step: tuple | None = None  # (pose before, predicted move (SI), move the table predicts, kind, mode)
        self._measure(settle=False)

    # -- readings -------------------------------------------------------------------------------------
    def _reading_pose(self) -> np.ndarray:
        c = self.cfg
        return counts_to_pose((self._sum / self._n)[None, :], c.geometry, c.optics_n)[0]

    def _inside(self, e: np.ndarray) -> bool:
        return bool(math.hypot(e[0], e[1]) <= self.cfg.tol_m and abs(e[2]) <= self.cfg.tol_rad)

    def _track_hold(self, e) -> None:
        self.max_hold_error_m = max(self.max_hold_error_m, math.hypot(e[0], e[1]))
        self.max_hold_error_rad = max(self.max_hold_error_rad, abs(e[2]))

    def _decide(self) -> None:
        p = self._reading_pose()
        if self._seg.kind in ("step", "train"):
            self._judge(p)
            if self.finished:
                return
        e = self.target - p
        self.pose, self.last_error = p, e
        if self._arrive(e, self._inside):
            return
        self._choose(e, p)

    # -- choosing a step ------------------------------------------------------------------------------
    def _choose(self, e: np.ndarray, p: np.ndarray) -> None:
        c, t, w = self.cfg, self.tables, self.weights
        ew = e * w
        if self.coarse_allowed:
            cols = t.coarse * self.coarse_gain[:, None] * w
            plan = nnls(cols.T, ew)
            k = int(np.argmax(plan))
            if plan[k] >= COARSE_ENTRY_CYCLES:
                n = int(min(MAX_TRAIN_CYCLES, max(1, math.floor(COARSE_FRACTION * plan[k]))))
                codes = planar_coarse_train(STEP_KINDS[k], t.coarse_code, c.period_ticks, n, c.settle_ticks)
                self._step = (p, t.coarse[k] * n * self.coarse_gain[k], t.coarse[k] * n, k, "train")
                self._step_then_read("train", codes)
                return
        full = t.single[:, c.max_code, :] * self.gain[:, None] * w  # (kinds, 3), weighted m
        plan = nnls(full.T, ew)
        k = int(np.argmax(plan))
        size = float(np.linalg.norm(full[k]))
        if plan[k] <= 0 or size <= 0:
            self.fail(FailReason.NO_MOTION)  # no kind's step points anywhere toward the error
            return
        distance = plan[k] * size
        u = full[k] / size
        s = (t.single[k, : c.max_code + 1, :] * w) @ u * self.gain[k]  # each code's step along u
        usable = np.flatnonzero(s > 0)
        if usable.size == 0:
            self.fail(FailReason.NO_MOTION)
            return
        n = max(1, math.ceil(distance / float(s[usable].max())))
        code = int(usable[np.argmin(np.abs(s[usable] - distance / n))])
        codes = planar_single_step(STEP_KINDS[k], code, c.period_ticks, c.settle_ticks)
        self._step = (p, t.single[k, code] * self.gain[k], t.single[k, code], k, "single")
        self._step_then_read("step", codes)

    def _judge(self, p: np.ndarray) -> None:
        """After a step or train: adapt its kind's gain; DEAD_STEPS that moved the plate by almost
        nothing of what the table predicts, in a row, fail the move (no motion)."""
        before, predicted, raw, k, mode = self._step
        self._step = None
        w = self.weights
        raw_w = raw * w
        raw_size = float(np.linalg.norm(raw_w))
        if raw_size < MIN_ADAPT_COUNTS * self._count_m:
            return
        moved = float(((p - before) * w) @ (raw_w / raw_size))  # along the predicted direction
        if raw_size >= MIN_PREDICTED_COUNTS * self._count_m and self._count_dead(moved, raw_size):
            return
        gains = self.coarse_gain if mode == "train" else self.gain
        gains[k] = adapted_gain(gains[k], moved / (raw_size * gains[k]))

    # -- what the device reports -------------------------------------------------------------------
    def status(self) -> dict:
        """State, the tick it began, steps, the last error (SI) and the rest of PlanarMoveStatus."""
        return {"state": self.state, "state_tick": self.state_tick, "reason": self.reason, "tick": self.tick,
                "steps": self.steps, "last_error": self.last_error.copy(), "settled_tick": self.settled_tick,
                "window_tick": self.window_tick, "max_hold_error_m": self.max_hold_error_m,
                "max_hold_error_rad": self.max_hold_error_rad, "finished": self.finished}
