"""Output-error fits of the nominal model with or without effects, on many recordings at once.

Every recording is simulated from rest through the whole chain (8-bit DA voltages, drive
effects, amplifier, piezo, stick-slip plant) and compared with its measured position; the
laser zero of each recording is solved exactly (mean residual removed). Free parameters are
fitted by ``scipy.optimize.least_squares`` (trust-region reflective, bounds), positive ones in
log space, with standard errors from the Jacobian and a Bartlett (HAC) covariance that allows
for the residuals' correlation in time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from idmbench.ident.prepare import Prepared
from idmbench.ident.slider import rest_prefix
from idmbench.ident.stats import covariance
from idmbench.model.effects import EffectSet, Effect
from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant, SliderForces

HAC_LAG = 50
LOG_PARAMS = {"k", "c", "d", "mu", "cutoff_hz", "slew_v_per_s", "b_n_s_per_m", "v_s_m_s", "f_sat_n",
              "sigma0_n_per_m"}
"""Positive parameters fitted in log space (relative steps, never crossing zero)."""
NOMINAL_BOUNDS = {"k": (1e5, 1e9), "c": (1.0, 1e4), "d": (1e-9, 1e-5), "mu": (0.01, 2.0)}
FIXED_EFFECT_PARAMS: set[tuple[str, str]] = set()
"""Effect parameters held at their starting value in a fit (none at present)."""
FIT_BOUNDS = {("cable_spring", "x0_m"): (-2e-4, 2e-4), ("cable_saturating", "x0_m"): (-2e-4, 2e-4)}
"""Narrower than what a profile may state: a cable anchored within +-200 um of where the runs
start. Further out, a weak spring with a far anchor is only a constant force (that is ``tilt``)."""


@dataclass(frozen=True)
class Free:
    """One free parameter: ``name`` is ``k`` or ``effect.param``; ``ref`` its value at u = 0."""

    name: str
    ref: float
    scale: float
    lo: float
    hi: float
    log: bool

    def value(self, u: float) -> float:
        return self.ref * math.exp(u) if self.log else self.ref + self.scale * u

    def u(self, value: float) -> float:
        return math.log(value / self.ref) if self.log else (value - self.ref) / self.scale

    def dvalue_du(self, u: float) -> float:
        return self.value(u) if self.log else self.scale

    def u_bounds(self) -> tuple[float, float]:
        if self.log:
            return math.log(self.lo / self.ref), math.log(self.hi / self.ref)
        return (self.lo - self.ref) / self.scale, (self.hi - self.ref) / self.scale


class Problem:
    """The recordings to fit, prepared once (rest-at-v0 prefixes, segment bounds)."""

    def __init__(self, preps: list[Prepared]):
        self.preps = preps
        self.fs = preps[0].fs_hz
        self.prefix: list[np.ndarray | None] = [None] * len(preps)
        self._plants: dict[str, tuple[tuple, Plant]] = {}

    def choose_starts(self, params: PlantParams) -> list[str]:
        """For recordings whose drive starts above 0 V: at rest at 0 V (a step at t = 0) or at
        rest at that voltage? Whichever the model fits better; decided once, before any fit."""
        out = []
        for j, p in enumerate(self.preps):
            if p.v[0] == 0:
                out.append("rest at 0 V")
                continue
            self.prefix[j] = None
            step = float(np.mean(self.residual(j, params, EffectSet()) ** 2))
            self.prefix[j] = rest_prefix(float(p.v[0]), self.fs)
            rest = float(np.mean(self.residual(j, params, EffectSet()) ** 2))
            if step <= rest:
                self.prefix[j] = None
            out.append("rest at 0 V" if self.prefix[j] is None else f"rest at {p.v[0]:g} V")
        return out

    def _plant(self, setup: str, params: PlantParams, forces: dict) -> Plant:
        # one plant per setup and parameter set, reset per recording: building one costs ~1 ms
        key = (params, tuple(sorted(forces.items())))
        cached = self._plants.get(setup)
        if cached is None or cached[0] != key:
            cached = (key, Plant(params, setup, forces=SliderForces(**forces), fs_hz=self.fs))
            self._plants[setup] = cached
        plant = cached[1]
        plant.reset()
        return plant

    def simulate(self, j: int, params: PlantParams, effects: EffectSet) -> np.ndarray:
        """Model position of recording j at the start of each tick, m (no noise, no quantisation)."""
        p = self.preps[j]
        if effects.needs_general_plant:  # a law the exact engine cannot hold (general_plant.py)
            plant = effects.make_plant(params, p.setup, fs_hz=self.fs)
        else:
            pp, forces = effects.plant(params)
            plant = self._plant(p.setup, pp, forces)
        op = effects.drive_operator()
        pre = self.prefix[j]
        if pre is not None:
            effects.drive_and_run(plant, op, pre)
        return effects.drive_and_run(plant, op, p.v)  # creep as a continuous extension (general plant)

    def residual(self, j: int, params: PlantParams, effects: EffectSet) -> np.ndarray:
        r = self.preps[j].x - self.simulate(j, params, effects)
        return r - r.mean()  # the laser zero of each recording, solved exactly


@dataclass
class Fit:
    """A fitted model: parameters, effects, residual per recording (m), standard errors."""

    params: PlantParams
    effects: EffectSet
    free: list[str]
    resid: list[np.ndarray]
    stderr: dict[str, float] = field(default_factory=dict)
    nfev: int = 0
    converged: bool = True

    @property
    def sse(self) -> float:
        return float(sum(np.einsum("i,i->", r, r) for r in self.resid))

    @property
    def n(self) -> int:
        return int(sum(len(r) for r in self.resid))

    @property
    def rms(self) -> float:
        return math.sqrt(self.sse / max(1, self.n))

    def rms_of(self, j: int) -> float:
        r = self.resid[j]
        return float(np.sqrt(np.mean(r * r)))

    @property
    def effect_params(self) -> dict[str, dict[str, float]]:
        return self.effects.as_dict()


def nominal_frees(params: PlantParams, names: list[str]) -> list[Free]:
    return [Free(n, getattr(params, n), 1.0, *NOMINAL_BOUNDS[n], True) for n in names]


def effect_frees(effect: Effect) -> list[Free]:
    out = []
    for name, value in effect.params.items():
        if (effect.name, name) in FIXED_EFFECT_PARAMS:
            continue
        lo, hi = FIT_BOUNDS.get((effect.name, name), effect.BOUNDS[name])
        scale = effect.SCALE[name]
        log = name in LOG_PARAMS
        if log:
            lo = max(lo, 1e-12)
            ref = value if value > 0 else scale
        else:
            ref = value
        out.append(Free(f"{effect.name}.{name}", ref, scale, lo, hi, log))
    return out


def _apply(frees: list[Free], u: np.ndarray, params: PlantParams, effects: tuple[Effect, ...]):
    nominal: dict[str, float] = {}
    per_effect: dict[str, dict[str, float]] = {}
    for f, ui in zip(frees, u):
        val = f.value(float(ui))
        if "." in f.name:
            eff, par = f.name.split(".", 1)
            per_effect.setdefault(eff, {})[par] = val
        else:
            nominal[f.name] = val
    new_effects = tuple(e.with_params(**per_effect.get(e.name, {})) for e in effects)
    return params.with_(**nominal), EffectSet(new_effects)


def fit(problem: Problem, params: PlantParams, effects: tuple[Effect, ...], nominal_free: list[str],
        recs: list[int] | None = None, weights: list[float] | None = None, max_nfev: int | None = None,
        effects_free: bool = True) -> Fit:
    """Least-squares fit of ``nominal_free`` and every parameter of ``effects`` on recordings ``recs``.

    ``effects`` hold the starting values. ``weights`` (one per recording of the problem) scale
    each recording's residual in the cost, so that a recording the model misses by microns does
    not drown the ones it misses by nanometres. Recordings not in ``recs`` are not simulated
    and are left out of the returned Fit (the caller combines).
    """
    recs = list(range(len(problem.preps))) if recs is None else recs
    w = np.ones(len(problem.preps)) if weights is None else np.asarray(weights, dtype=np.float64)
    frees = nominal_frees(params, nominal_free)
    for e in effects if effects_free else ():
        frees += effect_frees(e)
    u0 = np.array([f.u(f.ref) for f in frees])
    lb = np.array([f.u_bounds()[0] for f in frees])
    ub = np.array([f.u_bounds()[1] for f in frees])
    u0 = np.clip(u0, lb + 1e-9, ub - 1e-9)
    nfev = [0]

    def fun(u):
        nfev[0] += 1
        p, es = _apply(frees, u, params, effects)
        return np.concatenate([w[j] * problem.residual(j, p, es) for j in recs])

    if not frees:
        p, es = params, EffectSet(effects)
        return Fit(p, es, [], [problem.residual(j, p, es) for j in recs])
    # residuals in nm keep the cost well scaled; steps of 1e-3 in u: 0.1 % in a log parameter,
    # a thousandth of the typical magnitude in a linear one (the stick-slip output is only
    # piecewise smooth: much smaller finite-difference steps see its kinks)
    res = least_squares(fun, u0, bounds=(lb, ub), method="trf", diff_step=1e-3,
                        x_scale=1.0, max_nfev=max_nfev or 25 * len(frees), xtol=1e-8, ftol=1e-8)
    p, es = _apply(frees, res.x, params, effects)
    resid = [problem.residual(j, p, es) for j in recs]
    # stderr of the unweighted model: d(resid)/d(value) = jac_w / w_row / (d value / d u)
    wrow = np.concatenate([np.full(len(r), w[j]) for j, r in zip(recs, resid)])
    jac = res.jac / wrow[:, None] / np.array([f.dvalue_du(float(ui)) for f, ui in zip(frees, res.x)])[None, :]
    segs, a = [], 0
    for r in resid:
        segs.append((a, a + len(r)))
        a += len(r)
    stderr = {}
    try:
        _, hac = covariance(jac, np.concatenate(resid), segs, HAC_LAG)
        stderr = {f.name: float(math.sqrt(max(hac[i, i], 0.0))) for i, f in enumerate(frees)}
    except (np.linalg.LinAlgError, ValueError):
        pass
    return Fit(p, es, [f.name for f in frees], resid, stderr, nfev[0] + 1, bool(res.success))
