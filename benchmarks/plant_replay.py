"""The simulation part of diagnose, recorded once and replayed in several trees (not a test).

    python benchmarks/plant_replay.py record CASE WORK.pkl      # e.g. tilt, hysteresis, stribeck
    nice -n 10 python benchmarks/plant_replay.py compare WORK.pkl TREE [TREE ...] [--rounds 3]

``record`` makes the concealed case's recordings (benchmarks/diagnose_matrix.py's cases), runs
diagnose on them in this tree with one worker (IDMBENCH_WORKERS=1: every simulation in this
process, deterministic) and stores every exact-plant simulation it makes, in order: each plant
built (parameters, setup, forces, sub-steps), each reset, each ``Plant.run`` and each
``simulate_plants`` batch with its drives. (General-plant simulations, e.g. smooth creep, are not
on this path and are not recorded.)

``compare`` replays that sequence in each tree, in fresh interpreters, interleaved round by
round: the plants are built from an empty table cache as diagnose built them, and the batches
run on the calling thread (``parallel=False``; the same bits as the parallel loop). Prints the
CPU seconds (process_time) of the builds, the single runs and the batches, the best of the
repeats, and a digest of every position simulated: equal digests mean the trees simulate bit
for bit the same.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))

RECORD = r"""
import os, pickle, sys
tree, folder, out_path = sys.argv[1], sys.argv[2], sys.argv[3]
os.environ["IDMBENCH_WORKERS"] = "1"
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, tree)
import numpy as np
from idmbench.recording import read_recordings
from idmbench.diagnose.engine import diagnose
from idmbench.model import plant as P, batch as B

drive_ids, drives, specs, events = {}, [], [], []
def did(a):
    a = np.ascontiguousarray(a, dtype=np.float64)
    key = a.tobytes()
    if key not in drive_ids:
        drive_ids[key] = len(drives)
        drives.append(a.copy())
    return drive_ids[key]
init, reset, run, batch = P.Plant.__init__, P.Plant.reset, P.Plant.run, B.simulate_plants
def init2(self, params, setup="idm", *, forces=None, fs_hz=20000.0, substeps=8):
    self._rec_id, self._rec_on = len(specs), False
    specs.append((params, setup, forces, fs_hz, substeps))
    events.append(("build", self._rec_id))
    init(self, params, setup, forces=forces, fs_hz=fs_hz, substeps=substeps)
    self._rec_on = True
def reset2(self):
    if getattr(self, "_rec_on", False):
        events.append(("reset", self._rec_id))
    reset(self)
def run2(self, drive_v):
    if getattr(self, "_rec_on", False):
        events.append(("run", self._rec_id, did(drive_v)))
    return run(self, drive_v)
def batch2(plants, drive_v, *, parallel=True):
    plants = list(plants)
    d = np.asarray(drive_v)
    ids = did(d) if d.ndim == 1 else [did(r) for r in d]
    for p in plants:
        p._rec_on = False
    try:
        return batch(plants, drive_v, parallel=parallel)
    finally:
        for p in plants:
            p._rec_on = True
        events.append(("batch", [p._rec_id for p in plants], ids))
P.Plant.__init__, P.Plant.reset, P.Plant.run, B.simulate_plants = init2, reset2, run2, batch2
j = diagnose(read_recordings([folder])).as_json()
with open(out_path, "wb") as fh:
    pickle.dump({"specs": specs, "drives": drives, "events": events}, fh)
print(j["verdict"], [e["name"] for e in j["effects"]], len(specs), "plants,", len(events), "events")
"""

REPLAY = r"""
import hashlib, json, os, pickle, sys, time
tree, work_path, repeats = sys.argv[1], sys.argv[2], int(sys.argv[3])
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, tree)
import numpy as np
from idmbench.model import plant as P, batch as B
with open(work_path, "rb") as fh:
    w = pickle.load(fh)
specs, drives, events = w["specs"], w["drives"], w["events"]
warm = P.Plant(P.PlantParams())  # load the compiled kernels outside the timing
warm.run(drives[0][:50]); B.simulate_plants([warm, warm], drives[0][:50], parallel=False)
best = None
for _ in range(repeats):
    P._TABLES.clear()
    digest, plants, cpu, ticks = hashlib.sha256(), {}, {"build": 0.0, "run": 0.0, "batch": 0.0}, 0
    for e in events:
        if e[0] == "build":
            p, setup, forces, fs, sub = specs[e[1]]
            c = time.process_time()
            plants[e[1]] = P.Plant(p, setup, forces=forces, fs_hz=fs, substeps=sub)
            cpu["build"] += time.process_time() - c
        elif e[0] == "reset":
            plants[e[1]].reset()
        elif e[0] == "run":
            c = time.process_time()
            x = plants[e[1]].run(drives[e[2]])
            cpu["run"] += time.process_time() - c
            ticks += x.size
            digest.update(x.tobytes())
        else:
            d = drives[e[2]] if isinstance(e[2], int) else np.stack([drives[i] for i in e[2]])
            ps = [plants[i] for i in e[1]]
            c = time.process_time()
            x = B.simulate_plants(ps, d, parallel=False)
            cpu["batch"] += time.process_time() - c
            ticks += x.size
            digest.update(x.tobytes())
    cpu["total"] = sum(cpu.values())
    best = cpu if best is None else {k: min(best[k], cpu[k]) for k in cpu}
print(json.dumps({**best, "ticks": ticks, "digest": digest.hexdigest()[:16], "load": os.getloadavg()[0]}))
"""


def record(case: str, out_path: str) -> None:
    sys.path.insert(0, os.path.dirname(__file__))
    sys.path.insert(0, ROOT)
    import diagnose_matrix as dm
    from idmbench.recording import write_recording

    cases = {c[0].split(" ")[0]: c for c in [getattr(c, "values", c) for c in dm.CASES] + dm.EXTRA}
    with tempfile.TemporaryDirectory() as folder:
        for r in dm.case_recordings(*cases[case]):
            write_recording(os.path.join(folder, f"{r.name}.csv"), r)
        out = subprocess.run([sys.executable, "-c", RECORD, ROOT, folder, out_path], capture_output=True,
                             text=True, check=True)
    print(out.stdout.strip().splitlines()[-1])


def compare(work_path: str, trees: list[str], rounds: int, repeats: int) -> None:
    trees = [os.path.abspath(t) for t in trees]
    runs: dict[str, list[dict]] = {t: [] for t in trees}
    for r in range(rounds):
        for t in trees:
            out = subprocess.run([sys.executable, "-c", REPLAY, t, work_path, str(repeats)], capture_output=True,
                                 text=True, check=True)
            res = json.loads(out.stdout.strip().splitlines()[-1])
            runs[t].append(res)
            print(f"round {r + 1} {t}: " + ", ".join(f"{k} {res[k]:.3f} s" for k in ("build", "run", "batch", "total"))
                  + f", {res['ticks'] / 1e6:.1f} M ticks, digest {res['digest']}, load {res['load']:.1f}", flush=True)
    med = {t: {k: statistics.median(x[k] for x in runs[t]) for k in ("build", "run", "batch", "total")} for t in trees}
    ref = trees[0]
    for t in trees[1:]:
        print(f"{t} against {ref} (median CPU, ratio {ref} / {t}): "
              + ", ".join(f"{k} {med[ref][k]:.3f} / {med[t][k]:.3f} s = {med[ref][k] / med[t][k]:.2f}x"
                          for k in ("build", "run", "batch", "total")))
    same = len({x["digest"] for t in trees for x in runs[t]}) == 1
    print("bitwise the same in every tree" if same else "DIGESTS DIFFER: the trees simulate different positions")
    print(json.dumps({"benchmark": "plant_replay", "work": work_path, "trees": trees, "medians": med, "same_bits": same}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record")
    rec.add_argument("case")
    rec.add_argument("out")
    cmp_ = sub.add_parser("compare")
    cmp_.add_argument("work")
    cmp_.add_argument("trees", nargs="+")
    cmp_.add_argument("--rounds", type=int, default=3)
    cmp_.add_argument("--repeats", type=int, default=1)
    a = ap.parse_args()
    if a.cmd == "record":
        record(a.case, a.out)
    else:
        compare(a.work, a.trees, a.rounds, a.repeats)


if __name__ == "__main__":
    main()
