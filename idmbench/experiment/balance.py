"""Voltage balancing of the planar stage: channel amplitudes that give pure motion in a direction.

Thesis conclusion 2: forward and backward steps differ, so a pure direction needs adjusted
voltages. Each channel drives a sawtooth whose *signed* amplitude a_i says both its sense
(a > 0: forward, duty ``duty``; a < 0: backward, duty 1 - duty) and its size |a_i| (V). The
channel with the largest push in the ideal (linear, frictionless) decomposition of the requested
motion is held at ``max_amp_v``; the other two signed amplitudes are solved, on the model or on
the bench, so that the measured per-cycle motion has no component across the direction and no
rotation. The search is SciPy's bounded ``least_squares`` over the measured per-cycle motion.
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
            freq_hz: float = 300.0, duty: float = 0.95, cycles: int = 16, plate_radius_m: float | None = None) -> BalanceResult:
    """Find the signed channel amplitudes that move the plate along ``direction_deg`` without rotation.

    ``evaluate`` runs a drive (on the model or on the bench) and returns its per-cycle motion.
    The residuals are the motion across the direction (m) and the rotation times the plate radius
    (m), so both count alike.
    """
    from scipy.optimize import least_squares  # only the balancing needs SciPy's optimiser

    pushes = ideal_pushes(params, direction_deg)
    lead = int(np.argmax(np.abs(pushes)))
    start = pushes / abs(pushes[lead]) * max_amp_v
    start[np.abs(start) < MIN_AMP_V] = 0.0
    free = [i for i in range(3) if i != lead]
    radius = params.R if plate_radius_m is None else plate_radius_m
    a = math.radians(direction_deg)
    calls = {"n": 0}

    def measure(amps: np.ndarray) -> np.ndarray:
        calls["n"] += 1
        return np.asarray(evaluate(signed_spec(amps, freq_hz=freq_hz, duty=duty, cycles=cycles)), dtype=float)

    def full(x: np.ndarray) -> np.ndarray:
        amps = start.copy()
        amps[free] = x
        return amps

    def residual(x: np.ndarray) -> np.ndarray:
        m = measure(full(x))
        return np.array([-m[0] * math.sin(a) + m[1] * math.cos(a), m[2] * radius])

    def jacobian(x: np.ndarray) -> np.ndarray:
        # the DA quantises amplitudes to 0.39 V: central differences over steps well above it
        cols = []
        for j in range(len(x)):
            hi, lo = x.copy(), x.copy()
            hi[j] = min(max_amp_v, x[j] + JAC_STEP_V)
            lo[j] = max(-max_amp_v, x[j] - JAC_STEP_V)
            cols.append((residual(hi) - residual(lo)) / (hi[j] - lo[j]))
        return np.column_stack(cols)

    start_motion = measure(start)
    sol = least_squares(residual, start[free], jac=jacobian, bounds=(-max_amp_v, max_amp_v), x_scale=10.0,
                        xtol=1e-3, ftol=1e-4, max_nfev=12)
    best = full(sol.x)
    best[np.abs(best) < MIN_AMP_V] = 0.0
    motion = measure(best)
    return BalanceResult(direction_deg=float(direction_deg) % 360.0, amps_v=tuple(float(v) for v in best),
                         per_cycle=tuple(float(v) for v in motion), start_per_cycle=tuple(float(v) for v in start_motion),
                         start_amps_v=tuple(float(v) for v in start), evaluations=calls["n"])
