"""Start-up cost of the command line (not a test).

    python benchmarks/startup.py [--repeats 7]

Medians over the repeats, each in a fresh interpreter, in seconds:

* ``python -c pass``: the interpreter alone (subtract it to get idmbench's own share);
* imports of ``idmbench.cli.main`` (what every command, ``--help`` included, loads), from
  ``python -X importtime``; and of the emulator's modules (firmware_sim.shell);
* ``python -m idmbench --help`` wall time;
* time to the first tick of ``sim``: from launching the interpreter until the bench model has
  advanced one tick (CLI imports, the run's modules incl. numba, loading the compiled plant from
  numba's cache, building the plant); its imports alone beside it;
* ``idmbench run --cycles 1`` end to end (spawning the emulator, handshake, one cycle, the
  recording): an upper bound on a run's time to its first tick.

Target (issue 14): imports <= 0.5 s. Last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}

_FIRST_TICK = """
import time
t0 = time.perf_counter()
import idmbench.cli.main
import numpy as np
from idmbench.experiment.simulate import bench_model
from idmbench.model.profile import DeviceProfile
t1 = time.perf_counter()
bench_model(DeviceProfile(), "idm").step(np.zeros(1, dtype=np.uint8))  # as sim builds it
print(time.time(), t1 - t0)
"""


def _wall(argv: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, env=ENV, check=True, capture_output=True)
    return time.perf_counter() - t


def _import_s(module: str) -> float:
    err = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"], cwd=ROOT,
                         env=ENV, check=True, capture_output=True, text=True).stderr
    for line in err.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \| (\S+)$", line)
        if m and m.group(2) == module:
            return int(m.group(1)) * 1e-6
    raise RuntimeError(f"no import line for {module}")


def _first_tick() -> tuple[float, float]:
    t_launch = time.time()
    out = subprocess.run([sys.executable, "-c", _FIRST_TICK], cwd=ROOT, env=ENV, check=True,
                         capture_output=True, text=True).stdout.split()
    return float(out[0]) - t_launch, float(out[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    n = args.repeats
    med = statistics.median

    py = med(_wall([sys.executable, "-c", "pass"]) for _ in range(n))
    imp_cli = med(_import_s("idmbench.cli.main") for _ in range(n))
    imp_emu = med(_import_s("firmware_sim.shell") for _ in range(n))
    helps = med(_wall([sys.executable, "-m", "idmbench", "--help"]) for _ in range(n))
    _first_tick()  # numba cache warm
    ticks = [_first_tick() for _ in range(n)]
    first, first_imp = med(t[0] for t in ticks), med(t[1] for t in ticks)
    with tempfile.TemporaryDirectory() as tmp:
        run = med(_wall([sys.executable, "-m", "idmbench", "run", "--cycles", "1", "--json",
                         "--out", str(Path(tmp) / f"r{i}.csv")]) for i in range(max(3, n // 2)))

    rows = [
        ("python -c pass", py),
        ("import idmbench.cli.main", imp_cli),
        ("import firmware_sim.shell (emulator)", imp_emu),
        ("idmbench --help (wall)", helps),
        ("sim: launch to first tick (wall)", first),
        ("sim: of which imports", first_imp),
        ("run --cycles 1 end to end (wall)", run),
    ]
    print(f"start-up, medians of {n} fresh interpreters, load average {os.getloadavg()[0]:.2f}")
    for name, v in rows:
        print(f"  {name:40s} {v:7.3f} s")
    ok = imp_cli <= 0.5 and first_imp <= 0.5
    print(f"target imports <= 0.5 s (CLI {imp_cli:.3f} s, sim's first tick {first_imp:.3f} s): "
          f"{'met' if ok else 'NOT met'}")
    print(json.dumps({"benchmark": "startup", "python_s": py, "import_cli_s": imp_cli,
                      "import_emulator_s": imp_emu, "help_s": helps, "sim_first_tick_s": first,
                      "sim_first_tick_imports_s": first_imp, "run_1_cycle_s": run}))


if __name__ == "__main__":
    main()
