"""Start-up cost of the command line (not a test).

    python benchmarks/startup.py [--repeats 7]

Medians over the repeats, each in a fresh interpreter, in seconds:

* ``python -c pass``: the interpreter alone (subtract it to get idmbench's own share);
* imports of ``idmbench.cli.main`` (what every command, ``--help`` included, loads), from
  ``python -X importtime``; and of the emulator's modules (firmware_sim.shell);
* ``python -m idmbench --help`` wall time;
* time to the first tick of ``idmbench sim`` as a process (benchmarks/_sim_first_tick.py runs
  the real command, ``sim --cycles 1 --out F --json``, and times it in place): from launching the
  interpreter until the plant kernel returns its first chunk, wall and CPU; of which the CLI's
  imports, numba's import, numba's one-off set-up at the first cached function it loads (its
  registries; numba's BLAS check imports scipy.linalg there), the cached functions loaded (how
  many, how long) and building the plant; and all of sim's imports up to the first tick (the
  top-level entries of ``-X importtime``, set-up imports included: a second, separate run);
* ``idmbench run --cycles 1`` end to end (spawning the emulator, handshake, one cycle, the
  recording): an upper bound on a run's time to its first tick.

Target (issue 14): imports <= 0.5 s (the CLI's, and a sim's up to its first tick). The machine is
shared: the load average is printed, and ``sim first tick / python -c pass`` is a ratio measured
in the same run. Last line is JSON.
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

PROBE = ROOT / "benchmarks" / "_sim_first_tick.py"
_IMPORT_LINE = re.compile(r"import time:\s+\d+ \|\s+(\d+) \| (\s*)(\S+)$")


def _wall(argv: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, env=ENV, check=True, capture_output=True)
    return time.perf_counter() - t


def _import_lines(err: str):
    """(cumulative s, depth, module) of each line of ``-X importtime`` output."""
    for line in err.splitlines():
        m = _IMPORT_LINE.match(line)
        if m:
            yield int(m.group(1)) * 1e-6, len(m.group(2)), m.group(3)


def _import_s(module: str) -> float:
    err = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"], cwd=ROOT,
                         env=ENV, check=True, capture_output=True, text=True).stderr
    for cum, _, name in _import_lines(err):
        if name == module:
            return cum
    raise RuntimeError(f"no import line for {module}")


def _first_tick(out: Path, importtime: bool = False) -> dict:
    """One ``idmbench sim`` process timed by the probe: its report, with ``wall`` (launch to the
    first tick) or, with ``importtime``, ``imports`` (the top-level imports after start-up, s)."""
    out.unlink(missing_ok=True)
    flags = ["-X", "importtime"] if importtime else []
    t_launch = time.time()
    err = subprocess.run([sys.executable, *flags, str(PROBE), "sim", "--cycles", "1", "--out", str(out), "--json"],
                         cwd=ROOT, env=ENV, check=True, capture_output=True, text=True).stderr
    report = json.loads(err.splitlines()[-1])
    if importtime:
        # top-level entries after the interpreter's own start-up (which ends with site)
        lines = list(_import_lines(err))
        start = max(i for i, (_, depth, name) in enumerate(lines) if depth == 0 and name == "site") + 1
        report["imports"] = sum(cum for cum, depth, _ in lines[start:] if depth == 0)
    else:
        report["wall"] = report["unix_first_tick"] - t_launch
    return report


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
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sim.csv"
        _first_tick(out)  # numba's cache warm
        ticks = [_first_tick(out) for _ in range(n)]
        imports = med(_first_tick(out, importtime=True)["imports"] for _ in range(n))
        run = med(_wall([sys.executable, "-m", "idmbench", "run", "--cycles", "1", "--json",
                         "--out", str(Path(tmp) / f"r{i}.csv")]) for i in range(max(3, n // 2)))
    part = {k: med(t.get(k, 0.0) for t in ticks) for k in ("wall", "cpu_first_tick", "cli_imports", "numba_import",
                                                           "numba_init", "plant_build", "first_tick")}
    loads = med(sum(s for _, s in t["cache_loads"]) for t in ticks)
    n_loads = med(len(t["cache_loads"]) for t in ticks)
    names = sorted({name.split()[1] for t in ticks for name, _ in t["cache_loads"]})
    rest = part["first_tick"] - part["cli_imports"] - part["numba_import"] - part["numba_init"] - loads - part["plant_build"]

    rows = [
        ("python -c pass", py),
        ("import idmbench.cli.main", imp_cli),
        ("import firmware_sim.shell (emulator)", imp_emu),
        ("idmbench --help (wall)", helps),
        ("sim: launch to first tick (wall)", part["wall"]),
        ("sim: CPU time at the first tick", part["cpu_first_tick"]),
        ("  of it: import idmbench.cli.main", part["cli_imports"]),
        ("  of it: import numba", part["numba_import"]),
        ("  of it: numba's one-off set-up", part["numba_init"]),
        (f"  of it: {n_loads:.0f} cached functions loaded", loads),
        ("  of it: building the plant", part["plant_build"]),
        ("  of it: the rest (sim's modules, options, writer)", rest),
        ("sim: every import up to the first tick", imports),
        ("run --cycles 1 end to end (wall)", run),
    ]
    print(f"start-up, medians of {n} fresh interpreters, load average {os.getloadavg()[0]:.2f}")
    for name, v in rows:
        print(f"  {name:50s} {v:7.3f} s")
    print(f"  cached functions loaded by sim: {', '.join(names)}")
    print(f"  sim's first tick / python -c pass: {part['wall'] / py:.1f}")
    ok = imp_cli <= 0.5 and imports <= 0.5
    print(f"target imports <= 0.5 s (CLI {imp_cli:.3f} s, sim's up to its first tick {imports:.3f} s): "
          f"{'met' if ok else 'NOT met'}")
    print(json.dumps({"benchmark": "startup", "load": os.getloadavg()[0], "python_s": py, "import_cli_s": imp_cli,
                      "import_emulator_s": imp_emu, "help_s": helps, "sim_first_tick_s": part["wall"],
                      "sim_first_tick_cpu_s": part["cpu_first_tick"], "sim_cli_imports_s": part["cli_imports"],
                      "sim_numba_import_s": part["numba_import"], "sim_numba_setup_s": part["numba_init"],
                      "sim_cache_loads": n_loads, "sim_cache_loads_s": loads, "sim_cached_functions": names,
                      "sim_plant_build_s": part["plant_build"], "sim_rest_s": rest,
                      "sim_first_tick_imports_s": imports, "run_1_cycle_s": run}))


if __name__ == "__main__":
    main()
