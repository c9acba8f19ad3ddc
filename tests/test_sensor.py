import numpy as np
import pytest

from idmbench.model.constants import count_m
from idmbench.model.sensor import LaserSensor, counts_to_m, decode_words, encode_words


def test_word_layout_positive_negative_and_valid_bit():
    words = encode_words(np.array([0, 1, -1, 5, -(1 << 30), (1 << 30) - 1]))
    assert words[0] == 0x8000_0000  # valid, position 0
    assert words[1] == 0x8000_0001
    assert words[2] == 0xFFFF_FFFF  # valid + sign + all ones = -1 in two's complement
    assert (int(words[4]) >> 30) & 1 == 1  # sign bit set for negative
    assert (int(words[5]) >> 30) & 1 == 0
    counts, valid = decode_words(words)
    assert counts.tolist() == [0, 1, -1, 5, -(1 << 30), (1 << 30) - 1]
    assert valid.all()


def test_invalid_word_decodes_as_invalid():
    words = encode_words(np.array([3, -3]), valid=np.array([False, True]))
    assert words[0] == 3 and words[0] >> 31 == 0
    counts, valid = decode_words(words)
    assert counts.tolist() == [3, -3]
    assert valid.tolist() == [False, True]


def test_register_overflow_is_refused():
    with pytest.raises(ValueError):
        encode_words(np.array([1 << 30]))


def test_counts_to_metres_uses_lambda_over_n_and_compensation():
    assert counts_to_m(np.array([128]), 128)[0] == pytest.approx(632.99135e-9 * 0.9997288)
    assert count_m(64) == pytest.approx(2 * count_m(128))


def test_sensor_rounds_to_counts_and_is_seeded_and_chunk_invariant():
    x = np.linspace(-2e-6, 3e-6, 1000)
    s = LaserSensor(128, 2e-9, seed=7)
    whole = s.counts(x)
    s.reset()
    parts = np.concatenate([s.counts(x[:13]), s.counts(x[13:500]), s.counts(x[500:])])
    assert np.array_equal(whole, parts)
    noiseless = LaserSensor(128, 0.0).counts(x)
    assert np.array_equal(noiseless, np.rint(x / count_m(128)).astype(np.int64))
    assert 0 < np.std(whole - noiseless) < 2  # 2 nm rms is under half a 4.94 nm count
