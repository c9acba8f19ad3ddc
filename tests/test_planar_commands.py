"""The planar stage's own commands: voltage balancing and the thesis programme report."""

import json

import numpy as np
import pytest

from conftest import run_cli
from idmbench.experiment.balance import ideal_pushes, signed_spec
from idmbench.model.planar_params import PlanarParams


def test_ideal_pushes_give_the_requested_wrench():
    p = PlanarParams()
    t = np.array(p.tangents(0.0)).T
    for deg in (0, 45, 90, 200):
        s = ideal_pushes(p, deg)
        assert np.allclose(t @ s, [np.cos(np.radians(deg)), np.sin(np.radians(deg))]) and abs(np.dot(p.r, s)) < 1e-12
    assert np.allclose(ideal_pushes(p, 0) / ideal_pushes(p, 0)[0], [1, -0.5, -0.5])  # pure +x: 1 : 1/2 : 1/2
    spec = signed_spec(np.array([100.0, -50.0, 0.2]), freq_hz=300, duty=0.95, cycles=3)
    assert [c.wave for c in spec.channels] == ["sawtooth", "sawtooth", "off"]
    assert spec.channels[1].duty == pytest.approx(0.05) and spec.channels[1].amp_v == 50.0


def test_balance_corrects_mismatched_actuators_on_the_model(tmp_path):
    prof = tmp_path / "mismatch.toml"
    prof.write_text('[stage]\nkind = "planar"\n[planar]\nd = [1e-7, 0.85e-7, 1.1e-7]\n')
    out = tmp_path / "verify.csv"
    r = run_cli("balance", "+y", "--model", "--device", prof, "--verify-cycles", "20", "--out", out, "--json")
    assert r.returncode == 0, r.stderr
    o = json.loads(r.stdout)
    start, bal = o["start_per_cycle"], o["per_cycle"]
    assert abs(start["across_m"]) > 5e-8 and abs(bal["across_m"]) < abs(start["across_m"]) / 10
    assert abs(bal["dtheta_rad"]) < abs(start["dtheta_rad"]) / 10 and abs(bal["heading_deg"] - 90) < 0.5
    assert max(abs(a) for a in o["amps_v"]) == pytest.approx(100.0)
    assert abs(o["verified"]["direction_deg"] - 90) < 0.5 and out.exists()


def test_balance_refuses_a_bad_direction_in_one_line():
    r = run_cli("balance", "north", "--model")
    assert r.returncode == 1 and "direction 'north'" in r.stderr and "Traceback" not in r.stderr


def test_thesis_planar_report(tmp_path):
    r = run_cli("thesis", "planar", "--out", tmp_path, "--long-s", "0.1", "--json")
    assert r.returncode == 0, r.stderr
    o = json.loads(r.stdout)
    headings = sorted(d["heading_deg"] for d in o["directions"])
    assert np.allclose(np.diff(headings), 60.0, atol=0.05)  # conclusion 3: six directions 60 deg apart
    aligned, raw = o["edges"]
    assert abs(aligned["heading_deg"] - 90) < 0.05 and abs(raw["heading_deg"] - 90) > 1.0
    assert abs(aligned["dtheta_deg"]) < abs(raw["dtheta_deg"]) / 20
    volts = [v["dtheta_deg"] for v in o["rotation_vs_voltage"]]
    assert all(abs(a) < abs(b) for a, b in zip(volts, volts[1:]))  # conclusion 1: more voltage, faster
    exp1 = o["rows"][0]
    assert exp1["thesis"]["dy_m"] == pytest.approx(0.3e-6) and exp1["model"]["dy_m"] > 1e-6 and exp1["why"]
    report = (tmp_path / "report.md").read_text()
    assert "| experiment 1" in report and "fig3_4.png" in report
    for f in o["figures"]:
        assert (tmp_path / f).stat().st_size > 5_000
