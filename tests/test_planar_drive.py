"""Planar drive (idmbench.model.planar_drive) and planar parameters (planar_params)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from idmbench.model.drive import WaveSpec, da_codes, volts_to_codes
from idmbench.model.planar_drive import (PAIR_DIRECTIONS, ChannelSpec, PlanarDriveSpec,
                                         pair_direction_deg, pair_move, planar_da_codes, rotation)
from idmbench.model.planar_params import PlanarParams

OFF = ChannelSpec("off")


# ------------------------------------------------------------------------------ parameters
def test_defaults_are_table_3_1():
    p = PlanarParams()
    assert (p.M, p.I, p.R, p.mu, p.amp_cutoff_hz) == (0.25, 0.0008, 0.062, 0.3, 10_000.0)
    assert p.m == (0.05,) * 3 and p.k == (1e7,) * 3 and p.c == (200.0,) * 3
    assert p.r == (0.05,) * 3 and p.phi_deg == (90.0, 210.0, 330.0) and p.d == (1e-7,) * 3
    assert p.friction == "decoupled" and p.moment_factor == pytest.approx(2 / 3)
    assert p.normal_force_n == pytest.approx(0.4 * 9.81)


def test_tangents_sum_to_zero_at_any_angle():
    for th in (0.0, 0.3, -2.0):
        t = np.array(PlanarParams().tangents(th))
        assert np.abs(t.sum(axis=0)).max() < 1e-15
    t = np.array(PlanarParams().tangents())
    np.testing.assert_allclose(t[1] - t[2], [0.0, math.sqrt(3)], atol=1e-15)


def test_from_dict_scalar_or_three_values():
    p = PlanarParams.from_dict({"k": 2e7, "c": [100, 200, 300], "friction": "limit_surface",
                                "moment_factor": 0.9, "M": 0.3})
    assert p.k == (2e7,) * 3 and p.c == (100.0, 200.0, 300.0) and p.M == 0.3
    assert p.friction == "limit_surface" and p.moment_factor == 0.9


@pytest.mark.parametrize("raw, words", [
    ({"kk": 1}, "kk: unknown parameter"),
    ({"k": [1, 2]}, "k: must be a number or a list of 3"),
    ({"k": -1}, "planar.k must be > 0"),
    ({"M": "heavy"}, "M: must be a number"),
    ({"friction": "sticky"}, "friction must be one of"),
    ({"moment_factor": 1.5}, "moment_factor must be in (0, 1]"),
    ({"c": [1, -1, 1]}, "planar.c must be >= 0"),
])
def test_from_dict_refuses_bad_input_naming_the_key(raw, words):
    with pytest.raises(ValueError) as e:
        PlanarParams.from_dict(raw)
    assert words in str(e.value) and "\n" not in str(e.value)


# ------------------------------------------------------------------------------ waveforms
def test_channel_with_phase_zero_is_the_1d_waveform_tick_exact():
    for wave, duty in (("sawtooth", 0.95), ("sawtooth", 0.05), ("triangle", 0.5), ("sine", 0.5),
                       ("square", 0.3)):
        ch = ChannelSpec(wave, 80.0, 300.0, duty)
        spec = PlanarDriveSpec((ch, OFF, OFF), cycles=6, align_edges=False)
        codes = planar_da_codes(spec)
        one_d = da_codes(WaveSpec(wave, 80.0, 300.0, duty, cycles=6))
        np.testing.assert_array_equal(codes[:, 0], one_d)
        assert not codes[:, 1:].any()


def test_phase_offset_shifts_the_wave_by_whole_ticks():
    # 200 Hz: 100 ticks per period, so a phase of 0.25 cycle is 25 ticks exactly
    base = ChannelSpec("sawtooth", 100.0, 200.0, 0.95)
    spec = PlanarDriveSpec((base, ChannelSpec("sawtooth", 100.0, 200.0, 0.95, 0.25),
                            ChannelSpec("triangle", 50.0, 200.0, 0.5, 0.5)), cycles=5)
    c = planar_da_codes(spec)
    assert len(c) == 500
    np.testing.assert_array_equal(c[:-25, 1], c[25:, 0])
    tri = da_codes(WaveSpec("triangle", 50.0, 200.0, 0.5, cycles=6))
    np.testing.assert_array_equal(c[:, 2], tri[50:550])


def test_aligned_backward_is_the_exact_mirror_and_unaligned_is_not():
    fwd, bwd = ChannelSpec("sawtooth", 100.0, 300.0, 0.95), ChannelSpec("sawtooth", 100.0, 300.0, 0.05)
    top = int(volts_to_codes(np.array([100.0]))[0])
    al = planar_da_codes(PlanarDriveSpec((fwd, bwd, OFF), cycles=9)).astype(int)
    np.testing.assert_array_equal(al[:, 0] + al[:, 1], top)
    raw = planar_da_codes(PlanarDriveSpec((fwd, bwd, OFF), cycles=9, align_edges=False)).astype(int)
    np.testing.assert_array_equal(raw[:, 1], da_codes(WaveSpec("sawtooth", 100.0, 300.0, 0.05, cycles=9)))
    assert (raw[:, 0] + raw[:, 1] != top).sum() > 100
    # the fast edges coincide when aligned: the backward channel rises where the forward falls
    fall = np.flatnonzero(np.diff(al[:, 0]) < -20)
    rise = np.flatnonzero(np.diff(al[:, 1]) > 20)
    np.testing.assert_array_equal(fall, rise)


def test_codes_are_chunk_invariant_and_hold_is_zero():
    spec = PlanarDriveSpec((ChannelSpec("sawtooth", 90.0, 300.0, 0.95, 0.3),
                            ChannelSpec("sawtooth", 70.0, 600.0, 0.05, 0.1),
                            ChannelSpec("table", table=bytes([0, 50, 100, 150]), phase=0.5)),
                           cycles=4, hold_s=0.002)
    whole = planar_da_codes(spec)
    assert len(whole) == spec.total_ticks() == round(4 * 20000 / 300) + 40
    parts = np.concatenate([planar_da_codes(spec, a, b - a)
                            for a, b in zip([0, 7, 100, 101, 250], [7, 100, 101, 250, len(whole)])])
    np.testing.assert_array_equal(parts, whole)
    assert not whole[-40:].any()
    np.testing.assert_array_equal(whole[:8, 2], [100, 150, 0, 50, 100, 150, 0, 50])


@pytest.mark.parametrize("spec, words", [
    (PlanarDriveSpec((ChannelSpec("saw"), OFF, OFF)), "channel 1: unknown wave 'saw'"),
    (PlanarDriveSpec((OFF, ChannelSpec(phase=1.0), OFF)), "channel 2: phase 1.0 outside [0, 1)"),
    (PlanarDriveSpec((OFF, OFF, ChannelSpec(phase=-0.1))), "channel 3: phase -0.1 outside"),
    (PlanarDriveSpec((OFF, OFF, ChannelSpec(amp_v=120))), "channel 3: amplitude 120 V outside"),
    (PlanarDriveSpec((OFF, OFF, OFF)), "all three channels are off"),
    (PlanarDriveSpec((ChannelSpec(), OFF)), "exactly 3 channels"),  # type: ignore[arg-type]
    (PlanarDriveSpec((ChannelSpec(), OFF, OFF), cycles=0), "cycles must be an integer >= 1"),
])
def test_validation_one_sentence(spec, words):
    with pytest.raises(ValueError) as e:
        spec.validate()
    assert words in str(e.value) and "\n" not in str(e.value)


def test_validation_limits_and_good_specs_pass():
    with pytest.raises(ValueError, match="channel 1: frequency 600"):
        PlanarDriveSpec((ChannelSpec(freq_hz=600), OFF, OFF)).validate(max_freq_hz=500)
    assert pair_move("+y").validate() and rotation("ccw", 0.2).validate()


def test_direction_shortcuts():
    assert pair_direction_deg("+y") == 90 and pair_direction_deg("-y") == 270
    assert pair_direction_deg("30deg") == 30 and pair_direction_deg(-30) == 330
    with pytest.raises(ValueError, match="pure x needs all three"):
        pair_direction_deg("+x")
    with pytest.raises(ValueError, match="not one of the six"):
        pair_direction_deg(45)
    s = pair_move("+y", amp_v=80.0, cycles=3)
    assert [c.wave for c in s.channels] == ["off", "sawtooth", "sawtooth"]
    assert s.channels[1].duty == 0.95 and s.channels[2].duty == pytest.approx(0.05)
    t = np.array(PlanarParams().tangents())
    for ang, (f, b) in PAIR_DIRECTIONS.items():
        d = t[f - 1] - t[b - 1]
        assert math.degrees(math.atan2(d[1], d[0])) % 360 == pytest.approx(ang)
    r = rotation("cw", 0.1)
    assert [c.duty for c in r.channels] == [0.95] * 3
    assert [c.phase for c in r.channels] == pytest.approx([0.0, 0.9, 0.8])
    assert all(c.duty == pytest.approx(0.05) for c in rotation("ccw").channels)
    with pytest.raises(ValueError, match="'cw' or 'ccw'"):
        rotation("left")
