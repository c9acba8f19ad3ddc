"""How far single steps carry the slider against a force: plain against shaped steps (not a test).

    python benchmarks/step_reach.py [--freq 500] [--profiles nominal cable ...] [--optics 128]

For each profile of benchmarks/closed_loop.py (2 nm sensor noise):

1. the ringing is estimated from the laser words after a plain full-amplitude fast edge, forward
   and backward (idmbench.control.calibrate.estimate_ringing: what the bench shows, not the
   profile), and the ZVD shaper's half-period in whole ticks from the mean frequency;
2. the size of one full-amplitude step from rest at 0 um, plain and shaped (true position after
   the step and its wait, as the calibration would see it: the step map's full-amplitude row);
3. the reach of each kind (closed_loop.reach: where 100 steps in a row gain less than a count).

Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "benchmarks"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import numpy as np  # noqa: E402

from closed_loop import PROFILES, fmt_reach, profile_for, reach  # noqa: E402
from idmbench.control.calibrate import estimate_ringing, shaper_half_ticks  # noqa: E402
from idmbench.control.steps import period_ticks, shaped_step, single_step  # noqa: E402
from idmbench.model.bench import BenchModel  # noqa: E402

SETTLE = 40


def ringing(profile, period):
    """(mean frequency Hz, mean damping ratio) seen on the laser after plain full-amplitude edges."""
    bench = BenchModel(profile, "idm")
    est = []
    for d in (+1, -1):
        s = single_step(255, period, d, SETTLE)
        counts = bench.step(np.concatenate([s, np.zeros(40, np.uint8)]))
        edge = int(np.argmax(np.abs(np.diff(s.astype(int))))) + 1
        est.append(estimate_ringing(counts, edge - 1))
    return float(np.mean([f for f, _ in est])), float(np.mean([z for _, z in est]))


def one_step(profile, codes):
    bench = BenchModel(profile, "idm")
    x = bench.plant.run(np.concatenate([codes, np.zeros(32, np.uint8)]).astype(np.float64) * 100.0 / 255.0)
    return float(x[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--freq", type=float, default=500.0)
    ap.add_argument("--optics", type=int, default=128)
    ap.add_argument("--profiles", nargs="+", default=list(PROFILES), choices=list(PROFILES))
    args = ap.parse_args()
    period = period_ticks(args.freq)
    t0 = time.perf_counter()
    print(f"# Single-step reach at {args.freq:g} Hz, full amplitude, N = {args.optics}, 2 nm sensor noise\n")
    print("| bench | ringing seen (kHz) | damping ratio seen | shaper half-period (ticks) | plain step fwd / bwd (um) "
          "| shaped step fwd / bwd (um) | plain reach (um) | shaped reach (um) | ticks per step plain fwd / bwd | shaped |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in args.profiles:
        prof = profile_for(name, args.optics)
        f, z = ringing(prof, period)
        h = shaper_half_ticks(f)

        def plain(d):
            return np.concatenate([single_step(255, period, d, SETTLE), np.zeros(32, np.uint8)])

        def shaped(d):
            return np.concatenate([shaped_step(255, period, d, h, SETTLE), np.zeros(SETTLE + 32, np.uint8)])

        steps_p = [one_step(prof, plain(d)) * 1e6 for d in (1, -1)]
        steps_s = [one_step(prof, shaped(d)) * 1e6 for d in (1, -1)]
        rp, rs = reach(prof, args.freq, plain), reach(prof, args.freq, shaped)
        print(f"| {PROFILES[name][0]} | {f / 1e3:.2f} | {z:.3f} | {h} | {steps_p[0]:.3f} / {steps_p[1]:.3f} "
              f"| {steps_s[0]:.3f} / {steps_s[1]:.3f} | {fmt_reach(rp)} | {fmt_reach(rs)} "
              f"| {len(plain(1))} / {len(plain(-1))} | {len(shaped(1))} / {len(shaped(-1))} |", flush=True)
    print(f"\ntotal {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
