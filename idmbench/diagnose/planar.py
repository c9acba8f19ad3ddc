"""Diagnosis of the planar (2-D, three-actuator) stage (docs/diagnosis-planar.md).

The 1-D procedure (:mod:`idmbench.diagnose.engine`) on planar recordings: sees only the
recordings (``# stage: planar``: three drive columns, x, y, theta) and the model's
:class:`~idmbench.model.planar_params.PlanarParams`, never a device profile.

1. Nominal refit of the thesis' model (identical actuators): d, k, c, mu, by output error on all
   recordings (every run simulated from rest through amplifiers and plant), mu profiled first.
   The residual of a recording is x, y and R theta (m; R the plate radius), each with its own
   laser zero (its mean) removed after the simulation.
2. Noise floor from the settled holds (second differences), never below the quantisation.
3. Significance: rms above 1.5 floors, else ``no_discrepancy``.
4. Locations: per recording, how far the per-cycle steps are off (dx, dy, dtheta).
5. Candidates, each with d, k, c, mu free alongside (:data:`CANDIDATES`).
6. Selection by BIC on the effective number of independent residuals, the best must beat the
   nominal model by delta BIC < -10 and cut its rms by 10 %; equivalent explanations (rms within
   3 %) named; ``explained`` when the rms is within 2 floors or below 30 % of the nominal.

Plant hooks: the planar plant takes a constant external force and one mu per construction; the
cable (a position-dependent force) and direction-dependent friction (one mu per direction of
travel) are set through :func:`retune` between chunks / runs, checked against a freshly built
plant by tests/test_diagnose_planar.py.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from idmbench.diagnose.engine import (
    ACF_LAG,
    EXPLAINED_CUT,
    EXPLAINED_RATIO,
    SIGNIFICANT_RATIO,
    Candidate,
    _best_fit,
    _bic,
    _floor,
    _map_candidates,
    _wsse,
    first_selection,
    forward_selection,
)
from idmbench.ident.prepare import hold_floor
from idmbench.ident.stats import autocorr_time
from idmbench.model.constants import FS_HZ, count_m
from idmbench.model.planar_params import PlanarParams

SETTLE_TICKS = 40
"""2 ms at 20 kHz: a hold counts as settled this long after the last drive change (the piezos'
ringing, ~2 kHz with the counter-masses, decays within ~0.5 ms)."""
CABLE_CHUNK = 10
"""Ticks over which a cable's force is held (0.5 ms: the plate moves nanometres)."""
CANDIDATE_NFEV = 25
"""Function evaluations (each: every recording simulated) per candidate's local fit."""
SCREEN_NFEV = 10
"""Function evaluations of a forward step's screening fit (the candidate's own parameters from
the current joint fit, the rest held): a ranking, not the joint fit (engine.forward_selection)."""
KEEP_STARTS = 3
"""At most this many of a candidate's starts (the cheapest) are fitted, each only if it starts
within 2x of the cheapest's cost (unless the candidate fits every start)."""
K_GRID = (0.6, 0.75, 0.9, 1.0, 1.1, 1.25, 1.5)
"""Stiffness factors scanned (the step is not monotonic in k: the counter-mass rings at ~2 kHz
and where in its ringing a fast edge falls decides the step, so a local fit of k from the
model's value can stop in the wrong valley)."""
K_FINE = tuple(0.5 + 0.04 * i for i in range(26))
"""Stiffness factors scanned per actuator for the mismatch (its valleys are narrow)."""
MU_GRID = (0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.7, 1.0, 1.5)


# ---------------------------------------------------------------------------- the model
@dataclass(frozen=True)
class PlanarModel:
    """What is simulated: parameters plus the diagnosis' forms of the planar effects.

    tilt_n : constant force on the plate (x, y), N (``planar_tilt``)
    cable : (T0 N, K N/m, azimuth rad): a string pulling the plate centre toward an anchor along
        the azimuth, tension max(0, T0 - K u.(p - p0)) along u = (cos, sin) azimuth, p0 where each
        run starts (``planar_cable``; the anchor far beyond the travel: its transverse stiffness
        T0 / L is left out)
    aniso : (ax, ay): friction mu (1 + ax cos psi + ay sin psi) for a run travelling along psi
        (``direction_friction``)
    """

    params: PlanarParams
    tilt_n: tuple[float, float] = (0.0, 0.0)
    cable: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def cable_force(self, x: float, y: float) -> tuple[float, float]:
        """The string's force (N, world x, y) with the plate centre at (x, y) m from where the run started."""
        t0, kc, az = self.cable
        ux, uy = math.cos(az), math.sin(az)
        t = max(0.0, t0 - kc * (ux * x + uy * y))
        return t * ux, t * uy
    aniso: tuple[float, float] = (0.0, 0.0)


def retune(plant, *, mu: float | None = None, ext_force_n: tuple[float, float] | None = None) -> None:
    """Change a built PlanarPlant's mu or constant external force without rebuilding it (the
    matrices do not depend on either). Uses the plant's private slots: checked by a test."""
    from idmbench.model import _planar_kernel as k

    p = plant.params
    if mu is not None:
        new = p.with_(mu=mu)
        old_fs = plant._fpar[k.P_FS]
        plant.params = new
        plant._fpar[k.P_FS] = new.friction_force_n
        plant._fpar[k.P_MS] = new.friction_moment_nm
        if old_fs > 0:
            plant._fpar[k.P_VSTOP] *= new.friction_force_n / old_fs
    if ext_force_n is not None:
        fx, fy = float(ext_force_n[0]), float(ext_force_n[1])
        if fx == 0.0 and fy == 0.0:
            fx = 1e-300  # keeps the kernel's per-tick update of the force switched on
        plant.ext_force_n = (fx, fy)
        plant._fpar[k.P_FEXTX], plant._fpar[k.P_FEXTY] = fx, fy


def _build(params: PlanarParams, ext=(0.0, 0.0)):
    from idmbench.model.planar_plant import PlanarPlant

    return PlanarPlant(params, fs_hz=FS_HZ, ext_force_n=ext)


@dataclass
class PlanarPrepared:
    """One planar recording as the diagnosis sees it (SI units)."""

    name: str
    drive_v: np.ndarray
    pose: np.ndarray
    floor_m: float | None
    hold_samples: int
    quantisation_rms_m: float
    direction: float | None
    """Direction of net travel, rad (None: the run mostly turns)."""
    rest: np.ndarray
    """Ticks just before each fast edge of the first driven channel (per-cycle steps)."""

    @property
    def n(self) -> int:
        return len(self.pose)


def _rest_ticks(v: np.ndarray) -> np.ndarray:
    """Indices where the first driven channel's voltage drops or jumps by > 20 % of its range."""
    for j in range(3):
        col = v[:, j]
        span = float(col.max() - col.min())
        if span <= 0:
            continue
        jumps = np.flatnonzero(np.abs(np.diff(col)) > 0.2 * span)
        if len(jumps):
            starts = jumps[np.concatenate([[True], np.diff(jumps) > 1])]
            return starts
    return np.zeros(0, np.int64)


def prepare_planar(rec, plate_r_m: float) -> PlanarPrepared:
    """A PlanarRecording ready for the fits (residual channels x, y, R theta)."""
    v = np.asarray(rec.drive_v, dtype=np.float64)
    pose = np.asarray(rec.pose, dtype=np.float64).copy()
    pose[:, 2] *= plate_r_m
    key = v[:, 0] + 1e3 * v[:, 1] + 1e6 * v[:, 2]
    floors, used = [], 0
    for j in range(3):
        f, _, n = hold_floor(pose[:, j], key, SETTLE_TICKS)
        if f is not None:
            floors.append(f)
            used = n
    optics = rec.meta_float("optics_n", 128.0) or 128.0
    base = rec.meta_float("laser_baseline_m", 0.08) or 0.08
    q = count_m(int(optics)) / math.sqrt(12.0)
    q = math.sqrt((2 * q * q + (q * math.sqrt(2) / base * plate_r_m) ** 2) / 3)
    net = pose[-1] - pose[0]
    direction = math.atan2(net[1], net[0]) if math.hypot(net[0], net[1]) > 0.3 * abs(net[2]) else None
    return PlanarPrepared(rec.name, v, pose, math.sqrt(np.mean(np.square(floors))) if floors else None,
                          used, q, direction, _rest_ticks(v))


def simulate(model: PlanarModel, preps: list[PlanarPrepared], plate_r_m: float) -> list[np.ndarray]:
    """Simulated poses (x, y, R theta) of every recording from rest, one plant per call."""
    p = model.params
    plant = _build(p, (1e-300, 0.0))
    ax, ay = model.aniso
    cabled = model.cable[0] != 0.0 or model.cable[1] != 0.0
    out = []
    for prep in preps:
        plant.reset()
        mu = p.mu
        if (ax or ay) and prep.direction is not None:
            mu = p.mu * max(0.05, 1.0 + ax * math.cos(prep.direction) + ay * math.sin(prep.direction))
        retune(plant, mu=mu)
        if cabled:
            pose = np.empty((prep.n, 3))
            pos = np.zeros(2)
            for a in range(0, prep.n, CABLE_CHUNK):
                cf = model.cable_force(pos[0], pos[1])
                f = (model.tilt_n[0] + cf[0], model.tilt_n[1] + cf[1])
                retune(plant, ext_force_n=f)
                chunk = plant.run(prep.drive_v[a:a + CABLE_CHUNK])
                pose[a:a + len(chunk)] = chunk
                st = plant.state
                pos[:] = st["x_m"], st["y_m"]
        else:
            retune(plant, ext_force_n=model.tilt_n)
            plant.reset()
            pose = plant.run(prep.drive_v)
        pose = pose.copy()
        pose[:, 2] *= plate_r_m
        out.append(pose)
    return out


# ---------------------------------------------------------------------------- free parameters
@dataclass(frozen=True)
class Free:
    """One fitted parameter: u is what the optimiser moves (log of the ratio to the start for
    positive ones, value / scale for the others)."""

    name: str
    start: float
    log: bool = True
    scale: float = 1.0
    lo: float = -np.inf
    hi: float = np.inf

    def value(self, u: float) -> float:
        return self.start * math.exp(u) if self.log else u * self.scale

    def u0(self) -> float:
        return 0.0 if self.log else self.start / self.scale

    def bounds(self) -> tuple[float, float]:
        if self.log:
            lo = math.log(self.lo / self.start) if self.lo > 0 else -np.inf
            hi = math.log(self.hi / self.start) if np.isfinite(self.hi) else np.inf
            return lo, hi
        return self.lo / self.scale, self.hi / self.scale


def _set(model: PlanarModel, name: str, value: float) -> PlanarModel:
    p = model.params
    if name in ("d", "k", "c"):
        return replace(model, params=p.with_(**{name: value}))
    if name[:-1] in ("d", "k") and name[-1] in "123":
        vals = list(getattr(p, name[:-1]))
        vals[int(name[-1]) - 1] = value
        return replace(model, params=p.with_(**{name[:-1]: tuple(vals)}))
    if name in ("mu", "moment_factor"):
        return replace(model, params=p.with_(**{name: value}))
    if name in ("fx", "fy"):
        t = list(model.tilt_n)
        t[name == "fy"] = value
        return replace(model, tilt_n=tuple(t))
    if name in CABLE:
        c = list(model.cable)
        c[CABLE.index(name)] = value
        return replace(model, cable=tuple(c))
    if name in ("aniso_x", "aniso_y"):
        a = list(model.aniso)
        a[name == "aniso_y"] = value
        return replace(model, aniso=tuple(a))
    raise KeyError(name)


def _get(model: PlanarModel, name: str) -> float:
    p = model.params
    if name in ("d", "k", "c"):
        return float(np.mean(getattr(p, name)))
    if name[:-1] in ("d", "k") and name[-1] in "123":
        return float(getattr(p, name[:-1])[int(name[-1]) - 1])
    if name in ("mu", "moment_factor"):
        return float(getattr(p, name))
    return float(dict(zip(("fx", "fy"), model.tilt_n)).get(name) if name in ("fx", "fy") else
                 dict(zip(CABLE, model.cable)).get(name) if name in CABLE else
                 dict(zip(("aniso_x", "aniso_y"), model.aniso))[name])


NOMINAL = ("d", "k", "c", "mu")
CABLE = ("cable_t0", "cable_k", "cable_az")


def _frees(model: PlanarModel, names) -> list[Free]:
    out = []
    for n in names:
        v = _get(model, n)
        if n in ("d", "k", "c", "mu") or n[:-1] in ("d", "k"):
            lo = {"mu": 0.01, "c": 1.0}.get(n, 1e-12)
            out.append(Free(n, max(v, 1e-3 if n == "mu" else 1.0 if n == "c" else 1e-12), True, 1.0, lo, np.inf))
        elif n == "moment_factor":
            out.append(Free(n, v, False, 0.1, 0.5, 1.0))
        elif n in ("fx", "fy"):
            out.append(Free(n, v, False, 0.05, -5.0, 5.0))
        elif n == "cable_k":
            out.append(Free(n, max(v, 1.0), True, 1.0, 1.0, 1e6))
        elif n == "cable_t0":
            out.append(Free(n, v, False, 0.02, 0.0, 5.0))
        elif n == "cable_az":
            out.append(Free(n, v, False, 0.3, -10.0, 10.0))
        else:
            out.append(Free(n, v, False, 0.05, -0.6, 0.6))
    return out


# ---------------------------------------------------------------------------- fits
@dataclass
class PlanarFit:
    model: PlanarModel
    free: list[str]
    resid: list[np.ndarray]
    sim: list[np.ndarray]
    stderr: dict[str, float] = field(default_factory=dict)
    effects: tuple[str, ...] = ()
    """The candidates switched on in ``model`` (names of CANDIDATES)."""

    @property
    def n(self) -> int:
        return sum(r.size for r in self.resid)

    @property
    def rms(self) -> float:
        return math.sqrt(sum(float(np.sum(r * r)) for r in self.resid) / max(1, self.n))

    def rms_of(self, j: int) -> float:
        return float(np.sqrt(np.mean(self.resid[j] ** 2)))


class PlanarProblem:
    """Recordings, the plate radius for the theta channel, and per-recording weights."""

    def __init__(self, preps: list[PlanarPrepared], plate_r_m: float):
        self.preps = preps
        self.plate_r_m = plate_r_m
        self.weights = [1.0] * len(preps)
        self.evaluations = 0

    def residuals(self, model: PlanarModel) -> tuple[list[np.ndarray], list[np.ndarray]]:
        self.evaluations += 1
        sims = simulate(model, self.preps, self.plate_r_m)
        res = []
        for prep, s in zip(self.preps, sims):
            r = s - prep.pose
            r -= r.mean(axis=0)  # each axis' laser zero, solved exactly
            res.append(r)
        return res, sims

    def cost(self, model: PlanarModel, idx: list[int] | None = None) -> float:
        """Weighted sum of squares over all recordings (or those in ``idx``)."""
        idx = list(range(len(self.preps))) if idx is None else idx
        sims = simulate(model, [self.preps[j] for j in idx], self.plate_r_m)
        self.evaluations += 1
        total = 0.0
        for j, sim in zip(idx, sims):
            r = sim - self.preps[j].pose
            r -= r.mean(axis=0)
            total += self.weights[j] ** 2 * float(np.sum(r * r))
        return total

    def fit(self, model: PlanarModel, names, max_nfev: int = 40, effects: tuple[str, ...] = ()) -> PlanarFit:
        from scipy.optimize import least_squares

        frees = _frees(model, names)

        def apply(u):
            m = model
            for f, ui in zip(frees, u):
                m = _set(m, f.name, f.value(ui))
            return m

        def fun(u):
            res, _ = self.residuals(apply(u))
            return np.concatenate([w * r.ravel() for w, r in zip(self.weights, res)])

        u0 = np.array([f.u0() for f in frees])
        lo = np.array([f.bounds()[0] for f in frees])
        hi = np.array([f.bounds()[1] for f in frees])
        u0 = np.clip(u0, lo + 1e-9, hi - 1e-9) if len(u0) else u0
        if len(frees):
            sol = least_squares(fun, u0, bounds=(lo, hi), method="trf", diff_step=1e-4, x_scale=1.0,
                                max_nfev=max_nfev, xtol=1e-8, ftol=1e-10)
            u, jac = sol.x, sol.jac
        else:
            u, jac = u0, None
        best = apply(u)
        res, sims = self.residuals(best)
        stderr = {}
        if jac is not None and jac.size:
            r = np.concatenate([w * rr.ravel() for w, rr in zip(self.weights, res)])
            n_eff = _n_eff(res)
            s2 = float(r @ r) / max(1.0, n_eff - len(u))
            try:
                cov = np.linalg.pinv(jac.T @ jac) * s2 * (r.size / n_eff)
                for f, ui, var in zip(frees, u, np.diag(cov)):
                    sd_u = math.sqrt(max(float(var), 0.0))
                    stderr[f.name] = sd_u * abs(f.value(ui)) if f.log else sd_u * f.scale
            except np.linalg.LinAlgError:
                pass
        return PlanarFit(best, list(names), res, sims, stderr, tuple(effects))


def _n_eff(res: list[np.ndarray]) -> float:
    flat, segs, a = [], [], 0
    for r in res:
        for j in range(3):
            flat.append(r[:, j])
            segs.append((a, a + len(r)))
            a += len(r)
    return max(10.0, a / autocorr_time(np.concatenate(flat), segs, ACF_LAG))


# ---------------------------------------------------------------------------- candidates
@dataclass(frozen=True)
class PlanarCandidate:
    """A planar effect the diagnosis tries: its parameters, how it is set up, and what it is."""

    name: str
    physics: str
    what: str
    params: tuple[str, ...]
    setup: Callable[[PlanarModel, PlanarFit, PlanarProblem], list[PlanarModel]]
    """Starting models (the effect switched on, its grid of starts) from the nominal refit's
    model, the nominal fit and the problem (recordings, weights)."""
    report: Callable[[PlanarModel], dict[str, float]]
    transfer: Callable[[PlanarModel, PlanarModel], PlanarModel]
    """``transfer(to, frm)``: ``to`` with this effect as ``frm`` has it (joint fits of a selection)."""
    every_start: bool = False
    """Fit every start, not only those within 2x of the cheapest: starts of different kinds, not a
    grid (the mismatch's per-actuator scan lands near the truth yet can start 7x worse than equal
    actuators, a pair run being sensitive to the difference of two steps: random case 1)."""

    @property
    def replaces(self) -> tuple[str, ...]:
        """Nominal parameters this effect's own replace (the mismatch's per-actuator d_i, k_i)."""
        return ("d", "k") if "d1" in self.params else ()


def _single_runs(preps) -> list[list[int]]:
    """Indices of the recordings that drive actuator i alone, per actuator."""
    out = [[], [], []]
    for j, pr in enumerate(preps):
        on = [i for i in range(3) if np.any(pr.drive_v[:, i] != 0)]
        if len(on) == 1:
            out[on[0]].append(j)
    return out


def _mismatch_starts(m, nominal, problem):
    """Equal actuators, and a start from a scan of each actuator's own d_i, k_i on the runs that
    drive it alone (its stroke from how far they travel against the nominal model, its stiffness
    on K_GRID: the cost is not monotonic in k)."""
    p = m.params
    d0, k0 = float(np.mean(p.d)), float(np.mean(p.k))
    equal = replace(m, params=p.with_(d=d0, k=k0))
    runs = _single_runs(problem.preps)
    if not all(runs):
        return [equal]
    d, k = list(equal.params.d), list(equal.params.k)
    for i, idx in enumerate(runs):
        meas = np.mean([np.hypot(*(problem.preps[j].pose[-1, :2] - problem.preps[j].pose[0, :2])) for j in idx])
        sim = np.mean([np.hypot(*(nominal.sim[j][-1, :2] - nominal.sim[j][0, :2])) for j in idx])
        ratio = meas / sim if sim > 0 and meas > 0 else 1.0
        d_i = d0 * ratio
        scan = sorted((problem.cost(_set(_set(equal, f"k{i + 1}", k0 * kf), f"d{i + 1}", d_i), idx), kf)
                      for kf in K_FINE)
        best = None
        for _, kf in scan[:3]:  # the three best stiffnesses, each with its stroke refined
            for df in (0.95, 1.0, 1.05):
                c = problem.cost(_set(_set(equal, f"k{i + 1}", k0 * kf), f"d{i + 1}", d_i * df), idx)
                if best is None or c < best[0]:
                    best = (c, k0 * kf, d_i * df)
        k[i], d[i] = best[1], best[2]
    return [replace(equal, params=equal.params.with_(d=tuple(d), k=tuple(k))), equal]


def _cable_starts(m, nominal, problem):
    """A string toward each of 8 directions, weak and strong pretension and stiffness: its
    constant part is a force of unknown direction, which a local fit from one start can miss."""
    return [replace(m, cable=(t0, kc, math.radians(az))) for az in range(0, 360, 45)
            for t0 in (0.02, 0.1) for kc in (300.0, 3000.0)]


def _directions(size: float) -> list[tuple[float, float]]:
    """(x, y) of ``size`` and 4 x ``size`` toward each of 8 directions."""
    return [(f * size * math.cos(math.radians(az)), f * size * math.sin(math.radians(az)))
            for az in range(0, 360, 45) for f in (1.0, 4.0)]


def _tilt_starts(m, nominal, problem):
    """No force and 0.01 / 0.04 N toward each of 8 directions: from no force alone a local fit,
    d, k, c, mu free alongside, can stay at the nominal model (a 0.9 deg tilt was missed so)."""
    return [m] + [replace(m, tilt_n=f) for f in _directions(0.01)]


def _aniso_starts(m, nominal, problem):
    """Isotropic friction and an asymmetry of 0.02 / 0.08 toward each of 8 directions (as the tilt)."""
    return [m] + [replace(m, aniso=a) for a in _directions(0.02)]


def _cable_report(m):
    t0, kc, az = m.cable
    return {"tension_n": t0, "k_n_per_m": kc, "toward_azimuth_deg": math.degrees(az) % 360.0}


def _with(**fields):
    """A transfer of the PlanarModel fields / PlanarParams fields named (``params.x``)."""
    def transfer(to: PlanarModel, frm: PlanarModel) -> PlanarModel:
        for f in fields:
            if f.startswith("params."):
                name = f.split(".", 1)[1]
                to = replace(to, params=to.params.with_(**{name: getattr(frm.params, name)}))
            else:
                to = replace(to, **{f: getattr(frm, f)})
        return to
    return transfer


def _tilt_report(m):
    fx, fy = m.tilt_n
    w = (m.params.M + sum(m.params.m)) * m.params.g
    return {"angle_deg": math.degrees(math.asin(min(1.0, math.hypot(fx, fy) / w))),
            "uphill_azimuth_deg": math.degrees(math.atan2(-fy, -fx)) % 360.0, "fx_n": fx, "fy_n": fy}


def _aniso_report(m):
    ax, ay = m.aniso
    return {"asymmetry": math.hypot(ax, ay), "higher_toward_deg": math.degrees(math.atan2(ay, ax)) % 360.0}


CANDIDATES: dict[str, PlanarCandidate] = {c.name: c for c in (
    PlanarCandidate("actuator_mismatch", "actuators", "per-actuator stroke d_i and stiffness k_i differ",
                    ("d1", "d2", "d3", "k1", "k2", "k3"), _mismatch_starts,
                    lambda m: {**{f"d{i + 1}_m_per_v": v for i, v in enumerate(m.params.d)},
                               **{f"k{i + 1}_n_per_m": v for i, v in enumerate(m.params.k)}},
                    _with(**{"params.d": 1, "params.k": 1}), every_start=True),
    PlanarCandidate("limit_surface", "friction law", "coupled friction: force and moment share one budget "
                    "(ellipsoidal limit surface)", (), lambda m, f, pr: [replace(m, params=m.params.with_(friction="limit_surface"))],
                    lambda m: {}, _with(**{"params.friction": 1})),
    PlanarCandidate("contact_pressure", "friction law", "contact pressure toward the rim: friction moment factor "
                    "above 2/3", ("moment_factor",),
                    lambda m, f, pr: [replace(m, params=m.params.with_(moment_factor=x)) for x in (0.75, 0.9)],
                    lambda m: {"moment_factor": m.params.moment_factor}, _with(**{"params.moment_factor": 1})),
    PlanarCandidate("planar_tilt", "constant force", "guide tilt in 2-D: a constant force on the plate", ("fx", "fy"),
                    _tilt_starts, _tilt_report, _with(tilt_n=1)),
    PlanarCandidate("planar_cable", "position force", "a cable: a string pulling the plate toward an anchor, "
                    "its tension rising as it is stretched", CABLE, _cable_starts, _cable_report, _with(cable=1)),
    PlanarCandidate("direction_friction", "friction anisotropy", "friction depends on the direction of travel "
                    "(forward against backward): mu (1 + a cos(psi - psi0))", ("aniso_x", "aniso_y"),
                    _aniso_starts, _aniso_report, _with(aniso=1)),
)}


@dataclass
class PlanarDiagnosis:
    verdict: str
    noise_floor_m: float
    nominal: PlanarFit
    final: PlanarFit
    preps: list[PlanarPrepared]
    candidates: list[Candidate]
    selected: list[Candidate]
    locations: list[dict]
    patterns: list[str]
    warnings: list[str]
    evaluations: int = 0

    def as_json(self) -> dict:
        p = self.nominal.model.params
        out = {
            "stage": "planar",
            "verdict": self.verdict,
            "noise_floor_m": self.noise_floor_m,
            "rms_nominal_m": self.nominal.rms,
            "rms_final_m": self.final.rms,
            "nominal_fit": {"k": p.k[0], "c": p.c[0], "d": p.d[0], "mu": p.mu},
            "nominal_stderr": self.nominal.stderr,
            "effects": [self._effect(c) for c in self.selected],
            "locations": self.locations,
            "patterns": self.patterns,
            "recordings": {pr.name: {"setup": "planar", "samples": pr.n, "rms_nominal_m": self.nominal.rms_of(j),
                                     "rms_final_m": self.final.rms_of(j)} for j, pr in enumerate(self.preps)},
            "candidates": [{"name": c.name, "rms_m": c.fit.rms, "delta_ic": c.delta_bic,
                            "params": _floats(CANDIDATES[c.name].report(c.fit.model))}
                           for c in sorted(self.candidates, key=lambda c: c.delta_bic)],
            "criterion": "BIC over the effective number of independent residuals (n / autocorrelation time)",
            "residual": "x, y and R theta (m), R the plate radius; each axis' mean removed per recording",
            "warnings": self.warnings,
        }
        if self.selected:
            q = self.final.model.params
            out["final_fit"] = {"k": list(q.k), "c": list(q.c), "d": list(q.d), "mu": q.mu}
        return out

    @staticmethod
    def _effect(c: Candidate) -> dict:
        cand = CANDIDATES[c.name]
        return {"name": c.name, "physics": cand.physics, "params": _floats(cand.report(c.fit.model)),
                "stderr": {k: v for k, v in c.fit.stderr.items() if k in cand.params},
                "delta_ic": c.delta_bic, "equivalent_to": c.equivalent_to, "evidence": c.evidence, "what": cand.what}


def _floats(d: dict) -> dict:
    return {k: float(v) for k, v in d.items()}


def _steps(pose: np.ndarray, rest: np.ndarray) -> np.ndarray | None:
    """Mean per-cycle (dx, dy, R dtheta) after the first cycle, or None (too few cycles)."""
    if len(rest) < 3:
        return None
    return np.diff(pose[rest], axis=0)[1:].mean(axis=0)


def _locations(preps, fit: PlanarFit, floor: float, plate_r: float) -> list[dict]:
    out = []
    for j, pr in enumerate(preps):
        if fit.rms_of(j) <= SIGNIFICANT_RATIO * floor:
            continue
        meas, sim = _steps(pr.pose, pr.rest), _steps(fit.sim[j], pr.rest)
        worst = ("x", "y", "R theta")[int(np.argmax(np.sqrt(np.mean(fit.resid[j] ** 2, axis=0))))]
        what = f"rms {fit.rms_of(j) * 1e9:.3g} nm ({fit.rms_of(j) / floor:.1f} floors), mostly in {worst}"
        if meas is not None:
            dd = sim - meas
            what += (f"; per cycle the model is off by dx {dd[0] * 1e9:+.3g} nm, dy {dd[1] * 1e9:+.3g} nm, "
                     f"dtheta {dd[2] / plate_r * 1e6:+.3g} urad (measured {meas[0] * 1e9:+.4g} / {meas[1] * 1e9:+.4g} nm, "
                     f"{meas[2] / plate_r * 1e6:+.4g} urad)")
        out.append({"recording": pr.name, "t_start_s": 0.0, "t_end_s": pr.n / FS_HZ, "what": what})
    return out


def _patterns(preps, fit: PlanarFit) -> list[str]:
    """Forward against backward single-actuator runs: measured and model step ratios."""
    out = []
    by = {p.name: (j, p) for j, p in enumerate(preps)}
    for name, (j, p) in by.items():
        if "-fwd-" not in name:
            continue
        other = by.get(name.replace("-fwd-", "-bwd-"))
        if other is None:
            continue
        jb, pb = other
        mf, mb = _steps(p.pose, p.rest), _steps(pb.pose, pb.rest)
        sf, sb = _steps(fit.sim[j], p.rest), _steps(fit.sim[jb], pb.rest)
        if mf is None or mb is None:
            continue
        ratio = np.hypot(mb[0], mb[1]) / max(1e-15, np.hypot(mf[0], mf[1]))
        mratio = np.hypot(sb[0], sb[1]) / max(1e-15, np.hypot(sf[0], sf[1]))
        out.append(f"{name.split('-fwd-')[0]}: backward / forward step {ratio:.4f} measured, {mratio:.4f} in the model")
    return out


def diagnose_planar(recordings, params: PlanarParams | None = None,
                    progress: Callable[[str, int, int], None] | None = None,
                    library: tuple[str, ...] = tuple(CANDIDATES)) -> PlanarDiagnosis:
    """Diagnose planar recordings against ``params`` (fixed masses, geometry, amplifier; starting
    values for d, k, c, mu). The same verdicts as the 1-D diagnosis."""
    from idmbench.ident._blas import single_threaded_blas

    with single_threaded_blas():
        return _diagnose(recordings, params or PlanarParams(), progress, library)


def _diagnose(recordings, params, progress, library) -> PlanarDiagnosis:
    steps = 2 + len(library)
    tick = (lambda what, i: progress(what, i, steps)) if progress else (lambda what, i: None)
    plate_r = params.R
    preps = [prepare_planar(r, plate_r) for r in recordings]
    problem = PlanarProblem(preps, plate_r)
    floor = _floor(preps)
    warnings: list[str] = []
    start = PlanarModel(params.with_(d=float(np.mean(params.d)), k=float(np.mean(params.k)), c=float(np.mean(params.c))))
    res0, _ = problem.residuals(start)
    problem.weights = [1.0 / max(float(np.sqrt(np.mean(r * r))), floor) / math.sqrt(r.size) for r in res0]

    # 1. nominal refit: mu profiled on a grid, then d, k, c, mu jointly
    tick("nominal refit", 0)
    m = start
    for name, grid in (("mu", MU_GRID), ("k", K_GRID), ("mu", MU_GRID)):
        base = _get(m, name) if name == "mu" else float(np.mean(start.params.k))
        values = grid if name == "mu" else [base * f for f in grid]
        m = min(((problem.cost(_set(m, name, v)), _set(m, name, v)) for v in values), key=lambda t: t[0])[1]
    nominal = problem.fit(m, NOMINAL)
    patterns = _patterns(preps, nominal)
    locations = _locations(preps, nominal, floor, plate_r)
    if nominal.rms <= SIGNIFICANT_RATIO * floor:
        return PlanarDiagnosis("no_discrepancy", floor, nominal, nominal, preps, [], [], [], patterns, warnings,
                               problem.evaluations)

    # 5. candidates from the nominal refit, nominal parameters free alongside
    job = _CandidateJob(problem, nominal)
    fits = []
    for i, (name, f) in enumerate(_map_candidates(job, list(library))):
        tick(f"candidate {name}", 1 + i)
        fits.append((name, f))
    fits = _nested_refits(problem, fits)
    n_eff = max(_n_eff(nominal.resid), _n_eff(_best_fit(fits, problem.weights).resid)) if fits else _n_eff(nominal.resid)
    bic0 = _bic(nominal, n_eff, len(NOMINAL), problem.weights)
    cands = [Candidate(n, f, _bic(f, n_eff, len(f.free), problem.weights) - bic0, len(f.free) - len(NOMINAL))
             for n, f in fits]

    # 6. selection: the best, then forward selection of a second and third (engine's rules)
    tick("selection", steps - 1)
    ranked = sorted(cands, key=lambda c: c.delta_bic)
    space = _PlanarSelection(problem, n_eff, floor)
    selected = []
    best = first_selection(ranked, nominal, problem.weights)
    if best is not None:
        best.evidence = space.evidence(best, nominal)
        selected = [best]
    final = best.fit if selected else nominal
    final = forward_selection(selected, final, ranked, floor, space)
    explained = bool(selected) and (final.rms <= EXPLAINED_RATIO * floor or final.rms <= EXPLAINED_CUT * nominal.rms)
    if not explained and selected:
        warnings.append(f"best partial explanation: {' + '.join(c.name for c in selected)} cuts the rms "
                        f"{nominal.rms * 1e9:.3g} -> {final.rms * 1e9:.3g} nm, not enough to call it explained")
        selected, final = [], nominal
    return PlanarDiagnosis("explained" if explained else "unexplained", floor, nominal, final, preps, cands, selected,
                           locations, patterns, warnings, problem.evaluations)


def _cable_as_tilt(m: PlanarModel) -> PlanarModel:
    """The constant-force model a cable reduces to as its stiffness goes to zero: the tilt's force
    plus the string's tension at the run's start along its direction, the string removed."""
    t0, _, az = m.cable
    fx, fy = m.tilt_n
    return replace(m, tilt_n=(fx + t0 * math.cos(az), fy + t0 * math.sin(az)), cable=(0.0, 0.0, 0.0))


def _tilt_as_cable(m: PlanarModel, rich: PlanarModel) -> list[PlanarModel]:
    """Starts of the cable in place of the tilt in ``m`` (the inverse of :func:`_cable_as_tilt`):
    the string pulling along the tilt's force with its size as pretension, the tilt removed,
    its stiffness that of the cable's own fit ``rich`` or 300 / 3000 N/m."""
    fx, fy = m.tilt_n
    t0, az = math.hypot(fx, fy), math.atan2(fy, fx)
    return [replace(m, tilt_n=(0.0, 0.0), cable=(t0, kc, az)) for kc in (max(rich.cable[1], 1.0), 300.0, 3000.0)]


NESTED = {"planar_cable": ("planar_tilt", _cable_as_tilt)}
"""richer candidate -> (the candidate nested in it, the richer model's projection onto it). A
cable with no stiffness is a constant force (the tilt's form): the nested model's best fit can
be no worse than the richer one's projection, so when it is, its own search was trapped (a
0.685 deg tilt: the tilt's fit from its 17 directional starts stopped at 27 nm where the cable's
got 2.49 nm with K = 2.7 N/m) and it is refitted from that projection. With the two then as good,
the selection's rule (BIC: fewer parameters) names the nested one, the richer as equivalent."""


def _nested_refits(problem: PlanarProblem, fits: list[tuple[str, PlanarFit]],
                   selected: tuple[str, ...] = ()) -> list[tuple[str, PlanarFit]]:
    """``fits`` (of each candidate with the ``selected`` effects) with each nested candidate
    refitted from its richer one's projection where the richer fit is the better (the better of
    its two fits kept)."""
    by = dict(fits)
    for rich, (nested, project) in NESTED.items():
        if rich not in by or nested not in by:
            continue
        w = problem.weights
        if _wsse(by[rich], w) >= _wsse(by[nested], w):
            continue
        effects = (*selected, nested)
        f = problem.fit(project(by[rich].model), _frees_of(effects), max_nfev=CANDIDATE_NFEV, effects=effects)
        if _wsse(f, w) < _wsse(by[nested], w):
            by[nested] = f
    return [(n, by[n]) for n, _ in fits]


def _frees_of(effects) -> tuple[str, ...]:
    """The fitted parameters of a model with ``effects``: d, k, c, mu (less what the effects
    replace) and every effect's own."""
    cands = [CANDIDATES[n] for n in effects]
    gone = {r for c in cands for r in c.replaces}
    return tuple(n for n in NOMINAL if n not in gone) + tuple(p for c in cands for p in c.params)


LIFTS = {("planar_tilt", "planar_cable"): _tilt_as_cable}
"""(nested, richer) -> starts of the richer in place of the nested in a joint model (forward
selection's replacement, engine._richer_in_place)."""


@dataclass
class _PlanarSelection:
    """The planar stage's fits for engine.forward_selection."""

    problem: PlanarProblem
    n_eff: float
    floor: float

    def screen(self, current: PlanarFit, pool: list[Candidate]) -> dict[str, PlanarFit]:
        job = _ScreenJob(self.problem, current, {c.name: c.fit.model for c in pool})
        return dict(_map_candidates(job, [c.name for c in pool]))

    def joint_fits(self, current: PlanarFit, tries: list[Candidate], screened: dict) -> dict[str, PlanarFit]:
        job = _AddJob(self.problem, current, {c.name: c.fit.model for c in tries},
                      {n: f.model for n, f in screened.items()})
        # as the candidates' nested refit: a richer addition (the cable) that fits better than the
        # one nested in it (the tilt) refits the nested one from its projection (a 0.19 deg tilt
        # under a mismatch was otherwise added as a cable of 19 N/m: random case 22)
        fits = list(_map_candidates(job, [c.name for c in tries]))
        return dict(_nested_refits(self.problem, fits, tuple(current.effects)))

    def richer(self, name: str) -> list[str]:
        return [r for r, (nested, _) in NESTED.items() if nested == name and (name, r) in LIFTS]

    def replaced(self, current: PlanarFit, name: str, richer: Candidate) -> PlanarFit:
        """``current`` with ``name`` replaced by ``richer`` (from LIFTS' starts, the cheapest
        fitted), every parameter refitted."""
        pr = self.problem
        effects = tuple(richer.name if e == name else e for e in current.effects)
        starts = LIFTS[(name, richer.name)](current.model, richer.fit.model)
        m0 = min(starts, key=pr.cost)
        return pr.fit(m0, _frees_of(effects), max_nfev=CANDIDATE_NFEV, effects=effects)

    def bic(self, f: PlanarFit) -> float:
        return _bic(f, self.n_eff, len(f.free), self.problem.weights)

    def polish(self, f: PlanarFit) -> PlanarFit:
        return f  # the planar fits keep the nominal model's weights (a refit costs minutes)

    def family(self, name: str) -> str:
        # as in 1-D, never two forms of one physics together: a coupled limit surface of another
        # shape than ours was otherwise "completed" by a moment factor 5 % off (0.70 for 2/3).
        # Direction-dependent friction is a physics of its own (how mu depends on the direction of
        # travel), not a law of the friction moment (how the pressure and the coupling of force
        # and moment share it): the pair anisotropy + pressure distribution combines
        return CANDIDATES[name].physics

    def conflict(self, a: str, b: str) -> bool:
        return False

    def evidence(self, c: Candidate, before: PlanarFit) -> str:
        ps = ", ".join(f"{k} = {v:.4g}" for k, v in CANDIDATES[c.name].report(c.fit.model).items())
        return (f"{CANDIDATES[c.name].what} ({ps}) cuts the rms {before.rms * 1e9:.3g} -> "
                f"{c.fit.rms * 1e9:.3g} nm (noise floor {self.floor * 1e9:.3g} nm); delta BIC {c.delta_bic:.1f}")


@dataclass
class _AddJob:
    """The current joint fit plus one candidate's effect, all refitted: from the candidate's own
    fit's values and from its screening (``screened``, when there is one), the better kept. Both:
    the screening starts closer (its cost is never higher) but a local fit from it can end in
    a worse valley (random case 6, direction friction alone: from the screenings alone a cable
    of 357 N/m was added at 28.3 nm, where the tilt from its own fit's values had reached
    26.4 nm before the screening)."""

    problem: PlanarProblem
    current: PlanarFit
    starts: dict[str, PlanarModel]
    screened: dict[str, PlanarModel] = field(default_factory=dict)

    def __call__(self, name: str) -> tuple[str, PlanarFit]:
        from idmbench.ident._blas import single_threaded_blas

        effects = (*self.current.effects, name)
        tr = CANDIDATES[name].transfer
        starts = [tr(self.current.model, m) for m in (self.starts[name], self.screened.get(name)) if m is not None]
        best = None
        with single_threaded_blas():
            for m0 in starts:
                f = self.problem.fit(m0, _frees_of(effects), max_nfev=CANDIDATE_NFEV, effects=effects)
                if best is None or _wsse(f, self.problem.weights) < _wsse(best, self.problem.weights):
                    best = f
        return name, best


@dataclass
class _ScreenJob:
    """A forward step's screening of one candidate: its own parameters fitted from the current
    joint fit (d, k, c, mu and the selected effects held), from the cheapest of its own single
    fit's values and its usual starts set up on the current model; SCREEN_NFEV evaluations. The
    fit's ``free`` is the joint model's, so that its BIC counts what the joint fit would."""

    problem: PlanarProblem
    current: PlanarFit
    own: dict[str, PlanarModel]

    def __call__(self, name: str) -> tuple[str, PlanarFit]:
        from idmbench.ident._blas import single_threaded_blas

        cand, pr, cur = CANDIDATES[name], self.problem, self.current
        effects = (*cur.effects, name)
        with single_threaded_blas():
            starts = [cand.transfer(cur.model, self.own[name])] + cand.setup(cur.model, cur, pr)
            m0 = min(starts, key=pr.cost)
            if cand.params:
                f = pr.fit(m0, cand.params, max_nfev=SCREEN_NFEV, effects=effects)
            else:
                res, sims = pr.residuals(m0)
                f = PlanarFit(m0, [], res, sims, {}, effects)
        return name, replace(f, free=list(_frees_of(effects)))


@dataclass
class _CandidateJob:
    """One candidate's fit from each of its starts, d, k, c, mu free alongside (picklable for the
    worker processes of engine._map_candidates)."""

    problem: PlanarProblem
    nominal: PlanarFit

    def __call__(self, name: str) -> tuple[str, PlanarFit]:
        from idmbench.ident._blas import single_threaded_blas

        cand = CANDIDATES[name]
        frees = _frees_of((name,))
        best = None
        with single_threaded_blas():
            starts = cand.setup(self.nominal.model, self.nominal, self.problem)
            # the cheapest start is fitted in full, the others only if they start within 2x of it
            costs = [self.problem.cost(m0) for m0 in starts]
            for c0, m0 in sorted(zip(costs, starts), key=lambda t: t[0])[:KEEP_STARTS]:
                if best is not None and c0 > 2.0 * min(costs) and not cand.every_start:
                    break
                f = self.problem.fit(m0, frees, max_nfev=CANDIDATE_NFEV, effects=(name,))
                if best is None or _wsse(f, self.problem.weights) < _wsse(best, self.problem.weights):
                    best = f
        return name, best



