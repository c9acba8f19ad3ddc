"""Fixed-step RK4 of the 1-D stick-slip plant, compiled: the speed reference of plant_speed.py.

The same algorithm as the independent reference of tests/test_plant.py (``reference_rk4``):
original coordinates (x1, v1, x2, v2, Va), ``nsub`` fixed RK4 steps per tick, the event
(v1 changes sign while sliding, Fnet leaves the static band while stuck) tested after every
step and located by bisection on the step length (``bisect`` halvings), v1 set to 0 at the
switch. It shares no code with idmbench.model; nominal Coulomb friction with the optional
slider forces of SliderForces (kinetic/static per direction, f_ext, viscous, cable).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _deriv(y, vc, mode, p, out):
    big_m, m, k, c, d, tau, fk_pos, fk_neg, b, kc, x0, fext = (p[0], p[1], p[2], p[3], p[4],
                                                               p[5], p[6], p[7], p[10], p[11],
                                                               p[12], p[13])
    x1, v1, x2, v2, va = y[0], y[1], y[2], y[3], y[4]
    ldot = d * (vc - va) / tau
    fp = k * (x2 - x1 - d * va) + c * (v2 - v1 - ldot)
    if mode == 0:
        out[0] = 0.0
        out[1] = 0.0
    else:
        fk = fk_pos if mode > 0 else -fk_neg
        out[0] = v1
        out[1] = (fp + fext - kc * (x1 - x0) - b * v1 - fk) / big_m
    out[2] = v2
    out[3] = -fp / m
    out[4] = (vc - va) / tau


@njit(cache=True)
def _rk4(y, vc, mode, s, p, out, k1, k2, k3, k4, tmp):
    _deriv(y, vc, mode, p, k1)
    for i in range(5):
        tmp[i] = y[i] + 0.5 * s * k1[i]
    _deriv(tmp, vc, mode, p, k2)
    for i in range(5):
        tmp[i] = y[i] + 0.5 * s * k2[i]
    _deriv(tmp, vc, mode, p, k3)
    for i in range(5):
        tmp[i] = y[i] + s * k3[i]
    _deriv(tmp, vc, mode, p, k4)
    for i in range(5):
        out[i] = y[i] + s / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def _fnet(y, vc, p):
    k, c, d, tau, kc, x0, fext = p[2], p[3], p[4], p[5], p[11], p[12], p[13]
    ldot = d * (vc - y[4]) / tau
    return k * (y[2] - y[0] - d * y[4]) + c * (y[3] - y[1] - ldot) + fext - kc * (y[0] - x0)


@njit(cache=True)
def _event(y, vc, mode, p):
    if mode == 0:
        f = _fnet(y, vc, p)
        return f > p[8] or f < -p[9]
    return mode * y[1] < 0.0


@njit(cache=True)
def _mode_at_rest(y, vc, p):
    f = _fnet(y, vc, p)
    if f > p[8]:
        return 1
    if f < -p[9]:
        return -1
    return 0


@njit(cache=True)
def run_rk4(drive, fs, nsub, bisect, p):
    """x1 at the start of each tick (m); p from :func:`pack`."""
    dt = 1.0 / fs
    h = dt / nsub
    y = np.zeros(5)
    yn = np.zeros(5)
    yt = np.zeros(5)
    k1, k2, k3, k4, tmp = np.zeros(5), np.zeros(5), np.zeros(5), np.zeros(5), np.zeros(5)
    out = np.empty(drive.shape[0])
    mode = _mode_at_rest(y, 0.0, p)
    for i in range(drive.shape[0]):
        vc = drive[i]
        out[i] = y[0]
        if mode == 0:
            mode = _mode_at_rest(y, vc, p)
        left = dt
        while left > 1e-3 * h:
            s = min(h, left)
            _rk4(y, vc, mode, s, p, yn, k1, k2, k3, k4, tmp)
            if not _event(yn, vc, mode, p):
                y[:] = yn
                left -= s
                continue
            lo, hi = 0.0, s
            for _ in range(bisect):
                mid = 0.5 * (lo + hi)
                _rk4(y, vc, mode, mid, p, yt, k1, k2, k3, k4, tmp)
                if _event(yt, vc, mode, p):
                    hi = mid
                else:
                    lo = mid
            _rk4(y, vc, mode, hi, p, yn, k1, k2, k3, k4, tmp)
            y[:] = yn
            left -= hi
            y[1] = 0.0
            if mode == 0:
                mode = 1 if _fnet(y, vc, p) > 0 else -1
            else:
                mode = _mode_at_rest(y, vc, p)
    return out


def pack(params, forces=None) -> np.ndarray:
    """Parameter vector of run_rk4 from PlantParams (+ SliderForces or None)."""
    mu = params.mu
    n_f = (params.M + params.m) * params.g
    kp = mu if forces is None or forces.mu_k_pos is None else forces.mu_k_pos
    kn = mu if forces is None or forces.mu_k_neg is None else forces.mu_k_neg
    sp = kp if forces is None or forces.mu_s_pos is None else forces.mu_s_pos
    sn = kn if forces is None or forces.mu_s_neg is None else forces.mu_s_neg
    tau = 1.0 / (2.0 * math.pi * params.amp_cutoff_hz)
    f = forces
    return np.array([params.M, params.m, params.k, params.c, params.d, tau, kp * n_f, kn * n_f,
                     sp * n_f, sn * n_f,
                     0.0 if f is None else f.viscous_n_s_per_m,
                     0.0 if f is None else f.cable_n_per_m,
                     0.0 if f is None else f.cable_x0_m,
                     0.0 if f is None else f.f_ext_n])
