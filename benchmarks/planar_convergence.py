"""Convergence of the planar plant in its sub-steps per tick (not a test).

    python benchmarks/planar_convergence.py [--cycles 30]

For each case (100 V, 300 Hz, Table 3.1) and substeps 4..64: the mean per-cycle motion after
the first 3 cycles (whole 3-cycle periods, see _planar_cases.per_cycle), and the change from
the previous row (substeps halved -> doubled): translation |d(dx, dy)| / |(dx, dy)| and
rotation |d dtheta| / |dtheta|, in %. Markdown tables, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math


from _planar_cases import cases, per_cycle
from idmbench.model.planar_plant import DEFAULT_SUBSTEPS, PlanarPlant

SUBSTEPS = (4, 8, 16, 32, 64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=30)
    args = ap.parse_args()
    out = {}
    print(f"planar plant convergence: {args.cycles} cycles, per-cycle means after cycle 3; "
          f"default substeps {DEFAULT_SUBSTEPS}\n")
    for name, (params, drive) in cases(args.cycles).items():
        print(f"### {name}\n")
        print("| substeps | dx um/cycle | dy um/cycle | dtheta mdeg/cycle | translation change % "
              "| rotation change % | turns |")
        print("|---:|---:|---:|---:|---:|---:|---:|")
        prev, rows = None, []
        for k in SUBSTEPS:
            plant = PlanarPlant(params, substeps=k)
            d = per_cycle(plant.run(drive))
            row = {"substeps": k, "dx_um": d[0] * 1e6, "dy_um": d[1] * 1e6,
                   "dtheta_mdeg": math.degrees(d[2]) * 1e3, "turns": plant.event_counts["turns"]}
            tc = rc = float("nan")
            if prev is not None:
                tr = math.hypot(d[0], d[1])
                tc = 100 * math.hypot(d[0] - prev[0], d[1] - prev[1]) / tr if tr > 0 else 0.0
                rc = 100 * abs(d[2] - prev[2]) / abs(d[2]) if d[2] != 0 else 0.0
            row["translation_change_pct"], row["rotation_change_pct"] = tc, rc
            rows.append(row)
            prev = d
            fmt = (lambda v: "" if math.isnan(v) else f"{v:.4f}")
            print(f"| {k} | {row['dx_um']:.6f} | {row['dy_um']:.6f} | {row['dtheta_mdeg']:.6f} | "
                  f"{fmt(tc)} | {fmt(rc)} | {row['turns']} |")
        print()
        out[name] = rows
    print(json.dumps({"benchmark": "planar_convergence", "cycles": args.cycles, "cases": out}))


if __name__ == "__main__":
    main()
