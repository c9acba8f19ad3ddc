"""Fast CSV rows, byte for byte what ``np.savetxt(fmt=[...], delimiter=",")`` writes.

The recording writer's column formats are printf conversions: ``%.Nf``, ``%.Ne`` and ``%d``
(see idmbench/recording.py). A compiled loop formats them into one byte buffer (about 10x
faster than savetxt's per-row Python ``%``). printf rounds the exact binary value to the nearest
decimal (ties to even); the loop scales in floating point, which is off by an ulp or two, so
every value whose scaled fraction lies within a few ulps of .5 (a possible tie), every
non-finite value and every value outside the fast path's range is formatted by Python's ``%``
instead (a few in a million), as is every column with another format (``%.9g`` ...). The result
is therefore identical to savetxt's, which tests/test_recording_speed.py checks on random and
edge values.

numba is imported on first use (the CLI must start fast).
"""

from __future__ import annotations

import re

import numpy as np

KIND_FIXED, KIND_EXP, KIND_INT, KIND_PY = 0, 1, 2, 3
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
        e = int(np.floor(np.log10(a)))
        lo = p10[off + prec]
        hi = p10[off + prec + 1]
        m = a / p10[off + e - prec]
        if m < lo:
            e -= 1
            m = a / p10[off + e - prec]
        elif m >= hi:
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
            buf[pos + i] = 48 + n % 10
            n //= 10
        return pos + width

    @njit(cache=True)
    def plan(fcols, kinds, precs, src, p10):
        """needs_python[i, j]: element (i, j) must be formatted by Python; also the bytes."""
        n = fcols.shape[0]
        ncol = kinds.shape[0]
        need = np.zeros((n, ncol), dtype=np.bool_)
        for i in range(n):
            for j in range(ncol):
                k = kinds[j]
                if k == KIND_FIXED:
                    ok, _ = _fixed_ok(fcols[i, src[j]], precs[j], p10)
                    need[i, j] = not ok
                elif k == KIND_EXP:
                    ok, _, _ = _exp_ok(fcols[i, src[j]], precs[j], p10)
                    need[i, j] = not ok
                elif k == KIND_PY:
                    need[i, j] = True
        return need

    @njit(cache=True)
    def render(fcols, icols, kinds, precs, src, need, pool, pool_off, p10):
        n = fcols.shape[0]
        ncol = kinds.shape[0]
        buf = np.empty(n * ncol * 28 + pool.shape[0] + n, dtype=np.uint8)
        pos = 0
        q = 0  # next pooled (Python-formatted) element
        for i in range(n):
            for j in range(ncol):
                if j > 0:
                    buf[pos] = 44  # ','
                    pos += 1
                k = kinds[j]
                if need[i, j]:
                    for b in range(pool_off[q], pool_off[q + 1]):
                        buf[pos] = pool[b]
                        pos += 1
                    q += 1
                elif k == KIND_INT:
                    v = icols[i, src[j]]
                    if v < 0:
                        buf[pos] = 45
                        pos += 1
                        v = -v
                    pos = _put_uint(buf, pos, v, 0)
                elif k == KIND_FIXED:
                    x = fcols[i, src[j]]
                    prec = precs[j]
                    _, nn = _fixed_ok(x, prec, p10)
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
                else:  # KIND_EXP
                    x = fcols[i, src[j]]
                    prec = precs[j]
                    _, nn, e = _exp_ok(x, prec, p10)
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
            buf[pos] = 10  # '\n'
            pos += 1
        return buf[:pos]

    _kernels = (plan, render, p10)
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
    plan, render, p10 = _compile()
    kinds, precs, src = [], [], []
    floats, ints = [], []
    for c, f in zip(cols, fmts):
        k, p = _kind(f, c)
        kinds.append(k)
        precs.append(p)
        if k == KIND_INT:
            src.append(len(ints))
            ints.append(c.astype(np.int64))
        elif k in (KIND_FIXED, KIND_EXP):
            src.append(len(floats))
            floats.append(c.astype(np.float64))
        else:
            src.append(-1)
    fcols = np.column_stack(floats) if floats else np.zeros((n, 0))
    icols = np.column_stack(ints) if ints else np.zeros((n, 0), dtype=np.int64)
    kinds_a = np.array(kinds, dtype=np.int64)
    precs_a = np.array(precs, dtype=np.int64)
    src_a = np.array(src, dtype=np.int64)
    need = plan(fcols, kinds_a, precs_a, src_a, p10)
    # Python's % for the flagged elements, in row-major order (the order render consumes them)
    rows_idx, cols_idx = np.nonzero(need)
    objs = {}
    pieces = []
    for i, j in zip(rows_idx.tolist(), cols_idx.tolist()):
        if j not in objs:
            o = np.empty(n, dtype=object)
            o[:] = cols[j]  # the very objects savetxt's object table would hold
            objs[j] = o
        pieces.append((fmts[j] % objs[j][i]).encode())
    pool = np.frombuffer(b"".join(pieces), dtype=np.uint8) if pieces else np.zeros(0, dtype=np.uint8)
    pool_off = np.zeros(len(pieces) + 1, dtype=np.int64)
    if pieces:
        np.cumsum([len(p) for p in pieces], out=pool_off[1:])
    return render(fcols, icols, kinds_a, precs_a, src_a, need, pool, pool_off, p10).tobytes()
