"""Planar diagnosis (idmbench/diagnose/planar.py) on recordings of the foreign planar simulator.

Short: four- and five-run subsets of the planar plan and libraries of two or three members; the
full plan and every candidate are benchmarks/diagnose_planar.py's and
benchmarks/diagnose_planar_random.py's job (and the long string-cable case here).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

import foreign_planar_sim as F

from idmbench.diagnose import planar as P
from idmbench.diagnose import planar_files as PF
from idmbench.diagnose.planar_plan import PLANAR_PLAN, planar_plan
from idmbench.model.drive import codes_to_volts
from idmbench.model.planar_drive import planar_da_codes
from idmbench.model.planar_params import PlanarParams
from idmbench.model.planar_plant import PlanarPlant

SUBSET = ("a1-fwd-100V-300Hz", "a1-bwd-100V-300Hz", "pair-90deg-100V-300Hz", "pair-270deg-100V-300Hz")


def _small_plan():
    return tuple(e for e in planar_plan(cycles=6) if e.name in SUBSET)


def test_plan_has_every_run_the_effects_need():
    names = {e.name for e in PLANAR_PLAN}
    for i in (1, 2, 3):
        assert {f"a{i}-fwd-100V-300Hz", f"a{i}-bwd-100V-300Hz", f"a{i}-fwd-60V-600Hz"} <= names
    assert {"rot-cw-100V-300Hz", "rot-ccw-100V-300Hz", "pair-90deg-100V-300Hz", "pair-270deg-100V-300Hz"} <= names
    assert all(e.spec.hold_s * 20000 - P.SETTLE_TICKS >= 100 for e in PLANAR_PLAN)  # a noise floor in every run
    assert sum(e.spec.total_ticks() for e in PLANAR_PLAN) < 20000  # short: the fits simulate it hundreds of times


def test_retune_gives_what_a_fresh_plant_gives():
    """The diagnosis changes mu and the external force of a built plant (private slots): must be exact."""
    v = codes_to_volts(planar_da_codes(PLANAR_PLAN[2].spec))[:600]
    fresh = PlanarPlant(PlanarParams().with_(mu=0.42), ext_force_n=(0.11, -0.07)).run(v)
    plant = P._build(PlanarParams(), (1e-300, 0.0))
    plant.run(v[:50])
    P.retune(plant, mu=0.42, ext_force_n=(0.11, -0.07))
    plant.reset()
    assert np.array_equal(plant.run(v), fresh)


def test_foreign_simulator_agrees_with_the_plant_on_the_nominal_stage():
    """Two independent numerics of the same equations: the +y pair and actuator 1 alone agree to 0.05 %."""
    stage = F.ForeignPlanar()
    for ex in (e for e in planar_plan(cycles=4) if e.name in ("pair-90deg-100V-300Hz", "a1-fwd-100V-300Hz")):
        v = codes_to_volts(planar_da_codes(ex.spec))
        a = F.simulate(stage, v)[-1]
        b = PlanarPlant(PlanarParams()).run(v)[-1]
        assert np.hypot(*(a[:2] - b[:2])) < 5e-4 * np.hypot(*b[:2])
        assert abs(a[2] - b[2]) < 5e-4 * abs(b[2]) + 1e-9


@pytest.fixture(scope="module")
def nominal_recs():
    return F.plan_recordings(F.ForeignPlanar(mu=0.31, d=(0.99e-7,) * 3, seed=5), _small_plan())


def test_nominal_foreign_stage_gives_no_discrepancy(nominal_recs):
    d = P.diagnose_planar(nominal_recs, library=())
    j = d.as_json()
    assert j["verdict"] == "no_discrepancy", j
    assert j["nominal_fit"]["mu"] == pytest.approx(0.31, rel=0.03)
    assert j["rms_nominal_m"] < 1.5 * j["noise_floor_m"]


def test_hidden_tilt_is_named_with_its_direction():
    """A 0.3 deg tilt uphill toward +y in the simulator's own form (counter-masses loaded too)."""
    stage = F.ForeignPlanar(tilt_deg=0.3, tilt_azimuth_deg=90.0, seed=6)
    recs = F.plan_recordings(stage, _small_plan())
    j = P.diagnose_planar(recs, library=("planar_tilt", "contact_pressure")).as_json()
    assert j["verdict"] == "explained", j["warnings"]
    e = j["effects"][0]
    assert e["name"] == "planar_tilt"
    assert e["params"]["angle_deg"] == pytest.approx(0.3, rel=0.15)
    assert e["params"]["uphill_azimuth_deg"] == pytest.approx(90.0, abs=10.0)
    assert j["rms_final_m"] < 0.3 * j["rms_nominal_m"]


def test_planar_folders_are_detected_and_mixtures_refused(tmp_path, nominal_recs):
    import subprocess

    from idmbench.recording import Recording, write_recording

    for r in nominal_recs[:2]:
        write_recording(tmp_path / "planar" / f"{r.name}.csv", r)
    assert PF.stage_of_paths([tmp_path / "planar"]) == "planar"
    assert sorted(r.name for r in PF.read_planar_recordings([tmp_path / "planar"])) == sorted(r.name for r in nominal_recs[:2])
    lin = Recording(meta={"setup": "idm", "fs_hz": "20000"}, t_s=np.arange(300) / 20000.0, drive_v=np.zeros(300),
                    x_m=np.zeros(300), name="lin")
    write_recording(tmp_path / "planar" / "lin.csv", lin)
    res = subprocess.run([sys.executable, "-m", "idmbench", "diagnose", str(tmp_path / "planar")],
                         check=False, cwd=Path(__file__).parents[1], capture_output=True, text=True, timeout=60)
    assert res.returncode != 0
    err = (res.stdout + res.stderr).strip()
    assert "mixed" in err and err.count("\n") == 0, err


def test_gap_fit_of_the_stroke_reproduces_experiment_1():
    """The thesis-gap section's machinery on its one-parameter set: the stroke that gives 0.3 um per step."""
    from idmbench.diagnose import planar_gap as G

    s = next(x for x in G.SETS if x.name == "stroke")
    f = G.fit_set(PlanarParams(), s)
    assert f["model"]["exp1"][1] == pytest.approx(0.3e-6, rel=0.02)
    assert 0.1e-7 < f["sizes"]["d_m_per_v"] < 0.6e-7  # well below the nominal 1e-7 m/V
    g = {"nominal": G.per_step(PlanarParams()), "fits": [f]}
    assert g["nominal"]["exp1"][1] > 1.4e-6  # the gap: the nominal model steps ~5x the measured 0.3 um
    text = "\n".join(G.markdown(g))
    assert "| stroke | exp1 |" in text and "Telling these apart" in text


def test_every_candidate_sets_up_and_reports():
    """Each library member's starts and report work (a cheap check of the ones the short cases skip)."""
    ex = next(e for e in planar_plan(cycles=2) if e.name == "pair-90deg-100V-300Hz")
    rec = F.plan_recordings(F.ForeignPlanar(seed=7), (ex,))[0]
    prob = P.PlanarProblem([P.prepare_planar(rec, PlanarParams().R)], PlanarParams().R)
    nominal = prob.fit(P.PlanarModel(PlanarParams()), ())
    for name, cand in P.CANDIDATES.items():
        starts = cand.setup(nominal.model, nominal, prob)
        assert starts and all(isinstance(m, P.PlanarModel) for m in starts), name
        assert all(isinstance(v, float) for v in P._floats(cand.report(starts[0])).values()), name
        assert np.isfinite(prob.cost(starts[0])), name


PAIR_PLAN = SUBSET + ("rot-cw-100V-300Hz",)


@pytest.fixture(scope="module")
def pair_diagnosis():
    """Two effects at once, in the simulator's own forms: a coupled friction law and a tilt."""
    plan = tuple(e for e in planar_plan(cycles=6) if e.name in PAIR_PLAN)
    recs = F.plan_recordings(F.ForeignPlanar(law="limit", tilt_deg=0.3, tilt_azimuth_deg=90.0, seed=8), plan)
    return P.diagnose_planar(recs, library=("planar_tilt", "limit_surface", "contact_pressure"))


def test_two_concealed_effects_are_selected_forward_with_a_joint_refit(pair_diagnosis):
    """engine.forward_selection on planar fits: the second effect added, both refitted jointly, to the noise."""
    j = pair_diagnosis.as_json()
    assert j["verdict"] == "explained", j["warnings"]
    assert [e["name"] for e in j["effects"]] == ["limit_surface", "planar_tilt"]
    tilt = j["effects"][1]["params"]
    assert tilt["angle_deg"] == pytest.approx(0.3, rel=0.1)
    assert tilt["uphill_azimuth_deg"] == pytest.approx(90.0, abs=5.0)
    assert "all refitted jointly" in j["effects"][1]["evidence"]
    assert j["rms_final_m"] <= 2 * j["noise_floor_m"] < 0.1 * j["rms_nominal_m"]
    # one joint model: the final fit has both effects switched on, and the first alone did not get there
    assert pair_diagnosis.final.effects == ("limit_surface", "planar_tilt")
    assert pair_diagnosis.final.model.params.friction == "limit_surface"
    first_alone = float(j["effects"][0]["evidence"].split(" -> ")[1].split(" nm")[0]) * 1e-9
    assert first_alone > 5 * j["noise_floor_m"]


def test_planar_report_plots_each_axis_before_and_after(pair_diagnosis, tmp_path):
    from idmbench.diagnose.planar_report import write_planar_report

    page = write_planar_report(pair_diagnosis, tmp_path)
    text = page.read_text()
    pngs = sorted(tmp_path.glob("*.png"))
    assert len(pngs) == len(pair_diagnosis.preps) and all(p.stat().st_size > 10_000 for p in pngs)
    assert all(f"]({p.name})" in text for p in pngs)
    assert "planar_tilt" in text and "R theta" in text and (tmp_path / "diagnosis.json").exists()


def test_string_cable_form_matches_a_distant_anchor():
    """The diagnosis' cable (tension along a fixed direction, axial stiffness) is the foreign
    simulator's string to an anchor 20 mm away, within its transverse stiffness T0 / L, over the
    plan's micrometres of travel; slack when pushed past its pretension."""
    t0, kc, anchor = 0.05, 3000.0, np.array([0.02, 0.008])
    m = P.PlanarModel(PlanarParams(), cable=(t0, kc, math.atan2(anchor[1], anchor[0])))
    L = np.hypot(*anchor)
    for p in ([0.0, 0.0], [5e-6, -3e-6], [-20e-6, 10e-6], [0.0, 30e-6]):
        d = anchor - np.asarray(p)
        ln = np.hypot(*d)
        want = max(0.0, t0 + kc * (ln - L)) * d / ln
        assert np.allclose(m.cable_force(*p), want, rtol=0, atol=t0 / L * 40e-6 + 1e-9)
    ux, uy = anchor / L
    assert m.cable_force(ux * 1e-4, uy * 1e-4) == (0.0, 0.0)  # 100 um toward the anchor: 0.3 N of slack


@pytest.mark.long  # the full plan with the whole library (about 100 s of CPU); benchmarks/diagnose_planar.py case 5
def test_string_cable_is_explained_to_the_noise():
    stage = F.ForeignPlanar(mu=0.312, k=(0.97e7,) * 3, c=(210.0,) * 3, d=(0.98e-7,) * 3, cable_anchor=(0.02, 0.008),
                            cable_t0_n=0.05, cable_k=3000.0, seed=105)
    j = P.diagnose_planar(F.plan_recordings(stage, PLANAR_PLAN)).as_json()
    assert j["verdict"] == "explained", j["warnings"]
    e = j["effects"][0]
    assert e["name"] == "planar_cable"
    assert e["params"]["tension_n"] == pytest.approx(0.05, rel=0.1)
    assert e["params"]["k_n_per_m"] == pytest.approx(3000.0, rel=0.2)
    assert e["params"]["toward_azimuth_deg"] == pytest.approx(math.degrees(math.atan2(8, 20)), abs=3.0)
    assert j["rms_final_m"] <= 2 * j["noise_floor_m"]


def test_a_stiffless_cable_gives_way_to_the_tilt_it_reduces_to():
    """Random case 4: a 0.685 deg tilt was named ``planar_cable`` (K 2.7 N/m: a constant force)
    because the tilt's own fit was trapped. A cable with no stiffness is the tilt's form, so the
    tilt is refitted from the cable's projection; as good with fewer parameters, the selection
    then names the tilt first and the cable as its equivalent."""
    from dataclasses import replace

    from idmbench.diagnose.engine import _bic, _wsse, first_selection

    p = PlanarParams()
    recs = F.plan_recordings(F.ForeignPlanar(tilt_deg=0.7, tilt_azimuth_deg=200.0, seed=9), _small_plan())
    prob = P.PlanarProblem([P.prepare_planar(r, p.R) for r in recs], p.R)
    prob.weights = [1.0 / max(float(np.std(pr.pose)), 1e-9) / math.sqrt(pr.pose.size) for pr in prob.preps]
    nominal = prob.fit(P.PlanarModel(p), P.NOMINAL, max_nfev=10)
    # the cable's fit as in case 4: pulling downhill with a pretension and a negligible stiffness
    w = (p.M + sum(p.m)) * p.g * math.sin(math.radians(0.7))
    cable = prob.fit(replace(nominal.model, cable=(w, 2.7, math.radians(20.0))), P._frees_of(("planar_cable",)),
                     max_nfev=8, effects=("planar_cable",))
    trapped = replace(nominal, effects=("planar_tilt",), free=list(P._frees_of(("planar_tilt",))))
    assert _wsse(cable, prob.weights) < 0.1 * _wsse(trapped, prob.weights)

    fits = P._nested_refits(prob, [("planar_cable", cable), ("planar_tilt", trapped)])
    assert [n for n, _ in fits] == ["planar_cable", "planar_tilt"] and fits[0][1] is cable  # the richer one kept
    tilt = fits[1][1]
    assert _wsse(tilt, prob.weights) <= _wsse(cable, prob.weights) * 1.03 ** 2
    assert P._tilt_report(tilt.model)["angle_deg"] == pytest.approx(0.7, rel=0.1)
    n_eff = P._n_eff(cable.resid)
    bic0 = _bic(nominal, n_eff, len(P.NOMINAL), prob.weights)
    cands = sorted((P.Candidate(n, f, _bic(f, n_eff, len(f.free), prob.weights) - bic0, len(f.free) - 4)
                    for n, f in fits), key=lambda c: c.delta_bic)
    best = first_selection(cands, nominal, prob.weights)
    assert best.name == "planar_tilt" and best.equivalent_to == ["planar_cable"]

    # a nested fit already the better one is left alone (no fit spent)
    before = prob.evaluations
    assert P._nested_refits(prob, fits) == fits and prob.evaluations == before

    # the same in a forward step's joint fits (random case 22: a tilt added as a cable of 19 N/m):
    # the cable added to the current fit (here the nominal one) beats the tilt's trapped joint fit
    space = P._PlanarSelection(prob, n_eff, 2.3e-9)
    joint = dict(P._nested_refits(prob, [("planar_cable", cable), ("planar_tilt", trapped)], tuple(nominal.effects)))
    assert joint["planar_cable"] is cable and joint["planar_tilt"].effects == ("planar_tilt",)
    assert _wsse(joint["planar_tilt"], prob.weights) <= _wsse(cable, prob.weights) * 1.03 ** 2
    assert space.bic(joint["planar_tilt"]) < space.bic(cable)  # as good, fewer parameters: the tilt is added


# ---------------------------------------------------------------------------- forward selection's rule
class _FakeFit:
    """A fit as forward_selection sees it: rms, free parameters, the effects switched on."""

    def __init__(self, effects, rms, bic):
        self.effects, self.rms, self.bic, self.free, self.resid = tuple(effects), rms, bic, [], []


class _FakeSpace:
    """engine.SelectionSpace over a table: effects (as a set) -> (rms nm, BIC). ``screens``: a
    candidate's screening from the current fit (None: the stage does not screen)."""

    FAMILY = {"mismatch": "actuators", "cable": "position force", "tilt": "constant force",
              "aniso": "friction anisotropy", "pressure": "friction law", "limit": "friction law"}

    def __init__(self, table, screens):
        self.table, self.screens, self.joint_calls, self.screened_pools = table, screens, [], []
        if screens is None:  # a stage without a screening (1-D)
            self.screen = None

    def fit(self, effects):
        rms, bic = self.table.get(frozenset(effects), (999.0, 0.0))  # not in the table: no evidence
        return _FakeFit(effects, rms, bic)

    def screen(self, current, pool):
        self.screened_pools.append([c.name for c in pool])
        out = {}
        for c in pool:
            f = self.fit((*current.effects, c.name))
            rms, bic = self.screens.get(c.name, (f.rms, f.bic))
            out[c.name] = _FakeFit(f.effects, rms, bic)
        return out

    def joint_fits(self, current, tries, screened):
        self.joint_calls.append([c.name for c in tries])
        return {c.name: self.fit((*current.effects, c.name)) for c in tries}

    def bic(self, f):
        return f.bic

    def polish(self, f):
        return f

    def family(self, name):
        return self.FAMILY[name]

    def conflict(self, a, b):
        return False

    def evidence(self, c, before):
        return f"{before.rms:g} -> {c.fit.rms:g}"

    def richer(self, name):
        return ["cable"] if name == "tilt" else []

    def replaced(self, current, name, richer):
        return self.fit(tuple(richer.name if e == name else e for e in current.effects))


def _cands(space, singles):
    from idmbench.diagnose.engine import Candidate

    return [Candidate(n, space.fit((n,)), dbic, 2) for n, dbic in singles]


def test_a_second_effect_hidden_by_the_first_is_tried_from_the_first_ones_fit():
    """Random case 21: a cable under a per-actuator mismatch is no evidence from the nominal
    model (its own fit delta BIC +4.7) but strong evidence from the mismatch's fit. Tried from
    the screening of the current fit (and found); the single fits alone would never try it."""
    from idmbench.diagnose.engine import forward_selection

    table = {frozenset(["mismatch"]): (75.0, -900.0), frozenset(["cable"]): (300.0, 4.7),
             frozenset(["pressure"]): (330.0, -12.0), frozenset(["mismatch", "cable"]): (2.5, -2000.0),
             frozenset(["mismatch", "pressure"]): (74.0, -905.0)}
    for screens, found in ((None, False), ({}, True)):
        space = _FakeSpace(table, screens)
        ranked = _cands(space, [("mismatch", -900.0), ("pressure", -12.0), ("cable", 4.7)])
        selected = [ranked[0]]
        final = forward_selection(selected, ranked[0].fit, ranked, 2.3, space)
        assert [c.name for c in selected] == (["mismatch", "cable"] if found else ["mismatch"])
        assert (final.rms == 2.5) == found
        assert all("cable" not in call for call in space.joint_calls) != found
    # a candidate neither screening nor its single fit calls strong evidence is not fitted jointly
    table[frozenset(["mismatch", "cable"])] = (75.0, -895.0)
    space = _FakeSpace(table, {})
    ranked = _cands(space, [("mismatch", -900.0), ("pressure", -12.0), ("cable", 4.7)])
    forward_selection([ranked[0]], ranked[0].fit, ranked, 2.3, space)
    assert space.joint_calls == [["pressure"]]


def test_a_nested_effect_is_replaced_by_its_richer_equivalent_once_another_is_in():
    """Random case 8: a string cable under a mismatch named ``tilt (= cable)`` (alone a stiffness
    is no evidence), then a spurious third effect made up for the stiffness. Once the mismatch is
    in, the cable in place of the tilt is tried; on strong evidence it replaces the tilt, and
    neither the tilt nor its family comes back."""
    from idmbench.diagnose.engine import forward_selection

    table = {frozenset(["tilt"]): (120.0, -500.0), frozenset(["cable"]): (119.0, -495.0),
             frozenset(["mismatch"]): (200.0, -300.0), frozenset(["aniso"]): (250.0, -100.0),
             frozenset(["tilt", "mismatch"]): (30.0, -1500.0), frozenset(["cable", "mismatch"]): (2.4, -2500.0),
             frozenset(["tilt", "mismatch", "aniso"]): (20.0, -1600.0),
             frozenset(["cable", "mismatch", "aniso"]): (2.39, -2492.0)}
    space = _FakeSpace(table, {})
    ranked = _cands(space, [("tilt", -500.0), ("cable", -495.0), ("mismatch", -300.0), ("aniso", -100.0)])
    ranked[0].equivalent_to = ["cable"]
    selected = [ranked[0]]
    final = forward_selection(selected, ranked[0].fit, ranked, 2.3, space)
    assert [c.name for c in selected] == ["cable", "mismatch"] and final.rms == 2.4
    assert "in place of tilt" in selected[0].evidence and all(c.fit is final for c in selected)
    # weak evidence for the stiffness: the tilt stays (and aniso, strong, is added third)
    table[frozenset(["cable", "mismatch"])] = (29.0, -1505.0)
    table[frozenset(["cable", "mismatch", "aniso"])] = (19.9, -1603.0)
    ranked = _cands(space, [("tilt", -500.0), ("cable", -495.0), ("mismatch", -300.0), ("aniso", -100.0)])
    ranked[0].equivalent_to = ["cable"]
    selected = [ranked[0]]
    forward_selection(selected, ranked[0].fit, ranked, 2.3, space)
    assert [c.name for c in selected] == ["tilt", "mismatch", "aniso"]


def test_screening_fits_a_second_effect_from_the_current_joint_fit():
    """planar._ScreenJob: a 0.25 deg tilt under a per-actuator mismatch, screened from a current
    fit that has the mismatch: the tilt's own parameters alone cut what is left, the mismatch and
    d, k, c, mu held, and its BIC counts every parameter of the joint model."""
    from idmbench.diagnose.engine import _bic

    d, k = (1.0e-7, 0.93e-7, 1.06e-7), (1.0e7, 0.85e7, 1.1e7)
    stage = F.ForeignPlanar(d=d, k=k, tilt_deg=0.25, tilt_azimuth_deg=300.0, seed=11)
    p = PlanarParams()
    prob = P.PlanarProblem([P.prepare_planar(r, p.R) for r in F.plan_recordings(stage, _small_plan())], p.R)
    prob.weights = [1.0 / max(float(np.std(pr.pose)), 1e-9) / math.sqrt(pr.pose.size) for pr in prob.preps]
    model = P.PlanarModel(p.with_(d=d, k=k))
    res, sims = prob.residuals(model)
    current = P.PlanarFit(model, list(P._frees_of(("actuator_mismatch",))), res, sims, {}, ("actuator_mismatch",))
    name, f = P._ScreenJob(prob, current, {"planar_tilt": model})("planar_tilt")
    assert name == "planar_tilt" and f.effects == ("actuator_mismatch", "planar_tilt")
    assert f.free == list(P._frees_of(("actuator_mismatch", "planar_tilt")))
    assert f.model.params == model.params  # the rest held
    assert f.rms < 0.3 * current.rms
    tilt = P.CANDIDATES["planar_tilt"].report(f.model)
    assert tilt["angle_deg"] == pytest.approx(0.25, rel=0.2)
    assert abs((tilt["uphill_azimuth_deg"] - 300.0 + 180.0) % 360.0 - 180.0) < 15.0
    n_eff = P._n_eff(res)
    assert _bic(f, n_eff, len(f.free), prob.weights) < _bic(current, n_eff, len(current.free), prob.weights) - 10
