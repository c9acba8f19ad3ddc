"""Where each recording starts is chosen by the model being fitted (issue 12, case 20 of
benchmarks/diagnose_random.py): a drive that begins at 100 V was either stepped to from rest
at 0 V at t = 0 or held there before. Through a strong slew limit the step is a ramp of
hundreds of microseconds that the recording shows; the nominal model, stepping at once, fits
it worse than a start at rest, so a choice made once with the nominal model leaves the slew
model hundreds of nm on the step. Foreign-simulator recordings (tests/foreign_sim.py), the
piezo rig only: fast."""

import math

import pytest

from foreign_sim import USER_PLAN
from test_diagnose_forms import NUISANCE, recordings
from idmbench.diagnose.engine import diagnose, own_starts
from idmbench.diagnose.fitting import Fit, Problem
from idmbench.ident.prepare import prepare_all
from idmbench.model.effects import AmpSlewContinuous, EffectSet
from idmbench.model.params import PlantParams

SLEW = {"slew": {"rate_v_per_us": 0.143}}  # 100 V in 700 us (the foreign bench starts at 0 V)


@pytest.fixture(scope="module")
def rig_recordings():
    # the user's rig step (a square starting at 100 V) and 100 V triangle (from 0 V); these excite
    # the rig's resonance too little for identify, so the nominal refit starts from the defaults
    return recordings(SLEW, [entry[:7] for entry in USER_PLAN[:2]])


def rms_nm(problem, j, params, effects):
    return math.sqrt(float((problem.residual(j, params, effects) ** 2).mean())) * 1e9


def test_the_start_of_a_drive_above_0_V_is_the_fitted_models_choice(rig_recordings):
    problem = Problem(prepare_all(rig_recordings))
    params = PlantParams(k=NUISANCE["k"], c=NUISANCE["c"], mu=NUISANCE["mu"])
    slew = EffectSet((AmpSlewContinuous(slew_v_per_s=1.43e5),))
    # the nominal model steps to 100 V at once: a start at rest there misses the ramp by less
    assert problem.choose_starts(params) == ["rest at 100 V", "rest at 0 V"]
    assert problem.starts == (True, False)
    at_rest = rms_nm(problem, 0, params, slew)
    # the slew model ramps from 0 V as the bench did: the step from rest at 0 V, to the noise
    assert problem.choose_starts(params, slew) == ["rest at 0 V", "rest at 0 V"]
    assert rms_nm(problem, 0, params, slew) < 3 * 2.0 and at_rest > 100 * 2.0
    problem.set_starts((True, False))
    assert problem.describe_starts() == ["rest at 100 V", "rest at 0 V"]

    # own_starts re-scores a fit made with the nominal model's starts, leaving the problem as it was
    f = Fit(params, slew, [], [problem.residual(j, params, slew) for j in range(2)], {"k": 1.0})
    g = own_starts(problem, f)
    assert g.starts == (False, False) and problem.starts == (True, False)
    assert g.rms_of(0) < 3e-9 and g.rms_of(1) == f.rms_of(1) and not g.stderr  # never fitted so: refitted when polished
    assert own_starts(problem, g) is g


def test_a_strong_slew_limit_is_explained_with_the_step_started_from_0_V(rig_recordings):
    j = diagnose(rig_recordings, library=("amp_slew_rate", "amp_slew_continuous"), discover_terms=False).as_json()
    assert j["verdict"] == "explained", j["candidates"]
    top = j["effects"][0]
    assert top["name"] == "amp_slew_continuous" and top["params"]["slew_v_per_s"] == pytest.approx(1.43e5, rel=0.02)
    assert j["rms_final_m"] <= 3 * j["noise_floor_m"], (j["rms_final_m"], j["noise_floor_m"])
    assert j["recordings"]["rig-step"]["rms_final_m"] <= 3 * j["noise_floor_m"]
    assert top["stderr"]  # refitted with its own starts
    assert not any("simulated from rest at 100 V" in w for w in j["warnings"]), j["warnings"]
