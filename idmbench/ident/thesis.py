"""The thesis's identification of k and c (Ch. 2.3, eq. 2.17-2.19), implemented as written.

Eq. 2.17 is the rig's equation of motion ``m x'' + c (x' - u') + k (x - u) = 0`` (u = d V the
free piezo extension, x the counter-mass) with backward differences over one tick Delta::

    (x_i - 2 x_{i-1} + x_{i-2}) + (c/m) Delta (x_i - x_{i-1} - u_i + u_{i-1})
                                + (k/m) Delta^2 (x_i - u_i) = 0

rearranged (eq. 2.18) as ``h_i w = y_i`` with ``h_i = [x_i - x_{i-1} - u_i + u_{i-1}, x_i - u_i]``,
``w = [c Delta / m, k Delta^2 / m]``, ``y_i = -(x_i - 2 x_{i-1} + x_{i-2})``, and solved by
recursive least squares with forgetting factor lambda = 0.99 (eq. 2.19), P_0 = I.

Choices the thesis leaves open, made here and reported:

* u needs d: it is the static gain from the settled parts of holds (x against V by least
  squares), or, without two distinct settled levels, from the regression extended to
  ``[dx, dV, x, V]`` (eq. 2.17 with u = d V multiplied out), d = -w4 / w3.
* u_i is the piezo voltage that acted up to t_i, i.e. ``drive_v[i-1]`` (row i's drive is
  held over [t_i, t_i+1) and first shows in row i+1).
* The printed update ``P_i = lambda [P_{i-1} - ...]`` is a typo: exponential forgetting is
  ``P_i = [P_{i-1} - ...] / lambda`` (that is what minimises sum lambda^(N-i) |y_i - h_i w|^2).
* P_0 = I is only meaningful in scaled units: positions are divided by their rms, so the
  rows are O(1) (in metres h P h* ~ 1e-12 and the estimate would not move from w_0 = 0).
* Rows more than ``settle`` after the last drive change carry no information on k, c; with
  forgetting they would wind up P and let the estimate wander on noise, so WRLS skips them
  (the batch least-squares solution over all rows is reported too).

Why it is biased at 20 kHz: the backward difference maps a discrete pole p = exp(s Delta) to
``s' = (1 - 1/p) / Delta``, so the regression sees ``k'/m = |s'|^2`` and ``c'/m = -2 Re s'``.
With omega Delta ~ 0.7 rad, ``Re s' = (1 - exp(sigma Delta) cos(omega_d Delta)) / Delta`` is
positive for the nominal rig (damping ratio 0.14): negative damping. :func:`backward_difference_bias`
gives that prediction from the refined (unbiased) k, c.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from idmbench.ident.prepare import settled_mask
from idmbench.ident.stats import lstsq_tall

LAMBDA = 0.99


@dataclass
class ThesisResult:
    """Thesis method estimates (SI units) and what they were computed from."""

    k: float
    c: float
    d: float
    d_source: str
    rows_used: int
    batch_k: float
    batch_c: float
    notes: list[str] = field(default_factory=list)

    def as_dict(self, m: float) -> dict:
        zeta = self.c / (2.0 * np.sqrt(self.k * m)) if self.k > 0 else float("nan")
        return {
            "method": "eq. 2.17/2.18 backward finite differences, WRLS with forgetting factor 0.99 (eq. 2.19)",
            "k": self.k, "c": self.c, "d": self.d, "d_source": self.d_source,
            "zeta_rig": float(zeta), "rows_used": self.rows_used,
            "batch_least_squares": {"k": self.batch_k, "c": self.batch_c},
            "notes": list(self.notes),
        }


@njit(cache=True)
def _wrls(h, y, lam):
    n, p = h.shape
    w = np.zeros(p)
    pm = np.eye(p)
    ph = np.zeros(p)
    for i in range(n):
        den = lam
        for a in range(p):
            s = 0.0
            for b in range(p):
                s += pm[a, b] * h[i, b]
            ph[a] = s
            den += h[i, a] * s
        err = y[i]
        for a in range(p):
            err -= h[i, a] * w[a]
        for a in range(p):
            w[a] += ph[a] / den * err
        for a in range(p):
            for b in range(p):
                pm[a, b] = (pm[a, b] - ph[a] * ph[b] / den) / lam
    return w


def wrls(h: np.ndarray, y: np.ndarray, lam: float = LAMBDA) -> np.ndarray:
    """Recursive least squares with forgetting factor ``lam`` (eq. 2.19), w_0 = 0, P_0 = I.

    h : (n, p) regressor rows, y : (n,) targets. Returns the final w (p,).
    ``P_i = (P_{i-1} - P h^T h P / (lam + h P h^T)) / lam``,
    ``w_i = w_{i-1} + P_{i-1} h^T / (lam + h P_{i-1} h^T) (y_i - h w_{i-1})``.
    """
    return _wrls(np.ascontiguousarray(h, dtype=np.float64), np.ascontiguousarray(y, dtype=np.float64), float(lam))


def _lagged(v: np.ndarray) -> np.ndarray:
    """The piezo voltage that acted up to t_i: drive_v[i-1] (row i's drive is held after t_i)."""
    return np.concatenate([[v[0]], v[:-1]])


def thesis_identify(recs: list[tuple[np.ndarray, np.ndarray]], m: float, fs_hz: float,
                    settle: int, lam: float = LAMBDA) -> ThesisResult:
    """Thesis method on piezo-rig recordings, each a (x_m, drive_v) pair at ``fs_hz``.

    m : counter-mass, kg (from the model); settle : ticks after a drive change before a hold
    counts as settled. Returns k (N/m), c (N s/m), d (m/V) and the batch least-squares k, c.
    """
    delta = 1.0 / fs_hz
    nrec = len(recs)
    notes = []
    # -- eq. 2.17 with u = d V multiplied out, plus a laser zero per recording:
    #    y = w1 dx + w2 dV + w3 x + w4 V + w5_j  ->  d = -w4/w3, zero_j = -w5_j/w3
    blocks, targets, excited = [], [], []
    for j, (x, v) in enumerate(recs):
        vin = _lagged(v)
        b = np.zeros((len(x) - 2, 4 + nrec))
        b[:, 0] = x[2:] - x[1:-1]
        b[:, 1] = vin[2:] - vin[1:-1]
        b[:, 2] = x[2:]
        b[:, 3] = vin[2:]
        b[:, 4 + j] = 1.0
        blocks.append(b)
        targets.append(-(x[2:] - 2.0 * x[1:-1] + x[:-2]))
        excited.append(~settled_mask(v, settle)[2:])
    y = np.concatenate(targets)
    ex = np.concatenate(excited)
    w_ext = lstsq_tall(np.vstack(blocks), y)
    zeros = -w_ext[4:] / w_ext[2]
    d, d_source = float(-w_ext[3] / w_ext[2]), "regression [dx, dV, x, V, 1] (no two settled hold levels)"

    # -- better, when there are holds: d as the static gain of the settled samples
    rows, ys, levels, has = [], [], set(), np.zeros(nrec, dtype=bool)
    for j, (x, v) in enumerate(recs):
        s = settled_mask(v, settle)
        if s.any():
            has[j] = True
            levels.update(np.unique(v[s]).tolist())
            a = np.zeros((int(s.sum()), 1 + nrec))
            a[:, 0] = v[s]
            a[:, 1 + j] = 1.0
            rows.append(a)
            ys.append(x[s])
    if len(levels) >= 2:
        sol = lstsq_tall(np.vstack(rows), np.concatenate(ys))
        d, d_source = float(sol[0]), "static gain of the settled holds"
        zeros = np.where(has, sol[1:], zeros)

    # -- eq. 2.18 rows with u = d V
    h = []
    for j, (x, v) in enumerate(recs):
        xr = x - zeros[j]
        u = d * _lagged(v)
        h.append(np.column_stack([xr[2:] - xr[1:-1] - (u[2:] - u[1:-1]), xr[2:] - u[2:]]))
    h = np.vstack(h)
    # P_0 = I in scaled units: rows and targets divided by the rms of the rows
    scale = float(np.sqrt(np.mean(h ** 2))) or 1.0
    w = wrls(h[ex] / scale, y[ex] / scale, lam)
    wb = lstsq_tall(h, y)
    c = float(w[0] * m / delta)
    k = float(w[1] * m / delta ** 2)
    if c < 0:
        notes.append("negative damping: the backward differences of eq. 2.17 at omega*dt ~ "
                     "0.7 rad/sample turn the rig's poles unstable (see backward_difference_bias)")
    return ThesisResult(k=k, c=c, d=d, d_source=d_source, rows_used=int(ex.sum()),
                        batch_k=float(wb[1] * m / delta ** 2), batch_c=float(wb[0] * m / delta),
                        notes=notes)


def backward_difference_bias(k: float, c: float, m: float, fs_hz: float) -> dict:
    """What eq. 2.17 converges to on noiseless free ringing of a rig with true k, c (SI).

    The rig's continuous poles s solve m s^2 + c s + k = 0; sampled, p = exp(s Delta); the
    backward-difference model reads them as s' = (1 - 1/p) / Delta, i.e.
    k' = m |s'|^2 and c' = -2 m Re(s'). (The amplifier lag and the drive terms are left out:
    this is the bias of the homogeneous part alone.)
    """
    delta = 1.0 / fs_hz
    s = np.roots([m, c, k]).astype(complex)
    s0 = s[np.argmax(s.imag)] if np.any(s.imag != 0) else s[0]
    sp = (1.0 - np.exp(-s0 * delta)) / delta
    return {"k": float(m * abs(sp) ** 2), "c": float(-2.0 * m * sp.real),
            "omega_dt_rad": float(abs(s0) * delta)}
