"""The Python API from a fresh virtual environment: install idmbench (the wheel built from this
tree) into a new venv, then, from an empty folder, a script that imports only ``idmbench`` drives
a short run on the emulator, the model, a recording and a closed-loop move.

Too slow for the test suite (venv + pip: tens of seconds); tests/test_api.py has the cheap
version (``python -I`` on the source tree). The venv sees the system site-packages for the
dependencies (numpy, numba ... are not downloaded again); idmbench itself is installed into it
with ``--no-deps`` (its build backend from the package index, as pip does) and must not be importable from the source tree (the script checks where it
was imported from).

    python benchmarks/fresh_venv.py
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent("""
    import sys, time
    t0 = time.perf_counter()
    import idmbench
    t_import = time.perf_counter() - t0
    assert "site-packages" in idmbench.__file__, idmbench.__file__
    assert not any(m in sys.modules for m in ("numpy", "numba", "scipy", "matplotlib", "rich"))
    with idmbench.Bench.open() as bench:
        r = bench.run(cycles=10, out="run.csv")
        g = bench.goto("10um", out="goto.csv")
    s = idmbench.sim(cycles=10, out="sim.csv")
    rec = idmbench.read_recording("run.csv")
    assert r.mean_step_m == s.mean_step_m and len(rec) == r.samples and g.status == "settled"
    print(f"import idmbench {t_import * 1e3:.1f} ms; run mean step {r.mean_step_m * 1e9:.2f} nm; "
          f"goto 10 um: {g.status}, final error {g.final_error_m * 1e9:.2f} nm; from {idmbench.__file__}")
""")


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="idmbench-venv-") as tmp:
        venv, work = Path(tmp) / "venv", Path(tmp) / "work"
        work.mkdir()
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
        py = venv / "bin" / "python"
        subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--no-deps",
                        "--disable-pip-version-check", str(ROOT)], check=True, cwd=work)
        t_install = time.perf_counter() - t
        p = subprocess.run([str(py), "-c", SCRIPT], cwd=work, capture_output=True, text=True, timeout=300)
        if p.returncode != 0:
            print(p.stdout, p.stderr, sep="\n")
            return 1
        print(f"venv + install {t_install:.1f} s; {p.stdout.strip()}")
        exe = venv / "bin" / "idmbench"
        h = subprocess.run([str(exe), "--version"], cwd=work, capture_output=True, text=True)
        print(f"console script: {h.stdout.strip() or h.stderr.strip()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
