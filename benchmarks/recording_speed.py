"""Recording writer and reader throughput (not a test).

    python benchmarks/recording_speed.py [--rows 200000] [--chunk 20000] [--repeats 3]

A linear run's columns (t_s, drive_v, x_m, da_code, word: what ``run``/``sim`` write) streamed
through RecordingWriter in chunks, as a run does, to CSV (the default) and HDF5 (.h5), and read
back with read_recording. The CSV writer is compared, in the same run, with the np.savetxt path
it replaced (recording._format_rows_savetxt), whose bytes it must equal (checked here too), and
with the finished file written alongside (``final_meta_known``, what sim uses; same bytes).
Medians over the repeats; target (issue 14): CSV writer >= 1,000,000 rows/s. Last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from idmbench import recording as R  # noqa: E402


def _columns(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(1)
    codes = rng.integers(0, 256, n).astype(np.uint8)
    counts = np.cumsum(rng.integers(-3, 4, n))
    return {"drive_v": codes * 100.0 / 255.0, "x_m": counts * 632.99e-9 / 128,
            "da_code": codes, "word": (counts & 0x7FFFFFFF).astype(np.uint32)}


def _write(path: Path, cols: dict[str, np.ndarray], chunk: int, alongside: bool = False) -> float:
    t = time.perf_counter()
    w = R.RecordingWriter(path, {"source": "benchmark"}, ["da_code", "word"], final_meta_known=alongside)
    n = len(cols["x_m"])
    for a in range(0, n, chunk):
        w.append(**{k: v[a:a + chunk] for k, v in cols.items()})
    w.finalize()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=200_000)
    ap.add_argument("--chunk", type=int, default=20_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    n = args.rows
    cols = _columns(n)
    table = {"t_s": np.arange(n) / 20000.0, **cols}
    med = statistics.median
    R._format_rows({k: v[:10] for k, v in table.items()})  # compile / load the formatter

    res: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        csv_w, csv_a, old_fmt, new_fmt = [], [], [], []
        for i in range(args.repeats):
            csv_w.append(_write(d / f"w{i}.csv", cols, args.chunk))
            csv_a.append(_write(d / f"a{i}.csv", cols, args.chunk, alongside=True))
            t = time.perf_counter()
            old = R._format_rows_savetxt(table)
            old_fmt.append(time.perf_counter() - t)
            t = time.perf_counter()
            new = R._format_rows(table)
            new_fmt.append(time.perf_counter() - t)
        identical = old == new and (d / "a0.csv").read_bytes() == (d / "w0.csv").read_bytes()
        res["csv_write_rows_per_s"] = n / med(csv_w)
        res["csv_write_alongside_rows_per_s"] = n / med(csv_a)
        res["format_rows_per_s"] = n / med(new_fmt)
        res["savetxt_rows_per_s"] = n / med(old_fmt)
        res["format_x_savetxt"] = med(o / f for o, f in zip(old_fmt, new_fmt))
        csv_bytes = (d / "w0.csv").stat().st_size
        res["csv_read_rows_per_s"] = n / med(_timed(R.read_recording, d / "w0.csv") for _ in range(args.repeats))
        try:
            import h5py  # noqa: F401
            h5 = [_write(d / f"w{i}.h5", cols, args.chunk) for i in range(args.repeats)]
            res["h5_write_rows_per_s"] = n / med(h5)
            res["h5_read_rows_per_s"] = n / med(_timed(R.read_recording, d / "w0.h5") for _ in range(args.repeats))
            h5_bytes = (d / "w0.h5").stat().st_size
        except ImportError:
            h5_bytes = None

    print(f"recording, {n} rows (t_s, drive_v, x_m, da_code, word) in chunks of {args.chunk}, "
          f"median of {args.repeats}, load average {os.getloadavg()[0]:.2f}")
    print(f"  CSV writer (RecordingWriter, whole run)  {res['csv_write_rows_per_s']:12,.0f} rows/s")
    print(f"  CSV writer, finished file alongside      {res['csv_write_alongside_rows_per_s']:12,.0f} rows/s "
          f"(final_meta_known: sim's path, synced per chunk, no copy at finalize)")
    print(f"  CSV row formatting, compiled             {res['format_rows_per_s']:12,.0f} rows/s")
    print(f"  CSV row formatting, np.savetxt (before)  {res['savetxt_rows_per_s']:12,.0f} rows/s "
          f"-> x{res['format_x_savetxt']:.1f}; bytes identical: {identical}")
    print(f"  CSV reader                               {res['csv_read_rows_per_s']:12,.0f} rows/s "
          f"({csv_bytes / n:.1f} bytes/row)")
    if h5_bytes is not None:
        print(f"  HDF5 writer                              {res['h5_write_rows_per_s']:12,.0f} rows/s")
        print(f"  HDF5 reader                              {res['h5_read_rows_per_s']:12,.0f} rows/s "
              f"({h5_bytes / n:.1f} bytes/row)")
    ok = res["csv_write_rows_per_s"] >= 1e6 and identical
    print(f"target CSV writer >= 1,000,000 rows/s, byte-identical: {'met' if ok else 'NOT met'}")
    print(json.dumps({"benchmark": "recording_speed", "rows": n, "identical": identical, **res}))


def _timed(fn, *a) -> float:
    t = time.perf_counter()
    fn(*a)
    return time.perf_counter() - t


if __name__ == "__main__":
    main()
