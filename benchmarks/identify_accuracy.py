"""Accuracy of ``identify`` on emulator recordings with known, non-default parameters.

For each parameter set the identification plan (3 piezo-rig + 7 IDM recordings, see
idmbench/ident/experiments.py) is recorded by the host model of the emulator with the default
sensor (plane-mirror optics, 2 nm rms noise) and identified without knowing the set. Prints,
per set and parameter: true value, refined (output-error) estimate and its error in % and in
stderrs, and the thesis method (eq. 2.17-2.19 WRLS) with its error, the batch least-squares
solution of the same regression, and the error the backward-difference analysis predicts
from the true k, c on noise-free ringing.

    python benchmarks/identify_accuracy.py [--seeds N]

``--seeds N`` repeats every set with N sensor seeds and adds the coverage of the 95 % CIs.
"""

from __future__ import annotations

import argparse
import time

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # the tree's idmbench

from idmbench.ident import identify
from idmbench.ident.experiments import record_on_model
from idmbench.ident.thesis import backward_difference_bias
from idmbench.model.params import PlantParams
from idmbench.model.profile import DeviceProfile, SensorConfig

SETS = [
    dict(k=0.7e7, c=120.0, d=0.08e-6, mu=0.20),
    dict(k=1.0e7, c=200.0, d=0.10e-6, mu=0.30),
    dict(k=1.5e7, c=300.0, d=0.12e-6, mu=0.40),
    dict(k=1.2e7, c=160.0, d=0.09e-6, mu=0.27),
    dict(k=0.85e7, c=280.0, d=0.115e-6, mu=0.33),
    dict(k=1.35e7, c=140.0, d=0.095e-6, mu=0.24),
]
BOUNDS = {"k": 0.01, "c": 0.03, "d": 0.01, "mu": 0.02}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=1, help="sensor seeds per set (default 1)")
    args = ap.parse_args()
    hdr = (f"{'set':>3} {'seed':>4} {'par':>3} {'true':>11} {'refined':>13} {'err %':>9} {'err/se':>7} "
           f"{'thesis':>12} {'thesis err %':>12} {'batch LS %':>10} {'predicted %':>11}")
    print(hdr)
    print("-" * len(hdr))
    inside = total = 0
    worst = {k: 0.0 for k in BOUNDS}
    t0 = time.perf_counter()
    for i, s in enumerate(SETS):
        for seed in range(1, args.seeds + 1):
            prof = DeviceProfile(plant=PlantParams(**s), sensor=SensorConfig(noise_m=2e-9, seed=seed))
            res = identify(record_on_model(prof))
            th = res.thesis
            pred = backward_difference_bias(s["k"], s["c"], 0.05, 20000.0)
            for name, true in s.items():
                est, se = res.params[name], res.stderr[name]
                err = est / true - 1
                worst[name] = max(worst[name], abs(err))
                inside += abs(est - true) <= 1.96 * se
                total += 1
                tcol = ""
                if name in ("k", "c", "d"):
                    tcol = f"{th[name]:12.5g} {100 * (th[name] / true - 1):12.2f}"
                if name in ("k", "c"):
                    # batch least squares of the same regression, and the noise-free backward-
                    # difference prediction from the true k, c (thesis.backward_difference_bias)
                    tcol += (f" {100 * (th['batch_least_squares'][name] / true - 1):10.2f}"
                             f" {100 * (pred[name] / true - 1):11.2f}")
                print(f"{i:>3} {seed:>4} {name:>3} {true:11.5g} {est:13.7g} {100 * err:9.4f} {(est - true) / se:7.2f} {tcol}")
            print(f"{'':>8} fit rms {res.fit_rms_m * 1e9:.3f} nm, floor {res.noise_floor_m * 1e9:.3f} nm, "
                  f"rig zeta {res.modes['rig']['zeta']:.4f} (thesis {th['zeta_rig']:.4f}), "
                  f"omega_n dt {res.modes['rig']['omega_n_dt_rad']:.3f} rad")
    print()
    print("worst |error|: " + ", ".join(f"{k} {100 * v:.4f} % (bound {100 * BOUNDS[k]:g} %)" for k, v in worst.items()))
    print(f"95 % CI coverage: {inside}/{total} = {inside / total:.0%}")
    print(f"wall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
