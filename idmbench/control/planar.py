"""The planar goto's step choice: a per-step table of (dx, dy, dtheta) and a small NNLS.

Built for the closed-loop planar move (not wired to the device yet, docs/closed-loop.md):
the planar stage moves by cycles of its eight step kinds, the six actuator pairs (one actuator
forward, one backward: directions 30, 90, ..., 330 deg) and the two rotations (all three forward:
clockwise, all backward: counter-clockwise). A calibrated :class:`PlanarStepTable` holds what one
cycle of each kind does to the plate pose. To move toward a target, the pose error is written as a
non-negative combination of the columns (numbers of cycles) by :func:`nnls`, with theta weighted
by a lever arm so that nanometres and microradians compare; the kind with the most cycles is the
next step (:func:`choose_planar_step`). Pure numpy: the DSP can run it (8 columns, 3 rows).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STEP_KINDS = ("pair30", "pair90", "pair150", "pair210", "pair270", "pair330", "rot_cw", "rot_ccw")
DEFAULT_LEVER_M = 0.01
"""Weight of theta in the error: 1 urad counts as much as 10 nm (a point 10 mm from the centre)."""


def nnls(a: np.ndarray, b: np.ndarray, max_iter: int = 100) -> np.ndarray:
    """min ||a x - b|| subject to x >= 0 (Lawson-Hanson active set); a is (m, n), small."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    m, n = a.shape
    x = np.zeros(n)
    passive = np.zeros(n, dtype=bool)
    tol = 10 * np.finfo(float).eps * np.linalg.norm(a, 1) * max(m, n)
    for _ in range(max_iter):
        w = a.T @ (b - a @ x)
        if passive.all() or np.max(np.where(passive, -np.inf, w)) <= tol:
            break
        passive[int(np.argmax(np.where(passive, -np.inf, w)))] = True
        while True:
            z = np.zeros(n)
            z[passive] = np.linalg.lstsq(a[:, passive], b, rcond=None)[0]
            if np.all(z[passive] > tol):
                x = z
                break
            neg = passive & (z <= tol)
            alpha = np.min(x[neg] / (x[neg] - z[neg]))
            x = x + alpha * (z - x)
            passive &= x > tol
            x[~passive] = 0.0
    return x


@dataclass(frozen=True)
class PlanarStepTable:
    """What one cycle of each step kind does to the plate: ``moves[k] = (dx_m, dy_m, dtheta_rad)``."""

    kinds: tuple[str, ...]
    moves: np.ndarray  # (len(kinds), 3)

    def __post_init__(self) -> None:
        m = np.asarray(self.moves, dtype=np.float64)
        if m.shape != (len(self.kinds), 3) or not np.all(np.isfinite(m)):
            raise ValueError(f"planar step table: expected {len(self.kinds)} rows of (dx, dy, dtheta)")
        object.__setattr__(self, "moves", m)

    def matrix(self, lever_m: float = DEFAULT_LEVER_M) -> np.ndarray:
        """(3, kinds) columns in metres: dx, dy, lever x dtheta."""
        return (self.moves * np.array([1.0, 1.0, lever_m])).T


def choose_planar_step(table: PlanarStepTable, error: np.ndarray, lever_m: float = DEFAULT_LEVER_M) -> tuple[str, float, np.ndarray]:
    """The next step toward a pose error ``(ex_m, ey_m, etheta_rad)`` (target minus pose).

    Returns ``(kind, cycles, plan)``: the kind with the most cycles in the non-negative
    least-squares plan, how many cycles of it the plan asks (fractional: below 1 the step is to be
    made smaller, by amplitude), and the whole plan (cycles per kind).
    """
    e = np.asarray(error, dtype=np.float64) * np.array([1.0, 1.0, lever_m])
    plan = nnls(table.matrix(lever_m), e)
    k = int(np.argmax(plan))
    return table.kinds[k], float(plan[k]), plan
