"""sim's pipeline: drive codes made ahead on a thread, the chunked model equal to the whole run."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from idmbench.experiment.pipeline import InOrder, prefetched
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


def test_in_order_calls_every_item_in_order_and_raises_the_first_error():
    done = []
    worker = InOrder(lambda i: done.append(i), depth=2)
    for i in range(100):
        worker.put(i)
    worker.close()
    assert done == list(range(100))

    def fails_at_3(i):
        if i == 3:
            raise ValueError("bad chunk")
        done.append(i)

    done.clear()
    worker = InOrder(fails_at_3, depth=2)
    with pytest.raises(ValueError, match="bad chunk"):
        for i in range(1000):  # raised by a put soon after the failing call, or by close
            worker.put(i)
        worker.close()
    with pytest.raises(ValueError, match="bad chunk"):
        worker.close()
    assert done == [0, 1, 2]  # nothing after the error
    assert not [t for t in threading.enumerate() if t.name == "in-order"]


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


def _old_sim_recording(req):
    """What sim wrote before it streamed: the whole run in memory, then write_recording."""
    from idmbench.experiment.simulate import simulate_planar_run
    from idmbench.model.constants import FS_HZ
    from idmbench.model.sensor import counts_to_m, encode_words
    from idmbench.recording import PlanarRecording, Recording, raw_columns

    meta = {**req.meta(), "source": "idmbench sim (host model)"}
    if req.planar:
        codes, counts, pose = simulate_planar_run(req.profile, req.spec)
        return PlanarRecording(meta=meta, t_s=np.arange(len(codes)) / FS_HZ, drive_v=codes_to_volts(codes), pose=pose,
                               extra=raw_columns(encode_words(counts), codes))
    codes, counts = simulate_run(req.profile, req.spec, req.setup)
    return Recording(meta=meta, t_s=np.arange(len(codes)) / FS_HZ, drive_v=codes_to_volts(codes),
                     x_m=counts_to_m(counts, req.profile.sensor.optics_n), extra=raw_columns(encode_words(counts), codes))


@pytest.mark.parametrize("planar", [False, True])
def test_streamed_sim_writes_the_file_and_summary_it_built_in_memory(tmp_path, planar):
    # several chunks (20,100 ticks > 16,384): the same bytes as the in-memory recording written at once
    from idmbench.experiment.bench import RunRequest, simulate_request, summarize_run
    from idmbench.model.planar_drive import pair_move
    from idmbench.recording import write_recording

    out = tmp_path / "sim.csv"
    if planar:
        req = RunRequest.for_planar(pair_move("+y", cycles=300, hold_s=0.005), device_file=None, out=str(out), plot=None)
    else:
        req = RunRequest.from_options(wave="sawtooth", amp_v=100.0, freq_hz=300.0, duty=0.95, cycles=300, hold_s=0.005,
                                      table_file=None, setup=None, device_file=None, out=str(out), plot=None)
    res = simulate_request(req)
    old = _old_sim_recording(req)
    assert res.out.read_bytes() == write_recording(tmp_path / "old.csv", old).read_bytes()
    assert json.dumps(res.summary.as_dict()) == json.dumps(summarize_run(req, old.pose if planar else old.x_m).as_dict())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.csv", "sim.csv"]
