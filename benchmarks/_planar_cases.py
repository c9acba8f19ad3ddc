"""Drive cases shared by the planar benchmarks (100 V, 300 Hz, Table 3.1)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from idmbench.model.drive import codes_to_volts  # noqa: E402
from idmbench.model.planar_drive import (ChannelSpec, PlanarDriveSpec, pair_move,  # noqa: E402
                                         planar_da_codes, rotation)
from idmbench.model.planar_params import PlanarParams  # noqa: E402


def cases(cycles: int) -> dict[str, tuple[PlanarParams, np.ndarray]]:
    """name -> (params, drive volts (n, 3))."""
    p0 = PlanarParams()
    off = ChannelSpec("off")
    act1 = PlanarDriveSpec((ChannelSpec(), off, off), cycles=cycles)
    specs = {
        "exp. 1: +y pair (2 fwd, 3 bwd, aligned)": (p0, pair_move("+y", cycles=cycles)),
        "rotation (all three fwd, in phase)": (p0, rotation("cw", cycles=cycles)),
        "actuator 1 alone": (p0, act1),
        "+y pair, unaligned edges": (p0, pair_move("+y", cycles=cycles, align_edges=False)),
        "rotation, lag 0.1 cycle": (p0, rotation("cw", 0.1, cycles=cycles)),
        "actuator 1 alone, limit surface": (p0.with_(friction="limit_surface"), act1),
    }
    return {k: (p, codes_to_volts(planar_da_codes(s))) for k, (p, s) in specs.items()}


def per_cycle(pose: np.ndarray, start: int = 200) -> np.ndarray:
    """Mean (dx, dy, dtheta) per cycle from tick `start` over whole 3-cycle periods (200 ticks:
    300 Hz repeats exactly every 3 cycles at 20 kHz)."""
    periods = (len(pose) - 1 - start) // 200
    return (pose[start + 200 * periods] - pose[start]) / (3 * periods)
