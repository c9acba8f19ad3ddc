"""Each effect is one physics term: it changes the bench the way its physics says, composes,
round-trips through profiles, and gives the same recording on the emulator and the host model."""

import numpy as np
import pytest

from conftest import run_cli
from idmbench.model.bench import BenchModel
from idmbench.model.drive import WaveSpec, codes_to_volts, da_codes
from idmbench.model.effects import (
    LIBRARY, AmpBandwidth, AmpSlewRate, AsymmetricFriction, CableSpring, Creep, EffectSet, Hysteresis,
    PiezoNonlinearity, Stribeck, Tilt, ViscousFriction, effects_from_dict,
)
from idmbench.model.profile import DeviceProfile, SensorConfig, parse_profile
from idmbench.model.sensor import counts_to_m
from idmbench.recording import read_recording

QUIET = SensorConfig(noise_m=0.0)


def positions(effects, spec, setup="idm"):
    prof = DeviceProfile(sensor=QUIET, effects=EffectSet(tuple(effects)))
    return counts_to_m(BenchModel(prof, setup).step(da_codes(spec)), 128)


def step(effects, duty=0.95, amp=100.0, freq=300.0, cycles=30):
    x = positions(effects, WaveSpec("sawtooth", amp, freq, duty, cycles, hold_s=0.005))
    return x[-1] / cycles


def test_library_names_are_the_documented_ones():
    assert set(LIBRARY) == {"tilt", "asymmetric_friction", "stribeck", "viscous_friction", "cable_spring",
                            "amp_bandwidth", "amp_slew_rate", "hysteresis", "hysteresis_bouc_wen", "creep",
                            "creep_exponential", "creep_asymmetric", "creep_log", "piezo_nonlinearity", "stribeck_exponential",
                            "stribeck_gaussian", "friction_dahl", "friction_lugre", "cable_saturating",
                            "amp_second_order", "amp_slew_continuous", "piezo_polynomial", "hysteresis_bouc_wen_output"}


def test_tilt_and_asymmetric_friction_make_forward_and_backward_differ():
    f0, b0 = step([]), step([], duty=0.05)
    assert f0 == pytest.approx(-b0, rel=0.05)  # the nominal bench is nearly symmetric (~3 % here)
    for eff in (Tilt(angle_deg=0.5), AsymmetricFriction(asymmetry=0.05)):
        f, b = step([eff]), step([eff], duty=0.05)
        assert f < f0 * 0.995 and -b > -b0 * 1.005  # harder forward (uphill / more friction), easier back


def test_stribeck_sets_breakaway_above_kinetic_per_direction():
    params, forces = (AsymmetricFriction(asymmetry=0.1) + Stribeck(static_excess=0.5)).plant(DeviceProfile().plant)
    assert forces["mu_k_pos"] == pytest.approx(0.33) and forces["mu_k_neg"] == pytest.approx(0.27)
    assert forces["mu_s_pos"] == pytest.approx(0.495) and forces["mu_s_neg"] == pytest.approx(0.405)
    # where the slider barely slips (40 V, 100 Hz) the higher breakaway changes the step
    lo = dict(amp=40.0, freq=100.0, cycles=10)
    assert abs(step([Stribeck(static_excess=0.5)], **lo) / step([], **lo) - 1) > 0.05


def test_viscous_friction_costs_more_at_high_slip_speed():
    assert step([ViscousFriction(b_n_s_per_m=100.0)]) < step([])


def test_cable_spring_makes_the_step_drift_with_position():
    spec = WaveSpec("sawtooth", 100, 300, 0.95, 300)
    x = positions([CableSpring(k_n_per_m=5000.0)], spec)
    per = np.rint(np.arange(301) * 20000 / 300).astype(int)[:-1]
    steps = np.diff(x[per])
    assert steps[-30:].mean() < 0.9 * steps[:30].mean()  # pulled back harder the further it went
    x0 = positions([], spec)
    assert np.diff(x0[per])[-30:].mean() == pytest.approx(np.diff(x0[per])[:30].mean(), rel=0.02)


def test_amplifier_effects_round_the_fast_edge():
    assert step([AmpBandwidth(cutoff_hz=1000.0)]) < 0.95 * step([])
    assert step([AmpSlewRate(slew_v_per_s=2e5)]) < 0.9 * step([])
    assert step([AmpSlewRate(slew_v_per_s=1e9)]) == pytest.approx(step([]), rel=1e-12)


def test_piezo_effects_on_the_rig():
    tri = WaveSpec("triangle", 100, 50, 0.5, 1)
    v = codes_to_volts(da_codes(tri))
    x = positions([Hysteresis(width=0.1)], tri, "piezo")
    up, down = x[100], x[300]  # 50 V on the rising and on the falling branch
    assert v[100] == pytest.approx(v[300], abs=0.5)
    assert (down - up) == pytest.approx(0.1 * 10e-6, rel=0.35)  # ~10 % of the 10 um stroke
    bow = positions([PiezoNonlinearity(bow=0.04)], tri, "piezo")
    lin = positions([], tri, "piezo")
    assert bow[100] - lin[100] == pytest.approx(0.04 * 10e-6, rel=0.1) and abs(bow[200] - lin[200]) < 20e-9
    hold = WaveSpec("hold", 80, 1, 0.5, 1)  # 1 s at 80 V
    c = positions([Creep(rate=0.02)], hold, "piezo")
    assert c[-1] - c[200] > 0.01 * 8e-6  # still drifting long after the step


def test_drive_operators_are_chunk_invariant():
    s = Hysteresis(width=0.1) + Creep(rate=0.02) + AmpSlewRate(slew_v_per_s=3e5) + PiezoNonlinearity(bow=0.04)
    v = codes_to_volts(da_codes(WaveSpec("sawtooth", 90, 700, 0.9, 20)))
    whole = s.drive_operator()(v)
    op = s.drive_operator()
    parts = np.concatenate([op(v[:7]), op(v[7:300]), op(v[300:])])
    assert np.array_equal(whole, parts)


def test_profile_effects_parse_and_refuse_bad_keys():
    p = parse_profile("[effects.tilt]\nangle_deg = 0.3\n[effects.hysteresis]\nwidth = 0.1\n")
    assert p.effects.as_dict() == {"tilt": {"angle_deg": 0.3}, "hysteresis": {"width": 0.1}}
    with pytest.raises(ValueError, match=r"\[effects\] wobble"):
        effects_from_dict({"wobble": {}})
    with pytest.raises(ValueError, match=r"\[effects.tilt\] angle_deg: 45 outside"):
        effects_from_dict({"tilt": {"angle_deg": 45}})


def test_emulator_and_host_model_agree_with_effects(tmp_path):
    dev = tmp_path / "fx.toml"
    dev.write_text("[effects.tilt]\nangle_deg = -0.4\n[effects.hysteresis]\nwidth = 0.12\n[effects.amp_slew_rate]\nslew_v_per_s = 4e5\n")
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert run_cli("run", "--device", dev, "--cycles", 20, "--out", a).returncode == 0
    assert run_cli("sim", "--device", dev, "--cycles", 20, "--out", b).returncode == 0
    ra, rb = read_recording(a), read_recording(b)
    assert np.array_equal(ra.extra["word"], rb.extra["word"])
    nominal = tmp_path / "n.csv"
    assert run_cli("sim", "--cycles", 20, "--out", nominal).returncode == 0
    assert not np.array_equal(read_recording(nominal).x_m, ra.x_m)
