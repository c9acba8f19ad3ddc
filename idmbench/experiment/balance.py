"""Voltage balancing of the planar stage: channel amplitudes that give pure motion in a direction.

Thesis conclusion 2: forward and backward steps differ, so a pure direction needs adjusted
voltages. Each channel drives a sawtooth whose *signed* amplitude a_i says both its sense
(a > 0: forward, duty ``duty``; a < 0: backward, duty 1 - duty) and its size |a_i| (V). The
search starts from the ideal (linear, frictionless) decomposition of the requested motion and
solves the three signed amplitudes, on the model or on the bench, so that the measured per-cycle
motion has no component across the direction and no rotation, the largest kept at
``max_amp_v`` (after every step the three are scaled together to it: fastest motion). The search is a damped Gauss-Newton iteration with a backtracking line search: the
measured motion is a rough function of the amplitudes (the DA quantises them to 0.39 V and
friction has a dead zone below the breakaway voltage), on which a trust-region solver's step
control (SciPy's ``least_squares``) stalls at its first rejected step; central differences over
2 V and halving steps until the residual drops do not. The answer is the best point measured
(the iterates and the Jacobian's difference points) with the largest amplitude at the limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from idmbench.model.planar_drive import ChannelSpec, PlanarDriveSpec
from idmbench.model.planar_params import PlanarParams

MIN_AMP_V = 0.5
"""Below this a channel is switched off (the DA resolution is 0.39 V)."""

JAC_STEP_V = 2.0
"""Central-difference step of the Jacobian, V: well above the DA's 0.39 V quantisation."""

MAX_STEP_V = 25.0
"""Largest change of the amplitudes in one iteration, V."""

Evaluate = Callable[[PlanarDriveSpec], np.ndarray]
"""A run of a drive -> measured per-cycle motion (dx_m, dy_m, dtheta_rad), first cycle excluded."""


def ideal_pushes(params: PlanarParams, direction_deg: float) -> np.ndarray:
    """Per-actuator pushes s_i with sum s_i t_i = (cos a, sin a) and sum R_i s_i = 0 (no moment).

    The linear, frictionless decomposition: it gives each channel's sense and rough share.
    """
    a = math.radians(direction_deg)
    tangents = np.array(params.tangents(0.0)).T  # 2 x 3
    matrix = np.vstack([tangents, np.asarray(params.r, dtype=float)])
    return np.linalg.solve(matrix, np.array([math.cos(a), math.sin(a), 0.0]))


def signed_spec(amps: np.ndarray, *, freq_hz: float, duty: float, cycles: int, hold_s: float = 0.0) -> PlanarDriveSpec:
    """The drive of signed amplitudes (V): + forward sawtooth, - backward, |a| < MIN_AMP_V off."""
    chans = []
    for a in amps:
        if abs(a) < MIN_AMP_V:
            chans.append(ChannelSpec("off", 0.0, freq_hz, duty))
        else:
            chans.append(ChannelSpec("sawtooth", float(round(abs(a), 3)), freq_hz, duty if a > 0 else 1.0 - duty))
    return PlanarDriveSpec(tuple(chans), int(cycles), hold_s, True)  # type: ignore[arg-type]


@dataclass(frozen=True)
class BalanceResult:
    """The balanced drive and what it does (SI units; angles in degrees where named so)."""

    direction_deg: float
    amps_v: tuple[float, float, float]
    """Signed amplitudes: + forward, - backward, 0 off."""
    per_cycle: tuple[float, float, float]
    """Measured per-cycle dx_m, dy_m, dtheta_rad of the balanced drive."""
    start_per_cycle: tuple[float, float, float]
    """The same for the unbalanced start (the ideal decomposition)."""
    start_amps_v: tuple[float, float, float]
    evaluations: int

    @staticmethod
    def _errors(m: tuple[float, float, float], direction_deg: float) -> dict:
        a = math.radians(direction_deg)
        along = m[0] * math.cos(a) + m[1] * math.sin(a)
        across = -m[0] * math.sin(a) + m[1] * math.cos(a)
        heading = math.degrees(math.atan2(m[1], m[0])) % 360.0 if math.hypot(m[0], m[1]) else None
        return {"dx_m": m[0], "dy_m": m[1], "dtheta_rad": m[2], "dtheta_deg": math.degrees(m[2]), "along_m": along,
                "across_m": across, "heading_deg": heading}

    def as_dict(self) -> dict:
        return {"direction_deg": self.direction_deg, "amps_v": list(self.amps_v),
                "senses": ["forward" if a > 0 else "backward" if a < 0 else "off" for a in self.amps_v],
                "per_cycle": self._errors(self.per_cycle, self.direction_deg),
                "start_amps_v": list(self.start_amps_v),
                "start_per_cycle": self._errors(self.start_per_cycle, self.direction_deg),
                "evaluations": self.evaluations}


def balance(evaluate: Evaluate, params: PlanarParams, direction_deg: float, *, max_amp_v: float = 100.0,
            freq_hz: float = 300.0, duty: float = 0.95, cycles: int = 16, plate_radius_m: float | None = None,
            tol_nm: float = 0.5, max_iterations: int = 8) -> BalanceResult:
    """Find the signed channel amplitudes that move the plate along ``direction_deg`` without rotation.

    ``evaluate`` runs a drive (on the model or on the bench) and returns its per-cycle motion.
    The residuals are the motion across the direction and the rotation times the plate radius,
    both per cycle in nm, so both count alike; the iteration stops below ``tol_nm``.
    """
    pushes = ideal_pushes(params, direction_deg)
    start = pushes / np.max(np.abs(pushes)) * max_amp_v
    start[np.abs(start) < MIN_AMP_V] = 0.0
    radius = params.R if plate_radius_m is None else plate_radius_m
    a = math.radians(direction_deg)
    calls = {"n": 0}
    seen: list[tuple[np.ndarray, np.ndarray]] = []

    def measure(amps: np.ndarray) -> np.ndarray:
        calls["n"] += 1
        m = np.asarray(evaluate(signed_spec(amps, freq_hz=freq_hz, duty=duty, cycles=cycles)), dtype=float)
        seen.append((amps.copy(), m))
        return m

    def residual(m: np.ndarray) -> np.ndarray:
        # across-direction motion and rotation x radius per cycle, in nm
        return 1e9 * np.array([-m[0] * math.sin(a) + m[1] * math.cos(a), m[2] * radius])

    def jacobian(x: np.ndarray) -> np.ndarray:
        # the DA quantises amplitudes to 0.39 V: central differences over steps well above it
        cols = []
        for j in range(len(x)):
            hi, lo = x.copy(), x.copy()
            hi[j] = min(max_amp_v, x[j] + JAC_STEP_V)
            lo[j] = max(-max_amp_v, x[j] - JAC_STEP_V)
            cols.append((residual(measure(hi)) - residual(measure(lo))) / (hi[j] - lo[j]))
        return np.column_stack(cols)

    x = start.astype(float)
    start_motion = motion = measure(x)
    r = residual(motion)
    for _ in range(max_iterations):
        if np.max(np.abs(r)) < tol_nm:
            break
        # minimum-norm Gauss-Newton step in all three amplitudes, then all scaled so the largest
        # stays at max_amp_v: a channel at its limit is balanced by easing the others
        step = np.linalg.lstsq(jacobian(x), -r, rcond=None)[0]
        norm = float(np.linalg.norm(step))
        if norm > MAX_STEP_V:
            step *= MAX_STEP_V / norm
        for _ in range(5):  # backtrack until the residual drops
            trial = x + step
            trial *= max_amp_v / np.max(np.abs(trial))
            m_trial = measure(trial)
            if np.linalg.norm(residual(m_trial)) < np.linalg.norm(r):
                x, motion, r = trial, m_trial, residual(m_trial)
                break
            step /= 2
        else:
            break  # no descent along the Gauss-Newton direction: as good as the roughness allows
    # The motion is rough in the amplitudes: a difference point of the Jacobian can beat the
    # iterate. The answer is the best point measured whose largest amplitude is at the limit.
    for amps, m in seen:
        if (abs(np.max(np.abs(amps)) - max_amp_v) <= 1e-9 * max_amp_v
                and np.linalg.norm(residual(m)) < np.linalg.norm(r)):
            x, motion, r = amps, m, residual(m)
    best = x.copy()
    best[np.abs(best) < MIN_AMP_V] = 0.0
    if not np.array_equal(best, x):
        motion = measure(best)
    return BalanceResult(direction_deg=float(direction_deg) % 360.0, amps_v=tuple(float(v) for v in best),
                         per_cycle=tuple(float(v) for v in motion), start_per_cycle=tuple(float(v) for v in start_motion),
                         start_amps_v=tuple(float(v) for v in start), evaluations=calls["n"])
