"""Write a folder of "foreign" recordings (the characterize plan) with chosen effects.

    python benchmarks/foreign_recordings.py --effect bouc_wen --out DIR
    python benchmarks/foreign_recordings.py --effect tilt --param tilt.angle_deg=0.2 --nuisance 0.03 --seed 7 --out DIR
    python benchmarks/foreign_recordings.py --effect none --out DIR          # nominal physics
    python benchmarks/foreign_recordings.py --list                           # effects and default parameters

The recordings come from tests/foreign_sim.py, a simulator written independently of
idmbench.model with its own forms of the effects, so `idmbench diagnose DIR` can be judged on
data it was not built from. Each recording is DIR/<experiment>.csv (columns t_s, drive_v, x_m;
no effect names in the metadata). The ground truth (effects, parameters, bench values) goes to
DIR/truth.json, or to --truth PATH (use --truth - for none) to keep it out of the folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "tests"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import numpy as np  # noqa: E402

from foreign_sim import EFFECTS, ForeignBench, effect_params, standard_set  # noqa: E402
from idmbench.recording import write_recording  # noqa: E402

NUISANCE_FIELDS = ("k", "c", "mu", "d")


def _value(text: str):
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def build_bench(effects: list[str], params: list[str], bench_kv: list[str], nuisance: float, seed: int) -> ForeignBench:
    chosen: dict[str, dict] = {}
    for name in effects:
        for n in name.split(","):
            n = n.strip()
            if n and n != "none":
                if n not in EFFECTS:
                    raise SystemExit(f"unknown effect {n!r}; known: {', '.join(EFFECTS)}")
                chosen.setdefault(n, {})
    for kv in params:
        key, sep, val = kv.partition("=")
        eff, dot, par = key.partition(".")
        if not sep or not dot:
            raise SystemExit(f"--param wants EFFECT.PARAM=VALUE, not {kv!r}")
        if eff not in chosen:
            raise SystemExit(f"--param {kv}: effect {eff!r} is not selected (add --effect {eff})")
        chosen[eff][par] = _value(val)
    bench = ForeignBench(seed=seed, effects=chosen)
    if nuisance > 0:
        rng = np.random.default_rng([seed, 0x6E75])
        for f in NUISANCE_FIELDS:
            setattr(bench, f, getattr(bench, f) * (1.0 + rng.uniform(-nuisance, nuisance)))
    for kv in bench_kv:
        key, sep, val = kv.partition("=")
        if not sep or key not in {f.name for f in dataclasses.fields(ForeignBench)} or key in ("effects", "seed"):
            raise SystemExit(f"--bench wants FIELD=VALUE with FIELD one of k c mu d M m amp_hz noise_m dt, not {kv!r}")
        setattr(bench, key, _value(val))
    try:
        effect_params(bench)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    return bench


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--effect", action="append", default=[], help="effect name (repeat or comma-separate; 'none' for nominal)")
    ap.add_argument("--param", action="append", default=[], help="EFFECT.PARAM=VALUE override of a default magnitude")
    ap.add_argument("--bench", action="append", default=[], help="FIELD=VALUE bench value (k, c, mu, d, M, m, amp_hz, noise_m, dt)")
    ap.add_argument("--nuisance", type=float, default=0.0, help="random relative offsets of k, c, mu, d within +-X (seeded)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, help="output folder")
    ap.add_argument("--truth", default=None, help="where to write the ground truth JSON (default OUT/truth.json; '-' for none)")
    ap.add_argument("--list", action="store_true", help="list the effects and their default parameters")
    args = ap.parse_args(argv)
    if args.list:
        for name, par in EFFECTS.items():
            print(f"{name:18s} " + ", ".join(f"{k}={v}" for k, v in par.items()))
        return 0
    if args.out is None or not args.effect:
        ap.error("--effect and --out are required (or --list)")
    bench = build_bench(args.effect, args.param, args.bench, args.nuisance, args.seed)
    t0 = time.perf_counter()
    recs = standard_set(bench)
    sim_s = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    for r in recs:
        write_recording(args.out / f"{r.name}.csv", r)
    truth = {"source": "tests/foreign_sim.py", "effects": effect_params(bench),
             "bench": {f.name: getattr(bench, f.name) for f in dataclasses.fields(bench) if f.name != "effects"},
             "recordings": [r.name for r in recs], "simulate_s": round(sim_s, 2)}
    if args.truth != "-":
        path = Path(args.truth) if args.truth else args.out / "truth.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(truth, indent=2) + "\n")
    print(f"{len(recs)} recordings in {args.out} ({sim_s:.1f} s simulation); effects: "
          f"{', '.join(truth['effects']) or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
