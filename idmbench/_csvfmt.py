"""Fast CSV rows, byte for byte what ``np.savetxt(fmt=[...], delimiter=",")`` writes.

The recording writer's column formats are printf conversions: ``%.Nf``, ``%.Ne`` and ``%d``
(see idmbench/recording.py). A compiled loop formats them into one byte buffer (about 10x
faster than savetxt's per-row Python ``%``). printf rounds the exact binary value to the nearest
decimal (ties to even); the loop scales in floating point, which is off by an ulp or two, so
every value whose scaled fraction lies within a few ulps of .5 (a possible tie), every
non-finite value and every value outside the fast path's range is formatted by Python's ``%``
instead (a few in a million), as is every column with another format (``%.9g`` ...). The result
is therefore identical to savetxt's, which tests/test_csv_format.py checks on random and edge
values.

numba is imported on first use (the CLI must start fast).
"""

from __future__ import annotations

import math
import re

import numpy as np

KIND_FIXED, KIND_EXP, KIND_INT, KIND_PY = 0, 1, 2, 3
MARKER = 0xFF  # never in ASCII output: where a Python-formatted field goes
_FMT_RE = re.compile(r"^%\.(\d+)([fe])$")

_kernels = None


def _compile():
    global _kernels
    if _kernels is not None:
        return _kernels
    from numba import njit

    # 10^k for k in [-350, 350], each correctly rounded (float("1e-5"), not 10.0 ** -5)
    p10 = np.array([float(f"1e{k}") for k in range(-350, 351)])
    off = 350

    @njit(cache=True)
    def _fixed_ok(x, prec, p10):
        # |x| 10^prec below 2^52 and its fraction not within a few ulps of .5
        if not np.isfinite(x):
            return False, 0
        v = abs(x) * p10[off + prec]
        if v >= 4.0e15:
            return False, 0
        f = v - np.floor(v)
        if abs(f - 0.5) <= 8.0 * 2.220446049250313e-16 * (v + 1.0):
            return False, 0
        return True, np.int64(np.floor(v + 0.5))

    @njit(cache=True)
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
        lo = p10[off + prec]
        hi = p10[off + prec + 1]
        m = a / p10[off + e - prec]
        while m < lo:
            e -= 1
            m = a / p10[off + e - prec]
        while m >= hi:
            e += 1
            m = a / p10[off + e - prec]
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

    @njit(cache=True)
    def _put_uint(buf, pos, n, width):
        # n >= 0 written in exactly `width` digits (zero padded), or its own length if width == 0
        if width == 0:
            width = 1
            t = n
            while t >= 10:
                t //= 10
                width += 1
        for i in range(width - 1, -1, -1):
            q = n // 10
            buf[pos + i] = 48 + (n - q * 10)
            n = q
        return pos + width

    @njit(cache=True)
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
                    pos = _put_uint(buf, pos, v, 0)
                elif k == KIND_FIXED:
                    x = fcols[src[j]][i]
                    prec = precs[j]
                    ok, nn = _fixed_ok(x, prec, p10)
                    if ok:
                        if np.signbit(x):
                            buf[pos] = 45
                            pos += 1
                        scale = np.int64(1)
                        for _ in range(prec):
                            scale *= 10
                        pos = _put_uint(buf, pos, nn // scale, 0)
                        if prec > 0:
                            buf[pos] = 46  # '.'
                            pos += 1
                            pos = _put_uint(buf, pos, nn % scale, prec)
                elif k == KIND_EXP:
                    x = fcols[src[j]][i]
                    prec = precs[j]
                    ok, nn, e = _exp_ok(x, prec, p10)
                    if ok:
                        if np.signbit(x):
                            buf[pos] = 45
                            pos += 1
                        scale = np.int64(1)
                        for _ in range(prec):
                            scale *= 10
                        pos = _put_uint(buf, pos, nn // scale, 1)
                        if prec > 0:
                            buf[pos] = 46
                            pos += 1
                            pos = _put_uint(buf, pos, nn % scale, prec)
                        buf[pos] = 101  # 'e'
                        buf[pos + 1] = 45 if e < 0 else 43
                        pos += 2
                        pos = _put_uint(buf, pos, abs(e), 2 if abs(e) < 100 else 3)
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

    _kernels = (render, p10)
    return _kernels


def _kind(fmt: str, col: np.ndarray) -> tuple[int, int]:
    m = _FMT_RE.match(fmt)
    if m and col.dtype.kind == "f" and int(m.group(1)) <= 15:
        return (KIND_FIXED if m.group(2) == "f" else KIND_EXP), int(m.group(1))
    if fmt == "%d" and col.dtype.kind in "iu" and (col.dtype.kind == "i" or col.dtype.itemsize < 8):
        return KIND_INT, 0
    return KIND_PY, 0


def format_rows(cols: list[np.ndarray], fmts: list[str]) -> bytes:
    """CSV rows (``\\n`` line ends, ``,`` between fields) of equal-length 1-D columns, each in
    its printf format: byte-identical to ``np.savetxt`` on an object table of the columns."""
    n = len(cols[0]) if cols else 0
    if n == 0:
        return b""
    render, p10 = _compile()
    kinds, precs, src = [], [], []
    floats, ints = [], []
    for c, f in zip(cols, fmts):
        k, p = _kind(f, c)
        kinds.append(k)
        precs.append(p)
        if k == KIND_INT:
            src.append(len(ints))
            ints.append(np.ascontiguousarray(c, dtype=np.int64))
        elif k in (KIND_FIXED, KIND_EXP):
            src.append(len(floats))
            floats.append(np.ascontiguousarray(c, dtype=np.float64))
        else:
            src.append(-1)
    # dummies keep the tuples non-empty (never indexed)
    fl = tuple(floats) if floats else (np.zeros(n),)
    it = tuple(ints) if ints else (np.zeros(n, dtype=np.int64),)
    buf, fi, fj = render(n, fl, it, np.array(kinds, dtype=np.int64), np.array(precs, dtype=np.int64),
                         np.array(src, dtype=np.int64), p10)
    out = buf.tobytes()
    if len(fi) == 0:
        return out
    # Python's % for the flagged fields, spliced in at the markers (in row-major order)
    # (on the Python scalars savetxt's object table holds: what .item() / .tolist() give)
    parts = out.split(bytes([MARKER]))
    fj_l = fj.tolist()
    counts = np.bincount(fj, minlength=len(cols))
    whole = {j: cols[j].tolist() for j in range(len(cols)) if counts[j] > n // 8}
    pieces = [parts[0]]
    for q, (i, j) in enumerate(zip(fi.tolist(), fj_l)):
        v = whole[j][i] if j in whole else cols[j][i].item()
        pieces.append((fmts[j] % v).encode())
        pieces.append(parts[q + 1])
    return b"".join(pieces)
