"""Peak memory of ``run`` and ``sim`` against the run length (not a test).

    python benchmarks/memory.py [--seconds 60] [--short 1]

Each command runs in a fresh wrapper process that reports ``ru_maxrss`` of its children
(resource.getrusage(RUSAGE_CHILDREN)): the peak resident set of the largest process of the
command's tree (for ``run``: the host, or the emulator it spawned and waited for). The
300 Hz sawtooth, ``--seconds`` of bench time (cycles = 300 x seconds) against ``--short``:
memory bounded by the chunk shows as the same peak for both lengths. The planar stage's
``sim`` and ``run`` (``--stage planar --move +y``, the same cycles) likewise. Target (issue 14):
a 60 s run and sim (each stage) in < 200 MB. Last line is JSON.

    python benchmarks/memory.py [--seconds 60] [--short 1] [--stages linear,planar]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_WRAP = """
import resource, subprocess, sys, time
t = time.perf_counter()
subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, time.perf_counter() - t)
"""


def peak_mb(argv: list[str]) -> tuple[float, float]:
    out = subprocess.run([sys.executable, "-c", _WRAP, *argv], cwd=ROOT, check=True, capture_output=True,
                         text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout.split()
    return int(out[0]) / 1024.0, float(out[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--short", type=float, default=1.0)
    ap.add_argument("--stages", default="linear,planar")
    args = ap.parse_args()
    stage_args = {"linear": [], "planar": ["--stage", "planar", "--move", "+y"]}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for stage in args.stages.split(","):
            for cmd in ("sim", "run"):
                for secs in (args.short, args.seconds):
                    cycles = int(round(300 * secs))
                    out = Path(tmp) / f"{stage}-{cmd}-{cycles}.csv"
                    mb, wall = peak_mb([sys.executable, "-m", "idmbench", cmd, *stage_args[stage], "--cycles", str(cycles),
                                        "--json", "--out", str(out)])
                    name = cmd if stage == "linear" else f"planar {cmd}"
                    rows.append({"command": name, "bench_s": secs, "cycles": cycles, "peak_rss_mb": mb, "wall_s": wall,
                                 "csv_mb": out.stat().st_size / 1e6})
    print(f"peak RSS, 300 Hz sawtooth, load average {os.getloadavg()[0]:.2f}")
    print(f"{'command':11} {'bench s':>8} {'cycles':>7} {'peak MB':>8} {'wall s':>7} {'CSV MB':>7}")
    for r in rows:
        print(f"{r['command']:11} {r['bench_s']:8.1f} {r['cycles']:7d} {r['peak_rss_mb']:8.1f} {r['wall_s']:7.1f} "
              f"{r['csv_mb']:7.1f}")
    long_ = [r for r in rows if r["bench_s"] == args.seconds]
    ok = all(r["peak_rss_mb"] < 200 for r in long_)
    print(f"target {args.seconds:g} s run and sim (each stage) < 200 MB: {'met' if ok else 'NOT met'}")
    print(json.dumps({"benchmark": "memory", "rows": rows}))


if __name__ == "__main__":
    main()
