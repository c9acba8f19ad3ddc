import os
import sys
from pathlib import Path

# before numpy loads: the plant and the fits make many tiny matrix calls, which OpenBLAS's
# thread pool only slows down (the CLI entry points set the same)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest

ROOT = Path(__file__).resolve().parents[1]
DEVICES = ROOT / "configs" / "devices"


LONG_TESTS = os.environ.get("IDMBENCH_LONG_TESTS") == "1"


def pytest_configure(config):
    config.addinivalue_line("markers", "long: a long case kept out of the default run (the suite stays under 10 "
                                       "minutes); IDMBENCH_LONG_TESTS=1 runs it, and its benchmark covers it")


def pytest_collection_modifyitems(config, items):
    if LONG_TESTS:
        return
    skip = pytest.mark.skip(reason="long case: run with IDMBENCH_LONG_TESTS=1 (its benchmark in benchmarks/ covers it)")
    for item in items:
        if "long" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """Compile (or load from numba's cache) every kernel once, before a test spawns an emulator:
    on a fresh clone the first emulator would otherwise spend its start-up deadline compiling.
    Under pytest-xdist each worker does this once; on a cold cache they compile side by side
    (numba writes its cache files atomically), each on its own core."""
    import numpy as np

    from idmbench.model.camera import CameraConfig, render_frame
    from idmbench.model.planar_params import PlanarParams
    from idmbench.model.planar_plant import PlanarPlant
    from idmbench.model.plant import simulate
    from idmbench.model.params import PlantParams

    simulate(PlantParams(), np.zeros(8))
    PlanarPlant(PlanarParams()).run(np.zeros((8, 3)))
    render_frame(CameraConfig(width=16, height=16), np.zeros((2, 3)), np.random.default_rng(0))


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


def popen_cli(*args):
    """Start the idmbench CLI in a subprocess that a SIGINT interrupts (the Ctrl-C tests).

    A shell starts a background job (``pytest ... &``, nohup) with SIGINT ignored, and an ignored
    signal stays ignored across exec: without the reset the child would finish its run and exit 0."""
    import signal
    import subprocess

    return subprocess.Popen([sys.executable, "-m", "idmbench", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
