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
import os
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from idmbench.ident.prepare import Prepared
from idmbench.ident.slider import rest_prefix
from idmbench.ident.stats import covariance
from idmbench.model.effects import Effect, EffectSet
from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant, SliderForces

# Idle OpenMP threads sleep instead of spinning (libgomp reads this when numba first loads it,
# at the first parallel batch): the fits' batches are short and many, and on a shared machine a
# spinning thread burns a core another process needs (same results; docs/speed.md).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

HAC_LAG = 50
LOG_PARAMS = {"k", "c", "d", "mu", "cutoff_hz", "slew_v_per_s", "b_n_s_per_m", "v_s_m_s", "f_sat_n",
              "sigma0_n_per_m"}
"""Positive parameters fitted in log space (relative steps, never crossing zero)."""
ZERO_LOG_START = 1e-4
"""A log-space effect parameter given as 0 (its neutral value) starts a fit at this fraction of
its scale (viscous b: 0.005 N s/m, a force below 0.1 % of the friction in the fastest slips)."""
NOMINAL_BOUNDS = {"k": (1e5, 1e9), "c": (1.0, 1e4), "d": (1e-9, 1e-5), "mu": (0.01, 2.0)}
FIXED_EFFECT_PARAMS: set[tuple[str, str]] = set()
"""Effect parameters held at their starting value in a fit (none at present)."""
FIT_BOUNDS = {("cable_spring", "x0_m"): (-2e-4, 2e-4), ("cable_saturating", "x0_m"): (-2e-4, 2e-4)}
"""Narrower than what a profile may state: a cable anchored within +-200 um of where the runs
start. Further out, a weak spring with a far anchor is only a constant force (that is ``tilt``)."""


SIM_MEMO = 512
"""Simulations kept per Problem (a few MB): the last fits' evaluations of every recording."""
PLANT_MEMO = 32
"""Plants kept per Problem (one per parameter set of a fit's last points)."""
DRIVE_MEMO = 64
"""Drives through drive effects kept per Problem."""
RIG_MU = 0.3
"""The mu the rig's (clamped) plant is built with: it does not enter the rig's positions."""
PARALLEL = True
"""Batches of simulations use numba's threads (prange over the sets). Set False in processes
forked after the parent ran a parallel region (OpenMP is not fork-safe): the diagnosis's
candidate workers (engine._map_candidates)."""


def drive_key(effects: EffectSet) -> tuple:
    """What of ``effects`` transforms the drive (the effects with a drive operator): hashable."""
    return tuple(e for e in effects.effects if type(e).operator is not Effect.operator)


def _general(effects: EffectSet, smooth_creep: bool = True) -> bool:
    """Does ``effects`` need a plant other than the exact stick-slip engine's (a friction law
    it cannot hold, or, with ``smooth_creep``, creep as a continuous piezo extension)? Such
    models are simulated one by one, never batched."""
    if any(e.GENERAL for e in effects.effects):
        return True
    return smooth_creep and bool(getattr(effects, "needs_general_plant", False))


def _lru_get(memo: OrderedDict, key):
    hit = memo.get(key)
    if hit is not None:
        memo.move_to_end(key)
    return hit


def _lru_put(memo: OrderedDict, key, value, size: int):
    memo[key] = value
    if len(memo) > size:
        memo.popitem(last=False)
    return value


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
        self._plants: OrderedDict[tuple, Plant] = OrderedDict()
        self._sims: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._drives: OrderedDict[tuple, tuple[np.ndarray | None, np.ndarray]] = OrderedDict()
        self.simulations = 0
        """Simulations run (not served from the memo): a counter for benchmarks/profiles."""
        self.smooth_creep = True
        """Creep as a continuous piezo extension (the general plant, exact within a tick); False:
        the creep held per tick on the exact engine, 5-15x cheaper, for screening candidates
        (engine.py refits the selected model with it on)."""

    def choose_starts(self, params: PlantParams, effects: EffectSet | None = None) -> list[str]:
        """For recordings whose drive starts above 0 V: at rest at 0 V (a step at t = 0) or at
        rest at that voltage? Whichever the model (``params`` with ``effects``) fits better, set
        on the problem. The choice belongs to the model: through a slew limit or a slow
        amplifier, the step from 0 V is a ramp the recording shows, so the diagnosis makes it
        again for each fitted model (engine.py)."""
        effects = EffectSet() if effects is None else effects
        for j, p in enumerate(self.preps):
            if p.v[0] == 0:
                continue
            self.prefix[j] = None
            step = float(np.mean(self.residual(j, params, effects) ** 2))
            self.prefix[j] = rest_prefix(float(p.v[0]), self.fs)
            rest = float(np.mean(self.residual(j, params, effects) ** 2))
            if step <= rest:
                self.prefix[j] = None
        return self.describe_starts()

    @property
    def starts(self) -> tuple[bool, ...]:
        """Per recording: simulated from rest at its first voltage (True) or from rest at 0 V."""
        return tuple(p is not None for p in self.prefix)

    def set_starts(self, at_first_voltage: tuple[bool, ...]) -> None:
        """Simulate each recording from rest at its first voltage (True) or at 0 V (False)."""
        self.prefix = [rest_prefix(float(p.v[0]), self.fs) if s else None for p, s in zip(self.preps, at_first_voltage)]

    def describe_starts(self, at_first_voltage: tuple[bool, ...] | None = None) -> list[str]:
        """Each recording's start in words ("rest at 0 V", "rest at 100 V")."""
        flags = self.starts if at_first_voltage is None else at_first_voltage
        return [f"rest at {p.v[0]:g} V" if s else "rest at 0 V" for p, s in zip(self.preps, flags)]

    def _plant(self, setup: str, params: PlantParams, forces: dict) -> Plant:
        """The plant of a setup and parameter set (the last PLANT_MEMO kept: building one costs
        ~0.4 ms, and a fit simulates every recording with each), reset to rest."""
        key = (setup, params, tuple(sorted(forces.items())))
        plant = _lru_get(self._plants, key)
        if plant is None:
            plant = _lru_put(self._plants, key, Plant(params, setup, forces=SliderForces(**forces), fs_hz=self.fs),
                             PLANT_MEMO)
        plant.reset()
        return plant

    def _drive(self, j: int, effects: EffectSet) -> tuple[np.ndarray | None, np.ndarray]:
        """(rest prefix, drive) of recording j through the drive effects, memoised: a fit
        changes k, c, d, mu far more often than a drive effect."""
        key = (j, drive_key(effects), self.prefix[j] is not None)
        hit = _lru_get(self._drives, key)
        if hit is None:
            op = effects.drive_operator()
            pre, v = self.prefix[j], self.preps[j].v
            if op is not None:
                pre = None if pre is None else op(pre)  # the operator's state runs on into v
                v = op(v)
            hit = _lru_put(self._drives, key, (pre, v), DRIVE_MEMO)
        return hit

    def _key(self, j: int, params: PlantParams, effects: EffectSet) -> tuple[tuple, PlantParams, dict]:
        """(memo key, plant parameters, slider forces) of recording j under a model."""
        if _general(effects, self.smooth_creep):  # a plant of its own: keyed by everything
            return (j, params, tuple(effects.effects), self.prefix[j] is not None), params, {}
        pp, forces = effects.plant(params)
        if self.preps[j].setup == "piezo":
            # bitwise the same positions whatever mu and the slider forces (tests/test_diagnose_speed.py)
            pp, forces = pp.with_(mu=RIG_MU), {}
        return (j, pp, tuple(sorted(forces.items())), drive_key(effects), self.prefix[j] is not None), pp, forces

    def simulate(self, j: int, params: PlantParams, effects: EffectSet) -> np.ndarray:
        """Model position of recording j at the start of each tick, m (no noise, no quantisation).

        Memoised on what the simulation depends on (the returned array is read-only): the
        rig's (a clamped slider) does not depend on mu or any slider force, so the rig
        recordings of a fit's mu and slider-effect steps are never simulated again.
        """
        key, pp, forces = self._key(j, params, effects)
        hit = _lru_get(self._sims, key)
        if hit is not None:
            return hit
        if _general(effects, self.smooth_creep):  # a law the exact engine cannot hold, or creep as a continuous extension
            plant = effects.make_plant(params, self.preps[j].setup, fs_hz=self.fs)
            op = effects.drive_operator()  # one operator: its state runs on from the prefix into v
            if self.prefix[j] is not None:
                effects.drive_and_run(plant, op, self.prefix[j])
            x = effects.drive_and_run(plant, op, self.preps[j].v)
        else:
            plant = self._plant(self.preps[j].setup, pp, forces)
            pre, v = self._drive(j, effects)
            if pre is not None:
                plant.run(pre)
            x = plant.run(v)
        x.setflags(write=False)
        self.simulations += 1
        return _lru_put(self._sims, key, x, SIM_MEMO)

    def simulate_many(self, j: int, models: list[tuple[PlantParams, EffectSet]]) -> list[np.ndarray]:
        """:meth:`simulate` of recording j under each (params, effects), bit for bit, the ones
        not memoised in one :func:`~idmbench.model.batch.simulate_plants` call (parallel over
        the cores in the main process, see :data:`PARALLEL`)."""
        if len(models) == 1 or any(_general(e, self.smooth_creep) for _, e in models):
            return [self.simulate(j, p, e) for p, e in models]
        from idmbench.model.batch import simulate_plants

        keys = [self._key(j, p, e) for p, e in models]
        out: list[np.ndarray | None] = [_lru_get(self._sims, k[0]) for k in keys]
        todo: dict[tuple, list[int]] = {}
        for i, (o, k) in enumerate(zip(out, keys)):
            if o is None:
                todo.setdefault(k[0], []).append(i)  # the same model twice: simulated once
        if todo:
            first = [idx[0] for idx in todo.values()]
            drives = {key[3]: None for key in todo}  # one drive per distinct drive chain
            for i in first:
                if drives[keys[i][0][3]] is None:
                    pre, v = self._drive(j, models[i][1])
                    drives[keys[i][0][3]] = v if pre is None else np.concatenate([pre, v])
            n_pre = 0 if self.prefix[j] is None else len(self.prefix[j])
            rows = [drives[keys[i][0][3]] for i in first]
            plants = [self._plant(self.preps[j].setup, keys[i][1], keys[i][2]) for i in first]
            xs = simulate_plants(plants, rows[0] if len(drives) == 1 else np.stack(rows), parallel=PARALLEL)
            for (key, idx), x in zip(todo.items(), xs):
                x = np.ascontiguousarray(x[n_pre:])
                x.setflags(write=False)
                self.simulations += 1
                _lru_put(self._sims, key, x, SIM_MEMO)
                for i in idx:
                    out[i] = x
        return out

    def residual_of(self, j: int, x: np.ndarray) -> np.ndarray:
        """Residual of recording j against simulated positions ``x`` (laser zero removed)."""
        r = self.preps[j].x - x
        return r - r.mean()  # the laser zero of each recording, solved exactly

    def residual(self, j: int, params: PlantParams, effects: EffectSet) -> np.ndarray:
        return self.residual_of(j, self.simulate(j, params, effects))

    def residuals_many(self, j: int, models: list[tuple[PlantParams, EffectSet]]) -> list[np.ndarray]:
        """:meth:`residual` of recording j under each model (:meth:`simulate_many`)."""
        return [self.residual_of(j, x) for x in self.simulate_many(j, models)]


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
    starts: tuple[bool, ...] = ()
    """The Problem's starts the fit was made with (Problem.starts; set by the diagnosis)."""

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
            # a neutral 0 (viscous b) starts where it still is neutral, not at the scale: from
            # there the fit began far worse than the start it was chosen for (hysteresis case:
            # 418x the cost, 94 evaluations, and still above the nominal model; docs/speed.md)
            ref = value if value > 0 else ZERO_LOG_START * scale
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


def _frees(params: PlantParams, effects: tuple[Effect, ...], nominal_free: list[str], effects_free: bool) -> list[Free]:
    """The search coordinates of a fit: ``nominal_free``, then every effect's parameters (if free)."""
    frees = nominal_frees(params, nominal_free)
    for e in effects if effects_free else ():
        frees += effect_frees(e)
    return frees


def _least_squares(fun, columns, frees: list[Free], max_nfev: int | None, ftol: float):
    """SciPy's bounded trust-region search over ``frees`` from their starts (``columns``: the
    finite-difference Jacobian's points evaluated in one batch)."""
    u0 = np.array([f.u(f.ref) for f in frees])
    lb = np.array([f.u_bounds()[0] for f in frees])
    ub = np.array([f.u_bounds()[1] for f in frees])
    u0 = np.clip(u0, lb + 1e-9, ub - 1e-9)
    # residuals in nm keep the cost well scaled; steps of 1e-3 in u: 0.1 % in a log parameter,
    # a thousandth of the typical magnitude in a linear one (the stick-slip output is only
    # piecewise smooth: much smaller finite-difference steps see its kinks)
    return least_squares(fun, u0, bounds=(lb, ub), method="trf", diff_step=1e-3, x_scale=1.0,
                         max_nfev=max_nfev or 25 * len(frees), xtol=1e-8, ftol=ftol, workers=columns)


def fit(problem: Problem, params: PlantParams, effects: tuple[Effect, ...], nominal_free: list[str],
        recs: list[int] | None = None, weights: list[float] | None = None, max_nfev: int | None = None,
        effects_free: bool = True, stderr: bool = True, project_d: bool = False, ftol: float = 1e-8) -> Fit:
    """Least-squares fit of ``nominal_free`` and every parameter of ``effects`` on recordings ``recs``.

    ``effects`` hold the starting values. ``stderr=False``: no standard errors (a global stage's
    fits, only ever compared by cost: the HAC covariance is ~20 ms a fit). ``weights`` (one per recording of the problem) scale
    each recording's residual in the cost, so that a recording the model misses by microns does
    not drown the ones it misses by nanometres. Recordings not in ``recs`` are not simulated
    and are left out of the returned Fit (the caller combines).

    ``project_d``: when ``recs`` are all piezo-rig recordings on the exact engine, whose
    positions are linear in d (:func:`rig_linear_in_d`), d is not a coordinate of the search but
    solved in closed form at every evaluation (variable projection: the least-squares gain of
    the simulation at the start's d, within d's bounds); one Jacobian column less, and a change
    of the effect's gain is followed at once instead of by trust-region steps. No standard
    errors (a global stage's fit). ``ftol``: SciPy's relative cost change at which the fit
    stops (tight by default: the stick-slip cost is only piecewise smooth, and a fit stopped
    early there can end on a kink far from its minimum, docs/speed.md).
    """
    recs = list(range(len(problem.preps))) if recs is None else recs
    w = np.ones(len(problem.preps)) if weights is None else np.asarray(weights, dtype=np.float64)
    if project_d and "d" in nominal_free and rig_linear_in_d(problem, recs, EffectSet(effects)):
        return _fit_projected(problem, params, effects, [n for n in nominal_free if n != "d"], recs, w, max_nfev,
                              effects_free, ftol)
    frees = _frees(params, effects, nominal_free, effects_free)
    nfev = [0]

    def fun(u):
        nfev[0] += 1
        p, es = _apply(frees, u, params, effects)
        return np.concatenate([w[j] * problem.residual(j, p, es) for j in recs])

    def columns(_fun, us):
        # the finite-difference Jacobian's points (scipy's own steps), every recording's
        # simulations of them in one batch: the same bits as fun's, one compiled call
        models = [_apply(frees, u, params, effects) for u in us]
        nfev[0] += len(models)
        per_rec = [problem.residuals_many(j, models) for j in recs]
        return [np.concatenate([w[j] * r[i] for j, r in zip(recs, per_rec)]) for i in range(len(models))]

    if not frees:
        p, es = params, EffectSet(effects)
        return Fit(p, es, [], [problem.residual(j, p, es) for j in recs])
    res = _least_squares(fun, columns, frees, max_nfev, ftol)
    p, es = _apply(frees, res.x, params, effects)
    resid = [problem.residual(j, p, es) for j in recs]
    if not stderr:
        return Fit(p, es, [f.name for f in frees], resid, {}, nfev[0] + 1, bool(res.success))
    # stderr of the unweighted model: d(resid)/d(value) = jac_w / w_row / (d value / d u)
    wrow = np.concatenate([np.full(len(r), w[j]) for j, r in zip(recs, resid)])
    jac = res.jac / wrow[:, None] / np.array([f.dvalue_du(float(ui)) for f, ui in zip(frees, res.x)])[None, :]
    segs, a = [], 0
    for r in resid:
        segs.append((a, a + len(r)))
        a += len(r)
    errors = {}
    try:
        _, hac = covariance(jac, np.concatenate(resid), segs, HAC_LAG)
        errors = {f.name: float(math.sqrt(max(hac[i, i], 0.0))) for i, f in enumerate(frees)}
    except (np.linalg.LinAlgError, ValueError):
        pass
    return Fit(p, es, [f.name for f in frees], resid, errors, nfev[0] + 1, bool(res.success))


def rig_linear_in_d(problem: Problem, recs: list[int], effects: EffectSet) -> bool:
    """Are recordings ``recs``' simulated positions linear in d under ``effects``? So on the
    clamped piezo rig with the exact engine: the slider is held (x1 = v1 = 0), the drive
    effects act on the voltage before the piezo, and d enters the plant only as the gain of
    the amplifier's states in the piezo force (Plant._build), so the counter-mass's positions
    are d times those at d = 1 (to rounding, ~1e-15; tests/test_diagnose_speed.py)."""
    return bool(recs) and all(problem.preps[j].setup == "piezo" for j in recs) and not _general(
        effects, problem.smooth_creep)


def project_gain(meas: list[np.ndarray], sims: list[np.ndarray], w, lo: float = 0.0, hi: float = math.inf) -> float:
    """The factor a (within [lo, hi]) minimising sum_j w_j^2 |meas_j - a sims_j|^2, each
    recording's mean removed from both (its laser zero, solved exactly as in
    :meth:`Problem.residual_of`); 1.0 when the simulations are flat. Positions in m."""
    num = den = 0.0
    for m, x, wj in zip(meas, sims, w):
        xc = x - x.mean()
        num += wj * wj * float(np.dot(m - m.mean(), xc))
        den += wj * wj * float(np.dot(xc, xc))
    return min(max(num / den, lo), hi) if den > 0 else 1.0


def _fit_projected(problem: Problem, params: PlantParams, effects: tuple[Effect, ...], nominal_free: list[str],
                   recs: list[int], w: np.ndarray, max_nfev: int | None, effects_free: bool, ftol: float) -> Fit:
    """:func:`fit` with d solved in closed form (``project_d``). Every evaluation simulates at
    the start's d (so the memo serves repeats) and scales the positions by the projected gain."""
    d_ref = params.d
    lo, hi = NOMINAL_BOUNDS["d"][0] / d_ref, NOMINAL_BOUNDS["d"][1] / d_ref
    frees = _frees(params, effects, nominal_free, effects_free)
    meas = [problem.preps[j].x for j in recs]
    mc = [m - m.mean() for m in meas]
    ww = [float(w[j]) for j in recs]
    nfev = [0]

    def vector(xs: list[np.ndarray]) -> np.ndarray:
        a = project_gain(meas, xs, ww, lo, hi)
        return np.concatenate([wj * (m - a * (x - x.mean())) for wj, m, x in zip(ww, mc, xs)])

    def fun(u):
        nfev[0] += 1
        p, es = _apply(frees, u, params, effects)
        return vector([problem.simulate(j, p, es) for j in recs])

    def columns(_fun, us):
        # as fit's: the Jacobian's points, every recording's simulations of them in one batch
        models = [_apply(frees, u, params, effects) for u in us]
        nfev[0] += len(models)
        per_rec = [problem.simulate_many(j, models) for j in recs]
        return [vector([xs[i] for xs in per_rec]) for i in range(len(models))]

    u_end, success = np.zeros(0), True
    if frees:
        res = _least_squares(fun, columns, frees, max_nfev, ftol)
        u_end, success = res.x, bool(res.success)
    p, es = _apply(frees, u_end, params, effects)
    a = project_gain(meas, [problem.simulate(j, p, es) for j in recs], ww, lo, hi)
    p = p.with_(d=a * d_ref)
    resid = [problem.residual(j, p, es) for j in recs]  # simulated at the solved d
    return Fit(p, es, ["d"] + [f.name for f in frees], resid, {}, nfev[0] + 1, success)
