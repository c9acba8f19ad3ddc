"""Wall time of `idmbench run` for 1 s of bench time (20,000 ticks), end to end.

Spawns the CLI as a user would (which spawns the emulator over a pty, streams 20,000 samples,
writes the CSV, stops the emulator). Reports the median of N runs, and separately the time of
`idmbench --version` (Python start-up + imports) for scale.

    python benchmarks/run_e2e.py [--runs 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time


def time_cmd(args: list[str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(args, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"command failed: {' '.join(args)}\n{r.stderr}")
    return dt


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run = [sys.executable, "-m", "idmbench", "run", "--wave", "sawtooth", "--freq", "300", "--cycles", "300",
               "--hold", "0", "--out", f"{tmp}/one-second.csv", "--json"]
        time_cmd(run)  # warm the numba cache and the OS file cache
        runs = [time_cmd(run) for _ in range(a.runs)]
        starts = [time_cmd([sys.executable, "-m", "idmbench", "--version"]) for _ in range(a.runs)]
    med = statistics.median(runs)
    print(f"idmbench run, 1 s of bench time (20,000 ticks), {a.runs} runs:")
    print(f"  median {med:.3f} s   min {min(runs):.3f} s   max {max(runs):.3f} s   (target < 2 s)")
    print(f"  host start-up alone (idmbench --version): median {statistics.median(starts):.3f} s")
    print(json.dumps({"bench_s": 1.0, "median_wall_s": med, "min_wall_s": min(runs), "runs": a.runs,
                      "startup_median_s": statistics.median(starts)}))


if __name__ == "__main__":
    main()
