"""Unit costs of the planar kernel's primitives, per mode class (not a test).

    python benchmarks/planar_kernel_units.py [--calls 200000] [--repeats 7]

CPU time per call (best of the repeats, in a compiled loop) of the operations a tick is
made of: the Taylor recursion of a fine cell and of a whole sub-step
(idmbench.model._planar_kernel._taylor, all its terms), one transition product Phi z on the evolving rows (_prop) and one event check at a
precomputed point (_event_rows). Classes: 0 all stuck, 1 rotation sliding, 2 translation
sliding, 3 both. With planar_plant_speed.py's counts per tick (fine intervals, cells, slide
steps, switches) this says where a tick's time goes. Markdown table, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
from _planar_cases import ROOT  # noqa: F401  (puts the tree on sys.path)
from numba import njit

from idmbench.model import _planar_kernel as k
from idmbench.model.planar_params import PlanarParams
from idmbench.model.planar_plant import PlanarPlant


@njit(_nrt=False)  # as the kernel: no reference counting of the arrays
def _loop_taylor(n, tc, c, z, terms, nterms, coefs):
    s = 0.0
    for _ in range(n):
        z[k.ID0] += 1e-12  # a new state each call
        k._taylor(tc, c, z, terms, nterms, coefs)
        s += terms[nterms, k.IDD0]
    return s


@njit(_nrt=False)  # as the kernel: no reference counting of the arrays
def _loop_prop(n, phis, c, z):
    for _ in range(n):
        k._prop(phis, c, 3, z)
        z[k.ID0] += 1e-12
    return z[k.IDD0]


@njit(_nrt=False)  # as the kernel: no reference counting of the arrays
def _loop_event(n, rows, c, z, istate, fstate, fpar):
    m = 0
    for _ in range(n):
        z[k.ID0] += 1e-12
        m += k._event_rows(rows, c, 3, z, istate, fstate, fpar)
    return m


@njit(_nrt=False)  # as the kernel: no reference counting of the arrays
def _loop_state_at(n, terms, nterms, z):
    s = 0.0
    for i in range(n):
        k._state_at(terms, nterms, 0.37 + 1e-9 * (i & 7), z)
        s += z[k.IDD0]
    return s


@njit(_nrt=False)  # as the kernel: no reference counting of the arrays
def _loop_horner(n, coefs, nterms):
    s = 0.0
    for i in range(n):
        p, dp = k._horner(coefs, k.EQ, nterms, 0.37 + 1e-9 * (i & 7) + 1e-3 * s)
        s += p * 1e-30
    return s


def _best_ns(fn, calls: int, repeats: int, *args) -> float:
    fn(10, *args)  # compile
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        fn(calls, *args)
        best = min(best, time.process_time() - t0)
    return best / calls * 1e9


def _unit_terms(plant, c, z):
    """A sub-step's series in class c from z, scaled to unit length (s in [0, 1])."""
    terms = np.zeros_like(plant._terms)
    k._taylor(plant._tc, c, z.copy(), terms, plant._nterms_c, plant._coefs.copy())
    h = plant._fpar[k.P_H]
    return terms * (h ** np.arange(terms.shape[0]))[:, None]


def _unit_coefs(plant, c, z):
    coefs = plant._coefs.copy()
    k._taylor(plant._tc, c, z.copy(), plant._terms.copy(), plant._nterms_c, coefs)
    h = plant._fpar[k.P_H]
    return coefs * (h ** np.arange(coefs.shape[1]))[None, :]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    plant = PlanarPlant(PlanarParams())
    rng = np.random.default_rng(0)
    scale = np.array([1e-6] * 3 + [1e-3] * 3 + [1e-6] * 3 + [1e-3] * 3 + [50.0] * 6 + [1.0] * 3)
    rows = []
    for c in range(4):
        z = rng.normal(size=k.NZ) * scale
        istate = np.array([c // 2, c % 2, 0], dtype=np.int64)
        rows.append({
            "class": c,
            "taylor_ns": _best_ns(_loop_taylor, args.calls, args.repeats, plant._tc, c, z.copy(),
                                  plant._terms, plant._nterms, plant._coefs),
            "taylor_substep_ns": _best_ns(_loop_taylor, args.calls, args.repeats, plant._tc, c,
                                          z.copy(), plant._terms, plant._nterms_c,
                                          plant._coefs),
            "state_at_substep_ns": _best_ns(_loop_state_at, args.calls, args.repeats,
                                            _unit_terms(plant, c, z), plant._nterms_c, z.copy()),
            "horner_substep_ns": _best_ns(_loop_horner, args.calls, args.repeats,
                                          _unit_coefs(plant, c, z), plant._nterms_c),
            "product_ns": _best_ns(_loop_prop, args.calls, args.repeats, plant._phis, c,
                                   z.copy() * 1e-3),
            "event_check_ns": _best_ns(_loop_event, args.calls, args.repeats, plant._rows, c,
                                       z.copy() * 1e-3, istate, plant._fstate, plant._fpar),
        })
    names = {0: "all stuck", 1: "rotation sliding", 2: "translation sliding", 3: "both sliding"}
    print(f"planar kernel unit costs, CPU ns per call (best of {args.repeats} x {args.calls}); "
          f"Taylor terms {plant._nterms} (fine cell), {plant._nterms_c} (sub-step)\n")
    print("| class | Taylor recursion, fine cell | Taylor recursion, sub-step | transition product "
          "| event check | state at a point, sub-step series | one event series at a point |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['class']} {names[r['class']]} | {r['taylor_ns']:.0f} | "
              f"{r['taylor_substep_ns']:.0f} | {r['product_ns']:.0f} | {r['event_check_ns']:.0f} | "
              f"{r['state_at_substep_ns']:.0f} | {r['horner_substep_ns']:.0f} |")
    load = os.getloadavg()
    print(f"\nload average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    print(json.dumps({"benchmark": "planar_kernel_units", "nterms": plant._nterms,
                      "nterms_substep": plant._nterms_c, "rows": rows,
                      "load_average": load}))


if __name__ == "__main__":
    main()
