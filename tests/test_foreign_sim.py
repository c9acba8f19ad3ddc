"""Sanity of the independent "foreign" bench simulator (tests/foreign_sim.py)."""

import math
from fractions import Fraction

import numpy as np
import pytest

from foreign_sim import (COUNT_M, EFFECTS, STANDARD_PLAN, ForeignBench, cycle_steps, drive_codes, plan_codes,
                         record, simulate, standard_set)
from idmbench.recording import read_recording, write_recording


def steps_nm(bench, amp=100, freq=300, duty=0.95, cycles=15, dt=None, skip=3):
    codes = drive_codes("sawtooth", amp, freq, duty, cycles, 0.0)
    return cycle_steps(simulate(bench, "idm", codes, dt=dt)["x"], freq, cycles)[skip:] * 1e9


def rig(bench, wave="triangle", amp=100, freq=20, duty=0.5, cycles=3):
    codes = drive_codes(wave, amp, freq, duty, cycles, 0.0)
    return codes, simulate(bench, "piezo", codes)["x"]


def loop_width(bench):
    """Largest gap between the falling and the rising branch of the last rig triangle, / peak-to-peak."""
    codes, x = rig(bench)
    seg, v = x[2000:], codes[2000:].astype(float) * 100 / 255
    grid = np.linspace(10, 90, 81)
    up = np.interp(grid, v[:500], seg[:500])
    down = np.interp(grid, v[500:][::-1], seg[500:][::-1])
    return np.max(down - up) / np.ptp(seg), np.min(down - up) / np.ptp(seg)


# --- waveforms ------------------------------------------------------------------------------


def test_waveforms_follow_the_stated_formulas():
    c = drive_codes("sawtooth", 100, 300, 0.95, 40, 0.005)
    assert c.dtype == np.uint8 and len(c) == round(40 * 20000 / 300) + 100
    duty = Fraction("0.95")  # the exact formula in rationals, Python's round (half to even)
    ref = []
    for i in range(2667):
        ph = Fraction(i * 300 % 20000, 20000)
        v = 100 * ph / duty if ph < duty else 100 * (1 - ph) / (1 - duty)
        ref.append(round(v * 255 / 100))
    assert np.array_equal(c[:2667], ref) and not c[2667:].any()
    assert c[197] == 230 and c[131] == 178  # 90 V and 70 V are exact ties (229.5, 178.5)
    sq = drive_codes("square", 20, 20, 0.5, 3, 0)
    assert len(sq) == 3000 and set(sq[:500]) == {51} and not sq[500:1000].any()
    tri = drive_codes("triangle", 100, 20, 0.3, 1, 0)  # a triangle is duty 0.5 whatever is passed
    assert tri.max() == 255 and np.argmax(tri) == 500
    assert np.array_equal(drive_codes("hold", 50, 100, 0.5, 1, 0.001), np.r_[np.full(200, 128), np.zeros(20)].astype(np.uint8))
    tab = plan_codes([e for e in STANDARD_PLAN if e[0] == "piezo-minor-loops"][0])[0]
    assert len(tab) == 1840 and tab.max() == 255 and tab[-400:].max() == 0


# --- numerics -------------------------------------------------------------------------------


@pytest.mark.parametrize("effects", [{}, {"stribeck_exp": {}, "cable": {}}])
def test_converged_halving_the_step_moves_no_per_cycle_step(effects):
    b = ForeignBench(effects=effects)
    coarse, fine, finer = (steps_nm(b, cycles=12, dt=dt, skip=0) for dt in (1e-6, 0.5e-6, 0.25e-6))
    mean = np.abs(finer).mean()
    assert np.max(np.abs(fine - finer)) / mean < 1e-3  # the brief asks for < 1 %
    assert np.max(np.abs(coarse - finer)) / mean < 1e-3


def test_nominal_forward_and_backward_step_sizes():
    b = ForeignBench()
    fwd, bwd = steps_nm(b, duty=0.95), steps_nm(b, duty=0.05)
    assert 1000 < fwd.mean() < 1200 and -1200 < bwd.mean() < -1000
    # 300 Hz is 66.67 ticks: the pattern repeats every 3 cycles and is real (not noise)
    assert np.allclose(fwd[:3], fwd[3:6], atol=0.01) and np.ptp(fwd[:3]) > 50


def test_piezo_rig_static_extension_is_d_times_voltage():
    codes, x = rig(ForeignBench(), "hold", 100, 10, 0.5, 1)
    assert x[-1] == pytest.approx(1e-7 * 100, rel=1e-4)
    codes, x = rig(ForeignBench(d=1.03e-7), "hold", 100, 10, 0.5, 1)
    assert x[-1] == pytest.approx(1.03e-5, rel=1e-4)


# --- effects move the output the way their physics says ----------------------------------


def test_bouc_wen_opens_a_loop_on_the_rig_triangle():
    hi_nom, _ = loop_width(ForeignBench())
    hi, lo = loop_width(ForeignBench(effects={"bouc_wen": {}}))
    assert hi_nom < 0.015
    assert 0.08 < hi < 0.13 and lo > -0.01  # the falling branch lies above the rising one


def test_log_creep_drifts_during_a_hold_by_gamma_per_decade():
    codes = drive_codes("square", 100, 3, 0.5, 1, 0)  # 100 V from tick 0 to 3333
    x_nom = simulate(ForeignBench(), "piezo", codes)["x"]
    x = simulate(ForeignBench(effects={"log_creep": {"gamma": 0.02, "t0_s": 1e-3}}), "piezo", codes)["x"]
    t1, t2 = 200, 3000  # 10 ms and 150 ms after the step
    expect = 0.02 * 1e-5 * math.log10((1 + 150) / (1 + 10))
    assert abs(x_nom[t2] - x_nom[t1]) < 1e-11
    assert x[t2] - x[t1] == pytest.approx(expect, rel=0.02)
    assert x[-1] > 1e-8  # and it recovers only slowly after the fall to 0 V


def test_poly_nonlinearity_bends_the_quasi_static_response():
    def chord_dev(b):
        codes, x = rig(b, cycles=1)
        up = x[:501]  # 0 -> 100 V in 25 ms, quasi-static
        return (up[250] - 0.5 * (up[0] + up[500])) / (up[500] - up[0])

    assert abs(chord_dev(ForeignBench())) < 0.005
    dev = chord_dev(ForeignBench(effects={"poly_nonlinearity": {}}))
    assert -0.05 < dev < -0.03  # a2 > 0: stiffening, below the chord by about 4 %


def test_stribeck_static_above_kinetic_matters_at_low_amplitude():
    nominal, strib, stat = (ForeignBench(), ForeignBench(effects={"stribeck_exp": {"mu_s": 0.39, "mu_k": 0.3}}),
                            ForeignBench(mu=0.39))
    low = [steps_nm(b, amp=30, cycles=9).mean() for b in (nominal, strib, stat)]
    high = [steps_nm(b, amp=100, cycles=9).mean() for b in (nominal, strib)]
    assert low[0] > low[1] > low[2]
    assert (low[0] - low[1]) / low[0] > 3 * (high[0] - high[1]) / high[0]


def test_tilt_and_friction_asymmetry_make_forward_and_backward_differ():
    for effects in ({"tilt": {"angle_deg": 0.3}}, {"asym_friction": {"mu_fwd": 0.306, "mu_bwd": 0.294}}):
        b = ForeignBench(effects=effects)
        fwd, bwd = steps_nm(b, duty=0.95, cycles=9).mean(), steps_nm(b, duty=0.05, cycles=9).mean()
        assert fwd < 1090 < -bwd and -bwd - fwd > 50, effects
    b = ForeignBench(effects={"tilt": {"angle_deg": -0.3}})
    assert steps_nm(b, duty=0.95, cycles=9).mean() > -steps_nm(b, duty=0.05, cycles=9).mean()


def test_viscous_friction_shortens_steps_more_at_higher_slip_speed():
    nom, visc = ForeignBench(), ForeignBench(effects={"viscous": {"b": 10.0}})
    r300 = steps_nm(visc, cycles=9).mean() / steps_nm(nom, cycles=9).mean()
    r1k = steps_nm(visc, freq=1000, cycles=30).mean() / steps_nm(nom, freq=1000, cycles=30).mean()
    assert r1k < r300 < 0.99


def test_cable_force_makes_the_step_drift_with_position():
    codes = drive_codes("sawtooth", 100, 600, 0.95, 120, 0.0)
    for b, drifts in ((ForeignBench(), False), (ForeignBench(effects={"cable": {}}), True)):
        s = cycle_steps(simulate(b, "idm", codes)["x"], 600, 120)
        early, late = s[3:30].mean(), s[-30:].mean()
        assert (early - late > 100e-9) if drifts else abs(early - late) < 1e-10
    # the cable pulls back toward x0 from either side
    back = drive_codes("sawtooth", 100, 600, 0.05, 120, 0.0)
    sb = cycle_steps(simulate(ForeignBench(effects={"cable": {}}), "idm", back)["x"], 600, 120)
    assert sb[3:30].mean() - sb[-30:].mean() < -100e-9
    # its own hysteresis (a Dahl element) changes the travel again
    s_h = cycle_steps(simulate(ForeignBench(effects={"cable": {"hyst_N": 0.03}}), "idm", codes)["x"], 600, 120)
    assert abs(s_h[-30:].mean() / s[-30:].mean() - 1) > 0.003


def test_amplifier_slew_and_bandwidth_round_the_edge_and_cut_fast_steps():
    codes = drive_codes("square", 100, 3, 0.5, 1, 0)
    x_nom = simulate(ForeignBench(), "piezo", codes)["x"]
    nom_1k = steps_nm(ForeignBench(), freq=1000, cycles=30).mean()
    for effects in ({"slew": {"rate_v_per_us": 0.5}}, {"amp_2nd_order": {"f_hz": 3000, "zeta": 0.7}}):
        x = simulate(ForeignBench(effects=effects), "piezo", codes)["x"]
        assert x[2] < 0.4 * x_nom[2] and x[200] == pytest.approx(1e-5, rel=1e-3), effects
        assert steps_nm(ForeignBench(effects=effects), freq=1000, cycles=30).mean() < 0.7 * nom_1k, effects


def test_guide_waviness_modulates_the_step_with_position():
    codes = drive_codes("sawtooth", 100, 600, 0.95, 90, 0.0)

    def spread(b):  # step averaged over the 3-cycle pattern, its spread along the travel
        s = cycle_steps(simulate(b, "idm", codes)["x"], 600, 90)[3:87]
        return np.std(s.reshape(-1, 3).mean(axis=1))

    assert spread(ForeignBench()) < 1e-10
    assert spread(ForeignBench(effects={"guide_waviness": {"a": 0.1, "lambda_m": 10e-6}})) > 5e-9


def test_detent_modulates_the_step_alike_both_ways_and_floor_vibration_shakes_the_rest():
    codes = drive_codes("sawtooth", 100, 600, 0.95, 60, 0.0)

    def spread(b, c=codes, duty_cycles=60):
        s = cycle_steps(simulate(b, "idm", c)["x"], 600, duty_cycles)[3:57]
        return np.std(s.reshape(-1, 3).mean(axis=1))

    assert spread(ForeignBench(effects={"detent": {"F_N": 0.05, "lambda_m": 8e-6}})) > 5e-9
    # the floor shakes the counter-mass on the rig too (it is on the same floor); a held piezo
    # at rest stays at rest without it
    hold = np.zeros(2000, np.uint8)
    assert np.all(simulate(ForeignBench(), "piezo", hold)["x"] == 0.0)
    xv = simulate(ForeignBench(effects={"floor_vibration": {"accel_m_s2": 1.0, "freq_hz": 100.0}}), "piezo", hold)["x"]
    assert 4e-10 < np.ptp(xv[400:]) < 2e-8  # m a / k = 5 nN/N... a 0.05 kg mass on a 1e7 N/m spring: ~1e-8 m pp
    # each recording its own phase (random_phase), the same one for the same drive
    fv = {"floor_vibration": {"accel_m_s2": 1.0, "freq_hz": 100.0}}
    a = simulate(ForeignBench(effects=fv), "piezo", hold)["x"]
    b = simulate(ForeignBench(effects=fv), "piezo", np.concatenate([hold, hold[:1]]))["x"][:2000]
    assert np.array_equal(a, xv) and not np.allclose(a, b)


def test_payload_shortens_the_steps():
    assert steps_nm(ForeignBench(effects={"mass_change": {"extra_kg": 0.05}}), cycles=9).mean() < 0.9 * 1090


def test_unknown_effect_or_parameter_is_refused():
    with pytest.raises(ValueError, match="unknown effect"):
        simulate(ForeignBench(effects={"magic": {}}), "idm", np.zeros(10, np.uint8))
    with pytest.raises(ValueError, match="unknown parameter"):
        simulate(ForeignBench(effects={"tilt": {"angle": 1}}), "idm", np.zeros(10, np.uint8))
    assert set(EFFECTS) >= {"bouc_wen", "log_creep", "poly_nonlinearity", "stribeck_exp", "tilt", "asym_friction",
                            "viscous", "cable", "slew", "amp_2nd_order", "guide_waviness", "mass_change",
                            "floor_vibration", "detent"}


# --- recordings -----------------------------------------------------------------------------


def test_record_is_deterministic_for_a_seed_and_quantised_to_counts(tmp_path):
    codes = drive_codes("sawtooth", 100, 300, 0.95, 6, 0.005)
    a = record(ForeignBench(seed=3), "idm", codes, {"wave": "sawtooth"})
    b = record(ForeignBench(seed=3), "idm", codes, {"wave": "sawtooth"})
    c = record(ForeignBench(seed=4), "idm", codes, {"wave": "sawtooth"})
    assert np.array_equal(a.x_m, b.x_m) and not np.array_equal(a.x_m, c.x_m)
    assert np.allclose(a.x_m / COUNT_M, np.rint(a.x_m / COUNT_M), atol=1e-9)
    quiet = record(ForeignBench(noise_m=2e-9), "piezo", np.zeros(4000, np.uint8), {})
    assert 1.5e-9 < np.std(quiet.x_m) < 2.8e-9
    assert np.allclose(a.drive_v, codes.astype(float) * 100 / 255) and a.t_s[1] == pytest.approx(5e-5)
    assert a.meta["setup"] == "idm" and a.meta["fs_hz"] == "20000" and a.meta["optics_n"] == "128"
    back = read_recording(write_recording(tmp_path / "a.csv", a))
    assert not back.extra and np.allclose(back.x_m, a.x_m, rtol=1e-6, atol=1e-15)


def test_standard_set_matches_the_plan_and_hides_the_effects(tmp_path):
    recs = standard_set(ForeignBench(effects={"tilt": {}}))
    assert [r.name for r in recs] == [e[0] for e in STANDARD_PLAN]
    for r, (name, setup, wave, amp, freq, duty, cycles, hold) in zip(recs, STANDARD_PLAN):
        assert r.setup == setup and r.meta["wave"] == wave
        if wave != "table":
            assert len(r) == round(cycles * 20000 / freq) + round(hold * 20000)
            assert float(r.meta["amp_v"]) == amp and float(r.meta["duty"]) == duty
        text = " ".join(f"{k} {v}" for k, v in r.meta.items())
        assert "tilt" not in text and "effect" not in text
    fwd = [r for r in recs if r.name == "idm-fwd-100V-300Hz"][0]
    assert 0.8e-6 * 40 < fwd.x_m[-1] < 1.2e-6 * 40


def test_dahl_presliding_yields_elastically_below_breakaway_and_converges():
    # a 10 V triangle on the IDM: the push on the slider stays below mu N, Coulomb never moves it
    codes = drive_codes("triangle", 10, 100, 0.5, 3, 0.0)
    assert np.all(simulate(ForeignBench(), "idm", codes)["x"] == 0.0)
    ptp = {}
    for s0 in (2e6, 8e6):
        b = ForeignBench(effects={"dahl_presliding": {"sigma0": s0, "n": 2.0}})
        x = simulate(b, "idm", codes)["x"]
        ptp[s0] = np.ptp(x[200:])
        assert np.max(np.abs(simulate(b, "idm", codes, dt=0.25e-6)["x"] - x)) < 1e-3 * ptp[s0]
    assert ptp[2e6] > 1.1 * ptp[8e6] and ptp[8e6] > 5e-9  # softer bristles yield further
    # sliding: the force nears mu N only algebraically for n > 1, so a slip goes further than
    # with n = 1, and stiff bristles approach Coulomb's steps
    steps = {n: steps_nm(ForeignBench(effects={"dahl_presliding": {"sigma0": 2e6, "n": n}}), cycles=9).mean()
             for n in (1.0, 2.0)}
    coulomb = steps_nm(ForeignBench(), cycles=9).mean()
    stiff = steps_nm(ForeignBench(effects={"dahl_presliding": {"sigma0": 1e8, "n": 1.0}}), cycles=9).mean()
    assert steps[2.0] > steps[1.0] > coulomb and abs(stiff - coulomb) < 0.2 * (steps[1.0] - coulomb)
    with pytest.raises(ValueError, match="n >= 1"):
        simulate(ForeignBench(effects={"dahl_presliding": {"n": 0.5}}), "idm", codes)


def test_lugre_steady_sliding_force_is_its_stribeck_curve_and_the_contact_a_spring_at_rest():
    """The LuGre law checked on the simulator's own right-hand side (no piezo force: Va = 0):
    at the steady bristle deflection z = g(v) / sigma0 sgn v nothing changes (z' = 0) and the
    friction is g(v) sgn v + sigma2 v, from Fs at v << v_s to Fc at v >> v_s; at z = 0 the
    bristles deflect at the slider's speed, and at rest the contact is the spring sigma0 z."""
    import foreign_sim as fs

    s0, s1, s2, ratio, vs, mu = 4e6, 250.0, 3.0, 1.3, 1e-3, 0.3
    b = ForeignBench(mu=mu, effects={"lugre_presliding": {"sigma0": s0, "sigma1": s1, "sigma2": s2,
                                                          "fs_ratio": ratio, "v_s": vs}})
    p = fs._param_vector(b, "idm")
    fc = mu * (b.M + b.m) * 9.81

    def friction(v, z):  # from the slider's acceleration: M v' = -c v (the piezo's damper) - F
        y, dy = np.zeros(9), np.zeros(9)
        y[1], y[8] = v, z
        fs._rhs(y, 2, 0.0, 0.0, 0.0, p, dy)
        return -b.c * v - b.M * dy[1], dy[8]

    for v in (1e-5, -3e-4, 1e-3, -2e-2):
        g = fc * (1 + (ratio - 1) * math.exp(-(v / vs) ** 2))
        f, zd = friction(v, math.copysign(g / s0, v))
        assert abs(zd) < 1e-12 * abs(v) and f == pytest.approx(math.copysign(g, v) + s2 * v, rel=1e-9)
    assert friction(1e-5, fc * ratio / s0)[0] == pytest.approx(ratio * fc, rel=1e-3)  # Fs, slow
    assert friction(0.05, fc / s0)[0] == pytest.approx(fc + s2 * 0.05, rel=1e-6)  # Fc, fast
    f, zd = friction(2e-4, 0.0)
    assert zd == 2e-4 and f == pytest.approx((s1 + s2) * 2e-4, rel=1e-12)  # bristles follow the slider
    assert friction(0.0, 1e-8)[0] == pytest.approx(s0 * 1e-8, rel=1e-12)  # a spring at rest


def test_lugre_presliding_yields_below_breakaway_converges_and_is_refused_with_dahl():
    codes = drive_codes("triangle", 10, 100, 0.5, 3, 0.0)  # Coulomb holds the slider (test above)
    ptp = {}
    for s0 in (3e6, 1.2e7):
        b = ForeignBench(effects={"lugre_presliding": {"sigma0": s0}})
        x = simulate(b, "idm", codes)["x"]
        ptp[s0] = np.ptp(x[200:])
        assert np.max(np.abs(simulate(b, "idm", codes, dt=0.25e-6)["x"] - x)) < 1e-3 * ptp[s0]
    assert ptp[3e6] > 1.1 * ptp[1.2e7] and ptp[1.2e7] > 5e-9  # softer bristles yield further
    # sliding: halving the step moves no per-cycle step; stiff bristles with Fs = Fc are Coulomb's
    lug = ForeignBench(effects={"lugre_presliding": {}})
    assert np.max(np.abs(steps_nm(lug, cycles=9) - steps_nm(lug, cycles=9, dt=0.25e-6))) < 1e-3 * steps_nm(lug, cycles=9).mean()
    stiff = ForeignBench(effects={"lugre_presliding": {"sigma0": 1e8, "sigma1": 0.0, "fs_ratio": 1.0}})
    assert steps_nm(stiff, cycles=9).mean() == pytest.approx(steps_nm(ForeignBench(), cycles=9).mean(), rel=0.01)
    with pytest.raises(ValueError, match="choose one"):
        simulate(ForeignBench(effects={"lugre_presliding": {}, "dahl_presliding": {}}), "idm", codes)
    with pytest.raises(ValueError, match="fs_ratio"):
        simulate(ForeignBench(effects={"lugre_presliding": {"fs_ratio": 0.9}}), "idm", codes)
