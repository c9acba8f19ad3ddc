"""Run a block with OpenBLAS limited to one thread (what threadpoolctl does, minimal, Linux only).

Why: identification makes tens of thousands of tiny linear-algebra calls (scipy's ``expm`` of
the plant's 7x7 mode matrices, 48 per :class:`~idmbench.model.plant.Plant`; small solves). On
this 2-core machine, shared with other work, OpenBLAS's thread pool turned each of them into a
wake-up of its threads: ``expm`` of a 7x7 took 0.4 ms instead of 0.02 ms and ``identify`` 6 s
instead of 0.8 s. Nothing here is large enough to gain from BLAS threads.

The limit is process wide while the block runs and the previous thread counts are restored on
exit. Libraries that cannot be found or controlled are left alone (then nothing changes).
"""

from __future__ import annotations

import ctypes
from contextlib import contextmanager
from typing import Iterator

# (getter, setter) symbol names of the OpenBLAS builds numpy and scipy ship, then a plain build
_SYMBOLS = (
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
    ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
    ("openblas_get_num_threads", "openblas_set_num_threads"),
)


def _loaded_openblas() -> list[str]:
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            return sorted({line.split()[-1] for line in fh if "openblas" in line.split()[-1]})
    except OSError:
        return []


def _controls() -> list[tuple]:
    out = []
    for path in _loaded_openblas():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for get_name, set_name in _SYMBOLS:
            get = getattr(lib, get_name, None)
            put = getattr(lib, set_name, None)
            if get is not None and put is not None:
                get.restype = ctypes.c_int
                put.argtypes = [ctypes.c_int]
                out.append((get, put))
                break
    return out


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Limit every loaded OpenBLAS to one thread for the duration of the block."""
    controls = _controls()
    saved = []
    for get, put in controls:
        try:
            saved.append((put, int(get())))
            put(1)
        except Exception:  # pragma: no cover - an odd build: leave it as it is
            continue
    try:
        yield
    finally:
        for put, n in saved:
            put(n)
