"""Location lines come only from evidence: a disturbance frequency only where the residual
spectrum has a real line above its local floor."""

import numpy as np
import pytest

from idmbench.diagnose.locate import spectral_peak

FS = 20000.0


def _noise(n, seed=0, rms=2e-9):
    return np.random.default_rng(seed).standard_normal(n) * rms


@pytest.mark.parametrize("seed", range(5))
def test_white_noise_has_no_line(seed):
    assert spectral_peak(_noise(6000, seed), FS) is None


@pytest.mark.parametrize("shape", ["ramp", "quadratic", "exp", "sqrt"])
def test_slow_trend_is_not_a_frequency(shape):
    n = 2767
    t = np.arange(n) / FS
    trend = {"ramp": 1e-6 * t / t[-1], "quadratic": 3e-7 * (t / t[-1]) ** 2,
             "exp": 4e-7 * (1 - np.exp(-t / 0.05)), "sqrt": 2e-7 * np.sqrt(t / t[-1])}[shape]
    assert spectral_peak(trend + _noise(n), FS) is None


def test_floor_vibration_is_found_at_its_frequency():
    n = 6600  # 0.33 s: 15.5 periods of 47 Hz (idm-long-fwd)
    t = np.arange(n) / FS
    r = 2e-8 * np.sin(2 * np.pi * 47.0 * t) + 5e-7 * (t / t[-1]) ** 2 + _noise(n)
    f, ratio, share = spectral_peak(r, FS)
    assert f == pytest.approx(47.0, rel=0.05) and ratio > 100 and share > 0.5


def test_a_step_error_per_drive_cycle_is_a_line_at_the_drive_frequency():
    n = 2767
    t = np.arange(n) / FS
    f, _, _ = spectral_peak(1e-8 * np.floor(t * 300) ** 1.5 + _noise(n), FS)
    assert f == pytest.approx(300.0, rel=0.02)

