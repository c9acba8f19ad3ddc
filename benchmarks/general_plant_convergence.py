"""Convergence and speed of the general plant (idmbench.model.general_plant), law by law (not a test).

    python benchmarks/general_plant_convergence.py [--cycles 40] [--amp 100] [--freq 300] [--duty 0.95]

For each law: the per-cycle step (position at the first tick of each fast edge, slider at
rest, differenced; the first 3 cycles dropped) at 4..64 RK4 steps per tick, against the
finest run: the difference of the mean step and the largest per-cycle difference, nm. For the
Coulomb law also against the exact engine (Plant). Then the speed of one run at the default
substeps (8 in the fits, 16 in simulate_general) against the exact engine in the same process
(CPU time, median of 5). Last line JSON.
"""

from __future__ import annotations

import json
import time

import numpy as np

from _sawtooth import convergence_args, cycle_drive, cycle_steps, step_differences  # puts the repo root on sys.path
from idmbench.model.general_plant import AmplifierLaw, ForceTerm, FrictionLaw, GeneralPlant
from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant

SUBSTEPS = (4, 8, 16, 32, 64)
LAWS = {
    "coulomb": {},
    "static_kinetic": {"friction": FrictionLaw("coulomb", mu_s=0.39)},
    "stribeck_exp": {"friction": FrictionLaw("stribeck_exp", mu_s=0.39, v_s_m_s=1e-3)},
    "stribeck_gauss": {"friction": FrictionLaw("stribeck_gauss", mu_s=0.39, v_s_m_s=1e-3)},
    "stribeck_gauss_slow": {"friction": FrictionLaw("stribeck_gauss", mu_s=0.39, v_s_m_s=1e-4)},
    "dahl": {"friction": FrictionLaw("dahl", sigma0_n_per_m=1e6)},
    "lugre": {"friction": FrictionLaw("lugre", mu_s=0.39, sigma0_n_per_m=1e6, sigma1_n_s_per_m=300.0)},
    "cable_tanh_dahl": {"terms": [ForceTerm("tanh_x", -0.1, 30e-6), ForceTerm("dahl", 0.02, 2e4)]},
    "amp_2nd_order": {"amplifier": AmplifierLaw(2, 3000.0, 0.7)},
    "amp_slew": {"amplifier": AmplifierLaw(slew_v_per_s=5e5)},
}


def main() -> None:
    args = convergence_args(__doc__)
    drive, edges = cycle_drive(args)
    p = PlantParams()
    exact_steps = cycle_steps(Plant(p, substeps=64).run(drive), edges, args.cycles)
    out = {"benchmark": "general_plant_convergence", "cycles": len(exact_steps), "amp_v": args.amp,
           "freq_hz": args.freq, "duty": args.duty, "laws": {}}
    print(f"{args.amp:g} V, {args.freq} Hz, duty {args.duty:g}: {len(exact_steps)} cycles")
    print(f"{'law':>20} {'substeps':>8} {'mean step um':>13} {'d mean nm':>10} {'max d nm':>10} {'vs exact nm':>11}")
    for name, kw in LAWS.items():
        steps = {}
        for k in SUBSTEPS:
            x = GeneralPlant(p, substeps=k, **kw).run(drive)
            steps[k] = cycle_steps(x, edges, args.cycles)
        ref = steps[SUBSTEPS[-1]]
        rows = []
        for k in SUBSTEPS:
            d_mean, d_max = step_differences(steps[k], ref)
            vs = float(np.max(np.abs(steps[k] - exact_steps)) * 1e9) if name == "coulomb" else None
            rows.append({"substeps": k, "mean_step_um": steps[k].mean() * 1e6, "d_mean_nm": d_mean,
                         "max_d_nm": d_max, "max_vs_exact_nm": vs})
            print(f"{name:>20} {k:8d} {steps[k].mean() * 1e6:13.6f} {d_mean:10.2e} {d_max:10.2e} "
                  f"{'' if vs is None else f'{vs:11.2e}'}")
        out["laws"][name] = rows

    def timed(make) -> float:
        ts = []
        for _ in range(5):
            plant = make()
            t = time.process_time()  # CPU time: the shared machine's wall clock is no measure
            plant.run(drive)
            ts.append(time.process_time() - t)
        return float(np.median(ts))

    t_exact = timed(lambda: Plant(p))
    speed = {"exact_s": t_exact, "ticks": len(drive)}
    print(f"speed, {len(drive)} ticks: exact engine (8 substeps) {t_exact * 1e3:.2f} ms")
    for name in ("coulomb", "stribeck_gauss", "lugre", "amp_slew"):
        for k in (8, 16):
            t = timed(lambda: GeneralPlant(p, substeps=k, **LAWS[name]))
            speed[f"{name}_{k}_s"] = t
            print(f"  general {name:>15} {k:2d} substeps: {t * 1e3:7.2f} ms  ({t / t_exact:.2f} x exact)")
    out["speed"] = speed
    print(json.dumps(out))


if __name__ == "__main__":
    main()
