"""How finely the exact plants (1-D and planar) cut a tick for their Taylor-series event location."""

from __future__ import annotations

import math


def taylor_plan(rho: float, dt_s: float, substeps: int, n_fine: int, max_rho_h: float, tail: float,
                max_terms: int) -> tuple[int, float, int]:
    """(sub-steps per tick, sub-step h in s, Taylor terms) for modes of spectral radius ``rho``
    (1/s): at least ``substeps`` sub-steps, and enough that a fine cell (h / n_fine) has
    rho h / n_fine <= max_rho_h; terms until the next one is below ``tail`` (at least 4, at
    most ``max_terms``)."""
    k_sub = max(substeps, math.ceil(rho * dt_s / (n_fine * max_rho_h)))
    h = dt_s / k_sub
    rho_hf = rho * h / n_fine
    nterms, term = 0, 1.0
    while nterms < 4 or term > tail:
        nterms += 1
        term *= rho_hf / (nterms + 1)
    return k_sub, h, min(nterms, max_terms)
