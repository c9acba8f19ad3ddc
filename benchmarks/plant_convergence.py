"""Convergence of the stick-slip plant in the number of event-monitoring substeps (not a test).

    python benchmarks/plant_convergence.py [--cycles 40] [--amp 100] [--freq 300] [--duty 0.95]

Per-cycle step: position at the start of the first tick of each fast edge (after the slow
ramp, slider at rest), differenced cycle to cycle; the first 3 cycles (start-up) are dropped.
For substeps 4..64 prints the mean step and, against the finest run, the difference of the
mean and the largest per-cycle difference, in nm; last line is JSON.
"""

from __future__ import annotations

import json

from _sawtooth import convergence_args, cycle_drive, cycle_steps, step_differences  # puts the repo root on sys.path
from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant

SUBSTEPS = (4, 8, 16, 32, 64)


def main() -> None:
    args = convergence_args(__doc__)
    drive, edges = cycle_drive(args)
    steps, switches = {}, {}
    for k in SUBSTEPS:
        plant = Plant(PlantParams(), substeps=k)
        x = plant.run(drive)
        steps[k] = cycle_steps(x, edges, args.cycles)
        switches[k] = plant.switch_count
    ref = steps[SUBSTEPS[-1]]
    rows = []
    print(f"{args.amp:g} V, {args.freq} Hz, duty {args.duty:g}: {len(ref)} cycles")
    print(f"{'substeps':>8} {'mean step um':>13} {'d mean nm':>10} {'max d nm':>10} "
          f"{'switches':>9}")
    for k in SUBSTEPS:
        d_mean, d_max = step_differences(steps[k], ref)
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
