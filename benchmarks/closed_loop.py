"""Closed-loop positioning accuracy and settle time, against the open-loop way (not a test).

    python benchmarks/closed_loop.py [--moves 100] [--freq 500] [--dwell-ms 50] [--hold-s 1] [--seed 0]
                                     [--steps shaped|plain]

On the host model (the emulator runs the same code and gives the same recording, bit for bit:
tests/test_closed_loop.py), for the nominal bench and for profiles with a 0.5 deg tilt, a
3000 N/m cable, piezo creep (2 % per decade) and 5 % asymmetric friction, each with 2 nm rms
sensor noise, at N = 128 and N = 256:

1. the step-size map is measured on that bench (``idmbench calibrate steps --model``: by default
   the plain and the shaped steps, the shapers' ZVD spacing from the ringing the laser shows;
   ``--steps plain``: the plain steps only, the controller of before, for comparison);
2. ``--moves`` random targets within +-200 um, moved to one after the other, window one laser
   count, dwell 50 ms, then held for ``--hold-s``: final |error| (true slider position at the end,
   and as the laser shows it: the mean of the last 32 words), whether it stayed in the window
   during the hold (12.8 ms sliding means of the laser words; the true position at every tick,
   which includes the transients of correction steps), steps;
3. 20 moves of exactly 100 um (alternately forward and back): the median settle time (until
   SETTLED, i.e. including the dwell);
4. the open-loop way on the same targets: the mean step per cycle from a 40-cycle run each way
   (what ``idmbench run --json`` reports as mean_step_m), then round(distance / mean step) cycles
   from the true start position (the most favourable open loop: it knows where it starts);
5. the reach of full-amplitude single steps from 0 each way (``reach``): of the shaped ones when
   the map has them.

Prints Markdown tables.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from idmbench.control.steps import coarse_cycle, period_ticks, single_step  # noqa: E402
from idmbench.experiment.goto import CalibrationPlan, GotoRequest, calibrate_on_model, simulate_goto  # noqa: E402
from idmbench.model.bench import BenchModel  # noqa: E402
from idmbench.model.constants import count_m  # noqa: E402
from idmbench.model.profile import parse_profile  # noqa: E402

PROFILES = {  # name: (label, profile TOML)
    "nominal": ("nominal", ""),
    "tilt": ("tilt 0.5 deg", "[effects.tilt]\nangle_deg = 0.5\n"),
    "cable": ("cable 3000 N/m", "[effects.cable_spring]\nk_n_per_m = 3000.0\n"),
    "creep": ("creep 2 %/decade", "[effects.creep]\nrate = 0.02\n"),
    "asymmetric": ("asymmetric friction 5 %", "[effects.asymmetric_friction]\nasymmetry = 0.05\n"),
}


class TruePosition:
    """Wraps the bench's laser: keeps the true positions it is asked to measure (m)."""

    def __init__(self, sensor):
        self.sensor = sensor
        self.parts: list[np.ndarray] = []

    def reset(self):
        self.sensor.reset()

    def counts(self, x):
        self.parts.append(np.array(x, dtype=np.float64))
        return self.sensor.counts(x)

    def take(self) -> np.ndarray:
        x = np.concatenate(self.parts) if self.parts else np.zeros(0)
        self.parts = []
        return x


def profile_for(name: str, optics_n: int):
    return parse_profile(PROFILES[name][1] + f"[sensor]\noptics_n = {optics_n}\nnoise_m = 2e-9\nseed = 1\n", name)


def closed_loop(profile, targets, args, hold_s):
    one = count_m(profile.sensor.optics_n)
    bench = BenchModel(profile, "idm")
    tap = TruePosition(bench.sensor)
    bench.sensor = tap
    step_map = calibrate_on_model(profile, CalibrationPlan(args.freq, steps=args.steps), bench)
    tap.take()
    req = GotoRequest.from_options(targets_m=targets, tol_m=one, dwell_s=args.dwell_ms / 1e3, timeout_s=5.0,
                                   hold_s=hold_s, freq_hz=args.freq, profile=profile)
    req = GotoRequest(**{**req.__dict__, "step_map": step_map})
    rows = []

    def record(i, words, codes):
        x = tap.take()[: len(words)]
        rows.append({"x_true": x, "words": words})

    _, results = simulate_goto(req, bench=bench, record=record, stop_on_failure=False)
    out = []
    for res, row, target in zip(results, rows, targets):
        settled = None if res.settle_time_s is None else int(round(res.settle_time_s * 20000))
        true_final = row["x_true"][-1] - target
        hold_true = None
        hold_meas = res.max_error_while_holding_m  # 12.8 ms sliding means of the laser words
        if settled is not None:
            hold_true = float(np.max(np.abs(row["x_true"][settled:] - target)))
        out.append({"status": res.status, "final_true": true_final, "final_laser": res.final_error_m,
                    "hold_true": hold_true, "hold_laser": hold_meas, "settle": res.settle_time_s, "steps": res.steps,
                    "holding": any(s == "holding" for s, _ in res.transitions), "transitions": res.transitions,
                    "target": target})
    return out, step_map, bench


def open_loop(profile, targets, freq):
    """round(distance / mean step) full-amplitude cycles from the true start; the error at rest after."""
    period = period_ticks(freq)
    bench = BenchModel(profile, "idm")
    tap = TruePosition(bench.sensor)
    bench.sensor = tap
    mean = {}
    for d in (+1, -1):  # what `idmbench run --cycles 40` reports as mean_step_m
        bench.reset()
        tap.take()
        bench.step(np.concatenate([np.tile(coarse_cycle(255, period, d), 40), np.zeros(100, np.uint8)]))
        x = tap.take()
        mean[d] = (x[-1] - x[0]) / 40
    bench.reset()
    tap.take()
    bench.step(np.zeros(1, np.uint8))
    pos = tap.take()[-1]
    errs = []
    for t in targets:
        d = 1 if t > pos else -1
        n = int(round(abs(t - pos) / abs(mean[d])))
        if n:
            bench.step(np.concatenate([np.tile(coarse_cycle(255, period, d), n), np.zeros(200, np.uint8)]))
            pos = tap.take()[-1]
        errs.append(pos - t)
    return np.array(errs), mean


def reach(profile, freq, step_codes=None):
    """How far full-amplitude single steps carry the slider from 0 each way (m): where 100 of
    them in a row gain less than one count (a cable's pull grows until the steps vanish);
    infinite when they still move beyond 1 mm. ``step_codes(direction)``: the DA codes of one
    step and its wait (default: the plain single step of the controller)."""
    if step_codes is None:
        def step_codes(d):
            return single_step(255, period_ticks(freq), d, 40)
    out = {}
    for d in (+1, -1):
        bench = BenchModel(profile, "idm")
        tap = TruePosition(bench.sensor)
        bench.sensor = tap
        step = np.tile(step_codes(d), 100)
        last, out[d] = 0.0, d * np.inf
        for _ in range(40):  # up to 4000 steps
            bench.step(step)
            x = tap.take()[-1]
            if abs(x - last) < count_m(profile.sensor.optics_n):
                out[d] = x
                break
            if abs(x) > 1e-3:
                break
            last = x
    return out


def fmt_reach(r) -> str:
    return " .. ".join("beyond 1 mm" if np.isinf(r[d]) else f"{r[d] * 1e6:+.0f}" for d in (-1, 1))


def settle_times(profile, args):
    bench_targets = []
    rng = np.random.default_rng(args.seed + 99)
    base = rng.uniform(-100e-6, 0)
    for i in range(20):
        bench_targets.append(base + (100e-6 if i % 2 == 0 else 0.0))
    one = count_m(profile.sensor.optics_n)
    bench = BenchModel(profile, "idm")
    step_map = calibrate_on_model(profile, CalibrationPlan(args.freq, steps=args.steps), bench)
    # first move to the base, then 20 moves of exactly 100 um
    req = GotoRequest.from_options(targets_m=[base] + bench_targets, tol_m=one, dwell_s=args.dwell_ms / 1e3,
                                   timeout_s=5.0, hold_s=0.0, freq_hz=args.freq, profile=profile)
    req = GotoRequest(**{**req.__dict__, "step_map": step_map})
    _, results = simulate_goto(req, bench=bench, stop_on_failure=False)
    return [r.settle_time_s for r in results[1:] if r.settle_time_s is not None], sum(r.status == "failed" for r in results)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--moves", type=int, default=100)
    ap.add_argument("--freq", type=float, default=500.0, help="step frequency, Hz")
    ap.add_argument("--dwell-ms", type=float, default=50.0)
    ap.add_argument("--hold-s", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", choices=["both", "plain"], default="both", help="single steps of the map")
    ap.add_argument("--optics", type=int, nargs="+", default=[128, 256])
    ap.add_argument("--profiles", nargs="+", default=list(PROFILES), choices=list(PROFILES))
    ap.add_argument("--verbose", action="store_true", help="details of the moves that failed, corrected or missed")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    targets = list(rng.uniform(-200e-6, 200e-6, args.moves))
    t0 = time.perf_counter()
    print(f"# Closed loop: {args.moves} random targets within +-200 um, window one count, dwell {args.dwell_ms:g} ms, "
          f"hold {args.hold_s:g} s, {args.steps} steps at {args.freq:g} Hz, 2 nm sensor noise\n")
    print("| bench | N | count (nm) | final \\|err\\| <= 1 count (true) | (laser) | median \\|err\\| (nm) | max \\|err\\| (nm) "
          "| in window all hold (laser) | (true) | moves that corrected in hold | failed | median steps | "
          "median settle 100 um (s) | open loop \\|err\\| median (nm) | open loop <= 1 count | reach (um) "
          "| <= 1 count, targets in reach |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in args.optics:
        for name in args.profiles:
            prof = profile_for(name, n)
            one = count_m(n)
            t1 = time.perf_counter()
            moves, step_map, _ = closed_loop(prof, targets, args, args.hold_s)
            ok = [m for m in moves if m["status"] != "failed"]
            if args.verbose:
                for m in moves:
                    if m["holding"] or m["status"] == "failed" or abs(m["final_true"]) > one:
                        print("<!--", {k: m[k] for k in ("target", "status", "final_true", "final_laser", "hold_true",
                                                         "hold_laser", "steps")}, m["transitions"], "-->")
            ft = np.array([abs(m["final_true"]) for m in moves])
            fl = np.array([abs(m["final_laser"]) if m["final_laser"] is not None else np.inf for m in moves])
            in_hold_l = sum(m["hold_laser"] is not None and m["hold_laser"] <= one for m in moves)
            in_hold_t = sum(m["hold_true"] is not None and m["hold_true"] <= one for m in moves)
            settles, failed100 = settle_times(prof, args)
            h = step_map.shaper_half_ticks
            r = reach(prof, args.freq, lambda d: single_step(255, period_ticks(args.freq), d, 40, h))
            inside = [r[-1] < t < r[1] for t in targets]
            ok_inside = sum(a and abs(m["final_true"]) <= one for a, m in zip(inside, moves))
            ol, mean = open_loop(prof, targets, args.freq)
            print(f"| {PROFILES[name][0]} | {n} | {one * 1e9:.2f} | {np.mean(ft <= one) * 100:.0f} % | {np.mean(fl <= one) * 100:.0f} % "
                  f"| {np.median(ft) * 1e9:.2f} | {ft.max() * 1e9:.2f} | {in_hold_l}/{len(moves)} | {in_hold_t}/{len(moves)} "
                  f"| {sum(m['holding'] for m in moves)} | {len(moves) - len(ok)} + {failed100} "
                  f"| {statistics.median(m['steps'] for m in moves):.0f} "
                  f"| {statistics.median(settles):.4f} | {np.median(np.abs(ol)) * 1e9:.0f} | {np.mean(np.abs(ol) <= one) * 100:.0f} % "
                  f"| {fmt_reach(r)} | {ok_inside}/{sum(inside)} |",
                  flush=True)
            print(f"<!-- {name} N={n}: {time.perf_counter() - t1:.1f} s; shaper {h} ticks "
                  f"(ringing {step_map.meta.get('ringing_hz', '-')} Hz); mean step fwd {mean[1] * 1e6:.4f} um, "
                  f"bwd {mean[-1] * 1e6:.4f} um; max settle 100 um {max(settles):.4f} s -->", flush=True)
    print(f"\ntotal {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
