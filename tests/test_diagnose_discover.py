"""A term outside the library, found from the residual (idmbench/diagnose/discover.py).

The sparse regression is checked on synthetic columns (against PySINDy's STLSQ where the two
must agree); the estimate of a wavelength from per-slip forces on synthetic slips; the whole
discovery on recordings of the independent simulator (tests/foreign_sim.py: a friction
coefficient varying along the guide) and of our emulator (its floor_vibration, a sinusoid the
interferometer sees, kept out of the library on purpose), through ``diagnose``, its JSON and
its report.
"""

import math

import numpy as np
import pytest

from foreign_sim import ForeignBench, drive_codes, record
from idmbench.diagnose import discover as D
from idmbench.diagnose.engine import _floor, diagnose
from idmbench.diagnose.report import markdown
from idmbench.experiment.characterize import PLAN
from idmbench.experiment.plan import record_on_model
from idmbench.ident.prepare import prepare_all
from idmbench.model.params import PlantParams
from idmbench.model.profile import parse_profile


def gram(a, y):
    return a.T @ a, a.T @ y, float(y @ y)


def test_stlsq_agrees_with_pysindy_where_plain_stlsq_is_right():
    ps = pytest.importorskip("pysindy")
    rng = np.random.default_rng(1)
    q, _ = np.linalg.qr(rng.standard_normal((400, 8)))  # orthonormal columns
    truth = np.array([0.0, 3.0, 0.0, 0.0, -1.5, 0.0, 0.0, 0.4])
    y = q @ truth + 0.01 * rng.standard_normal(400)
    g, b, rr = gram(q, y)
    thr = 0.2
    coef, active = D.stlsq(g, b, {i: np.array([i]) for i in range(8)}, np.zeros(0, int), thr / math.sqrt(rr), rr)
    opt = ps.STLSQ(threshold=thr, alpha=0.0).fit(q, y)
    ref = np.asarray(opt.coef_).ravel()
    assert active == {1, 4, 7}
    assert np.allclose(coef, ref, atol=1e-9)


def test_stlsq_keeps_the_true_term_among_collinear_ones():
    # four columns that nearly repeat one another (like const, x, t, drive: all lengthen the
    # steps) and the true one, correlated with them: one term at a time survives
    rng = np.random.default_rng(2)
    base = rng.standard_normal(600)
    cols = [base + 0.05 * rng.standard_normal(600) for _ in range(4)]
    true = 0.6 * base + rng.standard_normal(600)
    a = np.stack(cols + [true], axis=1)
    y = 2.0 * true + 0.05 * rng.standard_normal(600)
    g, b, rr = gram(a, y)
    coef, active = D.stlsq(g, b, {i: np.array([i]) for i in range(5)}, np.zeros(0, int), 0.05, rr)
    assert active == {4}
    assert coef[4] == pytest.approx(2.0, rel=0.01)


def test_wavelength_of_a_force_and_of_a_friction_from_per_slip_estimates():
    rng = np.random.default_rng(3)
    x = np.concatenate([np.arange(150) * 1.1e-6, np.arange(150)[::-1] * 1.1e-6])
    d = np.concatenate([np.ones(150), -np.ones(150)])
    noise = 0.002 * rng.standard_normal(300)
    det = {"x_m": x, "dir": d, "force_n": 0.01 * np.sin(2 * np.pi * x / 8e-6) + noise, "sigma_n": np.full(300, 0.002)}
    fric = dict(det, force_n=-d * 0.03 * np.sin(2 * np.pi * x / 13e-6) + noise)
    assert D.wavelengths_from(det)["force"] == pytest.approx(8e-6, rel=0.01)
    assert D.wavelengths_from(fric)["friction"] == pytest.approx(13e-6, rel=0.01)


def foreign_short_set(bench):
    """A piezo step, forward and backward sawtooths, forward then back over ~70 um."""
    out = [record(bench, "piezo", drive_codes("square", 100, 20, 0.5, 2, 0.0), {"name": "rig-step"})]
    for name, duty in (("fwd-100V-300Hz", 0.95), ("bwd-100V-300Hz", 0.05)):
        out.append(record(bench, "idm", drive_codes("sawtooth", 100, 300, duty, 40, 0.005), {"name": name}))
    codes = np.concatenate([drive_codes("sawtooth", 100, 600, 0.95, 60, 0.0),
                            drive_codes("sawtooth", 100, 600, 0.05, 60, 0.005)])
    out.append(record(bench, "idm", codes, {"name": "fwd-then-bwd"}))
    return out


def weights_for(preps, params):
    sim = D.Simulator(preps)
    floor = _floor(preps)
    r0 = sim.residuals(D.Model(params, []))
    return [1.0 / max(float(np.sqrt(np.mean(r * r))), floor) / math.sqrt(len(r)) for r in r0], floor


def test_friction_varying_along_the_guide_is_discovered_with_its_wavelength():
    # mu(x) = mu (1 + 0.1 sin(2 pi x / 10 um)): no library member varies along the guide. The
    # nominal values (what a refit gives, tested elsewhere) are the start; k, c, d, mu stay free
    nuisance = dict(k=1.04e7, c=195.0, mu=0.31)
    preps = prepare_all(foreign_short_set(ForeignBench(**nuisance, effects={"guide_waviness": {"a": 0.1, "lambda_m": 10e-6}})))
    params = PlantParams(**nuisance)
    w, floor = weights_for(preps, params)
    d = D.discover(preps, params, w, floor)
    assert d.found, d.notes
    assert [t.kinds for t in d.terms] == [("mu_sin_x", "mu_cos_x")]
    t = d.terms[0]
    assert t.in_library is None and t.as_json()["library"] == "not in the library"
    assert t.scale == pytest.approx(10e-6, rel=0.01)
    amp, phase = t.coefs
    assert amp == pytest.approx(0.1, rel=0.05) and abs(phase) < 0.1
    assert t.equation.startswith("mu(x) = mu (1 + 0.09") and "9.99" in t.equation and " um " in t.equation
    assert d.rms_after_m < 1.5 * floor < 0.1 * d.rms_before_m
    assert d.cv_ratio < 0.5  # held out: a recording the coefficients were not fitted on
    assert d.params.mu == pytest.approx(0.31, rel=0.01)
    assert "[not in the library]" in d.summary() and "held-out" in d.summary()


def emulator_set(profile_text):
    plan = tuple(e for e in PLAN if e.name in ("piezo-small-steps", "idm-long-fwd", "idm-long-bwd"))
    return record_on_model(parse_profile(profile_text), plan)


def test_floor_vibration_outside_the_library_is_discovered_through_diagnose():
    recs = emulator_set("[plant]\nk = 1.05e7\nmu = 0.31\n[effects.floor_vibration]\namplitude_m = 2e-8\nfreq_hz = 47.0\n")
    d = diagnose(recs, library=())  # no candidate can explain: the discovery runs
    j = d.as_json()
    assert j["verdict"] == "unexplained"
    disc = j["discovered"]
    assert disc["found"], disc["notes"]
    (term,) = disc["terms"]
    assert term["side"] == "sensor" and term["library"] == "not in the library"
    assert term["scale"] == pytest.approx(47.0, rel=1e-3)
    assert term["coefs"][0] == pytest.approx(2e-8, rel=0.05)
    assert disc["rms_after_m"] < 1.5 * j["noise_floor_m"]
    text = markdown(d, [])
    assert "## Discovered outside the library" in text and "47" in text


def test_a_bench_without_missing_physics_discovers_nothing():
    recs = emulator_set("[plant]\nk = 1.05e7\nmu = 0.31\n")
    preps = prepare_all(recs)
    params = PlantParams(k=1.05e7, mu=0.31)
    w, floor = weights_for(preps, params)
    d = D.discover(preps, params, w, floor)
    assert not d.found and d.terms == [] and d.rms_after_m == d.rms_before_m
