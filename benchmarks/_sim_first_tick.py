"""Probe for benchmarks/startup.py (not a test): runs ``idmbench ARGS`` (a ``sim``) in this
process, timing its way to the first tick, and prints one JSON line to stderr at exit.

    python benchmarks/_sim_first_tick.py sim --cycles 1 --out F --json

Times, s, from this interpreter's first line (``perf_counter``) unless said otherwise:

* ``unix_first_tick``: wall clock (time.time) when the plant's kernel returns the first time
  (its first chunk computed: an upper bound; the caller subtracts its launch time);
* ``cli_imports``: ``import idmbench.cli.main`` (what every command loads);
* ``numba_import``: ``import numba`` (the probe imports it right after the CLI to hook it; sim
  would import it a little later, the sum is the same);
* ``numba_init``: numba's one-off set-up at its first compile or cache load (the first refresh
  of its target context: the typing and lowering registries, whose BLAS check imports
  scipy.linalg);
* ``cache_loads``: each compiled function loaded from numba's cache on the way (name, s, without
  the one-off set-up);
* ``plant_build``: building the plant (its transition tables: scipy.linalg.expm);
* ``first_tick``: from the first line to the first kernel call's return;
* ``cpu_first_tick``: the process's CPU time (all threads, from its start) at that moment.
"""

from __future__ import annotations

import time

T0 = time.perf_counter()

import atexit  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

REPORT: dict = {"cache_loads": []}


def _since() -> float:
    return time.perf_counter() - T0


def _hook() -> None:
    t = time.perf_counter()
    import numba  # noqa: F401
    import numba.core.base as base
    import numba.core.caching as caching

    REPORT["numba_import"] = time.perf_counter() - t
    refresh = base.BaseContext.refresh
    load = caching.Cache.load_overload

    def timed_refresh(self):
        if "numba_init" in REPORT:
            return refresh(self)
        t = time.perf_counter()
        try:
            return refresh(self)
        finally:
            REPORT["numba_init"] = time.perf_counter() - t

    def timed_load(self, sig, target_context):
        t, before = time.perf_counter(), REPORT.get("numba_init", 0.0)
        try:
            return load(self, sig, target_context)
        finally:
            spent = time.perf_counter() - t - (REPORT.get("numba_init", 0.0) - before)
            REPORT["cache_loads"].append([self._name, spent])

    base.BaseContext.refresh = timed_refresh
    caching.Cache.load_overload = timed_load

    from idmbench.model import _kernel, plant

    build, kernel = plant.Plant.__init__, _kernel.run_ticks

    def timed_build(self, *a, **k):
        t = time.perf_counter()
        try:
            return build(self, *a, **k)
        finally:
            REPORT["plant_build"] = REPORT.get("plant_build", 0.0) + time.perf_counter() - t

    class FirstCall:
        """run_ticks, noting the first call's time (plant.py calls it as _k.run_ticks)."""

        def __call__(self, *a):
            out = kernel(*a)
            if "first_tick" not in REPORT:
                REPORT["first_tick"], REPORT["unix_first_tick"] = _since(), time.time()
                REPORT["cpu_first_tick"] = time.process_time()
            return out

    plant.Plant.__init__ = timed_build
    _kernel.run_ticks = FirstCall()


def main() -> None:
    t = time.perf_counter()
    from idmbench.cli.main import main as cli_main

    REPORT["cli_imports"] = time.perf_counter() - t
    _hook()
    atexit.register(lambda: print(json.dumps(REPORT), file=sys.stderr))
    cli_main(sys.argv[1:])


if __name__ == "__main__":
    main()
