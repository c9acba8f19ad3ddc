"""The compiled CSV row formatter (idmbench/_csvfmt.py) is byte-identical to np.savetxt."""

from __future__ import annotations

import numpy as np
import pytest

from idmbench._csvfmt import format_rows
from idmbench.recording import (COLUMN_FORMATS, RecordingWriter, _format_rows,
                                _format_rows_savetxt, read_recording)

N = 20_000


def _edge_floats(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random magnitudes over many decades, and the values printf rounding is delicate on."""
    x = rng.normal(0.0, 1.0, n) * 10.0 ** rng.integers(-14, 6, n)
    edges = [0.0, -0.0, 5e-7, -5e-7, 1.5e-5, 2.5e-5, 0.125, -0.125, 0.5, 1.5, 2.5, 1e-300, -1e-300,
             5e-324, 9.9999995e-6, 9.99999949e-6, 9.9999996e-6, -1e-9, 1e15, 4.5e15, -7.3e18, 1e290,
             1e300, 99999.999995, 0.999999995, 9.999999e9, 1.0000005, 123456.5]
    x[: len(edges)] = edges
    # exact binary ties at the 4th/5th decimal and in the 7th / 9th significant digit
    k = rng.integers(-10**7, 10**7, n // 4)
    x[-n // 4:] = (k + 0.5) / 10.0 ** rng.integers(0, 9, n // 4)
    x[-n // 8:] = (k[: n // 8] * 2 + 1) / 2.0 ** rng.integers(1, 30, n // 8)
    return x


@pytest.mark.parametrize("fmt", ["%.5f", "%.4f", "%.6e", "%.8e", "%.2f", "%.0e", "%.9g"])
def test_float_formats_match_savetxt(fmt):
    rng = np.random.default_rng(sum(map(ord, fmt)))
    x = _edge_floats(rng, N)
    cols = {"a": x, "b": -x[::-1].copy()}
    got = format_rows(list(cols.values()), [fmt, fmt]).decode()
    want = "".join(f"{fmt % a},{fmt % b}\n" for a, b in zip(*cols.values()))
    assert got == want


def test_recording_columns_match_savetxt():
    rng = np.random.default_rng(14)
    n = N
    cols = {
        "t_s": (np.arange(n) + 2**40) / 20_000.0,     # long runs too
        "drive_v": np.round(rng.integers(0, 256, n) * 100.0 / 255.0, 12),
        "x_m": _edge_floats(rng, n),
        "theta_rad": _edge_floats(rng, n)[::-1].copy(),
        "da_code": rng.integers(0, 256, n).astype(np.uint8),
        "word": np.concatenate([[0, 1, 2**31 - 1, 2**31, 2**32 - 1],
                                rng.integers(0, 2**32, n - 5)]).astype(np.uint32),
        "count": rng.integers(-2**62, 2**62, n),
        "flag": rng.integers(0, 2, n).astype(bool),    # not an integer dtype: %.9g
        "other": rng.normal(0.0, 1.0, n),              # unknown float column: %.9g
    }
    cols["t_s"][:3] = [0.0, 0.00005, 0.000025]          # 0.000025 s: a tie at 1e-5
    assert set(COLUMN_FORMATS) >= {"t_s", "drive_v", "x_m", "theta_rad"}
    assert _format_rows(cols) == _format_rows_savetxt(cols)
    # and any subset / order of them, and a single row
    sub = {k: cols[k][:1] for k in ("word", "x_m", "t_s")}
    assert _format_rows(sub) == _format_rows_savetxt(sub)


def test_writer_file_is_what_savetxt_would_write(tmp_path):
    rng = np.random.default_rng(3)
    n = 5000
    drive = np.round(rng.integers(0, 256, n) * 100.0 / 255.0, 12)
    x = rng.normal(0, 1e-4, n)
    words = rng.integers(0, 2**32, n).astype(np.uint32)
    w = RecordingWriter(tmp_path / "r.csv", {"source": "test"}, ["word"])
    w.append(drive[:1234], x[:1234], word=words[:1234])
    w.append(drive[1234:], x[1234:], word=words[1234:])
    path = w.finalize()
    body = path.read_text().split("t_s,drive_v,x_m,word\n", 1)[1]
    assert body == _format_rows_savetxt({"t_s": np.arange(n) / 20000.0, "drive_v": drive, "x_m": x,
                                         "word": words})
    rec = read_recording(path)
    assert np.array_equal(rec.extra["word"], words) and len(rec) == n


def test_smooth_columns_and_decade_crossings_match_printf():
    # neighbouring values share their exponent (the formatter tries the previous one first):
    # slow drifts, runs across powers of ten both ways, signs flipping, zeros between
    rng = np.random.default_rng(21)
    drift = np.cumsum(rng.normal(0.0, 1e-9, N)) + 3e-6
    decades = np.concatenate([np.geomspace(1e-12, 1e3, N // 4), np.geomspace(1e3, 1e-12, N // 4)])
    near = 10.0 ** rng.integers(-9, 4, N // 2) * (1.0 - rng.integers(0, 3, N // 2) * 2.2e-16)  # just below 10^k
    near[::7] = 0.0
    near[::5] *= -1.0
    for x in (drift, decades, near):
        for fmt in ("%.6e", "%.8e", "%.5f"):
            assert format_rows([x], [fmt]).decode() == "".join(f"{fmt % v}\n" for v in x)
    # a block of integers: negative, the int64 extremes (the most negative one formatted by Python)
    ints = np.array([0, -1, 9, 10, 99, 100, -(2**63), 2**63 - 1, -(2**63) + 1, 12345678901234567], dtype=np.int64)
    assert format_rows([ints], ["%d"]).decode() == "".join(f"{v}\n" for v in ints.tolist())
