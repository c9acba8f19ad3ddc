"""The public API from a fresh virtual environment, as a user installs it: `pip install` of this
tree into a new venv, then, from an empty folder, a script that imports only `idmbench`."""

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent("""
    import sys
    import idmbench
    assert "site-packages" in idmbench.__file__, idmbench.__file__  # the installed copy, not the tree
    assert not any(m in sys.modules for m in ("numpy", "numba", "scipy", "matplotlib", "rich"))
    with idmbench.Bench.open() as bench:
        r = bench.run(cycles=10, out="run.csv")
    s = idmbench.sim(cycles=10, out="sim.csv")
    rec = idmbench.read_recording("run.csv")
    assert r.mean_step_m == s.mean_step_m > 0.5e-6 and len(rec) == r.samples == s.samples
    print("ok", r.mean_step_m)
""")


def test_api_from_a_fresh_venv_importing_only_idmbench(tmp_path):
    venv = tmp_path / "venv"
    # the dependencies come from the system's site-packages; idmbench itself is built and installed
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    inst = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--quiet", "--no-deps",
                           "--disable-pip-version-check", str(ROOT)], capture_output=True, text=True, timeout=300)
    assert inst.returncode == 0, inst.stderr[-2000:]
    work = tmp_path / "empty"
    work.mkdir()
    r = subprocess.run([str(py), "-c", SCRIPT], cwd=work, capture_output=True, text=True, timeout=300,
                       env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)})
    assert r.returncode == 0 and r.stdout.startswith("ok"), r.stderr[-2000:]
