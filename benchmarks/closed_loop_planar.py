"""Planar closed-loop positioning: accuracy and settle time on the 2-D stage (not a test).

    python benchmarks/closed_loop_planar.py [--moves 50] [--hold-s 0.2] [--seed 0] [--profiles ...]

On the host model (the emulator runs the same code and gives the same recording, bit for bit:
tests/test_closed_loop_planar.py), for the nominal planar stage (2 nm rms noise on each laser
axis, N = 128), the same stage with the limit-surface friction law, and one with unequal piezos
(d = 1.0, 0.85, 1.1 x 10 nm/V):

1. the planar step table is measured on that stage (``idmbench calibrate steps --stage planar --model``);
2. ``--moves`` random targets, x and y uniform within +-100 um, theta within +-0.05 deg, moved to
   one after the other from where the plate is, window 10 nm (radius in x, y) and 2 urad, dwell
   50 ms, then held for ``--hold-s``: the final error (the true plate pose at the end, mean of the
   last 32 ticks, and as the laser shows it: the pose of the mean of the last 32 words of each axis),
   the settle time (until SETTLED, including the dwell), the steps, the largest error while
   holding (12.8 ms sliding means of the words), and every move that did not end within both
   windows.

Prints Markdown tables, and the wall time of the whole run with the plant's ticks per second.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from idmbench.experiment.planar_goto import (  # noqa: E402
    PlanarCalibrationPlan,
    PlanarGotoRequest,
    calibrate_planar_on_model,
    simulate_planar_goto,
)
from idmbench.model.planar_bench import PlanarBenchModel  # noqa: E402
from idmbench.model.profile import parse_profile  # noqa: E402

BASE = '[stage]\nkind = "planar"\n'
PROFILES = {  # name: (label, profile TOML)
    "nominal": ("nominal planar", ""),
    "limit_surface": ("limit-surface friction", '[planar]\nfriction = "limit_surface"\n'),
    "unequal": ("unequal piezos (d x 1.0, 0.85, 1.1)", "[planar]\nd = [1e-7, 0.85e-7, 1.1e-7]\n"),
}
TOL_M, TOL_RAD = 10e-9, 2e-6


class TruePose:
    """Wraps the bench's step: keeps the true plate poses of every tick."""

    def __init__(self, bench: PlanarBenchModel):
        self.bench = bench
        self._step = bench.step  # the bench's own step (bench.step is this wrapper's during the moves)
        self.parts: list[np.ndarray] = []
        self.ticks = 0

    def step(self, codes):
        counts = self._step(codes)
        self.parts.append(self.bench.last_poses.copy())
        self.ticks += len(codes)
        return counts

    def take(self) -> np.ndarray:
        out = np.concatenate(self.parts) if self.parts else np.zeros((0, 3))
        self.parts = []
        return out


def run_profile(name: str, moves: int, hold_s: float, dwell_s: float, seed: int) -> dict:
    label, toml = PROFILES[name]
    profile = parse_profile(BASE + toml)
    bench = PlanarBenchModel(profile)
    t0 = time.perf_counter()
    table = calibrate_planar_on_model(profile, PlanarCalibrationPlan(500.0), bench)
    t_cal = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    wrap = TruePose(bench)
    bench_step = bench.step
    rows = []
    t1 = time.perf_counter()
    ticks0 = wrap.ticks
    bench.step = wrap.step  # the controller's loop calls bench.step: record the true poses too
    try:
        for i in range(moves):
            target = (rng.uniform(-100e-6, 100e-6), rng.uniform(-100e-6, 100e-6),
                      math.radians(rng.uniform(-0.05, 0.05)))
            req = PlanarGotoRequest.from_options(target=target, tol_m=TOL_M, tol_rad=TOL_RAD, dwell_s=dwell_s,
                                                 hold_s=hold_s, profile=profile)
            req = PlanarGotoRequest(**{**req.__dict__, "step_map": table})
            wrap.take()
            _, res = simulate_planar_goto(req, bench=bench)
            true = wrap.take()
            e_true = np.array(target) - true[-32:].mean(axis=0)
            rows.append({"i": i + 1, "target": target, "status": res.status, "reason": res.reason,
                         "err_m": res.final_error_m, "err_rad": abs(res.final_error_rad),
                         "true_m": float(math.hypot(e_true[0], e_true[1])), "true_rad": float(abs(e_true[2])),
                         "settle": res.settle_time_s, "steps": res.steps, "hold_m": res.max_error_while_holding_m,
                         "hold_rad": res.max_error_while_holding_rad, "ticks": res.samples})
    finally:
        bench.step = bench_step
    wall = time.perf_counter() - t1
    return {"name": name, "label": label, "rows": rows, "t_cal": t_cal, "wall": wall,
            "ticks": wrap.ticks - ticks0}


def ok(r, m="err_m", rad="err_rad") -> bool:
    return r[m] is not None and r[m] <= TOL_M and r[rad] <= TOL_RAD


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--moves", type=int, default=50)
    ap.add_argument("--hold-s", type=float, default=0.2)
    ap.add_argument("--dwell-ms", type=float, default=50.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profiles", nargs="+", default=list(PROFILES), choices=list(PROFILES))
    args = ap.parse_args()
    t_all = time.perf_counter()
    results = [run_profile(p, args.moves, args.hold_s, args.dwell_ms / 1000, args.seed) for p in args.profiles]
    print(f"{args.moves} random targets within +-100 um (x, y) and +-0.05 deg, one after the other; window "
          f"{TOL_M * 1e9:g} nm / {TOL_RAD * 1e6:g} urad, dwell {args.dwell_ms:g} ms, hold {args.hold_s:g} s; "
          f"steps at 500 Hz; 2 nm rms noise per axis, N = 128.\n")
    print("| stage | within 10 nm and 2 urad (laser) | (true) | median error (nm / urad, laser) | "
          "max error (nm / urad, laser) | settled | in window all hold (laser) | median steps | "
          "settle time median (s) | p90 (s) | max (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for res in results:
        rows = res["rows"]
        n = len(rows)
        good = [r for r in rows if r["err_m"] is not None]
        settle = sorted(r["settle"] for r in rows if r["settle"] is not None)
        held = sum(1 for r in rows if r["hold_m"] is not None and r["hold_m"] <= TOL_M and r["hold_rad"] <= TOL_RAD)
        p90 = settle[min(len(settle) - 1, int(math.ceil(0.9 * len(settle))) - 1)] if settle else float("nan")
        print(f"| {res['label']} | {100 * sum(ok(r) for r in rows) / n:.0f} % | "
              f"{100 * sum(ok(r, 'true_m', 'true_rad') for r in rows) / n:.0f} % | "
              f"{statistics.median(r['err_m'] for r in good) * 1e9:.2f} / "
              f"{statistics.median(r['err_rad'] for r in good) * 1e6:.3f} | "
              f"{max(r['err_m'] for r in good) * 1e9:.2f} / {max(r['err_rad'] for r in good) * 1e6:.3f} | "
              f"{sum(r['status'] in ('settled', 'holding') for r in rows)}/{n} | {held}/{n} | "
              f"{statistics.median(r['steps'] for r in rows):.0f} | "
              f"{statistics.median(settle) if settle else float('nan'):.4f} | {p90:.4f} | "
              f"{max(settle) if settle else float('nan'):.4f} |")
    print()
    for res in results:
        bad = [r for r in res["rows"] if not ok(r) or r["status"] not in ("settled", "holding")]
        speed = res["ticks"] / res["wall"]
        print(f"{res['label']}: calibration {res['t_cal']:.1f} s, moves {res['wall']:.1f} s wall for "
              f"{res['ticks']} ticks ({speed:,.0f} ticks/s, {res['ticks'] / 20000 / res['wall']:.2f} x real time)")
        for r in bad:
            x, y, th = r["target"]
            print(f"  move {r['i']} to ({x * 1e6:.2f} um, {y * 1e6:.2f} um, {math.degrees(th):.4f} deg): {r['status']}"
                  f"{' (' + r['reason'] + ')' if r['reason'] else ''}, error {r['err_m'] * 1e9:.2f} nm / "
                  f"{r['err_rad'] * 1e6:.3f} urad, {r['steps']} steps")
    print(f"\n(whole run {time.perf_counter() - t_all:.1f} s)")


if __name__ == "__main__":
    main()
