"""A term outside the library, found from the residual (docs/diagnosis.md, "A term outside the library").

When no library effect explains the recordings, the missing physics is looked for as a sparse
combination of candidate terms, the way SINDy does (sequentially thresholded least squares,
STLSQ, Brunton, Proctor & Kutz 2016), but in *output error*:

1. **The force, estimated per slip.** At each fast edge of an IDM drive the slider slips once;
   the residual's change over the cycle is the step error. Divided by the step's sensitivity to
   a constant force on the slider (one re-simulation), it is the missing force averaged over
   that slip, N, at a known position and direction: an inverse dynamics over the sliding
   intervals that never differentiates the noisy position. Its periodogram against position
   (the force itself, and the force times the slip direction, which a friction coefficient
   varying along the guide flips) gives the wavelengths of position-periodic terms; the
   residuals' spectral lines (:func:`~idmbench.diagnose.locate.spectral_peak`) give the
   frequencies of time-periodic ones.
2. **The dictionary** (the kinds of :class:`~idmbench.model.general_plant.ForceTerm`, so a
   discovered force re-simulates): const, x, v, v|v|, sign(v), drive, drive rate, t; sin/cos of
   position at the force's wavelength and a friction coefficient mu (1 + a sin/cos(2 pi x /
   lambda)) at the friction's; sinusoids in time at each spectral line, as a force on the slider
   and as a sinusoid on the measured position (a floor vibration seen by the interferometer),
   their phase free per recording (each was recorded at another moment). Each term's column is
   its *output sensitivity*: what a small amount of it changes in every recorded position,
   by re-simulation through the stick-slip plant (:func:`~idmbench.model.general_plant.simulate_general`):
   at 20 kHz a slip lasts 2-4 samples and the static reaction absorbs any force while the
   slider sticks, so regressing a differentiated position on the terms (what SINDy does) sees
   noise and the stick-slip switching, not the force. k, c, d, mu are columns too, never
   thresholded (the nominal refit may have bent them to absorb the missing term).
3. **STLSQ, cross-validated across recordings.** Terms (a sin/cos pair counts as one) whose
   contribution to the output is below a threshold are dropped and the rest refitted, until
   nothing changes; the threshold is the one whose leave-one-recording-out error is lowest
   (the most parsimonious within 2 % of it). The per-recording phases of a held-out recording
   are fitted on it (a vibration's phase is not predictable), everything else comes from the
   other recordings.
4. **Re-simulation.** The selected terms, their wavelengths / frequencies and k, c, d, mu are
   refined jointly by Gauss-Newton in output error (damped, finite differences, re-simulated),
   and reported as an equation with units, the rms before and after, the held-out improvement,
   and whether the term is a form of a library member or "not in the library".

Pure numerics: recordings in (prepared), a :class:`Discovery` out; no I/O.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from idmbench.diagnose import locate
from idmbench.ident.prepare import Prepared
from idmbench.model.params import PlantParams

SUBSTEPS = 8
"""RK4 steps per tick of the re-simulations (0.25 nm from 16 on the user's plan; every column is
a difference of two runs of the same simulator, so that error largely cancels)."""

# kind: (unit of its coefficient, the basis as written in an equation, library member it is a form of)
KINDS: dict[str, tuple[str, str, str | None]] = {
    "const": ("N", "1", "tilt"),
    "x": ("N/m", "x", "cable_spring"),
    "v": ("N s/m", "v", "viscous_friction"),
    "v_abs_v": ("N s^2/m^2", "v |v|", None),
    "sign_v": ("N", "sign(v)", "stribeck"),
    "drive": ("N/V", "Va", None),
    "drive_rate": ("N s/V", "dVa/dt", None),
    "t": ("N/s", "t", None),
}
EPS: dict[str, float] = {
    "const": 0.01, "x": 200.0, "v": 1.0, "v_abs_v": 100.0, "sign_v": 0.01, "drive": 2e-4,
    "drive_rate": 1e-7, "t": 0.02, "sin_x": 0.01, "cos_x": 0.01, "mu_sin_x": 0.02, "mu_cos_x": 0.02,
    "sin_t": 0.01, "cos_t": 0.01, "sensor_sin_t": 1e-9, "sensor_cos_t": 1e-9,
}
"""Finite-difference size of each kind: a force of ~10 mN on the slider (1 % of the friction),
2 % of mu, 1 nm on the sensor. The output is only piecewise smooth in a force (the switch
instants move), so the step is a secant over a physically small change, not an infinitesimal."""
NOMINAL = ("k", "c", "d", "mu")
NOMINAL_STEP = 2e-3
"""Relative step of the nominal parameters' columns."""
THRESHOLDS = (0.02, 0.03, 0.05, 0.08, 0.12, 0.2, 0.3, 0.5)
"""STLSQ path: a term is dropped when it explains less than this fraction of the base model's
(weighted) residual norm."""

PARSIMONY = 0.02
"""The sparsest threshold whose cross-validated error is within this fraction of the best."""
MIN_KEEP = 0.05
"""After re-simulation a term must still explain this share of the base residual norm (the SSE
its removal costs), else it is dropped."""
MIN_CV_TERM = 0.01
"""Each term kept must cut the held-out weighted SSE by this share of the base model's."""
MAX_SPREAD = 1.0
"""A per-recording sinusoid's amplitudes may differ between recordings by at most this much
(max - min over the median)."""
MIN_CV_GAIN = 0.9
"""A discovery must cut the held-out (weighted) residual norm to below this fraction."""
WAVELENGTHS_M = np.geomspace(2e-6, 200e-6, 600)
"""Wavelengths scanned on the per-slip force: a slip (~0.5-1.5 um) averages out shorter ones."""
MAX_FREQS = 2
GN_ITER = 5
CACHE = 64


@dataclass(frozen=True)
class Group:
    """One term of the dictionary: a single kind, or a sin/cos pair (amplitude and phase).

    ``side``: "force" (on the slider, re-simulated) or "sensor" (added to the measured position).
    ``per_recording``: the coefficients are free per recording (a phase that depends on when
    the recording was made)."""

    kinds: tuple[str, ...]
    scale: float = 0.0
    side: str = "force"
    per_recording: bool = False

    @property
    def label(self) -> str:
        k = self.kinds[0]
        if k in KINDS:
            return k
        if k.startswith("mu_"):
            return f"mu periodic in x (lambda {self.scale * 1e6:.3g} um)"
        if k == "sin_x":
            return f"force periodic in x (lambda {self.scale * 1e6:.3g} um)"
        if k == "sin_t":
            return f"force at {self.scale:.4g} Hz"
        return f"sensor sinusoid at {self.scale:.4g} Hz"


@dataclass
class Model:
    """A model on top of the nominal parameters: shared and per-recording coefficients per group."""

    params: PlantParams
    groups: list[Group]
    shared: dict[int, np.ndarray] = field(default_factory=dict)  # group index -> coefs (per kind)
    per_rec: dict[int, np.ndarray] = field(default_factory=dict)  # group index -> (n_rec, kinds)

    def force_terms(self, j: int):
        from idmbench.model.general_plant import ForceTerm

        out = []
        for gi, g in enumerate(self.groups):
            if g.side != "force":
                continue
            coefs = self.per_rec[gi][j] if g.per_recording else self.shared[gi]
            out += [ForceTerm(k, float(c), g.scale) for k, c in zip(g.kinds, coefs) if c != 0.0]
        return tuple(out)

    def sensor(self, j: int, n: int, fs_hz: float) -> np.ndarray | float:
        s: np.ndarray | float = 0.0
        t = np.arange(n) / fs_hz
        for gi, g in enumerate(self.groups):
            if g.side != "sensor":
                continue
            coefs = self.per_rec[gi][j] if g.per_recording else self.shared[gi]
            w = 2 * math.pi * g.scale * t
            s = s + coefs[0] * np.sin(w) + coefs[1] * np.cos(w)
        return s


@dataclass
class DiscoveredTerm:
    name: str
    equation: str
    in_library: str | None
    kinds: tuple[str, ...]
    side: str
    scale: float
    coefs: list[float]
    unit: str
    contribution: float
    """Share of the base model's weighted residual norm this term explains (linearised)."""

    def as_json(self) -> dict:
        return {"name": self.name, "equation": self.equation,
                "library": self.in_library or "not in the library", "kinds": list(self.kinds),
                "side": self.side, "scale": self.scale, "coefs": self.coefs, "unit": self.unit,
                "contribution": self.contribution}


@dataclass
class Discovery:
    found: bool
    terms: list[DiscoveredTerm]
    params: PlantParams
    rms_before_m: float
    rms_after_m: float
    cv_ratio: float
    """Held-out (leave-one-recording-out) weighted residual norm with the terms over without."""
    recordings: dict[str, tuple[float, float]]
    wavelengths_m: dict[str, float]
    frequencies_hz: list[float]
    resid: list[np.ndarray]
    notes: list[str]
    slip_force: dict[str, np.ndarray] = field(default_factory=dict)
    """The per-slip force estimate: ``x_m`` (slip mid-point), ``dir`` (+1/-1), ``force_n``, ``sigma_n``."""

    def as_json(self) -> dict:
        return {
            "found": self.found,
            "terms": [t.as_json() for t in self.terms],
            "rms_before_m": self.rms_before_m,
            "rms_after_m": self.rms_after_m,
            "cv_ratio": self.cv_ratio,
            "fit": {k: getattr(self.params, k) for k in NOMINAL},
            "recordings": {n: {"rms_before_m": a, "rms_after_m": b} for n, (a, b) in self.recordings.items()},
            "wavelengths_m": self.wavelengths_m,
            "frequencies_hz": self.frequencies_hz,
            "slips": int(len(self.slip_force.get("force_n", ()))),
            "method": "STLSQ on output sensitivities (re-simulated), threshold by leave-one-recording-out CV, "
                      "Gauss-Newton refinement in output error",
            "notes": self.notes,
        }

    def summary(self) -> str:
        """One or two lines for people."""
        if not self.found:
            return "no term outside the library found: " + (self.notes[-1] if self.notes else "")
        eq = "; ".join(f"{t.equation} [{t.in_library and 'a form of ' + t.in_library or 'not in the library'}]"
                       for t in self.terms)
        return (f"discovered: {eq}\n  rms {self.rms_before_m * 1e9:.3g} -> {self.rms_after_m * 1e9:.3g} nm "
                f"re-simulated; held-out residual x{self.cv_ratio:.2f}")


# ------------------------------------------------------------------------------------ simulation


class Simulator:
    """Re-simulates the recordings under a :class:`Model` (general plant, rest at t = 0)."""

    def __init__(self, preps: list[Prepared], prefixes: list[np.ndarray | None] | None = None,
                 substeps: int = SUBSTEPS):
        self.preps = preps
        self.prefixes = prefixes or [None] * len(preps)
        self.substeps = substeps
        self.runs = 0
        self._cache: OrderedDict = OrderedDict()

    def plant_position(self, j: int, params: PlantParams, terms: tuple) -> np.ndarray:
        """Simulated position of recording j, m, without sensor terms (the last CACHE runs are
        kept: a finite-difference column that moves one recording re-simulates only that one)."""
        from idmbench.model.general_plant import simulate_general

        p = self.preps[j]
        terms = terms if p.setup == "idm" else ()
        key = (j, params, terms)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        pre = self.prefixes[j]
        v = p.v if pre is None else np.concatenate([pre, p.v])
        self.runs += 1
        x = simulate_general(params, v, setup=p.setup, terms=terms, fs_hz=int(round(p.fs_hz)),
                             substeps=self.substeps)
        if pre is not None:
            x = x[len(pre):]
        self._cache[key] = x
        if len(self._cache) > CACHE:
            self._cache.popitem(last=False)
        return x

    def position(self, j: int, model: Model) -> np.ndarray:
        x = self.plant_position(j, model.params, model.force_terms(j))
        return x + model.sensor(j, len(x), self.preps[j].fs_hz)

    def residuals(self, model: Model, recs: list[int] | None = None) -> list[np.ndarray]:
        out = []
        for j in (range(len(self.preps)) if recs is None else recs):
            r = self.preps[j].x - self.position(j, model)
            out.append(r - r.mean())  # the laser zero of each recording
        return out


# ------------------------------------------------------------------------------ 1. slip forces


def fast_edges(v: np.ndarray) -> np.ndarray:
    """First tick of each fast drive edge (a change over a tick of >= 15 % of the drive's range)."""
    dv = np.diff(v)
    span = float(np.ptp(v))
    if span <= 0:
        return np.zeros(0, dtype=np.int64)
    big = np.flatnonzero(np.abs(dv) >= 0.15 * span) + 1
    if not len(big):
        return big
    first = big[np.concatenate([[True], np.diff(big) > 1])]
    return first - 1  # the sample just before the edge: the slider at rest after the slow ramp


def slip_forces(preps: list[Prepared], resid: list[np.ndarray], s_const: list[np.ndarray | None],
                floor: float) -> dict[str, np.ndarray]:
    """The missing force averaged over each slip, N: the residual's change over a cycle divided
    by the step's sensitivity to 1 N on the slider (``s_const``, m/N per recording)."""
    xs, ds, fs, sig = [], [], [], []
    for p, r, s in zip(preps, resid, s_const):
        if p.setup != "idm" or s is None:
            continue
        e = fast_edges(p.v)
        if len(e) < 3:
            continue
        step = np.diff(p.x[e])
        g = np.diff(s[e])
        ok = np.abs(g) > 0.2 * np.median(np.abs(g))  # cycles whose step is insensitive say nothing
        ok &= np.abs(step) > 20 * floor  # the slider moved
        xs.append(0.5 * (p.x[e[:-1]] + p.x[e[1:]])[ok] - p.x[0])
        ds.append(np.sign(step[ok]))
        fs.append(np.diff(r[e])[ok] / g[ok])
        sig.append(math.sqrt(2.0) * floor / np.abs(g[ok]))
    cat = (lambda a: np.concatenate(a) if a else np.zeros(0))
    return {"x_m": cat(xs), "dir": cat(ds), "force_n": cat(fs), "sigma_n": cat(sig)}


def periodogram(x: np.ndarray, y: np.ndarray, w: np.ndarray, wavelengths: np.ndarray) -> np.ndarray:
    """Weighted least-squares periodogram: the share of sum(w y^2) (about the weighted mean) that
    a sinusoid of each wavelength explains."""
    w = w / w.sum()
    y = y - np.sum(w * y)
    tot = float(np.sum(w * y * y)) or 1.0
    out = np.empty(len(wavelengths))
    for i, lam in enumerate(wavelengths):
        th = 2 * math.pi * x / lam
        a = np.stack([np.sin(th), np.cos(th), np.ones_like(x)], axis=1)
        aw = a * w[:, None]
        g = a.T @ aw
        b = aw.T @ y
        try:
            c = np.linalg.solve(g + 1e-12 * np.eye(3), b)
        except np.linalg.LinAlgError:
            out[i] = 0.0
            continue
        out[i] = float(c @ b) / tot
    return out


def wavelengths_from(slips: dict[str, np.ndarray]) -> dict[str, float]:
    """The wavelength of a force periodic in x (``force``) and of a friction coefficient
    periodic in x (``friction``: the force flips with the slip direction), m."""
    x, f, d, s = slips["x_m"], slips["force_n"], slips["dir"], slips["sigma_n"]
    if len(x) < 12:
        return {}
    span = float(np.ptp(x))
    lams = WAVELENGTHS_M[WAVELENGTHS_M < 2 * span] if span > 0 else WAVELENGTHS_M[:0]
    if not len(lams):
        return {}
    w = 1.0 / np.maximum(s, 1e-12) ** 2
    # robust: a few slips with a tiny sensitivity must not dominate
    w = np.minimum(w, np.quantile(w, 0.9))
    out = {}
    for name, y in (("force", f), ("friction", f * d)):
        pg = periodogram(x, y, w, lams)
        out[name] = float(lams[int(np.argmax(pg))])
    return out


def frequencies_from(preps: list[Prepared], resid: list[np.ndarray]) -> list[float]:
    """Lines of the residual spectra that are not harmonics of their drive, strongest first."""
    found = []
    for p, r in zip(preps, resid):
        peak = locate.spectral_peak(r, p.fs_hz)
        if peak is None:
            continue
        f, ratio, _ = peak
        fd = locate.drive_frequency(p.v, p.fs_hz)
        if fd and abs(f / fd - round(f / fd)) < 0.1 and round(f / fd) >= 1:
            continue
        found.append((ratio, f))
    out: list[float] = []
    for _, f in sorted(found, reverse=True):
        if all(abs(f - g) > 0.02 * g for g in out):
            out.append(f)
    return [joint_frequency(preps, resid, f) for f in out[:MAX_FREQS]]


def joint_frequency(preps: list[Prepared], resid: list[np.ndarray], f0: float, span: float = 0.05) -> float:
    """The frequency near ``f0`` whose sinusoid, phase free per recording, explains most of all
    the residuals together (one recording's line is only as sharp as that recording is long)."""
    grid = f0 * (1 + np.linspace(-span, span, 401))
    power = np.zeros(len(grid))
    for p, r in zip(preps, resid):
        t = np.arange(len(r)) / p.fs_hz
        rd = r - np.polyval(np.polyfit(t, r, 2), t)  # a slow trend is no line
        for i, f in enumerate(grid):
            w = 2 * math.pi * f * t
            a = np.stack([np.sin(w), np.cos(w)], axis=1)
            c = np.linalg.lstsq(a, rd, rcond=None)[0]
            power[i] += float(c @ (a.T @ rd))
    return float(grid[int(np.argmax(power))])


# ------------------------------------------------------------------------------- 2. the columns


def dictionary(wavelengths: dict[str, float], freqs: list[float]) -> list[Group]:
    groups = [Group((k,)) for k in KINDS]
    if "force" in wavelengths:
        groups.append(Group(("sin_x", "cos_x"), wavelengths["force"]))
    if "friction" in wavelengths:
        groups.append(Group(("mu_sin_x", "mu_cos_x"), wavelengths["friction"]))
    for f in freqs:
        groups.append(Group(("sin_t", "cos_t"), f, "force", True))
        groups.append(Group(("sensor_sin_t", "sensor_cos_t"), f, "sensor", True))
    return groups


@dataclass
class Columns:
    """The regression: per recording, the weighted columns' Gram matrix and right-hand side."""

    names: list[tuple]  # ("nominal", name) | ("term", group index, kind index, recording or None)
    gram: list[np.ndarray]
    rhs: list[np.ndarray]
    rr: list[float]
    halves: list[tuple[tuple[np.ndarray, np.ndarray, float], tuple[np.ndarray, np.ndarray, float]]]
    """Per recording, (gram, rhs, rr) of its first and its second half in time."""
    nominal: np.ndarray  # column indices never thresholded
    group_cols: dict[int, np.ndarray]
    col_rec: np.ndarray  # recording of a per-recording column, -1 for shared


def _sensor_column(p: Prepared, kind: str, f: float) -> np.ndarray:
    t = np.arange(len(p.x)) / p.fs_hz
    c = np.sin(2 * math.pi * f * t) if kind == "sensor_sin_t" else np.cos(2 * math.pi * f * t)
    return c - c.mean()


def build_columns(sim: Simulator, base: Model, groups: list[Group], resid: list[np.ndarray],
                  weights: list[float]) -> Columns:
    """Output sensitivities of every nominal parameter and dictionary kind, by re-simulation."""
    n_rec = len(sim.preps)
    x0 = [sim.position(j, base) for j in range(n_rec)]
    idm = [j for j, p in enumerate(sim.preps) if p.setup == "idm"]
    cols: list[list[np.ndarray]] = []  # per column: per recording array (zeros allowed)
    names: list[tuple] = []
    zero = [np.zeros(len(p.x)) for p in sim.preps]

    def diff(j, model, h):
        d = (sim.position(j, model) - x0[j]) / h
        return d - d.mean()

    for name in NOMINAL:
        m = Model(base.params.with_(**{name: getattr(base.params, name) * (1 + NOMINAL_STEP)}), base.groups,
                  base.shared, base.per_rec)
        cols.append([diff(j, m, NOMINAL_STEP) for j in range(n_rec)])
        names.append(("nominal", name))
    for gi, g in enumerate(groups):
        for ki, kind in enumerate(g.kinds):
            h = EPS[kind]
            if g.side == "sensor":
                per = [_sensor_column(p, kind, g.scale) for p in sim.preps]
            else:
                probe = Model(base.params, base.groups + [g], dict(base.shared), dict(base.per_rec))
                gk = len(base.groups)
                coefs = np.zeros(len(g.kinds))
                coefs[ki] = h
                if g.per_recording:
                    probe.per_rec[gk] = np.tile(coefs, (n_rec, 1))
                else:
                    probe.shared[gk] = coefs
                per = [diff(j, probe, h) if j in idm else zero[j] for j in range(n_rec)]
            if g.per_recording:
                for j in range(n_rec):
                    cols.append([per[i] if i == j else zero[i] for i in range(n_rec)])
                    names.append(("term", gi, ki, j))
            else:
                cols.append(per)
                names.append(("term", gi, ki, None))
    gram, rhs, rr, halves = [], [], [], []
    for j in range(n_rec):
        a = np.stack([c[j] for c in cols], axis=1) * weights[j]
        rw = resid[j] * weights[j]
        h = len(rw) // 2
        parts = tuple((a[s_].T @ a[s_], a[s_].T @ rw[s_], float(rw[s_] @ rw[s_])) for s_ in (slice(0, h), slice(h, None)))
        halves.append(parts)
        gram.append(parts[0][0] + parts[1][0])
        rhs.append(parts[0][1] + parts[1][1])
        rr.append(parts[0][2] + parts[1][2])
    nominal = np.array([i for i, n in enumerate(names) if n[0] == "nominal"])
    group_cols = {gi: np.array([i for i, n in enumerate(names) if n[0] == "term" and n[1] == gi])
                  for gi in range(len(groups))}
    col_rec = np.array([n[3] if n[0] == "term" and n[3] is not None else -1 for n in names])
    return Columns(names, gram, rhs, rr, halves, nominal, group_cols, col_rec)


# ------------------------------------------------------------------------------------ 3. STLSQ


def stlsq(gram: np.ndarray, rhs: np.ndarray, groups: dict[int, np.ndarray], free: np.ndarray,
          threshold: float, norm2: float, alpha: float = 1e-9) -> tuple[np.ndarray, set[int]]:
    """Sequentially thresholded least squares on normal equations (after Brunton et al. 2016,
    ``pysindy.optimizers.STLSQ``), thresholding each term by its *own* share of the fit.

    ``groups``: group -> its column indices (a sin/cos pair is one term). After each least-squares
    solve, the term whose removal costs least, c_g' [(G^-1)_gg]^-1 c_g in the weighted SSE, is
    dropped if that is below ``threshold``^2 ``norm2``, and the rest refitted, until every term
    left is above. Plain STLSQ drops every small coefficient at once; here the position, drive,
    time and constant terms all lengthen the steps alike, their least-squares coefficients
    cancel each other at large values and would all survive a threshold on the coefficients
    (or all fall at once with the true term among them): dropping the least useful one at a
    time is the stable form. ``free`` columns are never dropped; ``alpha``: ridge relative to
    the Gram's diagonal. Returns the coefficients (zero where dropped) and the terms kept.
    """
    n = len(rhs)
    active = {g for g, c in groups.items() if len(c)}
    diag = np.maximum(np.diag(gram), 1e-300)
    while True:
        cols = np.concatenate([free] + [groups[g] for g in sorted(active)]).astype(int)
        cols = cols[np.diag(gram)[cols] > 0]
        coef = np.zeros(n)
        if not len(cols):
            return coef, active
        g = gram[np.ix_(cols, cols)] + alpha * np.diag(diag[cols])
        inv = np.linalg.pinv(g)
        coef[cols] = inv @ rhs[cols]
        pos = {c: i for i, c in enumerate(cols)}
        cost = {}
        for gi in active:
            idx = [pos[c] for c in groups[gi] if c in pos]
            if not idx:
                cost[gi] = 0.0
                continue
            cg = coef[cols[idx]]
            cost[gi] = float(cg @ np.linalg.pinv(inv[np.ix_(idx, idx)]) @ cg)
        if not cost:
            return coef, active
        worst = min(cost, key=cost.get)
        if cost[worst] >= threshold ** 2 * norm2:
            return coef, active
        active = active - {worst}


def _sse(g: np.ndarray, b: np.ndarray, rr: float, c: np.ndarray) -> float:
    return rr - 2.0 * float(c @ b) + float(c @ g @ c)


def cross_validate(cols: Columns, threshold: float, norm2: float, only: set[int] | None = None) -> np.ndarray:
    """Leave-one-recording-out weighted SSE of STLSQ at ``threshold``: trained on the other
    recordings; the held-out recording's own per-recording columns fitted on one half of it and
    scored on the other. Per fold."""
    folds = []
    n_rec = len(cols.gram)
    g_all, b_all = sum(cols.gram), sum(cols.rhs)
    for j in range(n_rec):
        own = np.flatnonzero(cols.col_rec == j)
        g_tr, b_tr = g_all - cols.gram[j], b_all - cols.rhs[j]
        mask = np.ones(len(b_tr), bool)
        mask[own] = False
        groups = {gi: c[mask[c]] for gi, c in cols.group_cols.items() if only is None or gi in only}
        coef, active = stlsq(g_tr, b_tr, groups, cols.nominal, threshold, norm2 * (n_rec - 1) / n_rec)
        gj, bj, rj = cols.gram[j], cols.rhs[j], cols.rr[j]
        mine = np.array([c for c in own if any(c in cols.group_cols[gi] for gi in active)], dtype=int)
        if not len(mine):
            folds.append(_sse(gj, bj, rj, coef))
            continue
        # the held-out recording's own phases: fitted on one half of it, scored on the other
        # (both ways), the rest held; fitted and scored on the same samples, a per-recording
        # sinusoid would always look useful
        err = 0.0
        for fit_half, score_half in ((0, 1), (1, 0)):
            ga, ba, _ = cols.halves[j][fit_half]
            rest = ba[mine] - ga[np.ix_(mine, np.arange(len(coef)))] @ coef
            gm = ga[np.ix_(mine, mine)]
            c = coef.copy()
            c[mine] = np.linalg.lstsq(gm + 1e-9 * np.diag(np.maximum(np.diag(gm), 1e-300)), rest, rcond=None)[0]
            err += _sse(*cols.halves[j][score_half], c)
        folds.append(err)
    return np.array(folds)


def _amplitude_spread(cols: Columns, gi: int, coef: np.ndarray, idm: list[int]) -> float:
    """(max - min) / median of a per-recording sinusoid's output amplitude over the recordings
    it acts on (weighted columns: sqrt(c' G c / n) per recording is its rms in the fit's units)."""
    amps = []
    for j in range(len(cols.gram)):
        c = np.array([ci for ci in cols.group_cols[gi] if cols.col_rec[ci] == j], dtype=int)
        if not len(c) or not np.any(np.diag(cols.gram[j])[c] > 0):
            continue
        amps.append(float(np.hypot(*coef[c][:2])))
    if len(amps) < 2:
        return 0.0
    med = float(np.median(amps))
    return float(np.ptp(amps)) / med if med > 0 else math.inf


def stepwise(cols: Columns, active: set[int], norm2: float, min_gain: float) -> set[int]:
    """Polish a selection on the held-out error itself: add the term that cuts it most, drop the
    one whose removal costs least, while a change is worth ``min_gain`` (weighted SSE). A term
    that only trades with another (a force and a sensor sinusoid at one frequency; terms that
    cancel each other) goes; one that STLSQ dropped because a rival shared its explanation
    comes back."""
    def cv(a: set[int]) -> float:
        return float(cross_validate(cols, 0.0, norm2, a).sum()) if a else float(cross_validate(cols, math.inf, norm2).sum())

    now = cv(active)
    for _ in range(2 * len(cols.group_cols)):
        changed = False
        rest = [gi for gi in cols.group_cols if gi not in active and len(cols.group_cols[gi])]
        if rest:
            trial = {gi: cv(active | {gi}) for gi in rest}
            gi = min(trial, key=trial.get)
            if now - trial[gi] >= min_gain:
                active, now, changed = active | {gi}, trial[gi], True
        if len(active) > 1:
            trial = {gi: cv(active - {gi}) for gi in active}
            gi = min(trial, key=trial.get)
            if trial[gi] - now < min_gain:
                active, now, changed = active - {gi}, trial[gi], True
        if not changed:
            break
    return active


# ---------------------------------------------------------------------------------- 4. refine


def _pack(model: Model, sel: list[int]) -> tuple[np.ndarray, Callable[[np.ndarray], Model], list[str]]:
    """Free parameters of a model: log k, c, d, mu; every selected coefficient (in units of its
    EPS); log of each scaled group's scale."""
    base = model.params
    u0, labels = [0.0] * len(NOMINAL), list(NOMINAL)
    for gi in sel:
        g = model.groups[gi]
        c = model.per_rec[gi] if g.per_recording else model.shared[gi]
        u0 += list((np.asarray(c) / np.array([EPS[k] for k in g.kinds])).ravel())
        labels += [f"{gi}:{k}" for k in range(np.asarray(c).size)]
        if g.scale > 0:
            u0.append(0.0)
            labels.append(f"{gi}:scale")

    def unpack(u: np.ndarray) -> Model:
        params = base.with_(**{n: getattr(base, n) * math.exp(u[i]) for i, n in enumerate(NOMINAL)})
        i = len(NOMINAL)
        groups, shared, per_rec = list(model.groups), {}, {}
        for gi in sel:
            g = model.groups[gi]
            c = np.asarray(model.per_rec[gi] if g.per_recording else model.shared[gi])
            vals = u[i:i + c.size].reshape(c.shape) * np.array([EPS[k] for k in g.kinds])
            i += c.size
            if g.per_recording:
                per_rec[gi] = vals
            else:
                shared[gi] = vals
            if g.scale > 0:
                groups[gi] = Group(g.kinds, g.scale * math.exp(u[i]), g.side, g.per_recording)
                i += 1
        return Model(params, groups, shared, per_rec)

    return np.array(u0), unpack, labels


def refine(sim: Simulator, model: Model, sel: list[int], weights: list[float],
           iters: int = GN_ITER) -> tuple[Model, list[np.ndarray]]:
    """Damped Gauss-Newton in output error on the selected groups' coefficients, their scales
    and k, c, d, mu; finite-difference Jacobian by re-simulation. Never ends worse than it began."""
    u, unpack, labels = _pack(model, sel)

    def wres(m: Model) -> list[np.ndarray]:
        return [weights[j] * r for j, r in enumerate(sim.residuals(m))]

    cur = wres(unpack(u))
    cost = sum(float(r @ r) for r in cur)
    lam = 1e-3
    for _ in range(iters):
        jac = []
        for q in range(len(u)):
            h = 1e-3 if q < len(NOMINAL) or labels[q].endswith("scale") else 0.5
            uq = u.copy()
            uq[q] += h
            jac.append(np.concatenate([(r - c) / h for r, c in zip(wres(unpack(uq)), cur)]))
        a = np.stack(jac, axis=1)
        r0 = np.concatenate(cur)
        g = a.T @ a
        b = a.T @ r0
        improved = False
        for _ in range(6):
            step = -np.linalg.solve(g + lam * np.diag(np.maximum(np.diag(g), 1e-12)), b)
            un = u + step
            rn = wres(unpack(un))
            cn = sum(float(r @ r) for r in rn)
            if cn < cost:
                done = cn > (1 - 1e-3) * cost
                u, cur, cost, lam = un, rn, cn, max(lam / 10, 1e-6)
                improved = True
                break
            lam *= 10
        if not improved or done:
            break
    m = unpack(u)
    return m, sim.residuals(m)


# ---------------------------------------------------------------------------------- reporting


def _pair(c: np.ndarray) -> tuple[float, float]:
    """a sin + b cos = A sin(. + phi)."""
    return float(math.hypot(c[0], c[1])), float(math.atan2(c[1], c[0]))


def describe_group(g: Group, coefs: np.ndarray, params: PlantParams, idm: list[int], contribution: float) -> DiscoveredTerm:
    k = g.kinds[0]
    if k in KINDS:
        unit, basis, lib = KINDS[k]
        c = float(coefs[0])
        return DiscoveredTerm(k, f"F = {c:.4g} {unit} x {basis}", lib, g.kinds, g.side, 0.0, [c], unit, contribution)
    lam_um = g.scale * 1e6
    if k == "mu_sin_x":
        a, ph = _pair(coefs)
        return DiscoveredTerm("friction varying along the guide",
                              f"mu(x) = mu (1 + {a:.3g} sin(2 pi x / {lam_um:.4g} um {ph:+.2f} rad)), mu = {params.mu:.4g}",
                              None, g.kinds, g.side, g.scale, [a, ph], "-", contribution)
    if k == "sin_x":
        a, ph = _pair(coefs)
        return DiscoveredTerm("force periodic along the guide",
                              f"F = {a:.3g} N sin(2 pi x / {lam_um:.4g} um {ph:+.2f} rad)",
                              None, g.kinds, g.side, g.scale, [a, ph], "N", contribution)
    amps = [math.hypot(*coefs[j]) for j in (idm if g.side == "force" else range(len(coefs)))]
    a = float(np.median(amps)) if amps else 0.0
    spread = float(np.ptp(amps)) if amps else 0.0
    if g.side == "force":
        acc = a / (params.M + params.m)
        return DiscoveredTerm("vibration force on the slider",
                              f"F = {a:.3g} N sin(2 pi {g.scale:.5g} Hz t + phi_rec) (median over runs, spread "
                              f"{spread:.2g} N; a floor acceleration of {acc:.3g} m/s^2 on slider and counter-mass)",
                              None, g.kinds, g.side, g.scale, [a, spread], "N", contribution)
    return DiscoveredTerm("vibration seen by the interferometer",
                          f"x_measured = x + {a * 1e9:.3g} nm sin(2 pi {g.scale:.5g} Hz t + phi_rec) (median over "
                          f"recordings, spread {spread * 1e9:.2g} nm)",
                          None, g.kinds, g.side, g.scale, [a, spread], "m", contribution)


# ---------------------------------------------------------------------------------- the search


def _wsse(resid: list[np.ndarray], weights: list[float]) -> float:
    return sum(float(r @ r) * w * w for r, w in zip(resid, weights))


def _without(model: Model, i: int) -> Model:
    """The model with group i's coefficients zeroed."""
    shared = {g: (np.zeros_like(c) if g == i else c) for g, c in model.shared.items()}
    per_rec = {g: (np.zeros_like(c) if g == i else c) for g, c in model.per_rec.items()}
    return Model(model.params, model.groups, shared, per_rec)


def _subset(model: Model, keep: list[int]) -> Model:
    return Model(model.params, [model.groups[i] for i in keep],
                 {new: model.shared[old] for new, old in enumerate(keep) if old in model.shared},
                 {new: model.per_rec[old] for new, old in enumerate(keep) if old in model.per_rec})


def _rms(resid: list[np.ndarray]) -> float:
    n = sum(len(r) for r in resid)
    return math.sqrt(sum(float(r @ r) for r in resid) / max(1, n))


def discover(preps: list[Prepared], params: PlantParams, weights: list[float], floor: float,
             prefixes: list[np.ndarray | None] | None = None, substeps: int = SUBSTEPS) -> Discovery:
    """Look for a term outside the library on top of ``params`` (the nominal refit).

    ``weights``: one per recording, as the diagnosis weighs them; ``floor``: the noise floor, m;
    ``prefixes``: per recording, the drive simulated before it (rest at its first voltage) or None.
    """
    sim = Simulator(preps, prefixes, substeps)
    n_rec = len(preps)
    idm = [j for j, p in enumerate(preps) if p.setup == "idm"]
    base = Model(params, [])
    resid = sim.residuals(base)
    rms0 = _rms(resid)
    notes: list[str] = []

    # 1. the force per slip and the scales of the periodic terms
    slips: dict[str, np.ndarray] = {}
    lams: dict[str, float] = {}
    if idm:
        probe = Model(params, [Group(("const",))], {0: np.array([EPS["const"]])})
        s_const = [None] * n_rec
        for j in idm:
            s_const[j] = (sim.position(j, probe) - sim.position(j, base)) / EPS["const"]
        slips = slip_forces(preps, resid, s_const, floor)
        lams = wavelengths_from(slips)
    freqs = frequencies_from(preps, resid)
    groups = dictionary(lams, freqs)

    # 2./3. columns, STLSQ path, cross-validation across recordings
    cols = build_columns(sim, base, groups, resid, weights)
    g_all, b_all, rr_all = sum(cols.gram), sum(cols.rhs), sum(cols.rr)
    norm2 = rr_all
    cv0 = float(cross_validate(cols, math.inf, norm2).sum())
    path = {t: cross_validate(cols, t, norm2) for t in THRESHOLDS}
    best = min(path, key=lambda t: path[t].sum())
    thr = max(t for t, f in path.items() if f.sum() <= path[best].sum() * (1 + PARSIMONY))
    coef, active = stlsq(g_all, b_all, cols.group_cols, cols.nominal, thr, norm2)
    kept = active
    active = stepwise(cols, active, norm2, MIN_CV_TERM * cv0)
    for _ in range(len(groups)):
        # a vibration has one amplitude in every recording (only its phase depends on when the
        # recording was made): a per-recording sinusoid whose amplitudes disagree is fitting
        # whatever else each recording misses, and leaves the dictionary
        # (each judged fitted alone with k, c, d, mu: alongside other terms it shares their errors)
        bad = [gi for gi in active if groups[gi].per_recording and _amplitude_spread(
            cols, gi, stlsq(g_all, b_all, {gi: cols.group_cols[gi]}, cols.nominal, 0.0, norm2)[0], idm) > MAX_SPREAD]
        if not bad:
            break
        for gi in bad:
            notes.append(f"{groups[gi].label}: amplitudes disagree between recordings; left out")
            cols.group_cols[gi] = cols.group_cols[gi][:0]
        active = stepwise(cols, active - set(bad), norm2, MIN_CV_TERM * cv0)
    notes.append(f"STLSQ kept {', '.join(groups[g].label for g in sorted(kept)) or 'nothing'}; polished on the held-out "
                 f"error: {', '.join(groups[g].label for g in sorted(active)) or 'nothing'}")
    coef, active = stlsq(g_all, b_all, {gi: cols.group_cols[gi] for gi in active}, cols.nominal, 0.0, norm2)
    cv = float(cross_validate(cols, 0.0, norm2, active).sum())
    cv_ratio = math.sqrt(cv / cv0) if cv0 > 0 else 1.0
    wl = dict(lams)
    recs_before = {p.name: float(np.sqrt(np.mean(r * r))) for p, r in zip(preps, resid)}
    if not active or cv > MIN_CV_GAIN ** 2 * cv0:
        notes.append(f"no sparse combination of the dictionary lowers the held-out residual by {1 - MIN_CV_GAIN:.0%} "
                     f"(leave-one-recording-out x{cv_ratio:.2f})")
        return Discovery(False, [], params, rms0, rms0, cv_ratio, {n: (v, v) for n, v in recs_before.items()},
                         wl, freqs, resid, notes, slips)

    # 4. the selected groups as a model, refined in output error by re-simulation
    sel_groups = [groups[gi] for gi in sorted(active)]
    shared, per_rec = {}, {}
    contrib = {}
    for new, gi in enumerate(sorted(active)):
        c = cols.group_cols[gi]
        contrib[new] = math.sqrt(max(0.0, float(coef[c] @ g_all[np.ix_(c, c)] @ coef[c])) / norm2)
        g = groups[gi]
        if g.per_recording:
            arr = np.zeros((n_rec, len(g.kinds)))
            for ci in c:
                _, _, ki, j = cols.names[ci]
                arr[j, ki] = coef[ci]
            per_rec[new] = arr
        else:
            shared[new] = coef[c].copy()
    # a nominal column is d(position) / d(relative change): its coefficient is that change
    nom = params.with_(**{n: getattr(params, n) * math.exp(float(np.clip(coef[i], -0.5, 0.5)))
                          for i, n in zip(cols.nominal, NOMINAL)})
    model = Model(nom, sel_groups, shared, per_rec)
    model, resid1 = refine(sim, model, list(range(len(sel_groups))), weights)
    # a term the linear step needed but the re-simulated fit does not (its removal costs less than
    # MIN_KEEP of the residual norm, now in output error) is dropped, the weakest first, and the
    # rest refined again
    for _ in range(2):
        if len(model.groups) < 2:
            break
        cost = {i: _wsse(sim.residuals(_without(model, i)), weights) - _wsse(resid1, weights)
                for i in range(len(model.groups))}
        weakest = min(cost, key=cost.get)
        if cost[weakest] >= MIN_KEEP ** 2 * norm2:
            break
        keep = [i for i in range(len(model.groups)) if i != weakest]
        model = _subset(model, keep)
        contrib = {new: contrib[old] for new, old in enumerate(keep)}
        model, resid1 = refine(sim, model, list(range(len(model.groups))), weights)
    rms1 = _rms(resid1)
    terms = [describe_group(g, model.per_rec[i] if g.per_recording else model.shared[i], model.params, idm, contrib[i])
             for i, g in enumerate(model.groups)]
    found = rms1 < 0.9 * rms0
    if not found:
        notes.append(f"the selected terms did not survive re-simulation (rms {rms0 * 1e9:.3g} -> {rms1 * 1e9:.3g} nm)")
    recs = {p.name: (recs_before[p.name], float(np.sqrt(np.mean(r * r)))) for p, r in zip(preps, resid1)}
    notes.append(f"{len(groups)} dictionary terms, threshold {thr:.2g} of the residual chosen by leave-one-recording-out; "
                 f"{sim.runs} re-simulations")
    return Discovery(found, terms if found else [], model.params, rms0, rms1 if found else rms0, cv_ratio, recs, wl,
                     freqs, resid1 if found else resid, notes, slips)
