"""Wall time of the thesis' 30 s planar experiment end to end, beside the 1-D bench's.

`idmbench run --stage planar --move +y --cycles 9000` (30 s of bench time at 300 Hz, 600,000
ticks): the CLI spawns the planar emulator over a pty, streams three laser axes and three DA
channels per tick, writes the planar CSV and stops. The same command on the 1-D bench runs in
the same session as the reference (speed also as a ratio: machines differ 2-4x). Also times
`idmbench sim` of the same planar run (the host model, no link). Medians of N runs.

    python benchmarks/planar_e2e.py [--runs 3] [--seconds 30]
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
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=30.0)
    a = ap.parse_args()
    cycles = str(int(round(a.seconds * 300)))
    idm = [sys.executable, "-m", "idmbench"]
    planar = ["--stage", "planar", "--move", "+y"]
    kinds = {"planar run": ["run", *planar], "planar sim": ["sim", *planar], "linear run (reference)": ["run"]}

    def command(kind: str, n_cycles: str, out: str) -> list[str]:
        return idm + kinds[kind] + ["--cycles", n_cycles, "--hold", "0", "--out", out, "--json"]

    with tempfile.TemporaryDirectory() as tmp:
        for kind in kinds:
            time_cmd(command(kind, "30", f"{tmp}/warm.csv"))  # warm numba and file caches
        times = {kind: [time_cmd(command(kind, cycles, f"{tmp}/run.csv")) for _ in range(a.runs)] for kind in kinds}
    med = {k: statistics.median(v) for k, v in times.items()}
    ref = med["linear run (reference)"]
    print(f"{a.seconds:g} s of bench time ({int(cycles)} cycles at 300 Hz, {int(round(a.seconds * 20000)):,} ticks), "
          f"median of {a.runs} runs:\n")
    print("| command | median wall (s) | min (s) | x real time | / linear run |")
    print("|---|---|---|---|---|")
    for k, v in times.items():
        print(f"| {k} | {med[k]:.2f} | {min(v):.2f} | {a.seconds / med[k]:.2f} | {med[k] / ref:.2f} |")
    print(json.dumps({"bench_s": a.seconds, "median_wall_s": med, "runs": a.runs}))


if __name__ == "__main__":
    main()
