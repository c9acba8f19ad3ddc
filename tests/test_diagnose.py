"""Diagnosis on data where the effect is concealed.

Recordings of the characterisation plan are made by the host model of a bench whose profile
hides one effect (bit for bit what the emulator records with that profile: see
test_e2e_serial), with nuisance changes of k, c and mu and the default 2 nm sensor noise. The
diagnosis sees only the recordings. One case runs the whole way through the emulator and the
CLI (characterize, then diagnose --json --report).
"""

import json
import math

import pytest

from conftest import DEVICES, run_cli
from idmbench.diagnose.engine import diagnose
from idmbench.experiment.characterize import PLAN
from idmbench.experiment.plan import record_on_model
from idmbench.model.profile import parse_profile

# (hidden effect table, parameter, true value, nuisance [plant] changes)
CASES = [
    ("tilt", "angle_deg", 0.6, "k = 1.06e7\nc = 190\nmu = 0.31"),
    ("asymmetric_friction", "asymmetry", 0.04, "k = 0.95e7\nc = 210\nmu = 0.28"),
    ("stribeck", "static_excess", 0.35, "k = 1.04e7\nc = 205\nmu = 0.32"),
    ("viscous_friction", "b_n_s_per_m", 60.0, "k = 0.97e7\nc = 185\nmu = 0.29"),
    ("cable_spring", "k_n_per_m", 3000.0, "k = 1.03e7\nc = 196\nmu = 0.305"),
    pytest.param("amp_bandwidth", "cutoff_hz", 3000.0, "k = 1.06e7\nc = 190\nmu = 0.31", marks=pytest.mark.long),
    pytest.param("amp_slew_rate", "slew_v_per_s", 4e5, "k = 0.98e7\nc = 215\nmu = 0.29", marks=pytest.mark.long),
    ("hysteresis", "width", 0.1, "k = 1.05e7\nc = 195\nmu = 0.3"),
    ("creep", "rate", 0.02, "k = 0.96e7\nc = 205\nmu = 0.31"),
    pytest.param("piezo_nonlinearity", "bow", 0.04, "k = 1.02e7\nc = 188\nmu = 0.295", marks=pytest.mark.long),
]
EQUIVALENT = {("tilt", "asymmetric_friction"), ("asymmetric_friction", "tilt")}


def run(profile_text):
    recs = record_on_model(parse_profile(profile_text), PLAN)
    return diagnose(recs).as_json()


def value_as(named: dict, hidden: str, param: str, mu: float) -> float:
    """The hidden effect's magnitude from what was named (tilt and asymmetric friction are the
    same physics in 1-D: a force (M+m) g sin(a) = asymmetry x mu N)."""
    if named["name"] == hidden:
        return named["params"][param]
    if (named["name"], hidden) == ("tilt", "asymmetric_friction"):
        return math.sin(math.radians(named["params"]["angle_deg"])) / mu
    if (named["name"], hidden) == ("asymmetric_friction", "tilt"):
        return math.degrees(math.asin(named["params"]["asymmetry"] * mu))
    raise AssertionError(f"{named['name']} named for hidden {hidden}")


# the drive-chain cases of amplifier and piezo forms are the longest fits: kept for IDMBENCH_LONG_TESTS=1
# and benchmarks/diagnose_matrix.py, which runs every case
@pytest.mark.parametrize("hidden, param, true, nuisance", CASES, ids=[getattr(c, "values", c)[0] for c in CASES])
def test_hidden_effect_is_named_fitted_and_explains(hidden, param, true, nuisance):
    j = run(f"[plant]\n{nuisance}\n[effects.{hidden}]\n{param} = {true}\n")
    assert j["verdict"] == "explained", j["warnings"]
    top = j["effects"][0]
    assert top["name"] == hidden or hidden in top["equivalent_to"]
    mu = j["final_fit"]["mu"]
    got = value_as(top, hidden, param, mu)
    assert got == pytest.approx(true, rel=0.3)
    assert j["rms_final_m"] <= 0.5 * j["rms_nominal_m"]
    assert top["stderr"] and top["delta_ic"] < -10
    assert j["locations"], "the mismatch must be located"
    if hidden in ("tilt", "asymmetric_friction"):
        other = "asymmetric_friction" if top["name"] == "tilt" else "tilt"
        assert other in top["equivalent_to"]  # indistinguishable in 1-D with Coulomb friction: say so


def test_clean_bench_with_nuisance_changes_gives_no_discrepancy():
    j = run("[plant]\nk = 1.07e7\nc = 185\nmu = 0.27\nd = 1.03e-7\n")
    assert j["verdict"] == "no_discrepancy" and j["effects"] == []
    assert j["rms_nominal_m"] < 1.2 * j["noise_floor_m"]
    assert j["nominal_fit"]["k"] == pytest.approx(1.07e7, rel=0.01) and j["nominal_fit"]["mu"] == pytest.approx(0.27, rel=0.02)


@pytest.mark.long  # the full library on an unexplained case, then the discovery: ~40 s CPU (it was
# 1,122 s CPU, 699 s wall before the pre-sliding forms were kept out where the rig shows they cannot
# help: docs/speed.md); the default run keeps the discovery's own case (tests/test_diagnose_discover.py)
def test_effect_outside_the_library_is_unexplained_and_located():
    j = run("[plant]\nk = 1.05e7\nmu = 0.31\n[effects.floor_vibration]\namplitude_m = 2e-8\nfreq_hz = 47.0\n")
    assert j["verdict"] == "unexplained" and j["effects"] == []
    assert j["locations"] and any("not a harmonic of the drive" in loc["what"] for loc in j["locations"])
    assert all(loc["t_end_s"] > loc["t_start_s"] for loc in j["locations"])
    disc = j["discovered"]  # the term itself, found outside the library (diagnose/discover.py)
    assert disc["found"] and [t["side"] for t in disc["terms"]] == ["sensor"]
    assert disc["terms"][0]["scale"] == pytest.approx(47.0, rel=1e-3)
    # the rig (slider clamped) moves at rest as much as the IDM's slider: no evidence of a yielding
    # contact, and the rig alone leaves more than any slider effect may: the pre-sliding forms
    # (minutes of stiff RK4 fits) are not fitted (engine._held_ratio, engine._rig_bound)
    assert any("vibration of the sensor or the frame" in p for p in j["patterns"])
    assert not {"friction_dahl", "friction_lugre"} & {c["name"] for c in j["candidates"]}


def test_characterize_then_diagnose_through_the_emulator_and_cli(tmp_path):
    rec, rep = tmp_path / "rec", tmp_path / "report"
    r = run_cli("characterize", "--device", DEVICES / "hidden-tilt.toml", "--out", rec, "--json")
    assert r.returncode == 0, r.stderr
    assert len(json.loads(r.stdout)["recordings"]) == len(PLAN) and (rec / "plan.json").exists()
    r = run_cli("diagnose", rec, "--json", "--report", rep)
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["verdict"] == "explained"
    names = {j["effects"][0]["name"], *j["effects"][0]["equivalent_to"]}
    assert {"tilt", "asymmetric_friction"} <= names
    for key in ("noise_floor_m", "rms_nominal_m", "rms_final_m", "nominal_fit", "effects", "locations", "recordings"):
        assert key in j
    assert set(j["recordings"]) == {e.name for e in PLAN}
    assert (rep / "report.md").exists() and len(list(rep.glob("*.png"))) == len(PLAN)
    assert "![" in (rep / "report.md").read_text()


def test_diagnose_bad_input_is_one_line(tmp_path):
    r = run_cli("diagnose", tmp_path / "nothing-here")
    assert r.returncode == 1 and "no such file or folder" in r.stderr and "Traceback" not in r.stderr
    (tmp_path / "empty").mkdir()
    r = run_cli("diagnose", tmp_path / "empty")
    assert r.returncode == 1 and "no recordings (*.csv)" in r.stderr
    bad = tmp_path / "flat.csv"
    bad.write_text("# setup: idm\nt_s,drive_v,x_m\n" + "".join(f"{i / 20000:.5f},0,0\n" for i in range(500)))
    r = run_cli("diagnose", bad)
    assert r.returncode == 1 and "no excitation" in r.stderr and "Traceback" not in r.stderr
