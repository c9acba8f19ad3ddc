"""Batch simulation (idmbench.model.batch): every set bit for bit as if simulated alone."""

from __future__ import annotations

import numpy as np
import pytest

from idmbench.model.batch import simulate_batch, simulate_plants
from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant, SliderForces, simulate

P0 = PlantParams()


def _sawtooth(n: int, duty: float = 0.95) -> np.ndarray:
    phase = (np.arange(n, dtype=np.int64) * 300 % 20_000) / 20_000
    v = np.where(phase < duty, 100.0 * phase / duty, 100.0 * (1.0 - phase) / (1.0 - duty))
    return np.round(v / 100.0 * 255.0) * 100.0 / 255.0


def test_batch_equals_single_runs_bitwise():
    drive = _sawtooth(1500)
    params = [P0.with_(mu=mu) for mu in (0.05, 0.2, 0.3, 0.6)] + [
        P0.with_(k=2e7, c=150.0),
        P0.with_(amp_cutoff_hz=2e6),  # stiff: more sub-steps, its own group of shapes
    ]
    forces = [None, SliderForces(mu_k_pos=0.25, mu_s_pos=0.4, viscous_n_s_per_m=3.0), None,
              SliderForces(f_ext_n=0.05, cable_n_per_m=2000.0), None, None]
    assert Plant(params[-1]).substeps > Plant(params[0]).substeps
    batch = simulate_batch(params, drive, forces=forces)
    assert batch.shape == (len(params), len(drive))
    for row, p, f in zip(batch, params, forces):
        assert row.tobytes() == simulate(p, drive, forces=f).tobytes()
    # and the sets really differ (the comparison is not between copies of one run)
    assert len({row.tobytes() for row in batch}) == len(params)


def test_batch_per_set_drives_and_piezo_setup():
    drives = np.stack([_sawtooth(800, 0.95), _sawtooth(800, 0.05), np.full(800, 60.0)])
    params = [P0, P0.with_(c=300.0), P0.with_(k=5e6)]
    for setup in ("idm", "piezo"):
        batch = simulate_batch(params, drives, setup)
        for row, p, d in zip(batch, params, drives):
            assert row.tobytes() == simulate(p, d, setup).tobytes()


def test_batch_edge_cases_and_validation():
    assert simulate_batch([], np.zeros(10)).shape == (0, 10)
    assert simulate_batch([P0, P0], np.zeros(0)).shape == (2, 0)
    with pytest.raises(ValueError):
        simulate_batch([P0, P0], np.zeros((3, 10)))  # rows != sets
    with pytest.raises(ValueError):
        simulate_batch([P0], np.array([0.0, np.nan]))
    with pytest.raises(ValueError):
        simulate_batch([P0], np.zeros((1, 2, 3)))
    with pytest.raises(ValueError):
        simulate_batch([P0, P0], np.zeros(5), forces=[None])


def test_serial_batch_equals_parallel_bitwise():
    # the one-thread loop (for forked workers) is the same computation
    drive = _sawtooth(900)
    params = [P0.with_(mu=mu) for mu in (0.1, 0.3, 0.5)] + [P0.with_(k=1.5e7)]
    par = simulate_batch(params, drive)
    ser = simulate_batch(params, drive, parallel=False)
    assert par.tobytes() == ser.tobytes()


def test_simulate_plants_from_rest_whatever_the_plants_did_before():
    drive = _sawtooth(700)
    params = [P0, P0.with_(mu=0.45, k=1.2e7)]
    plants = [Plant(p) for p in params]
    for p in plants:
        p.run(_sawtooth(300, 0.05))  # leave them somewhere else
    assert simulate_plants(plants, drive).tobytes() == simulate_batch(params, drive).tobytes()
    assert simulate_plants(plants, drive, parallel=False).tobytes() == simulate_batch(params, drive).tobytes()
