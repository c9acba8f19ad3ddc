"""Start-up stays cheap: the CLI and the run path import heavy libraries only where used.

Each check runs a fresh interpreter (the test process has long imported everything) and looks
at sys.modules after the import.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numba", "scipy", "matplotlib", "can", "h5py")


def _loaded_after(code: str) -> set[str]:
    probe = (f"import sys\n{code}\nimport json\n"
             f"print(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}})))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    return set(json.loads(out.splitlines()[-1]))


@pytest.mark.parametrize("module", [
    "idmbench.cli.main",           # every command, --help included
    "idmbench.experiment.bench",   # the host side of run and sim
    "idmbench.model.profile",      # device profiles and their effects
    "idmbench.recording",
])
def test_module_import_pulls_in_no_heavy_library(module):
    loaded = _loaded_after(f"import {module}")
    assert not loaded & set(HEAVY), f"import {module} loads {sorted(loaded & set(HEAVY))}"


def test_help_does_not_import_heavy_libraries():
    loaded = _loaded_after("import idmbench.cli.main as m\n"
                           "try:\n    m.main(['--help'])\nexcept SystemExit:\n    pass")
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_sim_loads_neither_the_link_stack_nor_the_other_commands(tmp_path):
    # sim needs the model and the recording only: no serial/CAN link, no emulator, no other command
    out = tmp_path / "s.csv"
    probe = ("import sys, json\nfrom idmbench.cli.main import main\n"
             f"try:\n    main(['sim', '--cycles', '1', '--out', {str(out)!r}, '--json'])\nexcept SystemExit:\n    pass\n"
             "print(json.dumps(sorted(sys.modules)), file=sys.stderr)")
    err = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, check=True, capture_output=True, text=True).stderr
    loaded = set(json.loads(err.splitlines()[-1]))
    link = {"serial", "can", "idmbench.client", "idmbench.experiment.runner", "idmbench.transport.serial_link",
            "idmbench.transport.spawn", "firmware_sim"}
    others = {f"idmbench.cli.{m}" for m in ("diagnose_cmd", "goto_cmd", "ident_cmd", "planar_cmds", "session_cmd",
                                             "track_cmd", "plot_cmd")}
    assert out.exists() and not loaded & (link | others), sorted(loaded & (link | others))


def test_every_command_is_listed_and_loads(tmp_path):
    from idmbench.cli.main import commands

    names = sorted(commands())
    assert names == ["balance", "calibrate", "characterize", "diagnose", "goto", "identify", "info", "plot", "run",
                     "session", "sim", "thesis", "track"]
    assert all(c is not None and c.name == n for n, c in commands().items())
