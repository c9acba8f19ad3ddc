"""The forms an expert expects, on short recordings of the foreign simulator (tests/foreign_sim.py):
each hidden form is named (or its family with it as an equivalent), sized, and explained down
to the noise floor (rms final <= 3 floors). The library is narrowed to the family of each case
to keep the tests short; benchmarks/diagnose_forms.py runs the whole library on the user's plan."""

import math

import numpy as np
import pytest

from foreign_sim import ForeignBench, drive_codes, record
from idmbench.diagnose.engine import Candidate, diagnose, settle_named
from idmbench.diagnose.fitting import Fit
from idmbench.model.effects import EffectSet
from idmbench.model.params import PlantParams

NUISANCE = dict(k=1.04e7, c=195.0, mu=0.31)


def recordings(effects, runs):
    bench = ForeignBench(**NUISANCE, effects=effects)
    out = []
    for name, setup, wave, amp, freq, duty, cycles in runs:
        codes = drive_codes(wave, amp, freq, duty, cycles, hold_s=0.012)
        out.append(record(bench, setup, codes, {"name": name, "wave": wave, "amp_v": amp, "freq_hz": freq,
                                                "duty": duty, "cycles": cycles, "hold_s": 0.012}))
    return out


RIG = [("rig-triangle", "piezo", "triangle", 100, 40, 0.5, 2), ("rig-step", "piezo", "square", 100, 25, 0.5, 1)]
SLIP = [("fwd-100V", "idm", "sawtooth", 100, 300, 0.95, 12), ("bwd-60V", "idm", "sawtooth", 60, 300, 0.05, 12),
        ("fwd-60V", "idm", "sawtooth", 60, 300, 0.95, 12), ("fwd-100V-1k", "idm", "sawtooth", 100, 1000, 0.95, 20)]
TRAVEL = [("fwd-100V-600", "idm", "sawtooth", 100, 600, 0.95, 60), ("bwd-100V-600", "idm", "sawtooth", 100, 600, 0.05, 60)]


def check(j, name, params):
    assert j["verdict"] == "explained", (j["candidates"][:3], j["warnings"])
    top = j["effects"][0]
    assert name in (top["name"], *top["equivalent_to"]), j["candidates"][:3]
    assert j["rms_final_m"] <= 3 * j["noise_floor_m"], (j["rms_final_m"], j["noise_floor_m"])
    for k, (value, rel) in params.items():
        assert top["params"][k] == pytest.approx(value, rel=rel), (k, top["params"])
    return top


def test_stribeck_curve_gaussian_is_chosen_and_sized():
    j = diagnose(recordings({"stribeck_exp": {}}, RIG[:1] + SLIP[:3]),
                 library=("stribeck", "stribeck_exponential", "stribeck_gaussian", "friction_dahl")).as_json()
    top = check(j, "stribeck_gaussian", {"static_excess": (0.39 / 0.31 - 1, 0.1), "v_s_m_s": (1e-3, 0.2)})
    assert top["physics"] == "stribeck" and top["name"] == "stribeck_gaussian"
    # the slider sticks between slips and the Stribeck curve explains: pre-sliding is never fitted
    assert "friction_dahl" not in {c["name"] for c in j["candidates"]}
    assert not any("pre-sliding" in p for p in j["patterns"])


@pytest.mark.parametrize("effects, moves", [({"dahl_presliding": {"sigma0": 2e6, "n": 2.0}}, True), ({}, False),
                                             ({"stribeck_exp": {}}, False), ({"slew": {"rate_v_per_us": 0.5}}, False),
                                             ({"exp_creep": {}}, False), ({"lugre_presliding": {}}, True)],
                         ids=["dahl", "clean", "stribeck", "slew", "creep", "lugre"])
def test_only_a_contact_that_yields_moves_where_coulomb_holds_the_slider(effects, moves):
    """The evidence that lets the pre-sliding forms in (locate.held_motion): against the
    nominal Coulomb model (the bench's own k, c, d, mu; the diagnosis uses its refit), the
    recorded slider moves where the model holds it only with a pre-sliding contact."""
    from idmbench.diagnose.locate import held_motion
    from idmbench.model.params import PlantParams
    from idmbench.model.plant import simulate

    model = PlantParams(k=1.04e7, c=195.0, mu=0.31)
    sse, n = 0.0, 0
    for rec in recordings(effects, SLIP[1:3]):
        s, k = held_motion(rec.x_m, simulate(model, rec.drive_v))
        sse, n = sse + s, n + k
    rms = math.sqrt(sse / n)
    assert n > 100 and (rms > 5 * 2e-9 if moves else rms < 1.3 * 2e-9), rms


@pytest.mark.long  # the Dahl fits run at 44+ RK4 steps per tick (minutes): benchmarks/diagnose_forms.py
@pytest.mark.timeout(1800)
def test_presliding_dahl_with_its_exponent_is_chosen_by_the_data():
    # the foreign Dahl contact yields ~0.45 um before it slips; no exact member explains it. On
    # the user's 10 recordings (on the short ones above the refit's mu, 0.18 of 0.31, traps it)
    from foreign_sim import user_set

    recs = user_set(ForeignBench(**NUISANCE, effects={"dahl_presliding": {"sigma0": 2e6, "n": 2.0}}))
    j = diagnose(recs, library=("stribeck", "viscous_friction", "friction_dahl"), discover_terms=False).as_json()
    top = check(j, "friction_dahl", {"sigma0_n_per_m": (2e6, 0.1), "exponent": (2.0, 0.1)})
    assert top["physics"] == "pre_sliding_friction"
    assert any("pre-sliding" in p for p in j["patterns"])  # the slider moves where Coulomb holds it


def test_bouc_wen_on_the_amplifier_output_is_chosen_and_sized():
    # the loop on the commanded voltage (hysteresis_bouc_wen) misses the one-tick edges by tens
    # of nm (tests/test_effect_forms.py); the form on the amplifier output holds them
    j = diagnose(recordings({"bouc_wen": {}}, RIG + SLIP[:1] + SLIP[3:]),
                 library=("hysteresis", "hysteresis_bouc_wen", "hysteresis_bouc_wen_output")).as_json()
    top = check(j, "hysteresis_bouc_wen_output", {"alpha": (0.35, 0.05), "beta": (0.0075, 0.1), "gamma": (0.0025, 0.3)})
    assert top["physics"] == "hysteresis"


def test_saturating_cable_is_chosen_over_the_linear_one():
    j = diagnose(recordings({"cable": {"F0": 0.08, "L": 25e-6, "x0": 10e-6}}, RIG[:1] + TRAVEL),
                 library=("cable_spring", "cable_saturating")).as_json()
    top = check(j, "cable_saturating", {"k_n_per_m": (0.08 / 25e-6, 0.1), "f_sat_n": (0.08, 0.1)})
    assert top["name"] == "cable_saturating" and top["physics"] == "cable_spring"
    assert top["params"]["x0_m"] == pytest.approx(10e-6, abs=2e-6)


def test_second_order_amplifier_is_chosen_and_sized():
    j = diagnose(recordings({"amp_2nd_order": {"f_hz": 3000.0, "zeta": 0.5}}, RIG + SLIP[3:]),
                 library=("amp_bandwidth", "amp_second_order")).as_json()
    top = check(j, "amp_second_order", {"cutoff_hz": (3000.0, 0.05), "zeta": (0.5, 0.1)})
    assert top["name"] == "amp_second_order" and top["physics"] == "amp_bandwidth"


def test_continuous_slew_limit_is_chosen_and_sized():
    j = diagnose(recordings({"slew": {"rate_v_per_us": 0.4}}, RIG + SLIP[3:]),
                 library=("amp_slew_rate", "amp_slew_continuous")).as_json()
    top = check(j, "amp_slew_continuous", {"slew_v_per_s": (4e5, 0.05)})
    assert top["name"] == "amp_slew_continuous" and top["physics"] == "amp_slew_rate"


def test_log_creep_with_its_cut_off_is_chosen_and_sized():
    # the foreign creep gamma d dV log10(1 + t / t0); fixed-tau creep leaves ~4 floors on the rig,
    # creep_log, seeded by its fit over a grid of cut-offs, finds both rate and t0
    j = diagnose(recordings({"log_creep": {"gamma": 0.03, "t0_s": 2e-3}}, RIG), library=("creep", "creep_log")).as_json()
    top = check(j, "creep_log", {"rate": (0.03, 0.02), "t0_s": (2e-3, 0.1)})
    assert top["name"] == "creep_log" and top["physics"] == "creep"
    assert [c["name"] for c in j["candidates"]] == ["creep_log", "creep"]


def _candidate(name, rms_m, equivalent_to=()):
    resid = [np.full(100, rms_m)]
    return Candidate(name, Fit(PlantParams(), EffectSet(), [], resid), -100.0, 2, list(equivalent_to))


def test_an_equivalent_that_settles_to_the_noise_is_named_over_a_best_that_does_not():
    """The nominal weights tie a form leaving nm with one leaving tens of nm on the IDM runs
    (lugre_stiff: friction_dahl named, 20.7 nm of a 2.4 nm floor, friction_lugre's own fit 5.3
    nm): the equivalents closer to the data are settled too and the lowest is named."""
    floor = 2e-9
    after = {"friction_dahl": 20e-9, "friction_lugre": 2.4e-9, "stribeck": 30e-9}
    calls = []

    def settled(f):
        name = next(c.name for c in ranked if c.fit is f)
        calls.append(name)
        return _candidate(name, after[name]).fit

    ranked = [_candidate("friction_dahl", 48e-9, ["friction_lugre", "stribeck"]), _candidate("friction_lugre", 5e-9),
              _candidate("stribeck", 60e-9)]
    named = settle_named(ranked[0], ranked, settled, floor)
    assert named.name == "friction_lugre" and named.fit.rms == pytest.approx(2.4e-9)
    assert named.equivalent_to == []  # the Dahl fit settles 8 floors higher: not as good
    assert calls == ["friction_dahl", "friction_lugre"]  # stribeck's own fit (60 nm) is no closer: not settled

    # the best settling to the noise: named, nothing else refitted
    calls.clear()
    after["friction_dahl"] = 2.5e-9
    ranked = [_candidate("friction_dahl", 48e-9, ["friction_lugre"]), _candidate("friction_lugre", 5e-9)]
    named = settle_named(ranked[0], ranked, settled, floor)
    assert named.name == "friction_dahl" and named.equivalent_to == ["friction_lugre"] and calls == ["friction_dahl"]
