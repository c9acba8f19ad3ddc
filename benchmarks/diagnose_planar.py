"""Planar diagnosis on concealed recordings of the foreign planar simulator (tests/foreign_planar_sim.py).

Each case hides one effect (in the simulator's own form) behind nuisance changes of d, k, c, mu
(+-5 %), makes the 15 runs of the planar characterisation plan (idmbench/diagnose/planar_plan.py)
with 2 nm noise per laser axis, and runs ``diagnose_planar`` on them, which sees only the
recordings. Prints one row per case: hidden effect, verdict, named effect, rms before and after,
noise floor, wall and CPU time.

    nice -n 10 python benchmarks/diagnose_planar.py [--cases 0,1,2] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import foreign_planar_sim as F
from diagnose_random import timed  # noqa: E402

from idmbench.diagnose.planar import diagnose_planar
from idmbench.diagnose.planar_plan import PLANAR_PLAN

NUISANCE = dict(mu=0.3 * 1.04, k=(0.97e7,) * 3, c=(210.0,) * 3, d=(0.98e-7,) * 3)
CASES = [
    ("none", "-", {}),
    ("actuator_mismatch", "d x (1, 0.90, 1.08), k x (1, 0.8, 1.1)",
     dict(d=(0.98e-7, 0.882e-7, 1.058e-7), k=(0.97e7, 0.776e7, 1.067e7))),
    ("limit_surface", "superellipsoid, exponent 2.5", dict(law="limit", ls_exponent=2.5)),
    ("contact_pressure", "pressure ~ r^3: moment factor 5/6", dict(pressure_exponent=3.0)),
    ("planar_tilt", "0.3 deg uphill toward 60 deg, counter-masses loaded too", dict(tilt_deg=0.3, tilt_azimuth_deg=60.0)),
    ("planar_cable", "string to (20, 8) mm, 0.05 N pretension, 3000 N/m", dict(cable_anchor=(0.02, 0.008), cable_t0_n=0.05, cable_k=3000.0)),
    ("direction_friction", "mu x (1 + 0.04 cos(psi - 30 deg))", dict(aniso=0.04, aniso_dir_deg=30.0)),
]
PHYSICS = {"actuator_mismatch": {"actuator_mismatch"}, "limit_surface": {"limit_surface"},
           "contact_pressure": {"contact_pressure"}, "planar_tilt": {"planar_tilt", "planar_cable", "direction_friction"},
           "planar_cable": {"planar_cable"}, "direction_friction": {"direction_friction", "planar_tilt"}}


def run_case(i: int) -> dict:
    hidden, truth, kw = CASES[i]
    stage = F.ForeignPlanar(**{**NUISANCE, **kw}, seed=100 + i)
    recs = F.plan_recordings(stage, PLANAR_PLAN)
    d, wall, cpu = timed(diagnose_planar, recs)
    j = d.as_json()
    named = j["effects"][0]["name"] if j["effects"] else "-"
    eq = j["effects"][0]["equivalent_to"] if j["effects"] else []
    if hidden == "none":
        result = "right" if j["verdict"] == "no_discrepancy" else ("wrong" if j["effects"] else "missed")
    elif not j["effects"]:
        result = "missed"
    else:
        result = "right" if named == hidden or hidden in eq else ("wrong" if named not in PHYSICS.get(hidden, ()) else "related")
    return {"case": i, "hidden": hidden, "truth": truth, "verdict": j["verdict"], "named": named, "equivalent": eq,
            "params": j["effects"][0]["params"] if j["effects"] else {}, "rms_nominal_m": j["rms_nominal_m"],
            "rms_final_m": j["rms_final_m"], "floor_m": j["noise_floor_m"], "result": result, "wall_s": wall, "cpu_s": cpu,
            "nominal_fit": j["nominal_fit"], "candidates": [(c["name"], c["rms_m"], c["delta_ic"]) for c in j["candidates"]]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default=",".join(str(i) for i in range(len(CASES))))
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    rows = []
    print("| # | hidden | truth | verdict | named | rms nominal (nm) | rms final (nm) | floor (nm) | result | wall (s) | CPU (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for i in (int(x) for x in a.cases.split(",")):
        r = run_case(i)
        rows.append(r)
        named = r["named"] + (f" (= {', '.join(r['equivalent'])})" if r["equivalent"] else "")
        print(f"| {i} | {r['hidden']} | {r['truth']} | {r['verdict']} | {named} | {r['rms_nominal_m'] * 1e9:.4g} | "
              f"{r['rms_final_m'] * 1e9:.3g} | {r['floor_m'] * 1e9:.3g} | {r['result']} | {r['wall_s']:.0f} | {r['cpu_s']:.0f} |",
              flush=True)
        if a.json:
            Path(a.json).write_text(json.dumps(rows, indent=1, default=float))
    right = sum(r["result"] == "right" for r in rows)
    wrong = sum(r["result"] == "wrong" for r in rows)
    print(f"\n{len(rows)} cases: right {right}, wrong effect named {wrong}; load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
