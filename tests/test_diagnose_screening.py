"""The screening holds creep per tick (the exact engine, 5-15x cheaper than the continuous
creep of the general plant). On long runs that approximation leaves tens of nm the continuous
form does not (benchmarks/diagnose_random.py case 10: 18.3 nm of 49 against 2.47): the
decision to fit the refinements (and, last, the pre-sliding forms: minutes) is taken on what
the best creep fit settles to, not on its screening fit."""

import pytest

from foreign_sim import ForeignBench, user_set
from idmbench.diagnose.engine import diagnose

ASYMMETRIC_CREEP = {"a_up": 0.00603, "tau_up_s": 0.0315, "a_down": 0.0221, "tau_down_s": 0.0324}


# the continuous creep refit of 10 recordings: 34-58 s on the shared 2-core machine (load 8);
# benchmarks/diagnose_random.py case 10 covers it in the default benchmark
@pytest.mark.long
def test_a_creep_the_continuous_refit_explains_fits_no_refinement():
    # the user's 10 recordings (the long forward-then-back run is where per-tick creep falls short)
    recs = user_set(ForeignBench(k=1.04e7, c=195.0, mu=0.31, effects={"asym_creep": ASYMMETRIC_CREEP}))
    j = diagnose(recs, library=("creep_asymmetric", "creep_log"), discover_terms=False).as_json()
    assert j["verdict"] == "explained" and j["effects"][0]["name"] == "creep_asymmetric"
    assert j["rms_final_m"] <= 1.1 * j["noise_floor_m"], (j["rms_final_m"], j["noise_floor_m"])
    assert [c["name"] for c in j["candidates"]] == ["creep_asymmetric"]  # creep_log was not needed
    params = j["effects"][0]["params"]
    assert abs(params["a_fall"] / ASYMMETRIC_CREEP["a_down"] - 1) < 0.02
    assert abs(params["tau_rise_s"] / ASYMMETRIC_CREEP["tau_up_s"] - 1) < 0.02
