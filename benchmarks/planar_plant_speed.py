"""Throughput of the planar plant (not a test).

    python benchmarks/planar_plant_speed.py [--cycles 300] [--repeats 5] [--ref-ticks 40]

Ticks/s: median over the repeats of PlanarPlant.reset() + run(drive) for each case (100 V,
300 Hz, Table 3.1, default substeps), by the wall clock and by this process's CPU time (the
latter is what a loaded, shared machine still measures fairly); "x real time" divides the CPU
figure by the bench's 20,000 ticks/s.
The independent reference (tests/planar_reference.py, RK4 2.5 us with located events) is
timed in the same run on the first --ref-ticks ticks of each case, for the ratio. First-call
time: a fresh interpreter with an empty numba cache (compile) and with the cache (load).
Where the time goes: coarse intervals resolved at the fine points, in-cell (Taylor) solutions,
sub-steps whose events were located on their own series and slide steps (one product each)
per tick; the switches per tick by kind (translation /
rotation: stick, breakaway, reversal) and the CPU time per switch, (us per tick - us per tick
of a plate at rest) / switches per tick; the plate at rest (0 V on all channels) is timed as
its own row.
Markdown tables, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from _planar_cases import ROOT, cases

sys.path.insert(0, str(ROOT / "tests"))
from planar_reference import PlanarReference  # noqa: E402

from idmbench.model.constants import FS_HZ  # noqa: E402
from idmbench.model.planar_plant import PlanarPlant  # noqa: E402

_FIRST_CALL = """
import sys, time
sys.path.insert(0, {root!r})
t0 = time.perf_counter()
import numpy as np
from idmbench.model.planar_params import PlanarParams
from idmbench.model.planar_plant import PlanarPlant
p = PlanarPlant(PlanarParams())
t1 = time.perf_counter()
p.run(np.zeros((4, 3)))
print(t1 - t0, time.perf_counter() - t1)
"""


def first_call_s(cache_dir: str | None) -> tuple[float, float]:
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL.format(root=str(ROOT))], env=env,
                         check=True, capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ref-ticks", type=int, default=40)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as cold_dir:
        build_cold, run_cold = first_call_s(cold_dir)
    build_warm, run_warm = first_call_s(None)

    rows = []
    all_cases = cases(args.cycles)
    p0 = next(iter(all_cases.values()))[0]
    n0 = len(next(iter(all_cases.values()))[1])
    all_cases["plate at rest (0 V)"] = (p0, np.zeros((n0, 3)))
    for name, (params, drive) in all_cases.items():
        plant = PlanarPlant(params)
        plant.run(drive[:8])
        wall, cpu = [], []
        for _ in range(args.repeats):
            plant.reset()
            t0, c0 = time.perf_counter(), time.process_time()
            plant.run(drive)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        tps_wall = len(drive) / statistics.median(wall)
        tps = len(drive) / statistics.median(cpu)
        ref = PlanarReference(params)
        c0 = time.process_time()
        ref.run(drive[:args.ref_ticks])
        ref_tps = args.ref_ticks / (time.process_time() - c0)
        w = plant.work_counts
        ev = {k: v / len(drive) for k, v in plant.event_counts.items()}
        rows.append({"events_per_tick": ev, "case": name, "ticks": len(drive), "ticks_per_s_wall": tps_wall,
                     "ticks_per_s_cpu": tps, "x_real_time": tps / FS_HZ, "us_per_tick": 1e6 / tps,
                     "switches_per_tick": plant.switch_count / len(drive),
                     "fine_intervals_per_tick": w["fine_intervals"] / len(drive),
                     "cells_per_tick": w["cells"] / len(drive),
                     "coarse_cells_per_tick": w["coarse_cells"] / len(drive),
                     "slide_steps_per_tick": w["slide_steps"] / len(drive),
                     "reference_ticks_per_s_cpu": ref_tps, "ratio_to_reference": tps / ref_tps})

    print(f"planar plant, {args.cycles} cycles per case, median of {args.repeats}; "
          f"reference on {args.ref_ticks} ticks\n")
    print("| case | ticks/s (CPU) | ticks/s (wall) | x real time | us/tick (CPU) | switches/tick "
          "| fine intervals/tick | cells/tick | coarse series/tick | slide steps/tick "
          "| reference ticks/s (CPU) | x reference |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['case']} | {r['ticks_per_s_cpu']:,.0f} | {r['ticks_per_s_wall']:,.0f} | "
              f"{r['x_real_time']:.1f} | {r['us_per_tick']:.2f} | {r['switches_per_tick']:.2f} | "
              f"{r['fine_intervals_per_tick']:.2f} | {r['cells_per_tick']:.2f} | "
              f"{r['coarse_cells_per_tick']:.2f} | "
              f"{r['slide_steps_per_tick']:.2f} | "
              f"{r['reference_ticks_per_s_cpu']:,.1f} | {r['ratio_to_reference']:,.0f} |")
    rest = rows[-1]["us_per_tick"]
    print("\nswitches per tick by kind (t: translation, r: rotation; limit surface: joint "
          "switches counted as translation) and CPU time per switch\n")
    print("| case | t stick | t breakaway | t reversal | r stick | r breakaway | r reversal "
          "| turns | us per switch (CPU) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows[:-1]:
        e = r["events_per_tick"]
        r["us_per_switch"] = ((r["us_per_tick"] - rest) / r["switches_per_tick"]
                              if r["switches_per_tick"] > 0 else float("nan"))
        print(f"| {r['case']} | {e['translation_stick']:.3f} | {e['translation_breakaway']:.3f} | "
              f"{e['translation_reversal']:.3f} | {e['rotation_stick']:.3f} | "
              f"{e['rotation_breakaway']:.3f} | {e['rotation_reversal']:.3f} | {e['turns']:.3f} | "
              f"{r['us_per_switch']:.2f} |")
    load = os.getloadavg()
    print(f"\nload average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    print(f"\nfirst call, fresh interpreter: empty numba cache {build_cold + run_cold:.1f} s "
          f"(import+build {build_cold:.1f} s, compile+run {run_cold:.1f} s); "
          f"from cache {build_warm + run_warm:.2f} s")
    print(json.dumps({"benchmark": "planar_plant_speed", "rows": rows,
                      "compile_s": run_cold, "cold_total_s": build_cold + run_cold,
                      "cache_total_s": build_warm + run_warm, "load_average": load}))


if __name__ == "__main__":
    main()
