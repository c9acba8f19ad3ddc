"""sim's pipeline: drive codes made ahead on a thread, the chunked model equal to the whole run."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from idmbench.experiment.pipeline import prefetched
from idmbench.experiment.simulate import simulate_run, simulate_run_chunks
from idmbench.model.drive import WaveSpec, codes_to_volts
from idmbench.model.profile import load_profile


def test_prefetched_keeps_order_and_raises_where_the_error_was():
    assert list(prefetched(iter(range(50)), depth=3)) == list(range(50))

    def items():
        yield 1
        yield 2
        raise ValueError("bad item")

    got = []
    with pytest.raises(ValueError, match="bad item"):
        for v in prefetched(items()):
            got.append(v)
    assert got == [1, 2]


def test_prefetched_stops_its_thread_when_the_loop_is_left():
    made = []

    def items():
        for i in range(10**6):
            made.append(i)
            yield i

    before = threading.active_count()
    it = prefetched(items(), depth=2)
    assert next(it) == 0
    it.close()
    assert threading.active_count() == before
    assert len(made) <= 5  # at most the queue's depth (and the one in hand) ahead


@pytest.mark.parametrize("spec", [WaveSpec("sawtooth", 100.0, 300.0, 0.95, cycles=30, hold_s=0.01),
                                  WaveSpec("sine", 60.0, 1234.5, 0.5, cycles=40)])
def test_chunks_are_the_whole_run_bit_for_bit(spec):
    profile = load_profile(None)
    codes, counts = simulate_run(profile, spec, "idm")
    parts = list(simulate_run_chunks(profile, spec, "idm", chunk=997))
    assert np.array_equal(np.concatenate([p[0] for p in parts]), codes)
    assert np.array_equal(np.concatenate([p[1] for p in parts]), codes_to_volts(codes))
    assert np.array_equal(np.concatenate([p[2] for p in parts]), counts)


def test_model_built_with_one_blas_thread_is_the_emulators_bit_for_bit():
    # the emulator builds BenchModel as it is; sim builds it with one BLAS thread (speed only)
    from idmbench.experiment.simulate import bench_model
    from idmbench.model.bench import BenchModel

    profile = load_profile(None)
    a, b = BenchModel(profile, "idm").plant, bench_model(profile, "idm").plant
    for name in ("_phis", "_rows", "_fphis", "_frows"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
