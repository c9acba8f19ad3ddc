"""Diagnosis on concealed effects: the README table, and diagnose's wall time.

For each hidden effect (plus a clean bench and one effect outside the library) the host model
of a bench with that profile (nuisance changes of k, c, mu; 2 nm sensor noise) records the
characterisation plan -- bit for bit what the emulator records -- and `diagnose` sees only
the recordings. Prints one Markdown table (effect, true value, verdict, named, fitted value,
rms before/after, time) and a JSON line. Then times diagnose on a folder of 10 recordings of
about 60,000 samples (the issue's speed target, < 60 s).

``--compare TREE ...`` (issue 14: diagnose >= 3x faster than at a reference commit) times
diagnose on the same cases in this tree and in other checkouts (e.g. a detached worktree of the
commit the issue was filed at), in fresh interpreters, interleaved case by case so that each
pair sees the same load; the recordings are made once, by this tree, and read from CSV by
every tree. Prints wall and CPU (the process and its fit workers) per case and tree, the
medians and their ratios; each tree compiles its numba kernels once before the timed runs.

    python benchmarks/diagnose_matrix.py [--skip-speed] [--only NAME ...]
    git -C . worktree add --detach /tmp/baseline 2ae886a
    nice -n 10 python benchmarks/diagnose_matrix.py --compare /tmp/baseline [--only NAME ...] [--no-warmup]
    nice -n 10 python benchmarks/diagnose_matrix.py --work [--compare TREE ...] [--only NAME ...]

``--work`` counts instead of timing: diagnose's simulations and simulated ticks (memo hits not
counted; one worker, so deterministic and independent of the load), per case and tree.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))  # the tree's idmbench

from test_diagnose import CASES, value_as  # noqa: E402  (the same cases as the tests)

from idmbench.diagnose.engine import diagnose  # noqa: E402
from idmbench.experiment.characterize import PLAN  # noqa: E402
from idmbench.experiment.plan import record_on_model  # noqa: E402
from idmbench.model.profile import parse_profile  # noqa: E402
from idmbench.recording import write_recording  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
CHILD = r"""
import json, os, sys, time
tree, folder = sys.argv[1], sys.argv[2]
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, tree)
from idmbench.recording import read_recordings
from idmbench.diagnose.engine import diagnose
recs = read_recordings([folder])
t, t0 = os.times(), time.perf_counter()
j = diagnose(recs).as_json()
dt, u = time.perf_counter() - t0, os.times()
cpu = sum(u[:4]) - sum(t[:4])  # user + system of this process and its reaped fit workers
print(json.dumps({"seconds": dt, "cpu_s": cpu, "verdict": j["verdict"], "named": [e["name"] for e in j["effects"]]}))
"""

WORK_CHILD = r"""
import json, os, sys
tree, folder = sys.argv[1], sys.argv[2]
os.environ["IDMBENCH_WORKERS"] = "1"  # every fit in this process: all simulations counted
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, tree)
from idmbench.recording import read_recordings
from idmbench.diagnose import fitting
from idmbench.diagnose.engine import diagnose
count = {"simulations": 0, "ticks": 0}
one, many = fitting.Problem.simulate, fitting.Problem.simulate_many
inside = [0]  # simulate_many falls back on simulate (the general plant): counted once
def simulate(self, j, params, effects):
    n = self.simulations
    x = one(self, j, params, effects)
    if not inside[0]:
        count["simulations"] += self.simulations - n
        count["ticks"] += (self.simulations - n) * len(x)
    return x
def simulate_many(self, j, models):
    n = self.simulations
    inside[0] += 1
    try:
        xs = many(self, j, models)
    finally:
        inside[0] -= 1
    count["simulations"] += self.simulations - n
    count["ticks"] += (self.simulations - n) * (len(xs[0]) if xs else 0)
    return xs
fitting.Problem.simulate, fitting.Problem.simulate_many = simulate, simulate_many
j = diagnose(read_recordings([folder])).as_json()
print(json.dumps({**count, "verdict": j["verdict"], "named": [e["name"] for e in j["effects"]],
                  "rms_final_nm": j["rms_final_m"] * 1e9}))
"""

EXTRA = [("(none: clean bench)", None, None, "k = 1.07e7\nc = 185\nmu = 0.27\nd = 1.03e-7"),
         ("floor_vibration (outside the library)", "amplitude_m", 2e-8, "k = 1.05e7\nmu = 0.31")]


def case_recordings(hidden, param, true, nuisance):
    text = f"[plant]\n{nuisance}\n"
    name = hidden.split(" ")[0]
    if param:
        text += f"[effects.{name}]\n{param} = {true}\n" + ("freq_hz = 47.0\n" if name == "floor_vibration" else "")
    return record_on_model(parse_profile(text), PLAN)


def run_case(hidden, param, true, nuisance):
    name = hidden.split(" ")[0]
    recs = case_recordings(hidden, param, true, nuisance)
    t0 = time.perf_counter()
    j = diagnose(recs).as_json()
    dt = time.perf_counter() - t0
    named, fitted = "-", None
    if j["effects"]:
        top = j["effects"][0]
        named = top["name"] + (f" (= {', '.join(top['equivalent_to'])})" if top["equivalent_to"] else "")
        try:
            fitted = value_as(top, name, param, j["final_fit"]["mu"])
        except AssertionError:
            fitted = None
    return {"effect": hidden, "param": param, "true": true, "verdict": j["verdict"], "named": named, "fitted": fitted,
            "rms_nominal_nm": j["rms_nominal_m"] * 1e9, "rms_final_nm": j["rms_final_m"] * 1e9,
            "floor_nm": j["noise_floor_m"] * 1e9, "seconds": dt}


def speed_plan():
    """10 recordings, ~60,000 samples: the plan without two short runs, long runs lengthened."""
    keep = [e for e in PLAN if e.name not in ("piezo-minor-loops", "idm-fwd-30V-200Hz-d70")]
    out = []
    for e in keep:
        if e.name.startswith("idm-long"):
            e = dataclasses.replace(e, spec=dataclasses.replace(e.spec, cycles=450))
        out.append(e)
    return tuple(out)


def _time_in(tree: str, folder: str) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, tree, folder], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _write_cases(cases, tmp: str) -> list[str]:
    folders = []
    for i, c in enumerate(cases):
        folder = os.path.join(tmp, f"case{i:02d}")
        os.makedirs(folder)
        for r in case_recordings(*c):
            write_recording(os.path.join(folder, f"{r.name}.csv"), r)
        folders.append(folder)
    return folders


def work(cases, trees: list[str]) -> dict:
    """The work of diagnose on every case in each tree: simulations run and ticks simulated
    (memo hits not counted), one worker (deterministic), with the verdict and the final rms."""
    trees = [ROOT] + [os.path.abspath(t) for t in trees]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for c, folder in zip(cases, _write_cases(cases, tmp)):
            runs = {}
            for t in trees:
                out = subprocess.run([sys.executable, "-c", WORK_CHILD, t, folder], capture_output=True, text=True,
                                     check=True)
                runs[t] = json.loads(out.stdout.strip().splitlines()[-1])
            rows.append({"effect": c[0], "runs": runs})
            print(f"| {c[0]} | " + " | ".join(f"{runs[t]['simulations']:,} / {runs[t]['ticks'] / 1e6:.1f} M "
                                              f"({runs[t]['verdict']}: {', '.join(runs[t]['named']) or '-'}, "
                                              f"{runs[t]['rms_final_nm']:.5g} nm)" for t in trees) + " |", flush=True)
    return {"trees": trees, "rows": rows}


def compare(cases, trees: list[str], warm: bool = True) -> dict:
    """diagnose's wall and CPU seconds on every case in each tree, interleaved (see the module doc)."""
    trees = [ROOT] + [os.path.abspath(t) for t in trees]
    with tempfile.TemporaryDirectory() as tmp:
        folders = _write_cases(cases, tmp)
        for t in trees if warm else ():  # compile (or load) each tree's kernels outside the timed runs
            _time_in(t, folders[0])
        rows = []
        for c, folder in zip(cases, folders):
            runs = {t: _time_in(t, folder) for t in trees}
            rows.append({"effect": c[0], "runs": runs})
            print(f"| {c[0]} | " + " | ".join(f"{runs[t]['seconds']:.1f} / {runs[t]['cpu_s']:.1f} "
                                              f"({runs[t]['verdict']}: {', '.join(runs[t]['named']) or '-'})"
                                              for t in trees) + " |", flush=True)
    med = {t: {k: statistics.median(r["runs"][t][k] for r in rows) for k in ("seconds", "cpu_s")} for t in trees}
    print()
    for t in trees[1:]:
        print(f"{os.path.basename(t) or t}: median wall {med[t]['seconds']:.1f} s, CPU {med[t]['cpu_s']:.1f} s; this tree "
              f"{med[ROOT]['seconds']:.1f} s, CPU {med[ROOT]['cpu_s']:.1f} s: ratio of medians (reference / this) wall "
              f"{med[t]['seconds'] / med[ROOT]['seconds']:.2f}x, CPU {med[t]['cpu_s'] / med[ROOT]['cpu_s']:.2f}x "
              f"({len(rows)} cases, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the end)")
    return {"trees": trees, "rows": rows, "medians": med}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--compare", nargs="+", metavar="TREE", help="time diagnose here and in these checkouts instead")
    ap.add_argument("--no-warmup", action="store_true", help="with --compare: the trees' numba caches are already warm")
    ap.add_argument("--work", action="store_true",
                    help="count diagnose's simulations and simulated ticks (one worker) here and in the --compare trees")
    a = ap.parse_args()
    cases = [getattr(c, "values", c) for c in CASES] + EXTRA  # the tests mark some cases long: their values
    if a.work:
        chosen = [c for c in cases if not a.only or c[0].split(" ")[0] in a.only]
        print("| hidden effect | " + " | ".join(["this tree"] + (a.compare or [])) + " |   (simulations / ticks "
              "(verdict: named, final rms))")
        print("|---|" + "---|" * (1 + len(a.compare or [])))
        print(json.dumps({"benchmark": "diagnose_matrix --work", **work(chosen, a.compare or [])}, default=float))
        return
    if a.compare:
        chosen = [c for c in cases if not a.only or c[0].split(" ")[0] in a.only]
        print("| hidden effect | " + " | ".join(["this tree"] + a.compare) + " |   (wall / CPU s (verdict: named))")
        print("|---|" + "---|" * (1 + len(a.compare)))
        print(json.dumps({"benchmark": "diagnose_matrix --compare", **compare(chosen, a.compare, not a.no_warmup)}, default=float))
        return
    rows = [run_case(*c) for c in cases if not a.only or c[0].split(" ")[0] in a.only]
    print("| hidden effect | true | verdict | named | fitted | rms nominal (nm) | rms final (nm) | time (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        true = f"{r['param']} = {r['true']:g}" if r["param"] else "-"
        fit = f"{r['fitted']:.4g}" if r["fitted"] is not None else "-"
        print(f"| {r['effect']} | {true} | {r['verdict']} | {r['named']} | {fit} | {r['rms_nominal_nm']:.4g} | "
              f"{r['rms_final_nm']:.4g} | {r['seconds']:.1f} |")
    out = {"benchmark": "diagnose_matrix", "rows": rows}
    if not a.skip_speed:
        plan = speed_plan()
        recs = record_on_model(parse_profile("[plant]\nk = 1.04e7\nmu = 0.29\n[effects.hysteresis]\nwidth = 0.1\n"), plan)
        n = sum(len(r) for r in recs)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            diagnose(recs)
            times.append(time.perf_counter() - t0)
        times.sort()
        print(f"\ndiagnose, {len(recs)} recordings, {n} samples (hidden hysteresis): median {times[1]:.1f} s "
              f"(min {times[0]:.1f}, max {times[2]:.1f}; target < 60 s)")
        out["speed"] = {"recordings": len(recs), "samples": n, "median_s": times[1], "min_s": times[0], "max_s": times[2]}
    print(json.dumps(out, default=float))


if __name__ == "__main__":
    main()
