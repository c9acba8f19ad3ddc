"""Global stages of the diagnosis fits: where each local (least-squares) fit starts.

The output-error cost of a stick-slip model is rugged (every stick/slip decision is a kink)
and its parameters trade against each other (a constant force against mu, a cable's anchor
against its stiffness), so a local fit from one start can end far from the optimum. Every fit
of the diagnosis therefore starts from the best of several places:

* the **nominal refit**: k, c, d on the piezo rig alone (linear, quick, and blind to every
  force on the slider), then a profile of the cost over mu on the IDM runs (a scan over a
  wide logarithmic grid, refined in the best bracket), then all four jointly;
* each **slider effect** (tilt, friction forms, cable): k, c, d from the rig (which the
  effect cannot bias), a grid over the effect's parameters, each value scored with mu
  profiled for it; the neutral effect at the nominal refit is among the starts (engine.py),
  so the local fit never starts worse than the model it extends;
* each **drive effect** (amplifier, piezo): k, c, d and the effect fitted on the rig from
  every grid start, then mu profiled on the IDM runs for the winner (engine.py).

Costs are the weighted sums of squares the fits minimise (fitting.fit).
"""

from __future__ import annotations

import math
from itertools import product

import numpy as np
from scipy.optimize import minimize_scalar

from idmbench.diagnose.fitting import NOMINAL_BOUNDS, Problem, fit, project_gain, rig_linear_in_d
from idmbench.model.effects import LIBRARY, Effect, EffectSet
from idmbench.model.params import PlantParams

MU_SCAN = np.geomspace(0.05, 1.5, 25)
"""Profile grid of mu: the whole plausible range of a dry steel/ceramic contact."""
PROFILE_NFEV = 8
"""Evaluations of the local fit of mu alone that scores one grid value of a slider effect."""
KEEP_STARTS = 1
"""Local fits per candidate (from the best starts): the grids are fine enough that one does."""
RIG_FITS = 8
"""A drive effect's grid is scored on the rig at the rig's k, c, d; at most the best this many
are then fitted with k, c, d on the rig, best first ..."""
RIG_AGREE = 1e-3
"""... until a fit ends at the best cost so far (to this relative difference) from another
start: the rig's landscape is smooth there, and the remaining starts would end at the same
minimum (measured on the project's cases: of 8 starts, all but the one or two stuck in a
shallower minimum did; docs/speed.md)."""
RIG_FTOL = 1e-4
"""Relative cost change at which a drive effect's rig fit stops. The clamped rig makes no
stick/slip decision (its positions are smooth in k, c and the drive effect's parameters, linear
in d), unlike the stick-slip cost, whose fits keep SciPy's tight default (docs/speed.md: a
loose tolerance there trapped a friction fit at its grid start). These fits only rank starts
and are refitted on every recording; the agreement test (RIG_AGREE) is ten times coarser."""

# Starting grids of each candidate: parameter -> values, crossed (a tuple of parameters -> tuples
# of their values, gridded together). A cable's anchor anywhere
# within +-50 um of where the runs start; sizes over two decades.
GRID: dict[str, dict[str, tuple[float, ...]]] = {
    "tilt": {"angle_deg": (-1.0, -0.4, -0.15, 0.0, 0.15, 0.4, 1.0)},
    "asymmetric_friction": {"asymmetry": (-0.06, -0.025, -0.01, 0.0, 0.01, 0.025, 0.06)},
    "stribeck": {"static_excess": (0.05, 0.15, 0.3, 0.5, 0.8)},
    "viscous_friction": {"b_n_s_per_m": (5.0, 20.0, 60.0, 200.0)},
    "cable_spring": {"k_n_per_m": (300.0, 1000.0, 3000.0, 10000.0), "x0_m": (-40e-6, -15e-6, 0.0, 15e-6, 40e-6)},
    "amp_bandwidth": {"cutoff_hz": (800.0, 1200.0, 1800.0, 2600.0, 3800.0, 5500.0, 8000.0)},
    "amp_slew_rate": {"slew_v_per_s": (5e4, 1e5, 2e5, 4e5, 8e5, 1.6e6, 3.2e6)},
    "hysteresis": {"width": (0.02, 0.06, 0.12, 0.2)},
    "creep": {"rate": (0.003, 0.01, 0.02, 0.04)},
    "creep_exponential": {"a1": (0.005, 0.02, 0.05), "tau1_s": (0.003, 0.03, 0.3), "a2": (0.0, 0.02),
                          "tau2_s": (0.5, 3.0)},
    "creep_asymmetric": {"a_rise": (0.005, 0.02, 0.06), "tau_rise_s": (0.005, 0.05, 0.5),
                         "a_fall": (0.005, 0.02, 0.06), "tau_fall_s": (0.005, 0.05, 0.5)},
    "creep_log": {"rate": (0.003, 0.01, 0.02, 0.04), "t0_s": (1e-4, 1e-3, 1e-2, 0.1)},  # seeded instead when it can be
    "hysteresis_bouc_wen": {"alpha": (0.1, 0.25, 0.5), "beta": (0.002, 0.008, 0.03), "gamma": (-0.004, 0.0, 0.004)},
    "hysteresis_bouc_wen_output": {"alpha": (0.1, 0.25, 0.5), "beta": (0.002, 0.008, 0.03), "gamma": (-0.004, 0.0, 0.004)},  # seeded instead when it can be
    "piezo_nonlinearity": {"bow": (-0.08, -0.04, -0.015, 0.0, 0.015, 0.04, 0.08)},
    "piezo_polynomial": {"bow": (-0.08, -0.04, -0.015, 0.0, 0.015, 0.04, 0.08)},  # seeded instead when it can be
    "stribeck_exponential": {"static_excess": (0.05, 0.15, 0.3, 0.5, 0.8), "v_s_m_s": (1e-4, 3e-4, 1e-3, 3e-3, 1e-2)},
    "stribeck_gaussian": {"static_excess": (0.05, 0.15, 0.3, 0.5, 0.8), "v_s_m_s": (1e-4, 3e-4, 1e-3, 3e-3, 1e-2)},
    "friction_dahl": {"sigma0_n_per_m": (3e4, 1e5, 3e5, 1e6, 3e6, 1e7), "exponent": (1.0, 1.5, 2.0, 3.0)},
    "friction_lugre": {"sigma0_n_per_m": (1e5, 1e6, 1e7), "static_excess": (0.0, 0.15, 0.4),
                       "sigma1_n_s_per_m": (0.0, 30.0, 300.0)},
    # as the linear cable (stiffness, anchor), then stiffness and saturation together (they trade:
    # a weak spring, or a stiffer one that saturates)
    "cable_saturating": {"k_n_per_m": (300.0, 1000.0, 3000.0, 10000.0), "x0_m": (-40e-6, -15e-6, 0.0, 15e-6, 40e-6),
                         ("k_n_per_m", "f_sat_n"): tuple(product((300.0, 1000.0, 3000.0, 10000.0), (0.03, 0.1, 0.3, 10.0)))},
    "amp_second_order": {"cutoff_hz": (1500.0, 3000.0, 6000.0, 10000.0), "zeta": (0.4, 0.7, 1.0)},
    "amp_slew_continuous": {"slew_v_per_s": (5e4, 1e5, 2e5, 4e5, 8e5, 1.6e6, 3.2e6)},
}


def grid_effects(name: str) -> list[Effect]:
    """Every starting point of candidate ``name`` (the effect's other parameters at default)."""
    spec = GRID.get(name) or {}
    keys = list(spec)
    return [LIBRARY[name](**_values(keys, vals)) for vals in product(*(spec[k] for k in keys))]


def _values(keys, vals) -> dict[str, float]:
    """Parameter values of one grid point; a tuple key grids its parameters together (vals tuples)."""
    out: dict[str, float] = {}
    for k, v in zip(keys, vals):
        out.update(zip(k, v) if isinstance(k, tuple) else ((k, v),))
    return out


def cost(problem: Problem, params: PlantParams, effects: EffectSet, weights, recs=None) -> float:
    """Weighted sum of squares of ``recs`` (all recordings by default), m^2."""
    recs = range(len(problem.preps)) if recs is None else recs
    return sum(float(np.sum((weights[j] * problem.residual(j, params, effects)) ** 2)) for j in recs)


def rig_cost(problem: Problem, params: PlantParams, effects: EffectSet, weights, rig: list[int]) -> float:
    """:func:`cost` of the rig recordings ``rig`` with d at its least-squares value for them
    (the gain of the rig's positions, where they are linear in it: fitting.rig_linear_in_d;
    else at ``params.d``), m^2: where a fit with d projected starts."""
    if not rig_linear_in_d(problem, rig, effects):
        return cost(problem, params, effects, weights, rig)
    xs = [problem.simulate(j, params, effects) for j in rig]
    lo, hi = (b / params.d for b in NOMINAL_BOUNDS["d"])
    a = project_gain([problem.preps[j].x for j in rig], xs, [weights[j] for j in rig], lo, hi)
    return sum(float(np.sum((weights[j] * problem.residual_of(j, a * x)) ** 2)) for j, x in zip(rig, xs))


def profile_mu(problem: Problem, params: PlantParams, effects: EffectSet, weights, recs,
               grid: np.ndarray = MU_SCAN) -> tuple[PlantParams, float]:
    """mu minimising the cost on ``recs`` with everything else held: a scan over ``grid``
    (the cost in mu has local minima: a slip more or less after an edge), then a bounded
    refinement inside the best bracket. Returns (params with that mu, its cost)."""
    def c(log_mu: float) -> float:
        return cost(problem, params.with_(mu=math.exp(log_mu)), effects, weights, recs)

    logs = np.log(grid)
    # the scan: every recording's grid values in one batch (the same bits as c's)
    models = [(params.with_(mu=math.exp(g)), effects) for g in logs]
    per_rec = [problem.residuals_many(j, models) for j in recs]
    costs = [sum(float(np.sum((weights[j] * r[i]) ** 2)) for j, r in zip(recs, per_rec)) for i in range(len(logs))]
    i = int(np.argmin(costs))
    lo, hi = logs[max(0, i - 1)], logs[min(len(logs) - 1, i + 1)]
    res = minimize_scalar(c, bounds=(lo, hi), method="bounded", options={"xatol": 1e-4, "maxiter": 30})
    if res.fun < costs[i]:
        return params.with_(mu=math.exp(float(res.x))), float(res.fun)
    return params.with_(mu=float(grid[i])), float(costs[i])


def slider_starts(problem: Problem, name: str, rig_params: PlantParams, refit: PlantParams, weights,
                  idm: list[int]) -> list[tuple[float, PlantParams, Effect]]:
    """Starts of a slider effect's fit, best first: (IDM cost, params, effect).

    k, c, d are the rig's (a force on the slider cannot bias them). The cost is steep in mu
    (1 % of mu is ~2 % of every step, microns over a run) and the effect trades against it,
    so each grid value of the effect is scored with mu profiled for it (a local fit of mu
    alone from the nominal refit's value). Effects with several parameters are gridded one
    parameter after the other, each from the best so far (a cable: stiffness, then anchor).
    """
    out: list[tuple[float, PlantParams, Effect]] = []
    spec = GRID[name]
    best: tuple[float, PlantParams, Effect] | None = None
    for key, values in spec.items():
        base = best[2] if best else LIBRARY[name]()
        for value in values:
            effect = base.with_params(**_values((key,), (value,)))
            f = fit(problem, rig_params.with_(mu=refit.mu), (effect,), ["mu"], recs=idm, weights=weights,
                    max_nfev=PROFILE_NFEV, effects_free=False, stderr=False)
            s = (sum(float(np.sum((weights[j] * r) ** 2)) for j, r in zip(idm, f.resid)), f.params, effect)
            out.append(s)
            if best is None or s[0] < best[0]:
                best = s
    out.sort(key=lambda s: s[0])
    return out
