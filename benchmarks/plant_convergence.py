"""Convergence of the stick-slip plant in the number of event-monitoring substeps (not a test).

    python benchmarks/plant_convergence.py [--cycles 40] [--amp 100] [--freq 300] [--duty 0.95]

Per-cycle step: position at the start of the first tick of each fast edge (after the slow
ramp, slider at rest), differenced cycle to cycle; the first 3 cycles (start-up) are dropped.
For substeps 4..64 prints the mean step and, against the finest run, the difference of the
mean and the largest per-cycle difference, in nm; last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from idmbench.model.constants import FS_HZ  # noqa: E402
from idmbench.model.params import PlantParams  # noqa: E402
from idmbench.model.plant import Plant  # noqa: E402

SUBSTEPS = (4, 8, 16, 32, 64)


def sawtooth(n: int, f_hz: int, amp_v: float, duty: float) -> tuple[np.ndarray, np.ndarray]:
    """8-bit DA sawtooth, exact phase frac(i f / fs): (drive V, phase)."""
    phase = (np.arange(n, dtype=np.int64) * f_hz % FS_HZ) / FS_HZ
    v = np.where(phase < duty, amp_v * phase / duty, amp_v * (1.0 - phase) / (1.0 - duty))
    return np.clip(np.round(v / 100.0 * 255.0), 0, 255) * 100.0 / 255.0, phase


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=40)
    ap.add_argument("--amp", type=float, default=100.0)
    ap.add_argument("--freq", type=int, default=300)
    ap.add_argument("--duty", type=float, default=0.95)
    args = ap.parse_args()

    n = int(np.ceil((args.cycles + 4) * FS_HZ / args.freq)) + 2
    drive, phase = sawtooth(n, args.freq, args.amp, args.duty)
    fast = phase >= args.duty if args.duty > 0.5 else phase < args.duty
    edges = np.flatnonzero(fast[1:] & ~fast[:-1]) + 1
    steps, switches = {}, {}
    for k in SUBSTEPS:
        plant = Plant(PlantParams(), substeps=k)
        x = plant.run(drive)
        steps[k] = np.diff(x[edges])[3:3 + args.cycles]
        switches[k] = plant.switch_count
    ref = steps[SUBSTEPS[-1]]
    rows = []
    print(f"{args.amp:g} V, {args.freq} Hz, duty {args.duty:g}: {len(ref)} cycles")
    print(f"{'substeps':>8} {'mean step um':>13} {'d mean nm':>10} {'max d nm':>10} "
          f"{'switches':>9}")
    for k in SUBSTEPS:
        d_mean = (steps[k].mean() - ref.mean()) * 1e9
        d_max = np.max(np.abs(steps[k] - ref)) * 1e9
        rows.append({"substeps": k, "mean_step_um": steps[k].mean() * 1e6,
                     "d_mean_nm": d_mean, "max_d_nm": d_max, "switches": switches[k]})
        print(f"{k:8d} {steps[k].mean() * 1e6:13.6f} {d_mean:10.2e} {d_max:10.2e} "
              f"{switches[k]:9d}")
    print("3-cycle pattern (um):", " / ".join(f"{s * 1e6:.4f}" for s in ref[-3:]))
    print(json.dumps({"benchmark": "plant_convergence", "cycles": len(ref), "amp_v": args.amp,
                      "freq_hz": args.freq, "duty": args.duty, "rows": rows,
                      "pattern_um": [s * 1e6 for s in ref[-3:]]}))


if __name__ == "__main__":
    main()
