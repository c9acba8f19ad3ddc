import os
import sys
from pathlib import Path

# before numpy loads: the plant and the fits make many tiny matrix calls, which OpenBLAS's
# thread pool only slows down (the CLI entry points set the same)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest

ROOT = Path(__file__).resolve().parents[1]
DEVICES = ROOT / "configs" / "devices"


@pytest.fixture
def emulator():
    """Factory: start firmware_sim with the given args; every started one is stopped at teardown."""
    from idmbench.transport.spawn import EmulatorProcess

    started = []

    def start(*args):
        emu = EmulatorProcess(list(args))
        started.append(emu)
        return emu

    yield start
    for emu in started:
        emu.stop()
        assert emu.proc.poll() is not None, "emulator left running"


def run_cli(*args, input=None):
    """Run the idmbench CLI in a subprocess (like a user); returns CompletedProcess."""
    import subprocess

    return subprocess.run([sys.executable, "-m", "idmbench", *map(str, args)], capture_output=True, text=True,
                          timeout=120, input=input, cwd=os.getcwd())
