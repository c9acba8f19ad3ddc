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

import numpy as np
from scipy.linalg import expm
from scipy.signal import lfilter, ss2tf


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
from dataclasses import dataclass, field  # noqa: E402

from scipy.optimize import least_squares  # noqa: E402

from idmbench.ident.stats import autocorr_time, covariance  # noqa: E402


@dataclass
class RigFit:
    """Output-error fit of the rig (SI units).

    ``cov_white`` / ``cov_hac`` are the 3x3 covariances of (k, c, d); ``x_start`` (m) and
    ``v_init`` (V) are the per-recording laser zero and the piezo voltage the rig rested at
    before row 0; ``resid`` holds measured minus model per recording, m.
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
    """Variable projection: k, c nonlinear; d, laser zeros and initial voltages solved linearly."""

    def __init__(self, xs: list[np.ndarray], vs: list[np.ndarray], m: float, amp_cutoff_hz: float, fs_hz: float):
        self.xs, self.vs = xs, vs
        self.m, self.amp, self.fs = m, amp_cutoff_hz, fs_hz
        self.lengths = [len(x) for x in xs]
        self.bounds = np.cumsum([0] + self.lengths)
        self.y = np.concatenate(xs)
        self.ones = np.ones(max(self.lengths))
        self.nfev = 0

    def responses(self, k: float, c: float) -> tuple[list[np.ndarray], np.ndarray]:
        """Per recording the response to its drive, and the unit-step response (d = 1 m/V)."""
        num, den = rig_tf(k, c, self.m, self.amp, self.fs)
        self.nfev += 1
        return [rig_response(num, den, v) for v in self.vs], rig_response(num, den, self.ones)

    def design(self, gu: list[np.ndarray], g1: np.ndarray) -> np.ndarray:
        """Columns: d, then per recording (laser zero, d * initial voltage)."""
        r = len(gu)
        a = np.zeros((len(self.y), 1 + 2 * r))
        for j, g in enumerate(gu):
            s0, s1 = self.bounds[j], self.bounds[j + 1]
            a[s0:s1, 0] = g
            a[s0:s1, 1 + 2 * j] = 1.0
            a[s0:s1, 2 + 2 * j] = -g1[: s1 - s0]
        return a

    def solve_linear(self, k: float, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        gu, g1 = self.responses(k, c)
        a = self.design(gu, g1)
        # equilibrate: the d column is ~1e-5 m/V x V, the others ~1
        norms = np.linalg.norm(a, axis=0)
        norms[norms == 0] = 1.0
        sol, *_ = np.linalg.lstsq(a / norms, self.y, rcond=None)
        sol = sol / norms
        return sol, self.y - a @ sol, a

    def resid(self, theta: np.ndarray) -> np.ndarray:
        k, c = np.exp(theta)
        return self.solve_linear(k, c)[1]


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
            sse = float(r @ r)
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
    lin, resid, a = prob.solve_linear(k, c)
    d = float(lin[0])
    # full Jacobian of the model over (k, c, d, zeros, d * v_init) for the covariance
    cols = []
    for which in (0, 1):
        h = 1e-5
        kc_p = [k, c]
        kc_m = [k, c]
        kc_p[which] *= 1 + h
        kc_m[which] *= 1 - h
        ap = prob.design(*prob.responses(*kc_p))
        am = prob.design(*prob.responses(*kc_m))
        step = 2 * h * (k, c)[which]
        cols.append(((ap - am) @ lin) / step)
    jac = np.column_stack(cols + [a])
    segs = [(int(prob.bounds[j]), int(prob.bounds[j + 1])) for j in range(len(xs))]
    white, hac = covariance(jac, resid, segs, max_lag)
    sl = slice(0, 3)
    b = lin[2::2]
    v_init = np.where(d != 0, b / d, 0.0)
    return RigFit(k=k, c=c, d=d, cov_white=white[sl, sl], cov_hac=hac[sl, sl], x_start=lin[1::2],
                  v_init=v_init, resid=[resid[s0:s1] for s0, s1 in segs], nfev=prob.nfev,
                  autocorr_ticks=autocorr_time(resid, segs, max_lag))
