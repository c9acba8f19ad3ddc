import numpy as np
import pytest

from idmbench.experiment.summary import summarize
from idmbench.model.drive import WaveSpec


def test_steps_are_measured_before_each_fast_edge():
    spec = WaveSpec("sawtooth", 100, 1000, 0.9, 4, hold_s=0.001)  # 20 ticks a cycle, 20 ticks hold
    edges = np.array([18, 38, 58, 78])  # phase 0.9 of each 20-tick cycle
    x = 1e-6 * np.searchsorted(edges, np.arange(100), side="left")  # a step right after each edge
    s = summarize(x, spec, 20000)
    assert s.samples == 100 and s.cycles == 4
    assert s.net_travel_m == pytest.approx(4e-6) and s.mean_step_m == pytest.approx(1e-6)
    assert s.steps_m == pytest.approx((1e-6,) * 3) and s.step_std_m == pytest.approx(0, abs=1e-18)
    assert s.first_step_m == pytest.approx(1e-6) and s.step_pattern_m == pytest.approx((1e-6,))


def test_cut_short_run_counts_whole_cycles_only():
    spec = WaveSpec("sawtooth", 100, 1000, 0.9, 10)
    x = np.repeat(np.arange(4) * 1e-6, 20)[:70]  # faulted in cycle 4
    s = summarize(x, spec, 20000)
    assert s.cycles == 3 and s.mean_step_m == pytest.approx(3e-6 / 3)


# ---------------------------------------------------------------------------------------------
# steps where the slider rests


def test_rest_indices_sit_just_before_each_fast_edge():
    from idmbench.experiment.summary import rest_indices
    from idmbench.model.drive import da_codes

    spec = WaveSpec("sawtooth", 100, 300, 0.95, 9)
    idx = rest_indices(spec, spec.total_ticks(20000), 20000)
    assert idx.tolist() == [64, 130, 197, 264, 330, 397, 464, 530, 597]  # ceil((k + 0.95) * 66.67)
    codes = da_codes(spec).astype(int)
    # every code applied before sample i is on the slow rise (sample i is read before code i is
    # applied), and the fall is under way right after it
    assert all(codes[i - 1] >= codes[i - 2] and codes[i + 1] < codes[i - 1] for i in idx)
    back = WaveSpec("sawtooth", 100, 300, 0.05, 3)  # fast rise at each cycle start
    assert rest_indices(back, 200, 20000).tolist() == [0, 67, 134]
    assert rest_indices(spec, 300, 20000).tolist() == [64, 130, 197, 264]  # cut short: edges recorded


def test_pattern_cycles():
    from idmbench.experiment.summary import pattern_cycles

    assert pattern_cycles(WaveSpec("sawtooth", 100, 300, 0.95, 9), 20000) == 3
    assert pattern_cycles(WaveSpec("sawtooth", 100, 1000, 0.95, 9), 20000) == 1
    assert pattern_cycles(WaveSpec("sawtooth", 100, 333, 0.95, 9), 20000) == 1  # repeats after 333 cycles: no pattern


def test_synthetic_staircase_gives_its_steps_and_pattern():
    from idmbench.experiment.summary import rest_indices

    spec = WaveSpec("sawtooth", 100, 300, 0.95, 10)
    n = spec.total_ticks(20000)
    rest = rest_indices(spec, n, 20000)
    true = np.array([0.5, 1.0, 1.2, 0.9] + [1.0, 1.2, 0.9] * 2) * 1e-6  # step k happens after rest point k
    x = np.zeros(n)
    for k, r in enumerate(rest):
        x[r + 1 :] += true[k]
        x[r + 1 : r + 4] += 0.3e-6  # the slider rings after the edge: never where steps are read
    s = summarize(x, spec, 20000)
    assert s.first_step_m == pytest.approx(0.5e-6)
    assert s.steps_m == pytest.approx(tuple(true[:9]))
    assert s.step_pattern_m == pytest.approx((0.9e-6, 1.0e-6, 1.2e-6))  # cycles k = 0, 1, 2 mod 3
    assert s.step_std_m == pytest.approx(0, abs=1e-15)
    d = s.as_dict()
    assert d["first_step_m"] == pytest.approx(0.5e-6) and len(d["step_pattern_m"]) == 3


def test_nominal_bench_three_cycle_pattern_at_rest():
    # design notes section 2: 1.062 / 1.176 / 1.032 um with the slider at rest before each edge
    from idmbench.experiment.simulate import simulate_run
    from idmbench.model.profile import DeviceProfile
    from idmbench.model.sensor import counts_to_m

    spec = WaveSpec("sawtooth", 100, 300, 0.95, 40)
    _, counts = simulate_run(DeviceProfile(), spec, "idm")
    s = summarize(counts_to_m(np.asarray(counts), 128), spec, 20000)
    assert np.array(s.step_pattern_m) * 1e6 == pytest.approx([1.062, 1.176, 1.032], abs=0.005)
    assert s.step_std_m < 10e-9  # noise and word quantisation only (at cycle starts it was ~355 nm)
    assert s.first_step_m == pytest.approx(1.058e-6, abs=5e-9)


@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize("cut", [None, 5000])
def test_summary_from_streamed_rest_samples_equals_the_whole_array(planar, cut):
    # run and sim keep only what the summary reads (first, last, the rest ticks) as chunks stream by
    import json

    from idmbench.experiment.planar_summary import rest_indices as planar_rest
    from idmbench.experiment.planar_summary import summarize_planar, summarize_planar_rest
    from idmbench.experiment.summary import RestSampler, rest_indices, summarize_rest
    from idmbench.model.planar_drive import pair_move

    spec = pair_move("+y", cycles=120, hold_s=0.01) if planar else WaveSpec("sawtooth", 100, 300, 0.95, 120, hold_s=0.01)
    total = spec.total_ticks(20000)
    rng = np.random.default_rng(7)
    pos = np.cumsum(rng.normal(0, 1e-8, (total, 3) if planar else total), axis=0)[:cut]
    sampler = RestSampler((planar_rest if planar else rest_indices)(spec, total, 20000), (3,) if planar else ())
    edges = np.sort(rng.choice(np.arange(1, len(pos)), 12, replace=False))
    for part in np.split(pos, edges):
        sampler.add(part)
    if planar:
        got, want = summarize_planar_rest(sampler.samples(), spec, 20000), summarize_planar(pos, spec, 20000)
    else:
        got, want = summarize_rest(sampler.samples(), spec, 20000), summarize(pos, spec, 20000)
    assert json.dumps(got.as_dict()) == json.dumps(want.as_dict())
    assert got.samples == len(pos) and (cut is None) == (got.cycles == 120)
