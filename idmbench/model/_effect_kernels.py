"""Compiled tick loops of the drive-chain effects (idmbench.model.effects).

Kept apart so that importing the effect classes (every CLI start-up does, through the device
profile) does not import numba (~0.25 s); the operators import this module on first call.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def slew(v, cur, s):
    out = np.empty(len(v))
    for i in range(len(v)):
        t = v[i]
        cur = min(t, cur + s) if t >= cur else max(t, cur - s)
        out[i] = cur
    return out, cur


@njit(cache=True)
def play(v, z, r, eta):
    out = np.empty(len(v))
    n = len(z)
    for i in range(len(v)):
        acc = 0.0
        for j in range(n):
            zj = max(z[j], v[i] - r[j])
            zj = min(zj, v[i] + r[j])
            z[j] = zj
            acc += zj
        out[i] = (1 - eta) * v[i] + eta * acc / n
    return out


@njit(cache=True)
def creep(v, w, a, g):
    """v plus the creep: relaxations w[j] (V) toward v at rates a[j] per tick, weighted g[j]."""
    out = np.empty(len(v))
    for i in range(len(v)):
        acc = 0.0
        for j in range(len(w)):
            acc += g[j] * w[j]
        out[i] = v[i] + acc
        for j in range(len(w)):
            w[j] += a[j] * (v[i] - w[j])
    return out



@njit(cache=True)
def creep_instants(v, w, a, g):
    """The creep of :func:`creep` at the tick instants 0..n (V): e[i] is what creep adds over
    tick i at its start, e[n] the value after the last tick (the next chunk's e[0])."""
    out = np.empty(len(v) + 1)
    for i in range(len(v)):
        acc = 0.0
        for j in range(len(w)):
            acc += g[j] * w[j]
        out[i] = acc
        for j in range(len(w)):
            w[j] += a[j] * (v[i] - w[j])
    acc = 0.0
    for j in range(len(w)):
        acc += g[j] * w[j]
    out[len(v)] = acc
    return out
