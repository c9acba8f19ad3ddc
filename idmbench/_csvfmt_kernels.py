"""Compiled loops of idmbench._csvfmt (imported on first use: numba costs start-up time)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from idmbench._csvfmt import KIND_EXP, KIND_FIXED, KIND_INT, MARKER

OFF = 350
"""p10[OFF + k] = 10^k, k in [-350, 350]."""
P10 = np.array([float(f"1e{k}") for k in range(-OFF, OFF + 1)])
"""Powers of ten, each correctly rounded (float("1e-5"), not 10.0 ** -5)."""


@njit(cache=True, inline="always")
def _fixed_ok(x, prec, p10):
    # |x| 10^prec below 2^52 and its fraction not within a few ulps of .5
    if not np.isfinite(x):
        return False, 0
    v = abs(x) * p10[OFF + prec]
    if v >= 4.0e15:
        return False, 0
    f = v - np.floor(v)
    if abs(f - 0.5) <= 8.0 * 2.220446049250313e-16 * (v + 1.0):
        return False, 0
    return True, np.int64(np.floor(v + 0.5))

@njit(cache=True, inline="always")
def _exp_ok(x, prec, p10):
    # (ok, mantissa digits as an integer of prec+1 digits, decimal exponent)
    if not np.isfinite(x):
        return False, 0, 0
    a = abs(x)
    if a == 0.0:
        return True, 0, 0
    if a < 1e-290 or a > 1e290:
        return False, 0, 0
    e = int(np.floor((math.frexp(a)[1] - 1) * 0.30102999566398120))  # off by 1 at most
    lo = p10[OFF + prec]
    hi = p10[OFF + prec + 1]
    m = a / p10[OFF + e - prec]
    while m < lo:
        e -= 1
        m = a / p10[OFF + e - prec]
    while m >= hi:
        e += 1
        m = a / p10[OFF + e - prec]
    if not (lo * 0.999999 <= m < hi * 1.000001):
        return False, 0, 0
    f = m - np.floor(m)
    if abs(f - 0.5) <= 16.0 * 2.220446049250313e-16 * m:
        return False, 0, 0
    n = np.int64(np.floor(m + 0.5))
    if n >= np.int64(hi):
        n //= 10
        e += 1
    return True, n, e

@njit(cache=True, inline="always")
def _put_digits(buf, pos, n, min_digits, dot_at):
    """n >= 0 in decimal, zero padded to min_digits, with '.' before its last dot_at digits
    (dot_at 0: none); written right to left, dividing only by the constant 10."""
    nd = 1
    t = n
    while t >= 10:
        t //= 10
        nd += 1
    if nd < min_digits:
        nd = min_digits
    end = pos + nd + (1 if dot_at > 0 else 0)
    p = end - 1
    for k in range(nd):
        if k == dot_at and dot_at > 0:
            buf[p] = 46  # '.'
            p -= 1
        q = n // 10
        buf[p] = 48 + (n - q * 10)
        n = q
        p -= 1
    return end

@njit(cache=True, nogil=True)
def render(n, fcols, icols, kinds, precs, src, p10):
    """(bytes with MARKER where Python must format, flagged row and column indices)."""
    ncol = kinds.shape[0]
    buf = np.empty(n * ncol * 28 + n, dtype=np.uint8)
    flag_i = np.empty(16, dtype=np.int64)
    flag_j = np.empty(16, dtype=np.int64)
    nflag = 0
    pos = 0
    for i in range(n):
        for j in range(ncol):
            if j > 0:
                buf[pos] = 44  # ','
                pos += 1
            k = kinds[j]
            ok = True
            if k == KIND_INT:
                v = icols[src[j]][i]
                if v < 0:
                    buf[pos] = 45
                    pos += 1
                    v = -v
                pos = _put_digits(buf, pos, v, 1, 0)
            elif k == KIND_FIXED:
                x = fcols[src[j]][i]
                prec = precs[j]
                ok, nn = _fixed_ok(x, prec, p10)
                if ok:
                    if np.signbit(x):
                        buf[pos] = 45
                        pos += 1
                    pos = _put_digits(buf, pos, nn, prec + 1, prec)
            elif k == KIND_EXP:
                x = fcols[src[j]][i]
                prec = precs[j]
                ok, nn, e = _exp_ok(x, prec, p10)
                if ok:
                    if np.signbit(x):
                        buf[pos] = 45
                        pos += 1
                    pos = _put_digits(buf, pos, nn, prec + 1, prec)
                    buf[pos] = 101  # 'e'
                    buf[pos + 1] = 45 if e < 0 else 43
                    pos = _put_digits(buf, pos + 2, abs(e), 2, 0)
            else:
                ok = False
            if not ok:
                buf[pos] = MARKER
                pos += 1
                if nflag == flag_i.shape[0]:
                    flag_i = np.concatenate((flag_i, np.empty(nflag, dtype=np.int64)))
                    flag_j = np.concatenate((flag_j, np.empty(nflag, dtype=np.int64)))
                flag_i[nflag] = i
                flag_j[nflag] = j
                nflag += 1
        buf[pos] = 10  # '\n'
        pos += 1
    return buf[:pos], flag_i[:nflag], flag_j[:nflag]
