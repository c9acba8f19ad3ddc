import numpy as np
import pytest

from idmbench.experiment.summary import summarize
from idmbench.model.drive import WaveSpec


def test_steps_are_measured_at_cycle_starts():
    spec = WaveSpec("sawtooth", 100, 1000, 0.9, 4, hold_s=0.001)  # 20 ticks a cycle, 20 ticks hold
    x = np.repeat(np.arange(4) * 1e-6, 20)
    x = np.concatenate([x, np.full(20, 4e-6)])
    s = summarize(x, spec, 20000)
    assert s.samples == 100 and s.cycles == 4
    assert s.net_travel_m == pytest.approx(4e-6) and s.mean_step_m == pytest.approx(1e-6)
    assert s.steps_m == pytest.approx((1e-6,) * 4) and s.step_std_m == pytest.approx(0, abs=1e-18)


def test_cut_short_run_counts_whole_cycles_only():
    spec = WaveSpec("sawtooth", 100, 1000, 0.9, 10)
    x = np.repeat(np.arange(4) * 1e-6, 20)[:70]  # faulted in cycle 4
    s = summarize(x, spec, 20000)
    assert s.cycles == 3 and s.mean_step_m == pytest.approx(3e-6 / 3)
