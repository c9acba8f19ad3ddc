import numpy as np
import pytest

from idmbench.model.drive import WaveSpec, codes_to_volts, da_codes, volts_to_codes, wave_volts


def test_da_maps_0_to_100_volts_in_255_codes():
    assert volts_to_codes(np.array([0.0, 50.0, 100.0, 120.0, -5.0])).tolist() == [0, 128, 255, 255, 0]
    half = 178.5 * 100 / 255  # an exact half-code tie, whichever way float rounding leans
    assert volts_to_codes(np.array([half, np.nextafter(half, 0)]) ).tolist() == [179, 179]
    assert codes_to_volts(np.array([255]))[0] == pytest.approx(100.0)
    assert codes_to_volts(np.array([1]))[0] == pytest.approx(100 / 255)


def test_sawtooth_follows_phase_accumulator_formula():
    spec = WaveSpec("sawtooth", amp_v=100, freq_hz=300, duty=0.95, cycles=3)
    i = np.arange(200)
    phase = (i * 300 % 20000) / 20000
    expect = np.where(phase < 0.95, 100 * phase / 0.95, 100 * (1 - phase) / 0.05)
    assert np.allclose(wave_volts(spec, 0, 200), expect)
    codes = da_codes(spec)
    assert len(codes) == round(3 * 20000 / 300)
    assert np.array_equal(codes[:200], np.clip(np.floor(expect / 100 * 255 + 0.5 + 1e-9), 0, 255))


def test_integer_frequency_drive_is_exactly_periodic():
    """300 Hz = 66.67 ticks: the codes repeat every 3 cycles (200 ticks), half-code ties included."""
    codes = da_codes(WaveSpec("sawtooth", 100, 300, 0.95, 300))
    assert np.array_equal(codes[200:], codes[:-200])


def test_forward_sawtooth_rises_slowly_and_falls_fast():
    codes = da_codes(WaveSpec("sawtooth", 100, 300, 0.95, 1)).astype(int)
    d = np.diff(codes)
    assert d.max() < 10 and d.min() < -40  # slow rise, fast fall
    back = np.diff(da_codes(WaveSpec("sawtooth", 100, 300, 0.05, 1)).astype(int))
    assert back.max() > 40 and back.min() > -10


def test_hold_after_cycles_is_zero_volts_and_chunking_is_consistent():
    spec = WaveSpec("sine", 80, 1000, 0.5, 4, hold_s=0.002)
    whole = da_codes(spec)
    assert len(whole) == 80 + 40
    assert not whole[80:].any()
    parts = np.concatenate([da_codes(spec, 0, 33), da_codes(spec, 33, 50), da_codes(spec, 83, 37)])
    assert np.array_equal(whole, parts)


@pytest.mark.parametrize("wave", ["triangle", "sine", "square", "hold"])
def test_other_waves_stay_within_amplitude(wave):
    v = codes_to_volts(da_codes(WaveSpec(wave, 60, 500, 0.3, 2)))
    assert v.max() == pytest.approx(60, abs=0.4) and v.min() >= 0


def test_table_plays_one_code_per_tick_cycles_times():
    spec = WaveSpec("table", cycles=3, table=bytes([0, 10, 20]))
    assert da_codes(spec).tolist() == [0, 10, 20] * 3


@pytest.mark.parametrize(
    "kw, msg",
    [
        (dict(duty=1.0), "duty"), (dict(duty=0.0), "duty"), (dict(amp_v=101), "amplitude"), (dict(amp_v=-1), "amplitude"),
        (dict(freq_hz=5001), "frequency"), (dict(freq_hz=0), "frequency"), (dict(cycles=0), "cycles"),
        (dict(wave="zigzag"), "unknown wave"), (dict(hold_s=-1), "hold"),
    ],
)
def test_out_of_range_specs_are_refused(kw, msg):
    with pytest.raises(ValueError, match=msg):
        WaveSpec(**kw).validate()
