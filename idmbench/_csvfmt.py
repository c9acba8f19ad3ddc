"""Fast CSV rows, byte for byte what ``np.savetxt(fmt=[...], delimiter=",")`` writes.

The recording writer's column formats are printf conversions: ``%.Nf``, ``%.Ne`` and ``%d``
(see idmbench/recording.py). A compiled loop formats them into one byte buffer (about 20x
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
FIELD_BYTES = 25
"""Upper bound of one formatted field of the compiled kinds and its separator."""
_FMT_RE = re.compile(r"^%\.(\d+)([fe])$")

_kernels = None


def _compile():
    global _kernels
    if _kernels is None:
        from idmbench._csvfmt_kernels import render

        _kernels = render
    return _kernels


def _kind(fmt: str, col: np.ndarray) -> tuple[int, int]:
    m = _FMT_RE.match(fmt)
    if m and col.dtype.kind == "f" and int(m.group(1)) <= 15:
        return (KIND_FIXED if m.group(2) == "f" else KIND_EXP), int(m.group(1))
    if fmt == "%d" and col.dtype.kind in "iu" and (col.dtype.kind == "i" or col.dtype.itemsize < 8):
        return KIND_INT, 0
    return KIND_PY, 0


class RowFormatter:
    """Formats blocks of rows of fixed columns (their formats and dtypes) into one reused buffer.

    :meth:`format` returns a view of that buffer: valid until the next call (write it out first).
    """

    def __init__(self, fmts: list[str], dtypes: list[np.dtype]):
        self.fmts = list(fmts)
        kinds = [_kind(f, np.empty(0, dtype=d)) for f, d in zip(fmts, dtypes)]
        self._kinds = np.array([k for k, _ in kinds], dtype=np.int64)
        self._precs = np.array([p for _, p in kinds], dtype=np.int64)
        self._float_cols = [j for j, (k, _) in enumerate(kinds) if k in (KIND_FIXED, KIND_EXP)]
        self._int_cols = [j for j, (k, _) in enumerate(kinds) if k == KIND_INT]
        src = np.full(len(kinds), -1, dtype=np.int64)
        src[self._float_cols] = np.arange(len(self._float_cols))
        src[self._int_cols] = np.arange(len(self._int_cols))
        self._src = src
        self._out = np.empty(0, dtype=np.uint8)
        self._fl = np.empty(0)
        self._it = np.empty(0, dtype=np.int64)
        self._flags = np.empty((2, 0), dtype=np.int64)

    def _scratch(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        # flat buffers reused across blocks, viewed C-contiguous (n_columns, n): one compiled
        # signature whatever the block length
        nf, ni = len(self._float_cols), len(self._int_cols)
        if len(self._fl) < nf * n:
            self._fl = np.empty(nf * n)
        if len(self._it) < ni * n:
            self._it = np.empty(ni * n, dtype=np.int64)
        need = n * (FIELD_BYTES * len(self.fmts) + 1)
        if len(self._out) < need:
            self._out = np.empty(need, dtype=np.uint8)
        if self._flags.shape[1] < n * len(self.fmts):
            self._flags = np.empty((2, n * len(self.fmts)), dtype=np.int64)
        return self._fl[:nf * n].reshape(nf, n), self._it[:ni * n].reshape(ni, n)

    def format(self, cols: list[np.ndarray]) -> memoryview:
        """CSV rows (``\\n`` line ends, ``,`` between fields) of equal-length 1-D columns."""
        n = len(cols[0]) if cols else 0
        if n == 0:
            return memoryview(b"")
        render = _compile()
        fl, it = self._scratch(n)
        for s, j in enumerate(self._float_cols):
            fl[s] = cols[j]
        for s, j in enumerate(self._int_cols):
            it[s] = cols[j]
        end, nflag = render(self._out, self._flags, fl, it, self._kinds, self._precs, self._src)
        view = memoryview(self._out)[:end]
        if nflag == 0:
            return view
        return memoryview(self._splice(bytes(view), cols, self._flags[0, :nflag], self._flags[1, :nflag]))

    def _splice(self, out: bytes, cols: list[np.ndarray], fi: np.ndarray, fj: np.ndarray) -> bytes:
        # Python's % for the flagged fields, spliced in at the markers (in row-major order)
        # (on the Python scalars savetxt's object table holds: what .item() / .tolist() give)
        n = len(cols[0])
        parts = out.split(bytes([MARKER]))
        counts = np.bincount(fj, minlength=len(cols))
        whole = {j: cols[j].tolist() for j in range(len(cols)) if counts[j] > n // 8}
        pieces = [parts[0]]
        for q, (i, j) in enumerate(zip(fi.tolist(), fj.tolist())):
            v = whole[j][i] if j in whole else cols[j][i].item()
            pieces.append((self.fmts[j] % v).encode())
            pieces.append(parts[q + 1])
        return b"".join(pieces)


def format_rows(cols: list[np.ndarray], fmts: list[str]) -> bytes:
    """CSV rows (``\\n`` line ends, ``,`` between fields) of equal-length 1-D columns, each in
    its printf format: byte-identical to ``np.savetxt`` on an object table of the columns."""
    cols = [np.asarray(c) for c in cols]
    return bytes(RowFormatter(fmts, [c.dtype for c in cols]).format(cols))
