"""Diagnosis on recordings from another simulator (tests/foreign_sim.py: its own numerics, its
own forms of the effects: logarithmic creep, a quadratic piezo, a continuous-time slew limit,
tilt with the normal force's cosine, a position-periodic friction). What is judged is naming
the right physics, not matching our own equations."""

import math

import pytest

from foreign_sim import ForeignBench, standard_set
from idmbench.diagnose.engine import diagnose

NUISANCE = dict(k=1.04e7, c=195.0, mu=0.31)


def run(effects):
    return diagnose(standard_set(ForeignBench(**NUISANCE, effects=effects))).as_json()


@pytest.mark.parametrize(
    "effect, params, named, check",
    [
        ("tilt", {"angle_deg": 0.5}, {"tilt", "asymmetric_friction"},
         lambda e, mu: (math.degrees(math.asin(e["params"]["asymmetry"] * mu)) if e["name"] == "asymmetric_friction"
                        else e["params"]["angle_deg"]) == pytest.approx(0.5, rel=0.3)),
        ("log_creep", {"gamma": 0.02}, {"creep"}, lambda e, mu: e["params"]["rate"] == pytest.approx(0.02, rel=0.3)),
        # l = d (V + a2 V^2 / 100 V) is our bow b with a2 = -4 b / (1 + 4 b)
        ("poly_nonlinearity", {"a2": 0.19}, {"piezo_nonlinearity"},
         lambda e, mu: -4 * e["params"]["bow"] / (1 + 4 * e["params"]["bow"]) == pytest.approx(0.19, rel=0.3)),
        ("slew", {"rate_v_per_us": 0.5}, {"amp_slew_rate"},
         lambda e, mu: e["params"]["slew_v_per_s"] == pytest.approx(5e5, rel=0.3)),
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


def test_foreign_clean_bench_is_no_discrepancy():
    j = run({})
    assert j["verdict"] == "no_discrepancy"


def test_foreign_physics_outside_the_library_is_unexplained():
    j = run({"guide_waviness": {}})
    assert j["verdict"] == "unexplained" and j["effects"] == [] and j["locations"]
