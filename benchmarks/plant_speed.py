"""Throughput of the stick-slip plant on the nominal 300 Hz sawtooth (not a test).

    python benchmarks/plant_speed.py [--ticks 200000] [--repeats 5]

Prints a table and, last, one JSON line. Ticks/s is the median over the repeats of
Plant.reset() + Plant.run(drive) on the 100 V, 300 Hz, 95 % sawtooth (8-bit DA), idm setup;
"x real time" divides by the bench's 20,000 ticks/s. Compile time is measured in a child
process with an empty numba cache (cold), next to the load time from the cache (warm).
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
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from idmbench.model.constants import FS_HZ  # noqa: E402
from idmbench.model.params import PlantParams  # noqa: E402
from idmbench.model.plant import Plant  # noqa: E402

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


def sawtooth(n: int, f_hz: int = 300, amp_v: float = 100.0, duty: float = 0.95) -> np.ndarray:
    """8-bit DA sawtooth, exact phase frac(i f / fs)."""
    phase = (np.arange(n, dtype=np.int64) * f_hz % FS_HZ) / FS_HZ
    v = np.where(phase < duty, amp_v * phase / duty, amp_v * (1.0 - phase) / (1.0 - duty))
    return np.clip(np.round(v / 100.0 * 255.0), 0, 255) * 100.0 / 255.0


def first_call_s(cache_dir: str | None) -> tuple[float, float]:
    """(import + construction, first run) seconds in a fresh interpreter."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL.format(root=str(ROOT))], env=env,
                         check=True, capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


def bench(setup: str, substeps: int, drive: np.ndarray, repeats: int) -> dict:
    t0 = time.perf_counter()
    plant = Plant(PlantParams(), setup, substeps=substeps)
    build_s = time.perf_counter() - t0
    plant.run(drive[:16])  # compile / load outside the timing
    times = []
    for _ in range(repeats):
        plant.reset()
        t0 = time.perf_counter()
        plant.run(drive)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    return {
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

    drive = sawtooth(args.ticks)
    rows = [bench("idm", 8, drive, args.repeats), bench("idm", 16, drive, args.repeats),
            bench("piezo", 8, drive, args.repeats)]

    print(f"stick-slip plant, 300 Hz 100 V 95 % sawtooth, {args.ticks} ticks, "
          f"median of {args.repeats}")
    print(f"{'setup':6} {'substeps':>8} {'ticks/s':>12} {'x real time':>12} {'ns/tick':>8} "
          f"{'switch/tick':>11} {'build ms':>9}")
    for r in rows:
        print(f"{r['setup']:6} {r['substeps']:8d} {r['ticks_per_s']:12,.0f} "
              f"{r['x_real_time']:12.1f} {r['ns_per_tick']:8.0f} {r['switches_per_tick']:11.2f} "
              f"{r['build_ms']:9.1f}")
    print(f"numba: first run with empty cache (compile) {cold:.2f} s, from cache {warm:.2f} s")
    print(json.dumps({"benchmark": "plant_speed", "rows": rows, "compile_s": cold,
                      "cache_load_s": warm}))


if __name__ == "__main__":
    main()
