"""Planar diagnosis on random concealed cases of the foreign planar simulator (issue 12, items 1, 3, 5).

Each case hides one effect, or two at once, in tests/foreign_planar_sim.py (its own numerics and
effect forms: a superellipsoid limit surface, pressure ~ r^n, a tilt that loads the counter-masses
too, a string cable from a world anchor, friction changing with the instantaneous sliding
direction), sizes drawn over wide ranges (log-uniform over a decade or so, directions uniform),
behind nuisance changes common to the three actuators (d, k, c within +-5 %, mu within +-8 %),
2 nm noise per laser axis, the 15 runs of the planar characterisation plan. Case i hides
KINDS[i % len(KINDS)]: a clean stage, each of the six effects alone, then six pairs.

A case is *right* when the verdict is ``explained`` (``no_discrepancy`` for a clean stage) and the
selected effects (with their equivalents) name every hidden one and nothing unrelated; *wrong*
when a selected effect is unrelated to every hidden one (diagnose_planar.PHYSICS: a tilt and
direction-dependent friction are both a direction-dependent force); anything else is *missed*.
Seeded: the same command gives the same cases.

    nice -n 10 python benchmarks/diagnose_planar_random.py [--cases 20] [--seed 12]
    python benchmarks/diagnose_planar_random.py --range 10:20 > b.md     # a share of the cases
    python benchmarks/diagnose_planar_random.py --summarize a.md b.md     # one summary of the tables
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "benchmarks")]

import numpy as np  # noqa: E402

import foreign_planar_sim as F  # noqa: E402
from diagnose_planar import PHYSICS  # noqa: E402
from diagnose_random import cases_asked, random_cases_parser, timed  # noqa: E402
from idmbench.diagnose.planar import diagnose_planar  # noqa: E402
from idmbench.diagnose.planar_plan import PLANAR_PLAN  # noqa: E402

SINGLES = ("actuator_mismatch", "limit_surface", "contact_pressure", "planar_tilt", "planar_cable", "direction_friction")
PAIRS = (("planar_tilt", "contact_pressure"), ("planar_cable", "actuator_mismatch"), ("planar_tilt", "actuator_mismatch"),
         ("contact_pressure", "planar_cable"), ("limit_surface", "planar_tilt"), ("direction_friction", "contact_pressure"))
KINDS: tuple[tuple[str, ...], ...] = ((), *((s,) for s in SINGLES), *PAIRS)


def _log_uniform(rng, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _factor(rng, lo: float, hi: float) -> float:
    return 1.0 + (1.0 if rng.uniform() < 0.5 else -1.0) * _log_uniform(rng, lo, hi)


def draw(rng, effect: str, nuis: dict) -> tuple[dict, str]:
    """(ForeignPlanar fields, what was hidden) of one effect."""
    if effect == "actuator_mismatch":
        fd = [1.0] + [_factor(rng, 0.03, 0.12) for _ in range(2)]
        fk = [1.0] + [_factor(rng, 0.05, 0.2) for _ in range(2)]
        order = rng.permutation(3)  # which actuator is the reference
        fd, fk = [fd[i] for i in order], [fk[i] for i in order]
        return ({"d": tuple(nuis["d"] * f for f in fd), "k": tuple(nuis["k"] * f for f in fk)},
                "d x (" + ", ".join(f"{f:.3f}" for f in fd) + "), k x (" + ", ".join(f"{f:.3f}" for f in fk) + ")")
    if effect == "limit_surface":
        p = _log_uniform(rng, 1.6, 3.0)
        return {"law": "limit", "ls_exponent": p}, f"superellipsoid exponent {p:.2f}"
    if effect == "contact_pressure":
        n = _log_uniform(rng, 0.5, 6.0)
        return {"pressure_exponent": n}, f"pressure ~ r^{n:.2f} (moment factor {(n + 2) / (n + 3):.3f})"
    if effect == "planar_tilt":
        a, az = _log_uniform(rng, 0.1, 1.0), float(rng.uniform(0, 360))
        return {"tilt_deg": a, "tilt_azimuth_deg": az}, f"tilt {a:.3f} deg uphill toward {az:.0f} deg"
    if effect == "planar_cable":
        dist, az = _log_uniform(rng, 0.005, 0.05), float(rng.uniform(0, 2 * math.pi))
        t0, k = _log_uniform(rng, 0.01, 0.1), _log_uniform(rng, 300.0, 3000.0)
        return ({"cable_anchor": (dist * math.cos(az), dist * math.sin(az)), "cable_t0_n": t0, "cable_k": k},
                f"string to {dist * 1e3:.1f} mm toward {math.degrees(az):.0f} deg, {t0:.3f} N, {k:.0f} N/m")
    if effect == "direction_friction":
        a, az = _log_uniform(rng, 0.02, 0.1), float(rng.uniform(0, 360))
        return {"aniso": a, "aniso_dir_deg": az}, f"mu x (1 + {a:.3f} cos(psi - {az:.0f} deg))"
    raise KeyError(effect)


def case(seed: int, i: int) -> tuple[tuple[str, ...], F.ForeignPlanar, str]:
    """(hidden effects, the stage, what was hidden) of case i."""
    rng = np.random.default_rng([seed, i])
    nuis = {"d": 1e-7 * (1 + rng.uniform(-0.05, 0.05)), "k": 1e7 * (1 + rng.uniform(-0.05, 0.05)),
            "c": 200.0 * (1 + rng.uniform(-0.05, 0.05)), "mu": 0.3 * (1 + rng.uniform(-0.08, 0.08))}
    fields = {"d": (nuis["d"],) * 3, "k": (nuis["k"],) * 3, "c": (nuis["c"],) * 3, "mu": nuis["mu"]}
    hidden = KINDS[i % len(KINDS)]
    whats = []
    for e in hidden:
        kw, what = draw(rng, e, nuis)
        fields.update(kw)
        whats.append(what)
    return hidden, F.ForeignPlanar(**fields, seed=2000 + i), "; ".join(whats) or "-"


def judge(hidden: tuple[str, ...], j: dict) -> str:
    if not hidden:
        return "right" if j["verdict"] == "no_discrepancy" else ("wrong" if j["effects"] else "missed")
    if not j["effects"]:
        return "missed"
    allowed = set().union(*(PHYSICS[h] for h in hidden))
    if any(e["name"] not in allowed for e in j["effects"]):
        return "wrong"
    named = {n for e in j["effects"] for n in (e["name"], *e["equivalent_to"])}
    return "right" if j["verdict"] == "explained" and set(hidden) <= named else "missed"


def _read_table(path: str) -> list[dict]:
    out = []
    with open(path) as fh:
        lines = fh.readlines()
    for line in lines:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 11 and cells[0].isdigit():
            out.append({"case": int(cells[0]), "result": cells[8], "final_floors": float(cells[6]) / float(cells[7]),
                        "pair": " + " in cells[1], "seconds": float(cells[9]), "cpu_s": float(cells[10])})
    return out


def _summary(rows: list[dict]) -> dict:
    n = len(rows)
    counts = {k: sum(r["result"] == k for r in rows) for k in ("right", "wrong", "missed")}
    pairs = [r for r in rows if r["pair"]]
    floors = [r["final_floors"] for r in rows if r["result"] == "right"]
    print(f"\n{n} cases ({len(pairs)} pairs): right {counts['right']} ({counts['right'] / n:.0%}; pairs "
          f"{sum(r['result'] == 'right' for r in pairs)} of {len(pairs)}), wrong effect named {counts['wrong']}, "
          f"missed {counts['missed']}; rms final of the right cases median {statistics.median(floors) if floors else 0:.2f} "
          f"noise floors, max {max(floors, default=0):.2f}; diagnose wall median {statistics.median(r['seconds'] for r in rows):.0f} s, "
          f"CPU (this process and its fit workers) median {statistics.median(r['cpu_s'] for r in rows):.0f} s, "
          f"max {max(r['cpu_s'] for r in rows):.0f} s ({os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the end)")
    return counts


def main() -> int:
    ap = random_cases_parser(__doc__, 20)
    ap.add_argument("--json", help="also write the rows to this file")
    a = ap.parse_args()
    asked = cases_asked(a, _read_table, _summary)
    if asked is None:
        return 0
    rows = []
    for i in asked:
        hidden, stage, what = case(a.seed, i)
        recs = F.plan_recordings(stage, PLANAR_PLAN)
        d, wall, cpu = timed(diagnose_planar, recs)
        j = d.as_json()
        res = judge(hidden, j)
        named = " + ".join(e["name"] + (f" (= {', '.join(e['equivalent_to'])})" if e["equivalent_to"] else "")
                           for e in j["effects"]) or "-"
        row = {"case": i, "hidden": " + ".join(hidden) or "none", "truth": what, "verdict": j["verdict"], "named": named,
               "rms_nominal_m": j["rms_nominal_m"], "rms_final_m": j["rms_final_m"], "floor_m": j["noise_floor_m"],
               "result": res, "wall_s": wall, "cpu_s": cpu, "effects": j["effects"], "warnings": j["warnings"],
               "candidates": [(c["name"], c["rms_m"], c["delta_ic"]) for c in j["candidates"]]}
        rows.append(row)
        print(f"| {i} | {row['hidden']} | {what} | {j['verdict']} | {named} | {j['rms_nominal_m'] * 1e9:.4g} | "
              f"{j['rms_final_m'] * 1e9:.3g} | {j['noise_floor_m'] * 1e9:.3g} | {res} | {wall:.0f} | {cpu:.0f} |", flush=True)
        if a.json:
            Path(a.json).write_text(json.dumps(rows, indent=1, default=float))
    _summary([{"result": r["result"], "final_floors": r["rms_final_m"] / r["floor_m"], "pair": " + " in r["hidden"],
               "seconds": r["wall_s"], "cpu_s": r["cpu_s"]} for r in rows])
    return 0


if __name__ == "__main__":
    sys.exit(main())
