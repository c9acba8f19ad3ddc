"""Parameter covariance from the Jacobian and the residuals of a least-squares fit.

Two estimates, both reported:

* ``white``: s^2 (J^T J)^-1 with s^2 = RSS / (n - p), right when the residuals are independent
  with equal variance (the interferometer's few nm of noise, dithering its quantisation).
* ``hac``: Newey-West (Bartlett-weighted) sandwich (J^T J)^-1 S (J^T J)^-1 with
  S = sum over lags |l| <= L of w_l sum_t g_t g_{t-l}^T, g_t = J_t r_t, per recording. It stays
  right when the residuals are correlated over up to ~L ticks (quantisation of a slow or held
  signal, a little model error that rings with the plant) and is the one quoted as stderr.

Neither covers systematic model error (a bias does not average out): compare the fit's rms to
the noise floor before trusting either.
"""

from __future__ import annotations

import numpy as np


def covariance(jac: np.ndarray, resid: np.ndarray, segments: list[tuple[int, int]],
               max_lag: int) -> tuple[np.ndarray, np.ndarray]:
    """(white, hac) covariance matrices of the parameters.

    jac : (n, p) d(model)/d(parameter) (sign irrelevant), resid : (n,) residuals,
    segments : (start, stop) row ranges of the separate recordings (no lag crosses them),
    max_lag : Bartlett bandwidth L, rows.
    """
    n, p = jac.shape
    # columns differ by ~14 orders of magnitude (k in N/m, d in m/V): equilibrate first
    norms = np.linalg.norm(jac, axis=0)
    norms[norms == 0] = 1.0
    jac = jac / norms
    jtj = np.einsum("ij,ik->jk", jac, jac)  # einsum: no BLAS threads (see rig.py)
    jtj_inv = np.linalg.pinv(jtj)
    dof = max(1, n - p)
    s2 = float(np.einsum("i,i->", resid, resid)) / dof
    white = s2 * jtj_inv
    meat = _bartlett_meat(jac * resid[:, None], segments, max_lag)
    hac = jtj_inv @ meat @ jtj_inv * (n / dof)
    scale = np.outer(norms, norms)
    return white / scale, hac / scale


def _bartlett_meat(g: np.ndarray, segments: list[tuple[int, int]], max_lag: int) -> np.ndarray:
    """sum over segments and lags |l| <= L of (1 - |l| / (L + 1)) sum_t g_t g_{t-l}^T, (p, p).

    The Bartlett weights are the overlap of two windows of L + 1 rows: with h_t the sum of the
    (zero-padded) g over rows t .. t + L, sum_t h_t h_t^T counts each pair of rows l apart
    L + 1 - l times. So one product of the window sums, (L + 1) x cheaper than a product per lag
    (the same value up to rounding; tests/test_ident.py)."""
    p = g.shape[1]
    meat = np.zeros((p, p))
    box = np.ones(max_lag + 1)
    for a, b in segments:
        # the full convolution is the window sums of the zero-padded segment (direct sums: no cancellation)
        h = np.stack([np.convolve(g[a:b, j], box) for j in range(p)], axis=1)
        meat += np.einsum("ij,ik->jk", h, h)  # einsum: no BLAS threads (see rig.py)
    return meat / (max_lag + 1.0)


def autocorr_time(resid: np.ndarray, segments: list[tuple[int, int]], max_lag: int) -> float:
    """Integrated autocorrelation time of the residuals, ticks (1 for white noise).

    tau = 1 + 2 sum_{l=1..L} (1 - l/(L+1)) rho_l, pooled over the recordings; the variance of a
    mean is tau times what independent samples would give.
    """
    num = np.zeros(max_lag + 1)
    for a, b in segments:
        r = resid[a:b] - np.mean(resid[a:b])
        for lag in range(0, min(max_lag, b - a - 1) + 1):
            num[lag] += float(np.einsum("i,i->", r[lag:], r[: len(r) - lag]))
    if num[0] <= 0:
        return 1.0
    rho = num / num[0]
    w = 1.0 - np.arange(max_lag + 1) / (max_lag + 1.0)
    return float(max(1.0, 1.0 + 2.0 * np.sum(w[1:] * rho[1:])))


def lstsq_tall(a: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least squares for a tall, narrow design (n >> p) by equilibrated normal equations.

    einsum instead of LAPACK/BLAS on purpose: OpenBLAS starts its threads for a long dot
    product, and on this busy 2-core machine a 20,000-element one cost 1.6-10 ms instead of
    3 us (see idmbench/ident/_blas.py).
    """
    norms = np.sqrt(np.einsum("ij,ij->j", a, a))
    norms[norms == 0] = 1.0
    an = a / norms
    gram = np.einsum("ij,ik->jk", an, an)
    rhs = np.einsum("ij,i->j", an, y)
    return np.linalg.lstsq(gram, rhs, rcond=1e-13)[0] / norms
