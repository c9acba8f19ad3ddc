"""Compiled tick loops of the other forms of the drive effects (Bouc-Wen hysteresis,
exponential and direction-dependent creep; idmbench.model.effects).

Apart from the effect classes, like _effect_kernels, so that importing them does not import
numba; the operators import this module on first call.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def bw_segment(h, du, s, alpha, beta, gamma):
    """Bouc-Wen state after the voltage moves |dv| = du in direction s (exact in v).

    dh/du = s alpha - (beta + gamma s sgn h) h: linear in h on each side of h = 0, so the
    solution is an exponential relaxation in the travelled voltage u; a crossing of h = 0 is
    located and the rest done with the other side's rate.
    """
    for _ in range(2):
        side = 1.0 if h * s > 0 or (h == 0.0 and alpha > 0) else -1.0
        lam = beta + gamma * side
        if abs(lam) < 1e-12:
            hn = h + s * alpha * du
        else:
            heq = s * alpha / lam
            hn = heq + (h - heq) * math.exp(-lam * du)
        if h * hn < 0.0 and abs(lam) >= 1e-12:
            # crosses zero: travel to h = 0, then continue on the other side
            heq = s * alpha / lam
            u0 = math.log((h - heq) / (0.0 - heq)) / lam
            if 0.0 < u0 < du:
                du -= u0
                h = 0.0
                continue
        return hn
    return h


@njit(cache=True)
def bouc_wen(v, state, alpha, beta, gamma):
    out = np.empty(len(v))
    prev, h = state[0], state[1]
    for i in range(len(v)):
        dv = v[i] - prev
        if dv != 0.0:
            h = bw_segment(h, abs(dv), 1.0 if dv > 0 else -1.0, alpha, beta, gamma)
        prev = v[i]
        out[i] = v[i] - h
    state[0], state[1] = prev, h
    return out


@njit(cache=True)
def lag_by_direction(v, state, a_up, g_up, a_dn, g_dn):
    """Creep by direction: the voltage risen so far (U) and fallen so far (D, negative) each
    feed a first-order lag; the piezo sees v + g_up lag(U) + g_dn lag(D)."""
    out = np.empty(len(v))
    prev, up, dn, wu, wd = state[0], state[1], state[2], state[3], state[4]
    for i in range(len(v)):
        dv = v[i] - prev
        if dv > 0:
            up += dv
        else:
            dn += dv
        prev = v[i]
        out[i] = v[i] + g_up * wu + g_dn * wd
        wu += a_up * (up - wu)
        wd += a_dn * (dn - wd)
    state[0], state[1], state[2], state[3], state[4] = prev, up, dn, wu, wd
    return out


@njit(cache=True)
def two_lags(v, w, a1, g1, a2, g2):
    out = np.empty(len(v))
    for i in range(len(v)):
        out[i] = v[i] + g1 * w[0] + g2 * w[1]
        w[0] += a1 * (v[i] - w[0])
        w[1] += a2 * (v[i] - w[1])
    return out


@njit(cache=True)
def lag_by_direction_instants(v, state, a_up, g_up, a_dn, g_dn):
    """The creep of :func:`lag_by_direction` at the tick instants 0..n (V, n + 1 values)."""
    out = np.empty(len(v) + 1)
    prev, up, dn, wu, wd = state[0], state[1], state[2], state[3], state[4]
    for i in range(len(v)):
        dv = v[i] - prev
        if dv > 0:
            up += dv
        else:
            dn += dv
        prev = v[i]
        out[i] = g_up * wu + g_dn * wd
        wu += a_up * (up - wu)
        wd += a_dn * (dn - wd)
    out[len(v)] = g_up * wu + g_dn * wd
    state[0], state[1], state[2], state[3], state[4] = prev, up, dn, wu, wd
    return out


@njit(cache=True)
def two_lags_instants(v, w, a1, g1, a2, g2):
    """The creep of :func:`two_lags` at the tick instants 0..n (V, n + 1 values)."""
    out = np.empty(len(v) + 1)
    for i in range(len(v)):
        out[i] = g1 * w[0] + g2 * w[1]
        w[0] += a1 * (v[i] - w[0])
        w[1] += a2 * (v[i] - w[1])
    out[len(v)] = g1 * w[0] + g2 * w[1]
    return out
