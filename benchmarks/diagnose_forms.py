"""The forms an expert expects (issue 12, item 2): each hidden in the foreign simulator, diagnosed
with the whole library on the user's 10 recordings (tests/foreign_sim.py USER_PLAN; nuisance
k, c, mu changed, 2 nm noise). A case is *right* when the named effect (or an equivalent) is of
the hidden physics and the verdict is explained; the table also gives rms final in noise
floors (the target: <= 3 where the form is in the library).

    nice -n 10 python benchmarks/diagnose_forms.py [--only NAME ...] [--family] [--json]

``--family`` narrows each case's candidates to the members of the hidden physics' family and
their usual confusions (quicker; the selection among forms is the same question).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests"), os.path.dirname(__file__)]

from diagnose_random import judge, timed  # noqa: E402
from foreign_sim import ForeignBench, user_set  # noqa: E402
from idmbench.diagnose.engine import diagnose  # noqa: E402

NUISANCE = dict(k=1.04e7, c=195.0, mu=0.31)

CASES = {
    # name: (physics expected, form expected, foreign effects, what)
    "stribeck_gaussian": ("stribeck", "stribeck_gaussian", {"stribeck_exp": {"mu_s": 0.39, "v_s": 1e-3}},
                          "mu_s 0.39 over mu_k 0.31, Gaussian decay, v_s 1 mm/s"),
    "stribeck_slow": ("stribeck", "stribeck_gaussian", {"stribeck_exp": {"mu_s": 0.36, "v_s": 2e-4}},
                      "mu_s 0.36 over mu_k 0.31, Gaussian decay, v_s 0.2 mm/s"),
    "cable_tanh": ("cable_spring", "cable_saturating", {"cable": {"F0": 0.1, "L": 30e-6, "x0": 0.0}},
                   "F0 0.1 N tanh(x / 30 um)"),
    "cable_tanh_anchor": ("cable_spring", "cable_saturating", {"cable": {"F0": 0.06, "L": 20e-6, "x0": -25e-6}},
                          "F0 0.06 N tanh((x + 25 um) / 20 um)"),
    "cable_tanh_dahl": ("cable_spring", "cable_saturating",
                        {"cable": {"F0": 0.1, "L": 30e-6, "x0": 0.0, "hyst_N": 0.01, "hyst_k": 2e4}},
                        "F0 0.1 N tanh(x / 30 um) with a 0.01 N Dahl hysteresis"),
    "amp_2nd_order": ("amp_bandwidth", "amp_second_order", {"amp_2nd_order": {"f_hz": 3000.0, "zeta": 0.7}},
                      "second order 3 kHz, zeta 0.7"),
    "amp_2nd_order_ringing": ("amp_bandwidth", "amp_second_order", {"amp_2nd_order": {"f_hz": 4500.0, "zeta": 0.35}},
                              "second order 4.5 kHz, zeta 0.35"),
    "slew": ("amp_slew_rate", "amp_slew_continuous", {"slew": {"rate_v_per_us": 0.5}}, "0.5 V/us on the output"),
    "slew_slow": ("amp_slew_rate", "amp_slew_continuous", {"slew": {"rate_v_per_us": 0.15}}, "0.15 V/us on the output"),
    "dahl_presliding": ("pre_sliding_friction", "friction_dahl", {"dahl_presliding": {"sigma0": 2e6, "n": 2.0}},
                        "Dahl pre-sliding, sigma0 2e6 N/m (yield ~0.45 um), exponent 2"),
    "dahl_stiff": ("pre_sliding_friction", "friction_dahl", {"dahl_presliding": {"sigma0": 1e7, "n": 1.5}},
                   "Dahl pre-sliding, sigma0 1e7 N/m (yield ~90 nm), exponent 1.5"),
    "lugre_presliding": ("pre_sliding_friction", "friction_lugre",
                         {"lugre_presliding": {"sigma0": 3e6, "sigma1": 300.0, "fs_ratio": 1.25, "v_s": 1e-3}},
                         "LuGre pre-sliding (foreign form), sigma0 3e6 N/m, sigma1 300 N s/m, Fs 1.25 Fc, v_s 1 mm/s"),
    "lugre_stiff": ("pre_sliding_friction", "friction_lugre",
                    {"lugre_presliding": {"sigma0": 1e7, "sigma1": 100.0, "fs_ratio": 1.4, "v_s": 3e-4}},
                    "LuGre pre-sliding (foreign form), sigma0 1e7 N/m, sigma1 100 N s/m, Fs 1.4 Fc, v_s 0.3 mm/s"),
    "bouc_wen": ("hysteresis", "hysteresis_bouc_wen_output", {"bouc_wen": {"alpha": 0.35, "beta": 0.0075, "gamma": 0.0025}},
                 "Bouc-Wen on the amplifier output, alpha 0.35, beta 0.0075 / V, gamma 0.0025 / V"),
    "bouc_wen_soft": ("hysteresis", "hysteresis_bouc_wen_output",
                      {"bouc_wen": {"alpha": 0.2, "beta": 0.02, "gamma": -0.005}},
                      "Bouc-Wen on the amplifier output, alpha 0.2, beta 0.02 / V, gamma -0.005 / V"),
    "asym_creep": ("creep", "creep_asymmetric",
                   {"asym_creep": {"a_up": 0.00603, "tau_up_s": 0.0315, "a_down": 0.0221, "tau_down_s": 0.0324}},
                   "rise 0.6 % / 32 ms, fall 2.2 % / 32 ms (diagnose_random case 10)"),
    "log_creep": ("creep", "creep_log", {"log_creep": {"gamma": 0.043, "t0_s": 1e-3}},
                  "0.043 of a voltage change per decade after t0 1 ms (diagnose_random case 8)"),
}


FAMILY = {
    "stribeck": ("stribeck", "stribeck_exponential", "stribeck_gaussian", "viscous_friction", "amp_slew_rate"),
    "cable_spring": ("cable_spring", "cable_saturating", "tilt"),
    "amp_bandwidth": ("amp_bandwidth", "amp_second_order", "amp_slew_rate", "amp_slew_continuous"),
    "amp_slew_rate": ("amp_bandwidth", "amp_second_order", "amp_slew_rate", "amp_slew_continuous"),
    "creep": ("creep", "creep_exponential", "creep_asymmetric", "creep_log", "hysteresis", "piezo_nonlinearity"),
    "pre_sliding_friction": ("friction_dahl", "friction_lugre", "stribeck", "stribeck_gaussian", "viscous_friction"),
    "hysteresis": ("hysteresis", "hysteresis_bouc_wen", "hysteresis_bouc_wen_output", "piezo_nonlinearity",
                   "piezo_polynomial", "creep"),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=list(CASES))
    ap.add_argument("--family", action="store_true", help="candidates: the hidden family's forms only")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    rows = []
    print("| case | truth | verdict | named | params | rms nominal (nm) | rms final (nm) | floors | result | wall (s) | CPU (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in a.only or CASES:
        physics, form, effects, what = CASES[name]
        recs = user_set(ForeignBench(**NUISANCE, effects=effects))
        d, dt, cpu = timed(diagnose, recs, library=FAMILY[physics] if a.family else None)
        j = d.as_json()
        res = judge(physics, j)
        named, params = "-", ""
        if j["effects"]:
            top = j["effects"][0]
            named = top["name"] + (f" (= {', '.join(top['equivalent_to'])})" if top["equivalent_to"] else "")
            params = ", ".join(f"{k} {v:.3g}" for k, v in top["params"].items())
        floors = j["rms_final_m"] / j["noise_floor_m"]
        row = {"case": name, "truth": what, "form": form, "verdict": j["verdict"], "named": named, "params": params,
               "rms_nominal_nm": j["rms_nominal_m"] * 1e9, "rms_final_nm": j["rms_final_m"] * 1e9, "floors": floors,
               "result": res, "form_named": bool(j["effects"]) and j["effects"][0]["name"] == form,
               "seconds": dt, "cpu_s": cpu}
        rows.append(row)
        print(f"| {name} | {what} | {j['verdict']} | {named} | {params} | {row['rms_nominal_nm']:.4g} | "
              f"{row['rms_final_nm']:.3g} | {floors:.2f} | {res} | {dt:.1f} | {cpu:.1f} |", flush=True)
    n = len(rows)
    right = sum(r["result"] == "right" for r in rows)
    forms = sum(r["form_named"] for r in rows)
    floor3 = sum(r["floors"] <= 3.0 for r in rows)
    cpus = sorted(r["cpu_s"] for r in rows)
    print(f"\n{n} cases: right {right}, wrong {sum(r['result'] == 'wrong' for r in rows)}, the hidden form named first "
          f"{forms}, rms final <= 3 floors {floor3}; CPU median {cpus[n // 2]:.1f} s, max {cpus[-1]:.1f} s "
          f"(load average {os.getloadavg()[0]:.1f} at the end)")
    if a.json:
        print(json.dumps({"benchmark": "diagnose_forms", "rows": rows}, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
