"""Planar plant speed of two trees, interleaved case by case (not a test).

    python benchmarks/planar_speed_ab.py TREE_A TREE_B [--rounds 5] [--cycles 300]

One long-lived worker process per tree (its own numba cache, warmed before timing); for every
round and case the two workers run PlanarPlant.reset() + run(drive) one after the other (the
order swapped every round), so both trees see the same load moment by moment: on a shared,
loaded machine this is what makes a ratio of a few per cent measurable (sequential runs of
planar_plant_speed.py drift by 10-30 % with the load). Prints per case the median CPU ticks/s of
each tree, the median (min-max) of the per-round ratios B / A, both switch counts and the
largest relative difference of the final pose components. Markdown table, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

_WORKER = r'''
import sys, time, json
sys.path.insert(0, "benchmarks")
import numpy as np
from _planar_cases import cases
from idmbench.model.planar_plant import PlanarPlant
cs = cases(int(sys.argv[1]))
p0 = next(iter(cs.values()))[0]
cs["plate at rest (0 V)"] = (p0, np.zeros((len(next(iter(cs.values()))[1]), 3)))
plants = {k: PlanarPlant(p) for k, (p, d) in cs.items()}
for k, pl in plants.items():
    pl.run(cs[k][1][:8])
print(json.dumps(list(cs)), flush=True)
for line in sys.stdin:
    k = line.strip()
    pl, d = plants[k], cs[k][1]
    pl.reset()
    c0 = time.process_time()
    pose = pl.run(d)
    t = time.process_time() - c0
    print(json.dumps([len(d) / t, pose[-1].tolist(), pl.switch_count]), flush=True)
'''


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tree_a")
    ap.add_argument("tree_b")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--cycles", type=int, default=300)
    args = ap.parse_args()
    trees = [os.path.abspath(args.tree_a), os.path.abspath(args.tree_b)]
    workers = [subprocess.Popen([sys.executable, "-c", _WORKER, str(args.cycles)], cwd=t,
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
               for t in trees]
    names = [json.loads(w.stdout.readline()) for w in workers][0]
    tps = {k: ([], []) for k in names}
    last = {}
    for r in range(args.rounds):
        for k in names:
            for i in ((0, 1) if r % 2 == 0 else (1, 0)):
                workers[i].stdin.write(k + "\n")
                workers[i].stdin.flush()
                rate, pose, switches = json.loads(workers[i].stdout.readline())
                tps[k][i].append(rate)
                last[k, i] = (pose, switches)
    for w in workers:
        w.stdin.close()
        w.wait()
    load = os.getloadavg()
    print(f"A = {trees[0]}\nB = {trees[1]}\n{args.rounds} rounds, {args.cycles} cycles, CPU time; "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores\n")
    print("| case | A ticks/s | B ticks/s | B / A median (min-max) | switches A / B "
          "| final pose, largest relative difference |")
    print("|---|---:|---:|---:|---:|---:|")
    rows = []
    for k in names:
        a, b = tps[k]
        ratios = [y / x for x, y in zip(a, b)]
        (pa, sa), (pb, sb) = last[k, 0], last[k, 1]
        rel = max(abs(u - v) / max(abs(u), 1e-300) if u != v else 0.0 for u, v in zip(pa, pb))
        row = {"case": k, "a_ticks_per_s": statistics.median(a), "b_ticks_per_s": statistics.median(b),
               "ratio": statistics.median(ratios), "ratio_min": min(ratios), "ratio_max": max(ratios),
               "switches": [sa, sb], "pose_rel_diff": rel}
        rows.append(row)
        print(f"| {k} | {row['a_ticks_per_s']:,.0f} | {row['b_ticks_per_s']:,.0f} | "
              f"{row['ratio']:.3f} ({row['ratio_min']:.2f}-{row['ratio_max']:.2f}) | {sa} / {sb} | "
              f"{rel:.1e} |")
    print(json.dumps({"benchmark": "planar_speed_ab", "trees": trees, "rounds": args.rounds,
                      "cycles": args.cycles, "rows": rows, "load_average": load}))


if __name__ == "__main__":
    main()
