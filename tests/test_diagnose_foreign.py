"""Diagnosis on recordings from another simulator (tests/foreign_sim.py: its own numerics, its
own forms of the effects: logarithmic creep, a quadratic piezo, a continuous-time slew limit,
tilt with the normal force's cosine, a position-periodic friction). What is judged is naming
the right physics, not matching our own equations."""

import math

import pytest

from foreign_sim import ForeignBench, standard_set, user_set
from idmbench.diagnose.engine import diagnose
from idmbench.model.effects import physics_of

NUISANCE = dict(k=1.04e7, c=195.0, mu=0.31)


def run(effects):
    return diagnose(standard_set(ForeignBench(**NUISANCE, effects=effects))).as_json()


@pytest.mark.parametrize(
    "effect, params, named, check",
    [
        ("tilt", {"angle_deg": 0.5}, {"tilt", "asymmetric_friction"},
         lambda e, mu: (math.degrees(math.asin(e["params"]["asymmetry"] * mu)) if e["name"] == "asymmetric_friction"
                        else e["params"]["angle_deg"]) == pytest.approx(0.5, rel=0.3)),
        pytest.param("log_creep", {"gamma": 0.02}, {"creep", "creep_log"},
                     lambda e, mu: e["params"]["rate"] == pytest.approx(0.02, rel=0.3), marks=pytest.mark.long),
        # l = d (V + a2 V^2 / 100 V) is our bow b with a2 = -4 b / (1 + 4 b); on the amplifier output
        # (piezo_polynomial) it is explained to the noise (the bow on the command leaves 28-55 floors)
        pytest.param("poly_nonlinearity", {"a2": 0.19}, {"piezo_polynomial"},
                     lambda e, mu: -4 * e["params"]["bow"] / (1 + 4 * e["params"]["bow"]) == pytest.approx(0.19, rel=0.3),
                     marks=pytest.mark.long),
        # a general-plant form (54 s): benchmarks/diagnose_forms.py covers it
        pytest.param("slew", {"rate_v_per_us": 0.5}, {"amp_slew_rate", "amp_slew_continuous"},
                     lambda e, mu: e["params"]["slew_v_per_s"] == pytest.approx(5e5, rel=0.3), marks=pytest.mark.long),
    ],
    ids=["tilt", "log_creep", "poly_nonlinearity", "slew"],
)
def test_foreign_effect_named_and_sized(effect, params, named, check):
    j = run({effect: params})
    assert j["verdict"] == "explained", (j["candidates"][:3], j["warnings"])
    top = j["effects"][0]
    assert top["name"] in named
    assert check(top, j["final_fit"]["mu"])
    assert j["rms_final_m"] <= 0.5 * j["rms_nominal_m"]
    if effect == "poly_nonlinearity":  # a form we have: down to the noise (issue 12, item 2)
        assert j["rms_final_m"] <= 3 * j["noise_floor_m"]


def test_foreign_clean_bench_is_no_discrepancy():
    j = run({})
    assert j["verdict"] == "no_discrepancy"


@pytest.mark.long  # every general-plant form is tried, then the discovery (54 s): benchmarks/diagnose_discover.py
def test_foreign_physics_outside_the_library_is_unexplained():
    j = run({"guide_waviness": {}})
    assert j["verdict"] == "unexplained" and j["effects"] == [] and j["locations"]
    disc = j["discovered"]  # mu (1 + 0.1 sin(2 pi x / 10 um)), found outside the library (diagnose/discover.py)
    assert disc["found"] and [t["kinds"] for t in disc["terms"]] == [["mu_sin_x", "mu_cos_x"]]
    assert disc["terms"][0]["scale"] == pytest.approx(10e-6, rel=0.02)
    assert disc["terms"][0]["coefs"][0] == pytest.approx(0.1, rel=0.1)


# --- the user's 10 recordings of issue 12 (tests/foreign_sim.py USER_PLAN) -------------------


def run_user(effects, library=None):
    recs = user_set(ForeignBench(**NUISANCE, effects=effects))
    return diagnose(recs, library=library).as_json() if library else diagnose(recs).as_json()


def test_cable_anchored_away_from_the_start_is_found_not_absorbed_by_mu():
    # a linear cable (tanh far from saturation: 1000 N/m) anchored 35 um ahead of where the runs start
    j = run_user({"cable": {"F0": 20.0, "L": 0.02, "x0": 35e-6}})
    assert j["verdict"] == "explained", (j["candidates"][:3], j["warnings"])
    top = j["effects"][0]
    assert top["name"] == "cable_spring"
    assert top["params"]["k_n_per_m"] == pytest.approx(1000.0, rel=0.1)
    assert top["params"]["x0_m"] == pytest.approx(35e-6, abs=5e-6)
    assert j["final_fit"]["mu"] == pytest.approx(NUISANCE["mu"], rel=0.02)  # mu not bent to absorb it
    assert not any("not a harmonic" in loc["what"] for loc in j["locations"])  # a trend is no frequency


def test_two_exponential_creep_is_explained_down_to_the_noise():
    j = run_user({"exp_creep": {"a1": 0.015, "tau1_s": 0.01, "a2": 0.02, "tau2_s": 0.3}})
    assert j["verdict"] == "explained"
    assert j["effects"][0]["physics"] == "creep"
    assert j["rms_final_m"] <= 3 * j["noise_floor_m"]


def test_two_concealed_effects_are_both_named():
    lib = ("tilt", "asymmetric_friction", "viscous_friction", "cable_spring", "hysteresis", "creep", "piezo_nonlinearity")
    j = run_user({"tilt": {"angle_deg": 0.4}, "log_creep": {"gamma": 0.02}}, library=lib)
    assert j["verdict"] == "explained", j["warnings"]
    named = [{e["name"], *e["equivalent_to"]} for e in j["effects"]]
    assert len(named) == 2 and any("tilt" in n for n in named) and any("creep" in n for n in named)
    assert j["rms_final_m"] <= 0.1 * j["rms_nominal_m"]


# --- forms we have, down to the noise floor (issue 12, item 2); benchmarks/diagnose_forms.py --------


@pytest.mark.long  # the hysteresis family on the general plant (~40 s CPU): diagnose_forms.py --only bouc_wen
def test_bouc_wen_on_the_amplifier_output_is_explained_down_to_the_noise():
    lib = ("hysteresis", "hysteresis_bouc_wen", "hysteresis_bouc_wen_output", "piezo_nonlinearity",
           "piezo_polynomial", "creep")
    j = run_user({"bouc_wen": {"alpha": 0.35, "beta": 0.0075, "gamma": 0.0025}}, library=lib)
    assert j["verdict"] == "explained" and j["effects"][0]["name"] == "hysteresis_bouc_wen_output"
    assert j["effects"][0]["params"]["alpha"] == pytest.approx(0.35, rel=0.05)
    assert j["rms_final_m"] <= 3 * j["noise_floor_m"]


@pytest.mark.long  # pre-sliding fits at >= 32 RK4 steps per tick: diagnose_forms.py --only lugre_presliding
def test_lugre_contact_is_named_pre_sliding_and_explained_down_to_the_noise():
    lib = ("friction_dahl", "friction_lugre", "stribeck", "stribeck_gaussian", "viscous_friction")
    j = run_user({"lugre_presliding": {"sigma0": 3e6, "sigma1": 300.0, "fs_ratio": 1.25, "v_s": 1e-3}}, library=lib)
    assert j["verdict"] == "explained"
    assert "pre_sliding_friction" in {physics_of(n) for n in (j["effects"][0]["name"], *j["effects"][0]["equivalent_to"])}
    assert j["rms_final_m"] <= 3 * j["noise_floor_m"]
