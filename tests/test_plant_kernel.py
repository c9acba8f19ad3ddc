"""The plant kernel's fast paths give the bits of the kernel before them (tests/plant_kernel_reference.py).

The lane layout (a tick's end state and its event function at every sub-point ahead, computed
side by side) and the cached tables must change no result: every run here is compared byte for
byte with the reference kernel on the same plant's tables, across modes, forces, sub-step counts
and both setups.
"""

from __future__ import annotations

import numpy as np
import pytest

import plant_kernel_reference as ref
from idmbench.model.batch import simulate_plants
from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant, SliderForces

P0 = PlantParams()


def _reference_run(plant: Plant, drive: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions, final state, counters) of the reference kernel from rest on plant's tables."""
    z = np.zeros(7)
    z[6] = plant._fpar[4]
    istate = np.zeros(2, dtype=np.int64)
    counters = np.zeros(4, dtype=np.int64)
    out = np.empty(len(drive))
    ref.run_ticks(drive, out, z, istate, counters, plant._phis, plant._rows, plant._fphis, plant._frows,
                  plant._av, plant._bv, plant._frow, plant._fpar, plant._nterms, plant._meas, plant._clamped,
                  np.empty(7), np.empty((plant._nterms + 1, 5)), np.empty(plant._nterms + 1))
    return out, z, counters


def _drives(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    da = 100.0 / 255.0
    phase = (np.arange(n) * 300 % 20_000) / 20_000
    saw = np.round(np.where(phase < 0.95, 100.0 * phase / 0.95, 100.0 * (1 - phase) / 0.05) / da) * da
    steps = np.round(rng.uniform(0.0, 255.0, n // 40 + 1)).repeat(40)[:n] * da
    noise = np.round(np.clip(50.0 + np.cumsum(rng.normal(0.0, 6.0, n)), 0.0, 100.0) / da) * da
    return [saw, saw[::-1].copy(), steps, noise, np.full(n, 100.0)]


CASES = [
    (P0, None),
    (P0.with_(mu=0.05), None),
    (P0.with_(k=2.3e7, c=90.0, mu=0.6), SliderForces(mu_k_pos=0.5, mu_s_pos=0.9, mu_s_neg=0.7)),
    (P0.with_(c=400.0), SliderForces(f_ext_n=0.3, viscous_n_s_per_m=60.0)),
    (P0, SliderForces(cable_n_per_m=3000.0, cable_x0_m=2e-5, f_ext_n=-0.1)),
    (P0.with_(amp_cutoff_hz=2e6), None),  # stiff: more sub-steps than 8, wider lanes
]


@pytest.mark.parametrize("params, forces", CASES)
@pytest.mark.parametrize("setup", ["idm", "piezo"])
def test_kernel_equals_reference_bitwise(params, forces, setup):
    rng = np.random.default_rng(7)
    plant = Plant(params, setup, forces=forces)
    switches = 0
    for drive in _drives(rng, 3000):
        x_ref, z_ref, c_ref = _reference_run(plant, drive)
        plant.reset()
        x = plant.run(drive)
        assert x.tobytes() == x_ref.tobytes()
        assert plant._z.tobytes() == z_ref.tobytes()
        assert plant._counters.tolist() == c_ref.tolist()
        switches += plant.switch_count
    if setup == "idm":
        assert switches > 100  # the event paths were taken, not only the quiet ticks


def test_stiff_case_has_more_sub_steps_and_lanes():
    stiff = Plant(P0.with_(amp_cutoff_hz=2e6))
    assert stiff.substeps > 8 and stiff._cmat.shape[1] == stiff.substeps
    assert stiff._cmat.shape[3] >= stiff.substeps + 5 and stiff._cmat.shape[3] % 8 == 0


def test_batch_equals_reference_bitwise():
    rng = np.random.default_rng(11)
    plants = [Plant(p, "idm", forces=f) for p, f in CASES[:5]]
    drive = _drives(rng, 2500)[3]
    xs = simulate_plants(plants, drive, parallel=False)
    for plant, x in zip(plants, xs):
        assert x.tobytes() == _reference_run(plant, drive)[0].tobytes()


def test_lane_table_holds_the_tables_numbers():
    plant = Plant(P0.with_(k=1.3e7))
    k_sub = plant.substeps
    for cls in (0, 1):
        for j in range(k_sub):
            left = k_sub - j
            lanes = plant._cmat[cls, j]
            assert np.array_equal(lanes[:, 0:5], plant._phis[cls, left, 0:5, :].T)
            assert np.array_equal(lanes[:, 5:5 + left], plant._rows[cls, 1:left + 1, :].T)
            assert not lanes[:, 5 + left:].any()


def test_powers_sum_as_einsum_does():
    # the transition tables' powers (Phi(j h) = Phi((j - 1) h) Phi(h)) were np.einsum products
    from idmbench.model._kernel import powers

    rng = np.random.default_rng(5)
    for _ in range(300):
        e = rng.normal(size=(7, 7)) * 10.0 ** rng.integers(-6, 7, size=(7, 7))
        e[rng.random((7, 7)) < 0.3] = 0.0  # zeros and spread magnitudes: the order shows
        want = np.empty((9, 7, 7))
        want[0] = rng.normal(size=(7, 7))
        got = want.copy()
        for j in range(1, 9):
            want[j] = np.einsum("ij,jk->ik", want[j - 1], e)
        powers(e, got)
        assert got.tobytes() == want.tobytes()


@pytest.mark.parametrize("setup", ["idm", "piezo"])
def test_tables_are_the_einsum_tables(setup, monkeypatch):
    from idmbench.model import _kernel, plant as plant_mod

    def einsum_powers(e, out):
        for j in range(1, out.shape[0]):
            out[j] = np.einsum("ij,jk->ik", out[j - 1], e)

    for params, forces in CASES:
        plant_mod._TABLES.clear()
        fast = Plant(params, setup, forces=forces)
        plant_mod._TABLES.clear()
        with monkeypatch.context() as m:
            m.setattr(_kernel, "powers", einsum_powers)
            slow = Plant(params, setup, forces=forces)
        for name in ("_phis", "_rows", "_fphis", "_frows", "_cmat"):
            assert getattr(fast, name).tobytes() == getattr(slow, name).tobytes(), name
    plant_mod._TABLES.clear()
