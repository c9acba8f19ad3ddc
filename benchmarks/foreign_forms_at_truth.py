"""Our library's forms run at the foreign bench's OWN parameters (no fit), recording by
recording, against the foreign simulator's noise-free output (tests/foreign_sim.py, the user's
10 recordings of issue 12, nuisance k 1.04e7, c 195, mu 0.31). It tells a form that is the
foreign physics (agreement far below the 2 nm noise) from one that only resembles it (where it
acts in the drive chain, say), before any fit could share a misfit out over k, c, d, mu.

    python benchmarks/foreign_forms_at_truth.py [--only NAME ...] [--json]

Rows: ``bouc_wen`` (the foreign l = gain d (Va - h), h driven by the amplifier output Va) against
``hysteresis_bouc_wen`` (the same loop on the commanded voltage, before the amplifier) and
``hysteresis_bouc_wen_output`` (on Va); ``lugre``, ``lugre_stiff`` (the foreign LuGre contacts of
benchmarks/diagnose_forms.py) against ``friction_lugre``; ``poly`` (the foreign quadratic piezo) against ``piezo_nonlinearity`` and
``piezo_polynomial``. Our general plant runs at 32 RK4 steps per tick.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]

import numpy as np  # noqa: E402

import foreign_sim as fs  # noqa: E402
from idmbench.model.effects import (BoucWenHysteresis, BoucWenOutput, EffectSet, FrictionLuGre,  # noqa: E402
                                    PiezoNonlinearity, PiezoPolynomial)
from idmbench.model.params import PlantParams  # noqa: E402

NUISANCE = dict(k=1.04e7, c=195.0, mu=0.31)
BW = {"alpha": 0.35, "beta": 0.0075, "gamma": 0.0025}
LUGRE = {"sigma0": 3e6, "sigma1": 300.0, "sigma2": 0.0, "fs_ratio": 1.25, "v_s": 1e-3}
LUGRE_STIFF = {"sigma0": 1e7, "sigma1": 100.0, "sigma2": 0.0, "fs_ratio": 1.4, "v_s": 3e-4}  # diagnose_forms' lugre_stiff
A2 = 0.19
CASES = {
    # name: (foreign effects, our equivalent forms, whether our d is the foreign d times its gain)
    "bouc_wen": ({"bouc_wen": BW}, (BoucWenHysteresis(**BW), BoucWenOutput(**BW)), True),
    "lugre": ({"lugre_presliding": LUGRE},
              (FrictionLuGre(sigma0_n_per_m=LUGRE["sigma0"], sigma1_n_s_per_m=LUGRE["sigma1"],
                             static_excess=LUGRE["fs_ratio"] - 1.0, v_s_m_s=LUGRE["v_s"]),), False),
    "lugre_stiff": ({"lugre_presliding": LUGRE_STIFF},
                    (FrictionLuGre(sigma0_n_per_m=LUGRE_STIFF["sigma0"], sigma1_n_s_per_m=LUGRE_STIFF["sigma1"],
                                   static_excess=LUGRE_STIFF["fs_ratio"] - 1.0, v_s_m_s=LUGRE_STIFF["v_s"]),), False),
    "poly": ({"poly_nonlinearity": {"a2": A2}},
             (PiezoNonlinearity(bow=PiezoPolynomial.from_quadratic(A2).bow), PiezoPolynomial.from_quadratic(A2)), False),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=list(CASES))
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    rows = []
    for case in a.only or CASES:
        effects, forms, gained = CASES[case]
        bench = fs.ForeignBench(**NUISANCE, effects=effects)
        # the bench's own d: a Bouc-Wen's l = gain d (Va - h) is ours with d' = gain d (the gain keeps
        # the virgin 100 V stroke); a quadratic's l = d (Va + a2 Va^2 / 100 V) / (1 + a2) has the chord d
        d = float(fs._param_vector(bench, "idm")[fs.P_D]) if gained else bench.d
        params = PlantParams(k=bench.k, c=bench.c, mu=bench.mu, d=d,
                             M=bench.M, m=bench.m, amp_cutoff_hz=bench.amp_hz)
        print(f"\n{case}: {effects}\n| recording | " + " | ".join(f"{e.name} rms / max (nm)" for e in forms) + " |")
        print("|---|" + "---|" * len(forms))
        for name, setup, codes, _ in fs.user_plan_codes():
            xf = fs.simulate(bench, setup, codes)["x"]
            v = codes.astype(np.float64) * 100.0 / 255.0
            cells = []
            for e in forms:
                es = EffectSet((e,))
                x = EffectSet.drive_and_run(es.make_plant(params, setup, fs_hz=fs.FS_HZ, general_substeps=32),
                                            es.drive_operator(), v)
                d = x - xf
                rms, mx = float(np.sqrt(np.mean(d ** 2))) * 1e9, float(np.max(np.abs(d))) * 1e9
                cells.append(f"{rms:.3g} / {mx:.3g}")
                rows.append({"case": case, "recording": name, "form": e.name, "rms_nm": rms, "max_nm": mx})
            print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    if a.json:
        print(json.dumps({"benchmark": "foreign_forms_at_truth", "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
