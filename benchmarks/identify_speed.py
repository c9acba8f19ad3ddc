"""Wall time of ``identify`` on the identification plan: 3 piezo-rig recordings of 0.3 s each
and 7 IDM recordings (idmbench/ident/experiments.py), recorded by the emulator's host model.

    python benchmarks/identify_speed.py [--repeat N]

Reports (median of N runs, default 5):

* in-process ``identify()`` on the recordings in memory, cold (first call in the process:
  numba's cached kernels are loaded) and warm, with the time per stage;
* the command line, ``python -m idmbench identify FOLDER --json``, end to end (interpreter
  start, imports, reading the 10 CSV files, estimating, printing). Target: under 10 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the tree's idmbench


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    from idmbench.ident import estimate, identify
    from idmbench.ident.experiments import record_on_model
    from idmbench.model.params import PlantParams
    from idmbench.model.profile import DeviceProfile
    from idmbench.recording import write_recording

    prof = DeviceProfile(plant=PlantParams(k=1.2e7, c=160.0, d=0.09e-6, mu=0.27))
    recs = record_on_model(prof)
    n_p = sum(r.setup == "piezo" for r in recs)
    print(f"recordings: {n_p} piezo ({', '.join(f'{len(r) / 20000:.2f} s' for r in recs if r.setup == 'piezo')}), "
          f"{len(recs) - n_p} idm ({sum(len(r) for r in recs if r.setup == 'idm')} ticks in all)")

    # stage timing by wrapping the estimator's steps
    stages: dict[str, float] = {}

    def timed(name, fn):
        def wrapper(*a, **kw):
            t = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                stages[name] = stages.get(name, 0.0) + time.perf_counter() - t
        return wrapper

    estimate.prepare_all = timed("checks", estimate.prepare_all)
    estimate.fit_rig = timed("rig output-error fit (k, c, d)", estimate.fit_rig)
    estimate.thesis_identify = timed("thesis WRLS", estimate.thesis_identify)
    estimate.fit_mu = timed("mu output-error fit", estimate.fit_mu)

    t = time.perf_counter()
    identify(recs)
    cold = time.perf_counter() - t
    warm, cpu, per_stage = [], [], []
    for _ in range(args.repeat):
        stages.clear()
        t, c = time.perf_counter(), time.process_time()
        identify(recs)
        warm.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        per_stage.append(dict(stages))
    # CPU time beside wall time: on a shared 2-core machine the wall time also measures the
    # other processes; CPU time well below wall time means waiting for a core, not work
    print(f"identify() in process: cold {cold:.2f} s, warm median {statistics.median(warm):.2f} s "
          f"(min {min(warm):.2f}, max {max(warm):.2f}, {args.repeat} runs), CPU time median "
          f"{statistics.median(cpu):.2f} s; load average {os.getloadavg()[0]:.2f}")
    for name in per_stage[0]:
        print(f"    {name:32s} {statistics.median(s[name] for s in per_stage):.3f} s")

    with tempfile.TemporaryDirectory() as tmp:
        for r in recs:
            write_recording(Path(tmp) / f"{r.name}.csv", r)
        cli = []
        for _ in range(max(3, args.repeat // 2)):
            t = time.perf_counter()
            p = subprocess.run([sys.executable, "-m", "idmbench", "identify", tmp, "--json"], cwd=ROOT,
                               capture_output=True, text=True)
            cli.append(time.perf_counter() - t)
            if p.returncode != 0:
                raise SystemExit(p.stderr)
    med = statistics.median(cli)
    print(f"python -m idmbench identify FOLDER --json: median {med:.2f} s (min {min(cli):.2f}, max {max(cli):.2f}, "
          f"{len(cli)} runs); target < 10 s: {'met' if med < 10 else 'NOT met'}")


if __name__ == "__main__":
    main()
