"""Scripted sessions: the CI smoke session with JUnit output, failures, errors, dry runs."""

import json
import xml.etree.ElementTree as ET

import pytest

from conftest import ROOT, run_cli


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_smoke_session_passes_with_junit_and_manifest(tmp_path):
    junit, out = tmp_path / "smoke.xml", tmp_path / "out"
    r = run_cli("session", "run", ROOT / "configs/sessions/smoke.toml", "--junit", junit, "--out", out)
    assert r.returncode == 0, r.stderr
    suite = ET.parse(junit).getroot()
    assert suite.tag == "testsuite" and suite.get("tests") == "4" and suite.get("failures") == "0" and suite.get("errors") == "0"
    assert [c.get("name") for c in suite.iter("testcase")] == ["forward", "backward", "model-forward", "piezo-step"]
    man = json.loads((out / "manifest.json").read_text())
    assert man["passed"] and man["device"]["name"] == "firmware_sim" and man["versions"]["idmbench"]
    for step in man["steps"]:
        assert step["status"] == "passed" and (out / step["result"]["out"].split("/")[-1]).exists()
        assert step["command"][0] == "idmbench" and "--json" in step["command"]


def test_failed_expectation_is_a_failure_and_a_fault_is_an_error(tmp_path):
    s = write(tmp_path, f'''
name = "mixed"
[[step]]
name = "too-demanding"
do = "sim"
args = {{ cycles = 5 }}
expect = {{ mean_step_m = [5e-6, 6e-6] }}
[[step]]
name = "blocked-beam"
do = "run"
args = {{ cycles = 40, device = "{ROOT / 'configs/devices/beam-block.toml'}" }}
[[step]]
name = "fine"
do = "sim"
args = {{ cycles = 5 }}
expect = {{ "faults" = [], cycles = 5 }}
''')
    junit = tmp_path / "j.xml"
    r = run_cli("session", "run", s, "--junit", junit, "--out", tmp_path / "o")
    assert r.returncode == 1 and "2 of 3 steps did not pass" in r.stderr
    cases = {c.get("name"): c for c in ET.parse(junit).getroot().iter("testcase")}
    assert cases["too-demanding"].find("failure") is not None and "outside" in cases["too-demanding"].find("failure").get("message")
    assert cases["blocked-beam"].find("error") is not None and "tick 400" in cases["blocked-beam"].find("error").get("message")
    assert cases["fine"].find("failure") is None and cases["fine"].find("error") is None
    assert (tmp_path / "o" / "02-blocked-beam.csv.partial").exists()  # a fault keeps its data in the session folder


@pytest.mark.parametrize(
    "body, msg",
    [('[[step]]\ndo = "fly"\n', "do must be one of"),
     ('[[step]]\ndo = "run"\nargs = { ampp = 3 }\n', "no option --ampp"),
     ('[[step]]\ndo = "run"\nargs = { duty = 1.5 }\n', "duty"),
     ('[[step]]\ndo = "run"\nargs = { amp = 80 }\n', "safety limit 60 V"),
     ('[[step]]\ndo = "run"\nexpect = { samples = [5, 1] }\n', "min <= max"),
     ("name = 'x'\n", "at least one"), ("[[step]\n", "TOML")],
)
def test_bad_session_files_are_refused_before_anything_runs(tmp_path, body, msg):
    s = write(tmp_path, "limits = { max_amp_v = 60 }\n" + body if "limits" not in body and "TOML" not in msg else body)
    r = run_cli("session", "run", s, "--out", tmp_path / "o")
    assert r.returncode == 1 and msg in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_dry_run_validates_and_touches_nothing(tmp_path):
    r = run_cli("session", "run", ROOT / "configs/sessions/smoke.toml", "--dry-run", "--out", tmp_path / "o")
    assert r.returncode == 0 and "4 steps valid" in r.stderr
    assert not (tmp_path / "o").exists()


def test_planar_session_validates_every_step_in_a_dry_run():
    r = run_cli("session", "run", ROOT / "configs/sessions/planar.toml", "--dry-run", "--json")
    assert r.returncode == 0, r.stderr
    obj = json.loads(r.stdout)
    assert obj["valid"] and obj["steps"] == ["experiment-1", "rotation-cw", "direction-150-model", "balance-plus-x"]
