"""Diagnosis on random foreign cases: is the search trapped? (issue 12, item 1)

Each case hides one effect in the independent foreign simulator (tests/foreign_sim.py: its own
numerics and effect forms), with its size drawn over a decade (log-uniform, random sign where
it has one), a cable's anchor anywhere within +-50 um of where the runs start, and nuisance
changes of k, c, mu, d within +-8 %; 2 nm sensor noise; the user's 10 recordings of issue 12
(forward and backward sawtooths at 100 and 60 V, 300 Hz and 1 kHz, a long forward-then-back
run, a rig step and two rig triangles). Only effects whose form the library has are drawn
(plus clean benches): a case is *right* when the verdict names the hidden physics (the effect
or a form of it, or lists it as equivalent) and explains it, or says no_discrepancy for a clean bench; *wrong* when it
names another effect; anything else is *missed*. Seeded: the same command gives the same cases.

    nice -n 10 python benchmarks/diagnose_random.py [--cases 30] [--seed 12] [--json]
    python benchmarks/diagnose_random.py --range 15:30 > b.md      # a share of the cases (two machines)
    python benchmarks/diagnose_random.py --only 12 25               # chosen cases (of the same sequence)
    python benchmarks/diagnose_random.py --summarize a.md b.md      # one summary of the printed tables
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]

import numpy as np  # noqa: E402

from foreign_sim import ForeignBench, user_set  # noqa: E402
from idmbench.diagnose.engine import diagnose  # noqa: E402
from idmbench.model.effects import physics_of  # noqa: E402


def _log_uniform(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _sign(rng):
    return 1.0 if rng.uniform() < 0.5 else -1.0


KINDS = ("none", "tilt", "asym_friction", "viscous", "cable", "stribeck", "amp_hz", "slew", "log_creep",
         "exp_creep", "asym_creep", "bouc_wen", "poly_nonlinearity")
"""Hidden in turn (case i hides KINDS[i % 13]), each with random sizes."""


def draw(rng, mu: float, kind: str) -> tuple[str, dict, dict, str]:
    """(physics expected, foreign effects, bench changes, what was hidden) of one case."""
    if kind == "none":
        return "none", {}, {}, "-"
    if kind == "tilt":
        a = _sign(rng) * _log_uniform(rng, 0.1, 1.0)
        return "tilt", {"tilt": {"angle_deg": a}}, {}, f"angle {a:+.3f} deg"
    if kind == "asym_friction":
        a = _sign(rng) * _log_uniform(rng, 0.01, 0.1)
        return "asymmetric_friction", {"asym_friction": {"mu_fwd": mu * (1 + a), "mu_bwd": mu * (1 - a)}}, {}, \
            f"mu fwd/bwd x(1 {a:+.3f})"
    if kind == "viscous":
        b = _log_uniform(rng, 10.0, 100.0)
        return "viscous_friction", {"viscous": {"b": b}}, {}, f"b {b:.3g} N s/m"
    if kind == "cable":
        k, x0 = _log_uniform(rng, 300.0, 3000.0), float(rng.uniform(-50e-6, 50e-6))
        L = 0.02  # tanh far from saturation over the ~150 um of travel: a linear spring
        return "cable_spring", {"cable": {"F0": k * L, "L": L, "x0": x0}}, {}, f"k {k:.0f} N/m, anchor {x0 * 1e6:+.1f} um"
    if kind == "stribeck":
        s = _log_uniform(rng, 0.1, 1.0)
        return "stribeck", {"stribeck_exp": {"mu_s": mu * (1 + s), "mu_k": mu, "v_s": 1e-5}}, {}, \
            f"static {s:+.0%} over kinetic"
    if kind == "amp_hz":
        f = _log_uniform(rng, 1500.0, 6000.0)
        return "amp_bandwidth", {}, {"amp_hz": f}, f"amplifier corner {f:.0f} Hz"
    if kind == "slew":
        r = _log_uniform(rng, 0.1, 1.0)
        return "amp_slew_rate", {"slew": {"rate_v_per_us": r}}, {}, f"slew {r:.3g} V/us"
    if kind == "log_creep":
        g = _log_uniform(rng, 0.005, 0.05)
        return "creep", {"log_creep": {"gamma": g}}, {}, f"log creep {g:.3g}/decade"
    if kind == "exp_creep":
        c = {"a1": _log_uniform(rng, 0.005, 0.03), "tau1_s": _log_uniform(rng, 0.003, 0.03),
             "a2": _log_uniform(rng, 0.005, 0.03), "tau2_s": _log_uniform(rng, 0.1, 1.0)}
        return "creep", {"exp_creep": c}, {}, "two exponentials " + ", ".join(f"{k} {v:.3g}" for k, v in c.items())
    if kind == "asym_creep":
        c = {"a_up": _log_uniform(rng, 0.005, 0.03), "tau_up_s": _log_uniform(rng, 0.01, 0.1),
             "a_down": _log_uniform(rng, 0.02, 0.08), "tau_down_s": _log_uniform(rng, 0.01, 0.1)}
        return "creep", {"asym_creep": c}, {}, "rise/fall " + ", ".join(f"{k} {v:.3g}" for k, v in c.items())
    if kind == "bouc_wen":
        s = _log_uniform(rng, 0.5, 2.0)
        c = {"alpha": _log_uniform(rng, 0.1, 0.5), "beta": 0.0075 * s, "gamma": 0.0025 * s}
        return "hysteresis", {"bouc_wen": c}, {}, "Bouc-Wen " + ", ".join(f"{k} {v:.3g}" for k, v in c.items())
    a2 = _sign(rng) * _log_uniform(rng, 0.03, 0.3)
    return "piezo_nonlinearity", {"poly_nonlinearity": {"a2": a2}}, {}, f"quadratic a2 {a2:+.3f}"


def _summary(rows: list[dict]) -> dict:
    n = len(rows)
    counts = {k: sum(r["result"] == k for r in rows) for k in ("right", "wrong", "missed")}
    times = sorted(r["seconds"] for r in rows)
    cpus = sorted(r["cpu_s"] for r in rows)
    print(f"\n{n} cases: right {counts['right']} ({counts['right'] / n:.0%}), wrong effect named {counts['wrong']}, "
          f"missed {counts['missed']}; diagnose wall median {times[n // 2]:.1f} s, max {times[-1]:.1f} s; "
          f"CPU (this process and its fit workers) median {cpus[n // 2]:.1f} s, max {cpus[-1]:.1f} s "
          f"(10 recordings, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the end)")
    return counts


def _read_table(path: str) -> list[dict]:
    """Rows of a table this script printed (case, result, wall and CPU seconds)."""
    out = []
    for line in open(path):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 11 and cells[0].isdigit():
            out.append({"case": int(cells[0]), "result": cells[8], "seconds": float(cells[9]), "cpu_s": float(cells[10])})
    return out


def _cpu() -> float:
    """CPU seconds of this process and its reaped children (the candidate-fit workers), s."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def timed(fn, *args, **kwargs):
    """(fn(*args, **kwargs), wall s, CPU s of this process and its fit workers)."""
    t0, c0 = time.perf_counter(), _cpu()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0, _cpu() - c0


def judge(expected: str, j: dict) -> str:
    if expected == "none":
        return "right" if j["verdict"] == "no_discrepancy" else ("wrong" if j["effects"] else "missed")
    if not j["effects"]:
        return "missed"
    top = j["effects"][0]
    if expected in {physics_of(n) for n in (top["name"], *top["equivalent_to"])}:
        return "right" if j["verdict"] == "explained" else "missed"
    return "wrong"


def random_cases_parser(doc: str, cases: int) -> argparse.ArgumentParser:
    """The options of a seeded random-case benchmark (this one and diagnose_planar_random.py)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--cases", type=int, default=cases)
    ap.add_argument("--seed", type=int, default=12)
    ap.add_argument("--range", help="A:B runs cases A..B-1 only (of the same seeded sequence)")
    ap.add_argument("--only", type=int, nargs="+", help="run these case numbers only (of the same seeded sequence)")
    ap.add_argument("--summarize", nargs="+", help="summarise tables printed by earlier runs instead")
    return ap


TABLE_HEADER = ("| # | hidden | truth | verdict | named | rms nominal (nm) | rms final (nm) | floor (nm) | result "
                "| wall (s) | CPU (s) |\n|---|---|---|---|---|---|---|---|---|---|---|")


def cases_asked(a, read_table, summary) -> list[int] | None:
    """The case numbers to run (--only, else --range, else --cases), the table's header printed;
    None when --summarize summarised the tables of earlier runs (read_table: the rows of one)."""
    if a.summarize:
        summary(list({r["case"]: r for path in a.summarize for r in read_table(path)}.values()))
        return None
    first, last = (int(x) for x in a.range.split(":")) if a.range else (0, a.cases)
    print(TABLE_HEADER)
    return list(a.only) if a.only else list(range(first, last))


def main() -> int:
    ap = random_cases_parser(__doc__, 30)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    asked = cases_asked(a, _read_table, _summary)
    if asked is None:
        return 0
    rows = []
    for i in asked:
        rng = np.random.default_rng([a.seed, i])
        nuis = {f: base * (1 + rng.uniform(-0.08, 0.08)) for f, base in (("k", 1e7), ("c", 200.0), ("mu", 0.3), ("d", 1e-7))}
        expected, effects, bench, what = draw(rng, nuis["mu"], KINDS[i % len(KINDS)])
        recs = user_set(ForeignBench(**nuis, **bench, seed=1000 + i, effects=effects))
        d, dt, cpu = timed(diagnose, recs)
        j = d.as_json()
        res = judge(expected, j)
        named = "-"
        if j["effects"]:
            top = j["effects"][0]
            named = top["name"] + (f" (= {', '.join(top['equivalent_to'])})" if top["equivalent_to"] else "")
        row = {"case": i, "expected": expected, "truth": what, "verdict": j["verdict"], "named": named,
               "rms_nominal_nm": j["rms_nominal_m"] * 1e9, "rms_final_nm": j["rms_final_m"] * 1e9,
               "floor_nm": j["noise_floor_m"] * 1e9, "result": res, "seconds": dt, "cpu_s": cpu,
               "params": j["effects"][0]["params"] if j["effects"] else {}}
        rows.append(row)
        print(f"| {i} | {expected} | {what} | {j['verdict']} | {named} | {row['rms_nominal_nm']:.4g} | "
              f"{row['rms_final_nm']:.3g} | {row['floor_nm']:.2f} | {res} | {dt:.1f} | {cpu:.1f} |", flush=True)
    counts = _summary(rows)
    if a.json:
        print(json.dumps({"benchmark": "diagnose_random", "seed": a.seed, "counts": counts, "rows": rows}, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
