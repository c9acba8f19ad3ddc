"""Throughput of the stick-slip plant on the nominal 300 Hz sawtooth (not a test).

    python benchmarks/plant_speed.py [--ticks 200000] [--repeats 5]

Prints a table and, last, one JSON line. Ticks/s is the median over the repeats of
Plant.reset() + Plant.run(drive) on the 100 V, 300 Hz, 95 % sawtooth (8-bit DA), idm setup;
"x real time" divides by the bench's 20,000 ticks/s. Compile time is measured in a child
process with an empty numba cache (cold), next to the load time from the cache (warm).

Machines differ by 2-4x, so the speed is also given as a ratio to a reference measured in the
same run, interleaved with the plant (each repeat times both): the compiled fixed-step RK4 of
benchmarks/rk4_reference.py (the algorithm of the independent reference in tests/test_plant.py)
with the kernel's own event grid (8 RK4 steps per tick, the default substeps) and its root
tolerance (30 bisections: 1e-9 of a step). Its per-cycle steps agree with the plant's to
~0.005 nm (printed).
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
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from idmbench.model.constants import FS_HZ  # noqa: E402
from idmbench.model.params import PlantParams  # noqa: E402
from idmbench.model.plant import Plant  # noqa: E402

from _sawtooth import fast_edges, sawtooth  # noqa: E402  (benchmarks/ is on sys.path)
from rk4_reference import pack, run_rk4  # noqa: E402

RK4_NSUB, RK4_BISECT = 8, 30

_FIRST_CALL = """
import sys, time
sys.path.insert(0, {root!r})
t0 = time.perf_counter()
import numpy as np
from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant
p = Plant(PlantParams())
t1 = time.perf_counter()
p.run(np.zeros(4))
print(t1 - t0, time.perf_counter() - t1)
"""


def first_call_s(cache_dir: str | None) -> tuple[float, float]:
    """(import + construction, first run) seconds in a fresh interpreter."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL.format(root=str(ROOT))], env=env,
                         check=True, capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


def _time_rk4(drive: np.ndarray) -> float:
    t0 = time.perf_counter()
    run_rk4(drive, float(FS_HZ), RK4_NSUB, RK4_BISECT, pack(PlantParams()))
    return time.perf_counter() - t0


def bench(setup: str, substeps: int, drive: np.ndarray, repeats: int) -> dict:
    t0 = time.perf_counter()
    plant = Plant(PlantParams(), setup, substeps=substeps)
    build_s = time.perf_counter() - t0
    plant.run(drive[:16])  # compile / load outside the timing
    times, ratios = [], []
    for _ in range(repeats):
        plant.reset()
        t0 = time.perf_counter()
        plant.run(drive)
        times.append(time.perf_counter() - t0)
        if setup == "idm":
            ratios.append(_time_rk4(drive) / times[-1])
    med = statistics.median(times)
    return {
        "x_rk4": statistics.median(ratios) if ratios else None,
        "setup": setup,
        "substeps": plant.substeps,
        "ticks": len(drive),
        "ticks_per_s": len(drive) / med,
        "x_real_time": len(drive) / med / FS_HZ,
        "ns_per_tick": med / len(drive) * 1e9,
        "switches_per_tick": plant.switch_count / len(drive),
        "build_ms": build_s * 1e3,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as cold_dir:
        _, cold = first_call_s(cold_dir)
    _, warm = first_call_s(None)

    drive, phase = sawtooth(args.ticks, 300, 100.0, 0.95)
    x = Plant(PlantParams()).run(drive)
    x_ref = run_rk4(drive, float(FS_HZ), RK4_NSUB, RK4_BISECT, pack(PlantParams()))
    edges = fast_edges(phase, 0.95)
    rk4_step_diff_nm = float(np.max(np.abs(np.diff(x[edges]) - np.diff(x_ref[edges])))) * 1e9
    t_rk4 = statistics.median(_time_rk4(drive) for _ in range(args.repeats))
    rows = [bench("idm", 8, drive, args.repeats), bench("idm", 16, drive, args.repeats),
            bench("piezo", 8, drive, args.repeats)]

    print(f"stick-slip plant, 300 Hz 100 V 95 % sawtooth, {args.ticks} ticks, "
          f"median of {args.repeats}")
    print(f"{'setup':6} {'substeps':>8} {'ticks/s':>12} {'x real time':>12} {'ns/tick':>8} "
          f"{'switch/tick':>11} {'build ms':>9} {'x RK4':>6}")
    for r in rows:
        ratio = f"{r['x_rk4']:6.1f}" if r["x_rk4"] is not None else f"{'-':>6}"
        print(f"{r['setup']:6} {r['substeps']:8d} {r['ticks_per_s']:12,.0f} "
              f"{r['x_real_time']:12.1f} {r['ns_per_tick']:8.0f} {r['switches_per_tick']:11.2f} "
              f"{r['build_ms']:9.1f} {ratio}")
    print(f"RK4 reference ({RK4_NSUB} steps/tick, {RK4_BISECT} bisections): "
          f"{args.ticks / t_rk4:,.0f} ticks/s; per-cycle steps differ from the plant's by "
          f"{rk4_step_diff_nm:.4f} nm at most. x RK4: its time / the plant's, same repeat")
    print(f"numba: first run with empty cache (compile) {cold:.2f} s, from cache {warm:.2f} s")
    print(json.dumps({"benchmark": "plant_speed", "rows": rows, "compile_s": cold,
                      "cache_load_s": warm, "rk4_ticks_per_s": args.ticks / t_rk4,
                      "rk4_nsub": RK4_NSUB, "rk4_bisect": RK4_BISECT,
                      "rk4_max_step_diff_nm": rk4_step_diff_nm}))


if __name__ == "__main__":
    main()
