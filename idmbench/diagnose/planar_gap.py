"""Which planar effects, with what sizes, could close the gap between the nominal model and the
thesis' measured 2-D steps (Ch. 4.4): small least-squares fits of effect sizes to the per-step
figures, several alternative sets side by side (the data are six numbers, so the answer is not
unique, and the report says so).

Targets, per step (one drive cycle), camera measurement:

* experiment 1: actuator 2 forward, 3 backward (the +y pair): 0.3 um up, no rotation;
* experiment 2: the same drive again: 0.2 um right, 0.44 um up;
* experiment 3: all three forward (pure rotation): 0.17 um right, 0.11 um down, 5.56e-4 deg.

The thesis gives the rotation's size, not its sense; all three forward turns the plate clockwise
in the model, so the target is taken as -5.56e-4 deg (clockwise). Errors are scaled per component:
steps by 0.02 um (the camera's resolution of a step, about 0.002 px at 10 um/px, is finer, but
the thesis quotes two digits), the rotation by 0.2e-4 deg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from idmbench.model.constants import FS_HZ
from idmbench.model.planar_params import PlanarParams

TARGETS = {
    "exp1": (0.0, 0.3e-6, 0.0),
    "exp2": (0.2e-6, 0.44e-6, 0.0),
    "exp3": (0.17e-6, -0.11e-6, -5.56e-4),
}
SCALE = (0.02e-6, 0.02e-6, 0.2e-4)
CYCLES = 8


@dataclass(frozen=True)
class GapSet:
    """One alternative explanation: which parameters are free, on which experiments."""

    name: str
    free: tuple[str, ...]
    experiments: tuple[str, ...]
    what: str
    friction: str = "decoupled"


SETS = (
    GapSet("mu", ("mu",), ("exp1",), "an unidentified (higher) friction coefficient alone"),
    GapSet("stroke", ("d",), ("exp1",), "a smaller piezo stroke under load alone (d, all three alike)"),
    GapSet("stroke+pressure", ("d", "moment_factor"), ("exp1", "exp3"),
           "stroke and the contact pressure distribution (moment factor)"),
    GapSet("stroke+pressure+mismatch", ("d", "moment_factor", "r2", "r3"), ("exp1", "exp3"),
           "as above, with actuators 2 and 3 stroking r2, r3 times actuator 1"),
    GapSet("stroke+pressure+tilt", ("d", "moment_factor", "fx", "fy"), ("exp1", "exp3"),
           "as above, with a guide tilt (constant force on the plate) instead of the mismatch"),
    GapSet("limit surface+stroke+pressure+tilt", ("d", "moment_factor", "fx", "fy"), ("exp1", "exp3"),
           "the coupled limit surface (a turning plate slides under a small force) with stroke, "
           "pressure and a tilt", "limit_surface"),
    GapSet("exp2: stroke+mismatch", ("d", "r2", "r3"), ("exp2",),
           "experiment 2 (the same drive as 1, another outcome) by stroke and unequal strokes"),
    GapSet("exp2: stroke+tilt", ("d", "fx", "fy"), ("exp2",), "experiment 2 by stroke and a guide tilt"),
)
BOUNDS = {"mu": (0.05, 3.0), "d": (0.05, 2.0), "r2": (0.3, 3.0), "r3": (0.3, 3.0), "moment_factor": (0.5, 1.0),
          "fx": (-0.5, 0.5), "fy": (-0.5, 0.5)}
"""mu absolute; d relative to the model's; strokes ratios; moment factor; forces, N."""
LOG = ("mu", "d", "r2", "r3")


def _specs(amp_v: float, freq_hz: float):
    from idmbench.model.planar_drive import pair_move, rotation

    return {"pair": pair_move("+y", amp_v=amp_v, freq_hz=freq_hz, cycles=CYCLES),
            "rot": rotation("cw", 0.0, amp_v=amp_v, freq_hz=freq_hz, cycles=CYCLES)}


def per_step(params: PlanarParams, force=(0.0, 0.0), amp_v: float = 100.0, freq_hz: float = 300.0) -> dict:
    """Model per-step (dx_m, dy_m, dtheta_deg) of experiments 1 (= 2) and 3: the mean step between
    fast edges after the first cycle (as the thesis report's rows)."""
    from idmbench.experiment.planar_summary import summarize_planar
    from idmbench.model.drive import codes_to_volts
    from idmbench.model.planar_drive import planar_da_codes
    from idmbench.model.planar_plant import PlanarPlant

    out = {}
    for key, spec in _specs(amp_v, freq_hz).items():
        pose = PlanarPlant(params, fs_hz=FS_HZ, ext_force_n=force).run(codes_to_volts(planar_da_codes(spec)))
        d = summarize_planar(pose, spec, FS_HZ).step_mean
        out[key] = (float(d[0]), float(d[1]), math.degrees(float(d[2])))
    return {"exp1": out["pair"], "exp2": out["pair"], "exp3": out["rot"]}


def _apply(params: PlanarParams, values: dict, friction: str = "decoupled"):
    d0 = params.d[0] * values.get("d", 1.0)
    d = (d0, d0 * values.get("r2", params.d[1] / params.d[0]), d0 * values.get("r3", params.d[2] / params.d[0]))
    p = params.with_(d=d, mu=values.get("mu", params.mu), moment_factor=values.get("moment_factor", params.moment_factor),
                     friction=friction)
    return p, (values.get("fx", 0.0), values.get("fy", 0.0))


def fit_set(params: PlanarParams, s: GapSet, start: dict | None = None) -> dict:
    """Least-squares fit of one set's sizes to its experiments' per-step figures, from ``start``
    (values by name; the model's otherwise)."""
    from scipy.optimize import least_squares

    default = {"mu": params.mu, "d": 1.0, "r2": 1.0, "r3": 1.0, "moment_factor": params.moment_factor, "fx": 0.0, "fy": 0.0}
    start = {**default, **(start or {})}
    logs = [n in LOG for n in s.free]
    tr = [(math.log, math.exp) if lg else (float, float) for lg in logs]
    lo = np.array([t[0](BOUNDS[n][0]) for n, t in zip(s.free, tr)])
    hi = np.array([t[0](BOUNDS[n][1]) for n, t in zip(s.free, tr)])
    x0 = np.clip([t[0](start[n]) for n, t in zip(s.free, tr)], lo + 1e-6, hi - 1e-6)

    def values(x):
        return {n: t[1](v) for n, t, v in zip(s.free, tr, x)}

    def resid(x):
        st = per_step(*_apply(params, values(x), s.friction))
        return np.concatenate([(np.array(st[e]) - np.array(TARGETS[e])) / np.array(SCALE) for e in s.experiments])

    sol = least_squares(resid, x0, bounds=(lo, hi), diff_step=1e-3, max_nfev=40)
    st = per_step(*_apply(params, values(sol.x), s.friction))
    # local non-uniqueness: singular values of the scaled Jacobian (near 0: a direction of the
    # sizes the data do not pin)
    sv = np.linalg.svd(sol.jac, compute_uv=False) if sol.jac.size else np.zeros(0)
    w = (params.M + sum(params.m)) * params.g
    sizes = values(sol.x)
    if "d" in sizes:
        sizes["d_m_per_v"] = params.d[0] * sizes.pop("d")
    if "fx" in sizes:
        fx, fy = sizes["fx"], sizes["fy"]
        sizes["tilt_deg"] = math.degrees(math.asin(min(1.0, math.hypot(fx, fy) / w)))
        sizes["uphill_azimuth_deg"] = math.degrees(math.atan2(-fy, -fx)) % 360.0
    return {"set": s.name, "what": s.what, "friction": s.friction, "experiments": list(s.experiments), "sizes": sizes, "free": list(s.free),
            "model": {e: st[e] for e in (("exp2",) if "exp2" in s.experiments else ("exp1", "exp3"))},
            "misfit": float(math.sqrt(np.mean(sol.fun ** 2))), "n_data": 3 * len(s.experiments),
            "singular_values": [float(v) for v in sv], "x": {n: float(v) for n, v in values(sol.x).items()}}


def gap_fits(params: PlanarParams | None = None, sets=SETS) -> dict:
    """The nominal per-step figures and every set's fit (the stroke found alone starts the others)."""
    params = params or PlanarParams()
    fits, start = [], {}
    for s in sets:
        f = fit_set(params, s, start)
        if s.name == "stroke":
            start = {"d": f["x"]["d"], "moment_factor": 0.8}
        fits.append(f)
    return {"nominal": per_step(params), "targets": TARGETS, "fits": fits}


def markdown(g: dict) -> list[str]:
    """The report section."""
    def fmt(t):
        return f"{t[0] * 1e6:+.3f} / {t[1] * 1e6:+.3f} um, {t[2] * 1e3:+.4f} mdeg"

    lines = ["## What could close the gap (fits of effect sizes to the measured steps)", "",
             f"Nominal model: experiment 1 {fmt(g['nominal']['exp1'])}, experiment 3 {fmt(g['nominal']['exp3'])} per step; "
             f"measured: {fmt(TARGETS['exp1'])}, {fmt(TARGETS['exp3'])} (rotation sense taken clockwise, as the drive "
             "turns the model). Each row fits the named sizes by least squares (steps scaled by 0.02 um, rotation by "
             "2e-5 deg); misfit = rms of the scaled errors (1 = at the quoted precision).", "",
             "| set | fitted to | sizes | model per step | misfit | data / free | smallest / largest singular value |",
             "|---|---|---|---|---|---|---|"]
    for f in g["fits"]:
        sizes = ", ".join(f"{k} = {v:.4g}" for k, v in f["sizes"].items())
        model = "; ".join(f"{e}: {fmt(v)}" for e, v in f["model"].items())
        sv = f["singular_values"]
        cond = f"{min(sv):.3g} / {max(sv):.3g}" if sv else "-"
        lines.append(f"| {f['set']} | {', '.join(f['experiments'])} | {sizes} | {model} | {f['misfit']:.3g} | "
                     f"{f['n_data']} / {len(f['free'])} | {cond} |")
    lines += [""] + _conclusions(g) + [""]
    return lines


def _conclusions(g: dict) -> list[str]:
    """What the fits say, computed from them (so the text holds for any model file)."""
    by = {f["set"]: f for f in g["fits"]}
    out = []
    mu, st = by.get("mu"), by.get("stroke")
    if mu and st:
        out.append(f"- Experiment 1 alone cannot tell friction from stroke: mu = {mu['sizes']['mu']:.3g} or a stroke of "
                   f"{st['sizes']['d_m_per_v'] * 100 / 1e-6:.3g} um at 100 V both give its 0.3 um. Experiment 3 can: they "
                   f"predict {mu['model']['exp3'][2] * 1e3:+.3f} and {st['model']['exp3'][2] * 1e3:+.3f} mdeg per step "
                   f"against the measured {TARGETS['exp3'][2] * 1e3:+.3f}, so a smaller stroke (or drive) is far closer "
                   "than a higher friction coefficient.")
    six = [f for f in g["fits"] if f["experiments"] == ["exp1", "exp3"]]
    if six:
        best = min(six, key=lambda f: f["misfit"])
        drift = min(six, key=lambda f: math.hypot(f["model"]["exp3"][0] - TARGETS["exp3"][0],
                                                   f["model"]["exp3"][1] - TARGETS["exp3"][1]))
        out.append(f"- On experiments 1 and 3 together the best set is `{best['set']}` (misfit {best['misfit']:.3g}); "
                   f"none reproduces experiment 3's centre drift ({TARGETS['exp3'][0] * 1e6:+.2f} / "
                   f"{TARGETS['exp3'][1] * 1e6:+.2f} um): the closest, `{drift['set']}`, gives "
                   f"{drift['model']['exp3'][0] * 1e6:+.3f} / {drift['model']['exp3'][1] * 1e6:+.3f} um. Under the "
                   "decoupled law a force below the friction limit cannot move a turning plate at all; under the limit "
                   "surface it can, but not that far within these bounds.")
        loose = [f["set"] for f in g["fits"] if f["singular_values"] and min(f["singular_values"]) < 1e-3 * max(f["singular_values"])]
        if loose:
            out.append(f"- Not unique: in {', '.join(f'`{n}`' for n in loose)} a combination of the sizes is not pinned "
                       "at all (a singular value below 1e-3 of the largest): e.g. a tilt along x does nothing to "
                       "experiments 1 and 3 under the decoupled law.")
    e2 = [f for f in g["fits"] if f["experiments"] == ["exp2"]]
    if e2:
        out.append("- Experiment 2 repeats experiment 1's drive with another outcome, so no one set of sizes explains "
                   "both: " + "; ".join(f"`{f['set']}` misfit {f['misfit']:.3g}" for f in e2) + " (three sizes on three "
                   "numbers: a perfect fit is no evidence). The stage changed between them (a cable, the contact) or the "
                   "measurement did.")
    out.append("- Telling these apart needs the planar characterisation plan on the real stage "
               "(`idmbench characterize --stage planar`, then `idmbench diagnose`): each actuator alone, both ways.")
    return out
