"""Other forms of the library's drive effects: Bouc-Wen hysteresis, exponential and
direction-dependent creep. Each operator against an independent integration of its equation."""

import math

import numpy as np
import pytest

from idmbench.model.constants import DT_S
from idmbench.model.effects import (LIBRARY, BoucWenHysteresis, Creep, CreepAsymmetric, CreepExponential, CreepLog,
                                    EffectSet, effects_from_dict, physics_of)
from idmbench.model.params import PlantParams

V = np.concatenate([np.linspace(0, 100, 500), np.linspace(100, 20, 400), np.linspace(20, 80, 300),
                    np.zeros(10), np.full(10, 100.0), np.linspace(100, 0, 77)])


def _bouc_wen_euler(v, a, b, g, dv_max=1e-3):
    h, prev, out = 0.0, 0.0, []
    for x in v:
        n = max(1, int(abs(x - prev) / dv_max))
        dv = (x - prev) / n
        for _ in range(n):
            h += a * dv - b * abs(dv) * h - g * dv * abs(h)
        prev = x
        out.append(x - h)
    return np.array(out)


@pytest.mark.parametrize("a, b, g", [(0.35, 0.0075, 0.0025), (0.2, 0.002, -0.0015), (0.5, 0.03, 0.02)])
def test_bouc_wen_operator_is_the_exact_solution_of_its_equation(a, b, g):
    out = BoucWenHysteresis(alpha=a, beta=b, gamma=g).operator()(V)
    assert np.max(np.abs(out - _bouc_wen_euler(V, a, b, g))) < 2e-3 * a * 100 / 35  # Euler's own error


def test_bouc_wen_is_chunking_invariant_and_a_loop():
    op = BoucWenHysteresis(alpha=0.35, beta=0.0075, gamma=0.0025).operator()
    whole = op(V)
    op.reset()
    assert np.array_equal(np.concatenate([op(V[:333]), op(V[333:])]), whole)
    up, down = whole[250], whole[500 + 150 + 1]  # 50 V rising, ~60 V falling: branches differ
    assert down - up > 5.0


def test_exponential_creep_step_response():
    e = CreepExponential(a1=0.01, tau1_s=0.005, a2=0.02, tau2_s=0.1).operator()(np.full(4001, 100.0))
    t = np.arange(4001) * DT_S
    want = 100 * (1 + 0.01 * -np.expm1(-t / 0.005) + 0.02 * -np.expm1(-t / 0.1))
    assert np.max(np.abs(e - want)) < 100 * 0.03 * DT_S / 0.005  # one tick of lag at most


def test_asymmetric_creep_differs_after_rising_and_falling_voltage():
    op = CreepAsymmetric(a_rise=0.02, tau_rise_s=0.01, a_fall=0.08, tau_fall_s=0.05).operator()
    out = op(np.r_[np.full(4000, 100.0), np.zeros(8000)])
    assert out[3999] == pytest.approx(102.0, abs=1e-3)  # 2 % after the rise
    assert out[-1] == pytest.approx(2.0 - 8.0, abs=0.01)  # the fall's 8 % on top of the rise's 2 %
    assert out[4000 + int(0.05 / DT_S)] == pytest.approx(2.0 - 8.0 * (1 - math.exp(-1)), abs=0.02)


@pytest.mark.parametrize("t0", [1e-4, 1e-3, 0.1])
def test_log_creep_step_response_follows_the_log_with_its_cut_off(t0):
    rate, dv = 0.043, 10.0
    n = int(100.0 / DT_S)  # 100 s of ticks after a step at tick 0
    op = CreepLog(rate=rate, t0_s=t0).operator()
    out = np.concatenate([op(np.full(n // 2, dv)), op(np.full(n - n // 2, dv))]) - dv  # chunked: the same
    t = np.arange(n) * DT_S  # out[i]: the creep i ticks after the step
    want = rate * dv * np.log10(1.0 + t / t0)
    keep = t >= 1e-4
    assert np.max(np.abs(out[keep] - want[keep]) / want[keep]) < 0.002  # the quadrature: < 0.2 % of the creep
    assert out[0] == 0.0
    # the fixed-tau creep has no cut-off: after t0 it lags the log by a large part of a decade's rate
    fixed = Creep(rate=rate).operator()(np.full(int(1.0 / DT_S), dv)) - dv
    i = int(10 * t0 / DT_S)
    if t0 < 0.1:
        assert abs(fixed[i] - want[i]) > 0.2 * rate * dv


def test_log_creep_is_seeded_by_creep_over_a_grid_of_cut_offs():
    assert CreepLog.SEEDED_BY == "creep" and not CreepLog.GENERAL and CreepLog.SMOOTH_DRIVE
    starts = CreepLog.seeded_starts(Creep(rate=0.031))
    assert [s.rate for s in starts] == [0.031] * len(CreepLog.SEED_T0_S)
    assert [s.t0_s for s in starts] == list(CreepLog.SEED_T0_S)
    assert min(CreepLog.SEED_T0_S) >= CreepLog.BOUNDS["t0_s"][0] and max(CreepLog.SEED_T0_S) <= CreepLog.BOUNDS["t0_s"][1]
    with pytest.raises(ValueError, match="t0_s"):
        CreepLog(rate=0.01, t0_s=1.0).validate()


def test_creep_is_still_one_relaxation_per_decade_at_its_fixed_taus():
    rate, n = 0.02, 30000
    out = Creep(rate=rate).operator()(np.ones(n)) - 1.0
    t = np.arange(n) * DT_S
    assert np.allclose(out, rate * sum(-np.expm1(-t / tau) for tau in Creep.TAUS_S), rtol=1e-12, atol=1e-15)


def test_forms_are_library_members_of_one_physics_and_profiles_take_them():
    for name, family in (("hysteresis_bouc_wen", "hysteresis"), ("creep_exponential", "creep"),
                         ("creep_asymmetric", "creep"), ("creep_log", "creep"), ("tilt", "tilt")):
        assert name in LIBRARY and physics_of(name) == family
    es = effects_from_dict({"hysteresis_bouc_wen": {"alpha": 0.3, "beta": 0.01}, "creep_asymmetric": {"a_fall": 0.07}})
    assert [e.name for e in es] == ["hysteresis_bouc_wen", "creep_asymmetric"]


def test_piezo_polynomial_is_anchored_and_holds_every_cubic_through_zero():
    from idmbench.model import _general_kernel as g
    from idmbench.model.effects import PiezoPolynomial
    from idmbench.model.general_plant import PiezoLaw

    def ext(bow, skew, va, dva=1.0):
        f = np.zeros(g.N_FPAR)
        f[g.P_BOW], f[g.P_SKEW], f[g.P_VREF] = bow, skew, 100.0
        return g._piezo(va, dva, f)

    for va in (0.0, 100.0):  # the chord's ends: d keeps its meaning
        assert ext(0.05, -0.03, va)[0] == pytest.approx(va, abs=1e-12)
    assert ext(0.05, 0.0, 50.0)[0] == pytest.approx(50.0 + 0.05 * 100.0)  # bow: of the stroke at 50 V
    # the rate is the slope of the extension (the piezo damper sees it)
    for va in (3.0, 37.0, 81.0):
        num = (ext(0.04, 0.02, va + 1e-5)[0] - ext(0.04, 0.02, va - 1e-5)[0]) / 2e-5
        assert ext(0.04, 0.02, va, 7.0)[1] == pytest.approx(7.0 * num, rel=1e-7)
    # a quadratic defined over another range (Va + a2 Va^2 / 60 V), any gain: the same curve up to d
    a2, vref = 0.12, 60.0
    e = PiezoPolynomial.from_quadratic(a2, vref)
    va = np.linspace(0.0, 100.0, 11)
    want = (va + a2 * va ** 2 / vref) / (1 + a2 * 100.0 / vref)
    assert np.allclose([ext(e.bow, e.skew, x)[0] for x in va], want, atol=1e-12)
    assert "a2 = 0.2, a3 = 0," in e.other_forms()  # reported back over 100 V: 0.12 x 100 / 60
    # any cubic through 0 V: c1 Va + c2 Va^2 + c3 Va^3, normalised by its 100 V value, has one bow and skew
    c = (1.0, -2e-3, 1.5e-5)
    poly = c[0] * va + c[1] * va ** 2 + c[2] * va ** 3
    poly = poly / poly[-1] * 100.0
    s = va / 100.0
    dev = (poly[1:-1] - va[1:-1]) / 100.0 / (4 * s[1:-1] * (1 - s[1:-1]))  # = bow + skew (2 s - 1) exactly
    skew, bow = np.polyfit(2 * s[1:-1] - 1, dev, 1)
    assert np.allclose(dev, bow + skew * (2 * s[1:-1] - 1), atol=1e-12)
    assert np.allclose([ext(bow, skew, x)[0] for x in va], poly, atol=1e-9)
    assert "a2 = -0.2, a3 = 0.15," in PiezoPolynomial(bow=bow, skew=skew).other_forms()  # c2 100 V, c3 (100 V)^2
    with pytest.raises(ValueError, match="monotonic"):
        PiezoLaw(bow=0.2, skew=0.06)
    assert physics_of("piezo_polynomial") == "piezo_nonlinearity" and LIBRARY["piezo_polynomial"].GENERAL
    # a diagnosis starts it from the exact member's fit: the same bow (within its bounds), no skew
    assert PiezoPolynomial.seeded(LIBRARY["piezo_nonlinearity"](bow=-0.034)) == PiezoPolynomial(bow=-0.034)
    assert PiezoPolynomial.seeded(LIBRARY["piezo_nonlinearity"](bow=0.19)).bow == PiezoPolynomial.BOUNDS["bow"][1]


def test_the_bow_on_the_command_misses_the_amplifier_transient_of_a_one_tick_step():
    """Why ``piezo_nonlinearity`` (the bow on the commanded voltage, held per tick) left 28-55
    noise floors on the foreign quadratic piezo: where the command steps by tens of volts in a
    tick (a rig step, the fall of a 1 kHz sawtooth), the bow of the amplifier output's transient
    is not the transient of the bowed command. On slow drives the two agree."""
    import foreign_sim as fs
    from idmbench.model.effects import PiezoNonlinearity, PiezoPolynomial

    a2 = 0.16
    bench = fs.ForeignBench(effects={"poly_nonlinearity": {"a2": a2}})
    out, cmd = PiezoPolynomial.from_quadratic(a2), PiezoNonlinearity(bow=PiezoPolynomial.from_quadratic(a2).bow)
    gaps = _gaps_to_foreign(bench, PlantParams(), (out, cmd))
    assert gaps["1kHz", "piezo_polynomial"] < 0.05e-9 and gaps["slow", "piezo_polynomial"] < 0.05e-9
    assert gaps["slow", "piezo_nonlinearity"] < 0.05e-9  # slow: the same static bow
    assert gaps["1kHz", "piezo_nonlinearity"] > 50e-9  # a one-tick 100 V fall: tens of nm per step


def _gaps_to_foreign(bench, params: PlantParams, effects, **plant_kw) -> dict[tuple[str, str], float]:
    """Largest |x - foreign x| (m) of each effect, alone, at ``params``, on a slow rig triangle
    ("slow") and a 1 kHz sawtooth whose falls are one-tick 100 V steps ("1kHz"); no fit."""
    import foreign_sim as fs

    gaps = {}
    for run, (setup, wave, f, duty, cycles) in {"slow": ("piezo", "triangle", 20, 0.5, 1),
                                                "1kHz": ("idm", "sawtooth", 1000, 0.95, 12)}.items():
        codes = fs.drive_codes(wave, 100, f, duty, cycles)
        xf = fs.simulate(bench, setup, codes)["x"]
        v = codes * 100.0 / 255.0
        for e in effects:
            es = EffectSet((e,))
            x = EffectSet.drive_and_run(es.make_plant(params, setup, fs_hz=20000, **plant_kw), es.drive_operator(), v)
            gaps[run, e.name] = float(np.max(np.abs(x - xf)))
    return gaps


def test_bouc_wen_on_the_command_misses_the_amplifier_transient_the_output_form_holds_it():
    """The foreign Bouc-Wen bends the amplifier output (l = gain d (Va - h), h driven by Va);
    ``hysteresis_bouc_wen`` loops the commanded voltage before the amplifier. Run at the foreign
    bench's own parameters and the same loop (no fit), the two agree on a slow rig triangle, but
    a one-tick 100 V fall (1 kHz sawtooth) leaves tens of nm per step on the command form;
    ``hysteresis_bouc_wen_output`` (the loop on Va, general plant) holds it."""
    import foreign_sim as fs
    from idmbench.model.effects import BoucWenHysteresis, BoucWenOutput

    bw = {"alpha": 0.35, "beta": 0.0075, "gamma": 0.0025}
    bench = fs.ForeignBench(effects={"bouc_wen": bw})
    params = PlantParams(d=float(fs._param_vector(bench, "idm")[fs.P_D]))
    gaps = _gaps_to_foreign(bench, params, (BoucWenOutput(**bw), BoucWenHysteresis(**bw)), general_substeps=16)
    assert gaps["slow", "hysteresis_bouc_wen_output"] < 0.05e-9 and gaps["1kHz", "hysteresis_bouc_wen_output"] < 0.1e-9
    assert gaps["slow", "hysteresis_bouc_wen"] < 2e-9  # slow: the same loop (16 us late)
    assert gaps["1kHz", "hysteresis_bouc_wen"] > 50e-9
    # a diagnosis starts the output form from the command form's fit (the same loop)
    assert BoucWenOutput.seeded(BoucWenHysteresis(**bw)) == BoucWenOutput(**bw)
    assert physics_of("hysteresis_bouc_wen_output") == "hysteresis" and LIBRARY["hysteresis_bouc_wen_output"].GENERAL
    with pytest.raises(ValueError, match="cannot act together"):
        EffectSet((BoucWenOutput(**bw), BoucWenHysteresis(**bw)))


def test_bouc_wen_on_the_output_locates_the_kink_where_h_crosses_zero():
    """The gamma |h| term has a kink where h crosses 0, inside the tick of a large step; located
    as a step boundary, 16 RK4 steps per tick are within 0.006 nm of 64 on a 1 kHz sawtooth
    (unlocated: 0.16 nm, 1.5 nm over 80 cycles)."""
    import foreign_sim as fs
    from idmbench.model.general_plant import PiezoLaw, simulate_general

    piezo = PiezoLaw(bw_alpha=0.35, bw_beta=0.0075, bw_gamma=0.0025)
    v = fs.drive_codes("sawtooth", 100, 1000, 0.95, 12, 0.005) * 100.0 / 255.0
    p = PlantParams(k=1.04e7, c=195.0, mu=0.31, d=1.1e-7)
    x16, x64 = (simulate_general(p, v, piezo=piezo, substeps=n) for n in (16, 64))
    assert np.max(np.abs(x16 - x64)) < 0.03e-9 and np.ptp(x64) > 5e-6
