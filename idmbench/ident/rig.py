"""The piezo identification rig (thesis Fig. 2.3) as an exact discrete-time linear system.

With the piezo base clamped (x1 = 0) the plant of :mod:`idmbench.model.plant` reduces to

* amplifier:     Va' = (Vc - Va) / tau,           tau = 1 / (2 pi amp_cutoff_hz)
* counter-mass:  m x2'' = -k (x2 - d Va) - c (x2' - d Va'),

with the commanded voltage Vc zero-order held over each tick by the DA. State
z = [x2 (m), v2 (m/s), Va (V)], input Vc (V), output x2 (m). Because Vc is constant over a tick,
``z[i+1] = Ad z[i] + Bd Vc[i]`` with ``[[Ad, Bd], [0, 1]] = expm([[A, B], [0, 0]] dt)`` is
exact (no discretisation error at any omega dt), and the position sampled at the start of
tick i is ``x[i] = C z[i]`` (the response to a drive change in row i first shows in row i+1,
as in docs/recording-format.md).

The response is linear in d (every input path goes through the piezo extension d Va), so it is
computed for d = 1 and scaled: that makes d, the laser zero and the initial piezo voltage
linear parameters of the output-error fit, leaving only k and c nonlinear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm
from scipy.optimize import least_squares
from scipy.signal import lfilter, ss2tf

from idmbench.ident.stats import autocorr_time, covariance


def rig_matrices(k: float, c: float, m: float, amp_cutoff_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A, B) of the rig for d = 1 m/V (SI units: N/m, N s/m, kg, Hz)."""
    tau = 1.0 / (2.0 * math.pi * amp_cutoff_hz)
    a = np.array([[0.0, 1.0, 0.0],
                  [-k / m, -c / m, (k - c / tau) / m],
                  [0.0, 0.0, -1.0 / tau]])
    b = np.array([0.0, c / (tau * m), 1.0 / tau])
    return a, b


def rig_zoh(k: float, c: float, m: float, amp_cutoff_hz: float, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (Ad 3x3, Bd 3) of the rig for d = 1 m/V."""
    a, b = rig_matrices(k, c, m, amp_cutoff_hz)
    aug = np.zeros((4, 4))
    aug[:3, :3] = a
    aug[:3, 3] = b
    e = expm(aug / fs_hz)
    return e[:3, :3], e[:3, 3]


def rig_tf(k: float, c: float, m: float, amp_cutoff_hz: float, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete transfer function (num, den) from Vc[i] (V) to x2[i] (m) for d = 1 m/V.

    Strictly proper (num[0] = 0): x2[i] depends on Vc[0..i-1] only.
    """
    ad, bd = rig_zoh(k, c, m, amp_cutoff_hz, fs_hz)
    num, den = ss2tf(ad, bd[:, None], np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 1)))
    num = np.asarray(num[0], dtype=np.float64)
    num[0] = 0.0  # exactly zero in theory; ss2tf leaves ~1e-20
    return num, np.asarray(den, dtype=np.float64)


def rig_response(num: np.ndarray, den: np.ndarray, drive_v: np.ndarray) -> np.ndarray:
    """Position (m, per 1 m/V of d) at the start of each tick, from rest at 0 V."""
    return lfilter(num, den, np.asarray(drive_v, dtype=np.float64))


def simulate_rig(k: float, c: float, d: float, m: float, amp_cutoff_hz: float, fs_hz: float,
                 drive_v: np.ndarray) -> np.ndarray:
    """Counter-mass position x2 (m) at the start of each tick, from rest at 0 V (like Plant 'piezo')."""
    num, den = rig_tf(k, c, m, amp_cutoff_hz, fs_hz)
    return d * rig_response(num, den, drive_v)


# ---------------------------------------------------------------------------------------
# output-error fit of k, c, d on rig recordings
# ---------------------------------------------------------------------------------------
@dataclass
class RigFit:
    """Output-error fit of the rig (SI units).

    ``cov_white`` / ``cov_hac`` are the 3x3 covariances of (k, c, d); ``x_start`` (m) and
    ``v_init`` (V) are, per recording, the position at row 0 and the piezo voltage the rig
    rested at before row 0; ``resid`` holds measured minus model per recording, m.
    """

    k: float
    c: float
    d: float
    cov_white: np.ndarray
    cov_hac: np.ndarray
    x_start: np.ndarray
    v_init: np.ndarray
    resid: list[np.ndarray]
    nfev: int
    autocorr_ticks: float
    notes: list[str] = field(default_factory=list)


class _RigProblem:
    """Variable projection: k, c nonlinear; d, laser zeros and initial voltages solved linearly.

    Per recording j the model is ``x = e_j + d g_j + b_j t_j`` with g_j the response to its
    drive and t_j = 1 - (unit-step response) the decaying transient of starting in equilibrium
    with a voltage V_j other than 0 (b_j = d V_j; e_j = the laser reading of the rig at rest at
    0 V, so the reading at row 0 is e_j + b_j). The transient
    column is almost orthogonal to the constant one, which keeps the small normal equations
    well conditioned. Inner products use einsum, not BLAS (see idmbench/ident/_blas.py).
    """

    def __init__(self, xs: list[np.ndarray], vs: list[np.ndarray], m: float, amp_cutoff_hz: float, fs_hz: float):
        self.xs = [np.asarray(x, dtype=np.float64) for x in xs]
        self.vs = [np.asarray(v, dtype=np.float64) for v in vs]
        self.m, self.amp, self.fs = m, amp_cutoff_hz, fs_hz
        self.lengths = [len(x) for x in xs]
        self.bounds = np.cumsum([0] + self.lengths)
        self.ones = np.ones(max(self.lengths))
        self.nfev = 0

    def responses(self, k: float, c: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Per recording: response to its drive and the start transient (d = 1 m/V)."""
        num, den = rig_tf(k, c, self.m, self.amp, self.fs)
        self.nfev += 1
        step = rig_response(num, den, self.ones)
        return [rig_response(num, den, v) for v in self.vs], [1.0 - step[:n] for n in self.lengths]

    def solve(self, gs: list[np.ndarray], ts: list[np.ndarray]) -> np.ndarray:
        """Least-squares (d, e_0, b_0, e_1, b_1, ...) by the normal equations."""
        r = len(gs)
        p = 1 + 2 * r
        gram = np.zeros((p, p))
        rhs = np.zeros(p)
        dot = _dot
        for j, (g, t, y) in enumerate(zip(gs, ts, self.xs)):
            ie, ib = 1 + 2 * j, 2 + 2 * j
            gram[0, 0] += dot(g, g)
            gram[0, ie] = gram[ie, 0] = g.sum()
            gram[0, ib] = gram[ib, 0] = dot(g, t)
            gram[ie, ie] = len(g)
            gram[ie, ib] = gram[ib, ie] = t.sum()
            gram[ib, ib] = dot(t, t)
            rhs[0] += dot(g, y)
            rhs[ie] = y.sum()
            rhs[ib] = dot(t, y)
        sc = np.sqrt(np.diag(gram))
        sc[sc == 0] = 1.0
        sol = np.linalg.lstsq(gram / np.outer(sc, sc), rhs / sc, rcond=1e-13)[0]
        return sol / sc

    @staticmethod
    def model(sol: np.ndarray, gs: list[np.ndarray], ts: list[np.ndarray]) -> list[np.ndarray]:
        return [sol[0] * g + sol[1 + 2 * j] + sol[2 + 2 * j] * t for j, (g, t) in enumerate(zip(gs, ts))]

    def solve_linear(self, k: float, c: float) -> tuple[np.ndarray, np.ndarray, tuple]:
        gs, ts = self.responses(k, c)
        sol = self.solve(gs, ts)
        resid = np.concatenate([y - mdl for y, mdl in zip(self.xs, self.model(sol, gs, ts))])
        return sol, resid, (gs, ts)

    def resid(self, theta: np.ndarray) -> np.ndarray:
        k, c = np.exp(theta)
        return self.solve_linear(k, c)[1]


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.einsum("i,i->", a, b))


def _initial_guess(prob: _RigProblem) -> tuple[float, float]:
    """Coarse grid over rig natural frequency and damping ratio (the cost is oscillatory in
    frequency, so a local search from a nominal value could lock on a wrong lobe)."""
    m, fs = prob.m, prob.fs
    best = (np.inf, 0.0, 0.0)
    for f in np.geomspace(100.0, 0.45 * fs, 48):
        k = m * (2 * np.pi * f) ** 2
        for zeta in (0.02, 0.06, 0.15, 0.35, 0.7):
            c = 2.0 * zeta * np.sqrt(k * m)
            r = prob.solve_linear(k, c)[1]
            sse = _dot(r, r)
            if sse < best[0]:
                best = (sse, k, c)
    return best[1], best[2]


def fit_rig(xs: list[np.ndarray], vs: list[np.ndarray], m: float, amp_cutoff_hz: float,
            fs_hz: float, max_lag: int = 50) -> RigFit:
    """Output-error least squares of k (N/m), c (N s/m), d (m/V) on rig recordings.

    xs : measured counter-mass positions per recording, m; vs : drive held per tick, V.
    m (kg) and amp_cutoff_hz (Hz) are fixed from the model.
    """
    prob = _RigProblem(xs, vs, m, amp_cutoff_hz, fs_hz)
    k0, c0 = _initial_guess(prob)
    sol = least_squares(prob.resid, np.log([k0, c0]), method="lm", x_scale=1.0,
                        xtol=1e-12, ftol=1e-12, gtol=1e-12, diff_step=1e-7)
    k, c = (float(v) for v in np.exp(sol.x))
    lin, resid, (gs, ts) = prob.solve_linear(k, c)
    d = float(lin[0])
    # Jacobian of the model over (k, c, d, e_j, b_j) at the optimum, for the covariance
    n = len(resid)
    jac = np.zeros((n, 3 + 2 * len(xs)))
    segs = [(int(prob.bounds[j]), int(prob.bounds[j + 1])) for j in range(len(xs))]
    for which in (0, 1):
        h = 1e-5
        kc_p, kc_m = [k, c], [k, c]
        kc_p[which] *= 1 + h
        kc_m[which] *= 1 - h
        mp = np.concatenate(prob.model(lin, *prob.responses(*kc_p)))
        mm = np.concatenate(prob.model(lin, *prob.responses(*kc_m)))
        jac[:, which] = (mp - mm) / (2 * h * (k, c)[which])
    for j, (s0, s1) in enumerate(segs):
        jac[s0:s1, 2] = gs[j]
        jac[s0:s1, 3 + 2 * j] = 1.0
        jac[s0:s1, 4 + 2 * j] = ts[j]
    white, hac = covariance(jac, resid, segs, max_lag)
    sl = slice(0, 3)
    b = lin[2::2]
    v_init = b / d if d != 0 else np.zeros_like(b)
    return RigFit(k=k, c=c, d=d, cov_white=white[sl, sl], cov_hac=hac[sl, sl], x_start=lin[1::2] + b,
                  v_init=v_init, resid=[resid[s0:s1] for s0, s1 in segs], nfev=prob.nfev,
                  autocorr_ticks=autocorr_time(resid, segs, max_lag))
