"""``idmbench sim`` end to end against the plant kernel alone (not a test).

    python benchmarks/sim_speed.py [--cycles 3000] [--repeats 5]

The default 300 Hz, 100 V sawtooth with ``--cycles 3000`` (10 s of bench time, 200,000+
ticks), measured in one run, medians over the repeats:

* kernel: Plant.run on the run's drive (the DA codes' volts), ticks/s;
* sim pipeline in process: simulate_request (drive codes, drive chain, plant, laser words,
  the CSV recording streamed to disk, the summary) after the imports, ticks/s and its ratio to
  the kernel measured in the same repeat;
* the command as a process, ``python -m idmbench sim --cycles N --out F``, wall time, ticks/s
  (interpreter start, imports and numba cache loads included).

Target (issue 14): sim end to end >= 70 % of the kernel's ticks/s. Last line is JSON.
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

from idmbench.experiment.bench import RunRequest, simulate_request  # noqa: E402
from idmbench.model.bench import BenchModel  # noqa: E402
from idmbench.model.constants import FS_HZ  # noqa: E402
from idmbench.model.drive import codes_to_volts, da_codes  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    med = statistics.median
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sim.csv"
        req = RunRequest.from_options(wave="sawtooth", amp_v=100.0, freq_hz=300.0, duty=0.95, cycles=args.cycles,
                                      hold_s=0.005, table_file=None, setup=None, device_file=None, out=str(out),
                                      plot=None)
        n = req.spec.total_ticks(FS_HZ)
        volts = codes_to_volts(da_codes(req.spec, 0, None, FS_HZ))
        plant = BenchModel(req.profile, req.setup).plant
        simulate_request(req)  # warm: caches loaded, formatter compiled
        kernel, pipe, ratio = [], [], []
        for _ in range(args.repeats):
            plant.reset()
            t = time.perf_counter()
            plant.run(volts)
            kernel.append(time.perf_counter() - t)
            t = time.perf_counter()
            simulate_request(req)
            pipe.append(time.perf_counter() - t)
            ratio.append(kernel[-1] / pipe[-1])
        procs = []
        for _ in range(max(3, args.repeats // 2)):
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "idmbench", "sim", "--cycles", str(args.cycles), "--out", str(out),
                            "--json"], cwd=ROOT, check=True, capture_output=True,
                           env={**os.environ, "PYTHONPATH": str(ROOT)})
            procs.append(time.perf_counter() - t)
    res = {"ticks": n, "kernel_ticks_per_s": n / med(kernel), "pipeline_ticks_per_s": n / med(pipe),
           "pipeline_vs_kernel": med(ratio), "process_s": med(procs), "process_ticks_per_s": n / med(procs)}
    print(f"sim, 300 Hz sawtooth, {args.cycles} cycles = {n} ticks ({n / FS_HZ:.1f} s of bench time), "
          f"median of {args.repeats}, load average {os.getloadavg()[0]:.2f}")
    print(f"  plant kernel                      {res['kernel_ticks_per_s']:12,.0f} ticks/s")
    print(f"  sim pipeline in process           {res['pipeline_ticks_per_s']:12,.0f} ticks/s "
          f"= {res['pipeline_vs_kernel']:.0%} of the kernel")
    print(f"  python -m idmbench sim (process)  {res['process_ticks_per_s']:12,.0f} ticks/s "
          f"({res['process_s']:.2f} s wall)")
    print(f"target pipeline >= 70 % of the kernel: {'met' if res['pipeline_vs_kernel'] >= 0.7 else 'NOT met'}")
    print(json.dumps({"benchmark": "sim_speed", **res}))


if __name__ == "__main__":
    main()
