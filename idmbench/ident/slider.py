"""Output-error fit of the friction coefficient mu on IDM recordings (slider measured).

The whole nominal chain is simulated with the project's exact stick-slip plant
(:class:`idmbench.model.plant.Plant`, setup ``idm``): drive (8-bit DA volts) -> amplifier ->
piezo -> slider and counter-mass with Coulomb friction. k, c, d come from the piezo-rig fit
(or the model), M, m, g and the amplifier corner from the model. Per recording the laser zero
is a free offset (solved exactly: the mean residual). mu alone is searched: a log grid, then a
bounded Brent search in the best grid cell; the cost is the summed squared position error.

Initial state: the plant starts at rest with the piezo at 0 V (the recording format's "row 0
is the position at rest"). A recording whose first drive value is not 0 may instead have
rested at that voltage; both are tried at the grid's best mu and the better one is kept
(a rest at V0 is reached by a slow raised-cosine ramp before row 0, too gentle to slip).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

from idmbench.ident.errors import IdentificationError
from idmbench.ident.stats import covariance
from idmbench.model.batch import simulate_batch
from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant

MU_GRID = np.geomspace(0.01, 2.0, 25)
PREFIX_RAMP_S = 0.02
PREFIX_HOLD_S = 0.01


@dataclass
class MuFit:
    """mu and its uncertainty (variances, -^2); residuals per recording (laser zero removed), m.

    ``var_noise_*`` comes from the measurement noise alone (k, c, d held at their values);
    ``var_kcd_*`` is what the uncertainty of k, c, d adds (0 when they are fixed from the model).
    """

    mu: float
    var_noise_white: float
    var_noise_hac: float
    var_kcd_white: float
    var_kcd_hac: float
    resid: list[np.ndarray]
    prefixed: list[bool]
    nfev: int
    notes: list[str] = field(default_factory=list)

    @property
    def stderr(self) -> float:
        return math.sqrt(self.var_noise_hac + self.var_kcd_hac)

    @property
    def stderr_white(self) -> float:
        return math.sqrt(self.var_noise_white + self.var_kcd_white)


def rest_prefix(v0: float, fs_hz: float) -> np.ndarray:
    """Drive (V) that brings the plant from rest at 0 V to rest at ``v0`` before row 0: a
    raised-cosine ramp of PREFIX_RAMP_S (too gentle to slip the slider) and a PREFIX_HOLD_S
    settle. Simulate it first and drop its output."""
    n_ramp = int(round(PREFIX_RAMP_S * fs_hz))
    n_hold = int(round(PREFIX_HOLD_S * fs_hz))
    ramp = v0 * 0.5 * (1.0 - np.cos(np.pi * np.arange(n_ramp) / n_ramp))
    return np.concatenate([ramp, np.full(n_hold, v0)])




class _SliderProblem:
    def __init__(self, xs: list[np.ndarray], vs: list[np.ndarray], fs_hz: float, base: PlantParams):
        self.xs = [np.asarray(x, dtype=np.float64) for x in xs]
        self.vs = [np.asarray(v, dtype=np.float64) for v in vs]
        self.fs = fs_hz
        self.base = base
        self.prefixed = [False] * len(xs)
        self.nfev = 0
        self.segs = []
        a = 0
        for x in xs:
            self.segs.append((a, a + len(x)))
            a += len(x)

    def simulate(self, params: PlantParams, j: int, prefixed: bool | None = None) -> np.ndarray:
        pre = self.prefixed[j] if prefixed is None else prefixed
        v = self.vs[j]
        plant = Plant(params, "idm", fs_hz=self.fs)
        if pre:
            p = rest_prefix(float(v[0]), self.fs)
            plant.run(p)
        return plant.run(v)

    def resid_one(self, params: PlantParams, j: int, prefixed: bool | None = None) -> np.ndarray:
        r = self.xs[j] - self.simulate(params, j, prefixed)
        return r - r.mean()  # the laser zero, solved exactly

    def resid(self, params: PlantParams) -> np.ndarray:
        self.nfev += 1
        return np.concatenate([self.resid_one(params, j) for j in range(len(self.xs))])

    def resid_many(self, params_list: list[PlantParams]) -> list[np.ndarray]:
        """resid(p) for every p, the simulations of each recording in one batch call
        (bitwise what resid gives one by one)."""
        self.nfev += len(params_list)
        per_set: list[list[np.ndarray]] = [[] for _ in params_list]
        for j, (x, v) in enumerate(zip(self.xs, self.vs)):
            pre = rest_prefix(float(v[0]), self.fs) if self.prefixed[j] else v[:0]
            sims = simulate_batch(params_list, np.concatenate([pre, v]), "idm", fs_hz=self.fs)
            for out, sim in zip(per_set, sims):
                r = x - sim[len(pre):]
                out.append(r - r.mean())
        return [np.concatenate(r) for r in per_set]

    def sse(self, mu: float) -> float:
        r = self.resid(self.base.with_(mu=float(mu)))
        # Exactly rounded, so independent of the order the recordings were given in: the
        # bounded search turns ulp-level differences of the cost into ~1e-8 of mu.
        return math.fsum(np.square(r))


def fit_mu(xs: list[np.ndarray], vs: list[np.ndarray], fs_hz: float, base: PlantParams,
           cov_kcd_white: np.ndarray | None = None, cov_kcd_hac: np.ndarray | None = None,
           max_lag: int = 50) -> MuFit:
    """Fit mu (-) on IDM recordings with every other parameter from ``base`` (SI units).

    cov_kcd_* : 3x3 covariance of (k, c, d) when they were identified (propagated into mu's
    stderr), None when they are fixed from the model.
    """
    prob = _SliderProblem(xs, vs, fs_hz, base)
    costs = np.array([math.fsum(np.square(r))
                      for r in prob.resid_many([base.with_(mu=float(mu)) for mu in MU_GRID])])
    i = int(np.argmin(costs))
    if i == 0 or i == len(MU_GRID) - 1:
        raise IdentificationError(
            f"not identifiable: mu: the best fit lies at the search bound mu = {MU_GRID[i]:.3g} "
            f"(searched {MU_GRID[0]:g}..{MU_GRID[-1]:g}); the IDM recordings do not match the model's "
            f"k, c, d, M, m")
    # a start at rest with the piezo at 0 V, or at V0 = drive_v[0]: keep what fits better
    p_best = base.with_(mu=float(MU_GRID[i]))
    changed = False
    for j, v in enumerate(prob.vs):
        if v[0] != 0.0:
            r0 = prob.resid_one(p_best, j, False)
            r1 = prob.resid_one(p_best, j, True)
            if float(np.einsum("i,i->", r1, r1)) < float(np.einsum("i,i->", r0, r0)):
                prob.prefixed[j] = True
                changed = True
    lo, hi = MU_GRID[i - 1], MU_GRID[i + 1]
    if changed:
        lo, hi = MU_GRID[max(0, i - 2)], MU_GRID[min(len(MU_GRID) - 1, i + 2)]
    res = minimize_scalar(prob.sse, bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-7 * MU_GRID[i], "maxiter": 200})
    mu = float(res.x)
    p_fit = base.with_(mu=mu)
    resid = prob.resid(p_fit)

    # Gauss-Newton uncertainty: d(resid)/d(mu) by central differences. The step is large
    # enough (0.1 %) to average over the tiny jumps a grazing micro-slip can make. All the
    # perturbed simulations of a recording go in one batch.
    steps = [("mu", mu, 1e-3)]
    if cov_kcd_hac is not None:
        steps += [(n, getattr(base, n), 1e-4) for n in ("k", "c", "d")]
    sets = [base.with_(**{"mu": mu, name: value + sign * rel * value})
            for name, value, rel in steps for sign in (1.0, -1.0)]
    rs = prob.resid_many(sets)
    # resid = x - model, so d(model)/dp = -d(resid)/dp
    cols = [-(rs[2 * i] - rs[2 * i + 1]) / (2.0 * rel * value)
            for i, (_, value, rel) in enumerate(steps)]

    j_mu = cols[0][:, None]
    white, hac = covariance(j_mu, resid, prob.segs, max_lag)
    var_kw = var_kh = 0.0
    if cov_kcd_hac is not None:
        j_t = np.column_stack(cols[1:])
        # first-order sensitivity of the fitted mu to k, c, d: -(J_mu' J_mu)^-1 J_mu' J_theta
        a = -np.einsum("i,ij->j", j_mu[:, 0], j_t) / float(np.einsum("i,i->", j_mu[:, 0], j_mu[:, 0]))
        var_kw = float(a @ cov_kcd_white @ a)
        var_kh = float(a @ cov_kcd_hac @ a)
    return MuFit(mu=mu, var_noise_white=float(white[0, 0]), var_noise_hac=float(hac[0, 0]),
                 var_kcd_white=var_kw, var_kcd_hac=var_kh,
                 resid=[resid[a:b] for a, b in prob.segs], prefixed=list(prob.prefixed), nfev=prob.nfev)
