"""Location lines come only from evidence: a disturbance frequency only where the residual
spectrum has a real line above its local floor."""

import math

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



def test_held_motion_scores_the_slider_only_where_the_model_holds_it():
    from idmbench.diagnose.locate import HELD_MARGIN, held_motion

    rng = np.random.default_rng(3)
    # the model: at rest, a slip of 1 um over 10 ticks, at rest again (chattering by picometres)
    model = np.r_[np.zeros(200), np.linspace(0.0, 1e-6, 10), np.full(200, 1e-6)] + 1e-12 * rng.standard_normal(410)
    noise = 2e-9 * rng.standard_normal(410)
    sse, n = held_motion(model + noise, model)
    assert n == 409 - 9 - 2 * HELD_MARGIN  # of the 409 ticks, the 9 of the slip and its margins are left out
    assert math.sqrt(sse / n) == pytest.approx(2e-9, rel=0.15)  # a bench that sticks: the noise
    # the bench's slip starts 3 ticks late and ends 3 ticks late: inside the margins, still the noise
    late = np.r_[np.zeros(203), np.linspace(0.0, 1e-6, 10), np.full(197, 1e-6)]
    assert math.sqrt(held_motion(late + noise, model)[0] / n) < 1.2 * 2e-9
    # a contact that yields by 30 nm with the force while the model holds the slider
    yielding = model + noise + 30e-9 * np.sin(np.arange(410) / 15.0)
    assert math.sqrt(held_motion(yielding, model)[0] / n) > 10e-9
    assert held_motion(model, np.linspace(0.0, 1e-6, 410)) == (0.0, 0)  # never held: nothing scored
