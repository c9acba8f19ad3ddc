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

import re

import numpy as np

KIND_FIXED, KIND_EXP, KIND_INT, KIND_PY = 0, 1, 2, 3
MARKER = 0xFF  # never in ASCII output: where a Python-formatted field goes
_FMT_RE = re.compile(r"^%\.(\d+)([fe])$")

_kernels = None


def _compile():
    global _kernels
    if _kernels is None:
        from idmbench._csvfmt_kernels import P10, render

        _kernels = (render, P10)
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
