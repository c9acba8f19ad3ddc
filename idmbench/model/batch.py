"""Many parameter sets of the stick-slip plant in one compiled call, parallel over the cores.

``simulate_batch(params_list, drive_v, setup, forces=...)`` returns the positions of every set
(shape ``(n_sets, n_ticks)``, m), each bit for bit what :func:`idmbench.model.plant.simulate`
gives for that set alone: the sets are built exactly as :class:`~idmbench.model.plant.Plant`
builds them (same matrices) and advanced by the same compiled tick loop
(:func:`idmbench.model._kernel.run_ticks`), one set per thread of a numba ``prange``.

Use it wherever a fit makes many independent simulations of the same drive(s): grids and
multi-starts over a parameter, finite-difference Jacobians (one set per perturbed parameter).
Sets whose matrices have different shapes (the sub-step count is raised automatically for very
stiff parameters) are run as separate groups; the result is the same.

Threads: numba's default (all cores); cap with ``numba.set_num_threads`` or
NUMBA_NUM_THREADS, e.g. inside worker processes that already use every core.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numba import njit, prange

from idmbench.model import _kernel as _k
from idmbench.model.constants import FS_HZ
from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant, SliderForces

__all__ = ["simulate_batch", "simulate_plants"]


@njit(cache=True, parallel=True)
def _run_batch(drives, shared_drive, outs, zs, istates, counters, phis, cmats, fphis, frows, avs,
               bvs, frow, fpar, nterms, meas, clamped, tmp, acc, terms, coef):
    for s in prange(outs.shape[0]):
        d = drives[0] if shared_drive else drives[s]
        _k.run_ticks(d, outs[s], zs[s], istates[s], counters[s], phis[s], cmats[s], fphis[s],
                     frows[s], avs[s], bvs[s], frow[s], fpar[s], nterms[s], meas, clamped,
                     tmp[s], acc[s], terms[s], coef[s])


@njit(cache=True, nogil=True)
def _run_batch_serial(drives, shared_drive, outs, zs, istates, counters, phis, cmats, fphis, frows,
                      avs, bvs, frow, fpar, nterms, meas, clamped, tmp, acc, terms, coef):
    # the same loop on one thread: for processes forked after a parallel region had run
    # (numba's OpenMP layer is not fork-safe)
    for s in range(outs.shape[0]):
        d = drives[0] if shared_drive else drives[s]
        _k.run_ticks(d, outs[s], zs[s], istates[s], counters[s], phis[s], cmats[s], fphis[s],
                     frows[s], avs[s], bvs[s], frow[s], fpar[s], nterms[s], meas, clamped,
                     tmp[s], acc[s], terms[s], coef[s])


def _plants(params_list, setup, forces, fs_hz, substeps) -> list[Plant]:
    n = len(params_list)
    if forces is None or isinstance(forces, SliderForces):
        forces_list = [forces] * n
    else:
        forces_list = list(forces)
        if len(forces_list) != n:
            raise ValueError(f"forces: {len(forces_list)} entries for {n} parameter sets")
    return [Plant(p, setup, forces=f, fs_hz=fs_hz, substeps=substeps)
            for p, f in zip(params_list, forces_list)]


def simulate_batch(params_list: Sequence[PlantParams], drive_v: np.ndarray, setup: str = "idm", *,
                   forces: SliderForces | Sequence[SliderForces | None] | None = None,
                   fs_hz: float = float(FS_HZ), substeps: int = 8, parallel: bool = True) -> np.ndarray:
    """Measured coordinate (m) at the start of every tick, for every parameter set, from rest.

    params_list : the parameter sets (SI), n_sets >= 0
    drive_v     : commanded piezo voltage per tick, V: shape (n_ticks,) for one drive shared
                  by all sets, or (n_sets, n_ticks) for one drive per set
    setup       : ``"idm"`` (slider x1) or ``"piezo"`` (rig, counter-mass x2), as Plant
    forces      : None, one SliderForces for all sets, or one (or None) per set
    fs_hz, substeps : as Plant
    parallel    : one set per thread (numba prange); False runs the sets one after the other on
                  the calling thread (same bits), for processes forked from one that already ran
                  a parallel region

    Returns an (n_sets, n_ticks) float64 array; row s == simulate(params_list[s], drive, ...)
    bitwise.
    """
    params_list = list(params_list)
    drive = np.ascontiguousarray(drive_v, dtype=np.float64)
    n = len(params_list)
    if drive.ndim == 1:
        shared = True
        drives = drive[None, :]
    elif drive.ndim == 2:
        if drive.shape[0] != n:
            raise ValueError(f"drive_v has {drive.shape[0]} rows for {n} parameter sets")
        shared = False
        drives = drive
    else:
        raise ValueError(f"drive_v must be 1-D or 2-D, got shape {drive.shape}")
    if not np.all(np.isfinite(drives)):
        raise ValueError("drive_v must be finite")
    if n == 0 or drives.shape[1] == 0:
        return np.empty((n, drives.shape[1]))
    return _run_plants(_plants(params_list, setup, forces, fs_hz, substeps), drives, shared, parallel)


def simulate_plants(plants: Sequence[Plant], drive_v: np.ndarray, *, parallel: bool = True) -> np.ndarray:
    """As :func:`simulate_batch` for plants already built (e.g. kept by a caller that simulates
    many recordings with the same parameter sets): each from rest, whatever its state; the
    plants themselves are reset and not advanced. Returns (n_plants, n_ticks) positions, m."""
    plants = list(plants)
    drive = np.ascontiguousarray(drive_v, dtype=np.float64)
    shared = drive.ndim == 1
    drives = drive[None, :] if shared else drive
    if drive.ndim not in (1, 2) or (not shared and drives.shape[0] != len(plants)):
        raise ValueError(f"drive_v must be (n_ticks,) or ({len(plants)}, n_ticks), got shape {drive.shape}")
    if not np.all(np.isfinite(drives)):
        raise ValueError("drive_v must be finite")
    if not plants or drives.shape[1] == 0:
        return np.empty((len(plants), drives.shape[1]))
    for p in plants:
        p.reset()
    return _run_plants(plants, drives, shared, parallel)


def _run_plants(plants: list[Plant], drives: np.ndarray, shared: bool, parallel: bool) -> np.ndarray:
    n_ticks = drives.shape[1]
    out = np.empty((len(plants), n_ticks))
    # Group the sets whose precomputed arrays share a shape and a setup (almost always: one group).
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(plants):
        groups.setdefault((p._phis.shape, p._fphis.shape, p.setup), []).append(i)
    for idx in groups.values():
        ps = [plants[i] for i in idx]
        n = len(ps)
        max_terms = max(p._nterms for p in ps)

        def stack(name: str) -> np.ndarray:
            return np.array([getattr(p, name) for p in ps])  # one C-level copy (np.stack: ~4x the time)

        fpar = stack("_fpar")
        # Every set from rest (what Plant.reset makes): the state arrays are made here, not copied.
        zs = np.zeros((n, _k.NZ))
        zs[:, _k.IFC] = fpar[:, _k.P_F0]
        istates = np.zeros((n, 2), dtype=np.int64)
        counters = np.zeros((n, _k.N_COUNTERS), dtype=np.int64)
        sub_out = np.empty((n, n_ticks))
        sub_drives = drives if shared else np.ascontiguousarray(drives[idx])
        run = _run_batch if parallel else _run_batch_serial
        run(sub_drives, shared, sub_out, zs, istates, counters, stack("_phis"), stack("_cmat"), stack("_fphis"),
            stack("_frows"), stack("_av"), stack("_bv"), stack("_frow"), fpar,
            np.array([p._nterms for p in ps], dtype=np.int64), ps[0]._meas, ps[0]._clamped,
            np.empty((n,) + ps[0]._tmp.shape), np.empty((n,) + ps[0]._acc.shape), np.empty((n, max_terms + 1, 5)),
            np.empty((n, max_terms + 1)))
        out[idx] = sub_out
    return out
