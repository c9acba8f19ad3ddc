"""Compiled loops of idmbench._csvfmt (imported on first use: numba costs start-up time).

One pass over a block of rows writes every field into one byte buffer: digits two at a time
from a table of digit pairs, by integer division by the constants 10 and 100 only (no digit
counting by division, no per-digit division by a variable). The float-to-integer step is
printf's rounding done in floating point, guarded (see idmbench/_csvfmt.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from idmbench._csvfmt import KIND_EXP, KIND_FIXED, KIND_INT, MARKER

OFF = 350
"""P10[OFF + k] = 10^k, k in [-350, 350]."""
P10 = np.array([float(f"1e{k}") for k in range(-OFF, OFF + 1)])
"""Powers of ten, each correctly rounded (float("1e-5"), not 10.0 ** -5)."""
P10I = np.array([10**k for k in range(19)], dtype=np.int64)
"""Integer powers of ten, 10^0 .. 10^18."""
DIGIT_PAIRS = np.frombuffer(b"".join(b"%02d" % k for k in range(100)), dtype=np.uint8).copy()
"""ASCII of 00, 01, ..., 99: the two digits of k at [2k], [2k + 1]."""
INT64_MIN = -(2**63)


@njit(cache=True, inline="always")
def _fixed_ok(x, prec):
    # (ok, round(|x| 10^prec)): |x| 10^prec below 4e15 and its fraction not within a few ulps of .5
    if not np.isfinite(x):
        return False, 0
    v = abs(x) * P10[OFF + prec]
    if v >= 4.0e15:
        return False, 0
    f = v - np.floor(v)
    if abs(f - 0.5) <= 8.0 * 2.220446049250313e-16 * (v + 1.0):
        return False, 0
    return True, np.int64(np.floor(v + 0.5))


@njit(cache=True, inline="always")
def _exp_ok(x, prec, e_guess):
    """(ok, mantissa digits as an integer of exactly prec+1 digits, decimal exponent).

    ``e_guess``: the exponent to try first (the column's previous one: neighbouring values
    mostly share it), else one from the binary exponent."""
    if not np.isfinite(x):
        return False, 0, 0
    a = abs(x)
    if a == 0.0:
        return True, 0, 0
    if a < 1e-290 or a > 1e290:
        return False, 0, 0
    lo = P10[OFF + prec]
    hi = P10[OFF + prec + 1]
    e = e_guess
    m = a * P10[OFF + prec - e]  # within ~1 ulp of the exact quotient, as a / 10^(e - prec)
    if not (lo <= m < hi):
        e = int(np.floor((math.frexp(a)[1] - 1) * 0.30102999566398120))  # off by 1 at most
        m = a * P10[OFF + prec - e]
        while m < lo:
            e -= 1
            m = a * P10[OFF + prec - e]
        while m >= hi:
            e += 1
            m = a * P10[OFF + prec - e]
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
def _ndigits(v, at_least):
    """Decimal digits of v >= 0, at least ``at_least`` (1..19): comparisons, no division."""
    nd = at_least
    while nd < 19 and v >= P10I[nd]:
        nd += 1
    return nd


@njit(cache=True, inline="always")
def _put_digits(buf, end, v, nd, prec):
    """v >= 0 as nd decimal digits (zero padded) ending just before ``end``, with a '.' before
    the last prec digits (none when prec is 0), written right to left two digits at a time.

    (Writes only: a helper returning a tuple, or taking the table as an argument, compiles to
    code 2-4x slower here.)"""
    p = end
    k = prec
    while k >= 2:
        q = v // 100
        r = (v - q * 100) * 2
        buf[p - 2] = DIGIT_PAIRS[r]
        buf[p - 1] = DIGIT_PAIRS[r + 1]
        p -= 2
        v = q
        k -= 2
    if k == 1:
        q = v // 10
        buf[p - 1] = 48 + (v - q * 10)
        p -= 1
        v = q
    if prec > 0:
        p -= 1
        buf[p] = 46  # '.'
    k = nd - prec
    while k >= 2:
        q = v // 100
        r = (v - q * 100) * 2
        buf[p - 2] = DIGIT_PAIRS[r]
        buf[p - 1] = DIGIT_PAIRS[r + 1]
        p -= 2
        v = q
        k -= 2
    if k == 1:
        buf[p - 1] = 48 + v % 10


@njit(cache=True, nogil=True)
def render(out, flags, fcols, icols, kinds, precs, src):
    """Rows of the columns into ``out`` (uint8, at least 25 bytes a field, no check here):
    ``fcols`` (n_float, n) float64 and ``icols`` (n_int, n) int64 by ``src[j]``, column j of
    kind ``kinds[j]`` and precision ``precs[j]``.

    ``flags`` (2, n * n_columns) int64 receives the row and column of each field Python must
    format (MARKER stands in ``out`` for it). Returns (bytes written, fields flagged).
    (Fixed-size scratch from the caller: an array grown in the loop costs reference counting
    on every field.)"""
    ncol = kinds.shape[0]
    n = fcols.shape[1]
    nflag = 0
    pos = 0
    last_e = np.zeros(ncol, dtype=np.int64)
    for i in range(n):
        for j in range(ncol):
            k = kinds[j]
            ok = True
            if k == KIND_INT:
                v = icols[src[j], i]
                if v < 0:
                    if v == INT64_MIN:
                        ok = False
                    else:
                        out[pos] = 45  # '-'
                        pos += 1
                        v = -v
                if ok:
                    nd = _ndigits(v, 1)
                    _put_digits(out, pos + nd, v, nd, 0)
                    pos += nd
            elif k == KIND_FIXED:
                x = fcols[src[j], i]
                prec = precs[j]
                ok, nn = _fixed_ok(x, prec)
                if ok:
                    if np.signbit(x):
                        out[pos] = 45
                        pos += 1
                    nd = _ndigits(nn, prec + 1)
                    pos += nd + (1 if prec > 0 else 0)
                    _put_digits(out, pos, nn, nd, prec)
            elif k == KIND_EXP:
                x = fcols[src[j], i]
                prec = precs[j]
                ok, nn, e = _exp_ok(x, prec, last_e[j])
                if ok:
                    last_e[j] = e
                    if np.signbit(x):
                        out[pos] = 45
                        pos += 1
                    pos += prec + 1 + (1 if prec > 0 else 0)  # nn has prec + 1 digits
                    _put_digits(out, pos, nn, prec + 1, prec)
                    out[pos] = 101  # 'e'
                    if e < 0:
                        out[pos + 1] = 45
                        e = -e
                    else:
                        out[pos + 1] = 43
                    ne = 3 if e >= 100 else 2
                    pos += 2 + ne
                    _put_digits(out, pos, e, ne, 0)
            else:
                ok = False
            if not ok:
                out[pos] = MARKER
                pos += 1
                flags[0, nflag] = i
                flags[1, nflag] = j
                nflag += 1
            out[pos] = 44  # ','
            pos += 1
        out[pos - 1] = 10  # the row's last ',' becomes its '\n'
    return pos, nflag
