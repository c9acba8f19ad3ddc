from pathlib import Path

import pytest

from idmbench.model.profile import DeviceProfile, ProfileError, load_profile, parse_profile

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_profiles_load():
    for p in (ROOT / "configs" / "devices").glob("*.toml"):
        load_profile(p)


def test_nominal_profile_is_the_default():
    assert load_profile(ROOT / "configs/devices/nominal.toml").plant == DeviceProfile().plant
    assert load_profile(ROOT / "configs/devices/nominal.toml").sensor == DeviceProfile().sensor


def test_partial_profile_takes_defaults_for_the_rest():
    p = parse_profile("[plant]\nk = 2e7\n")
    assert p.plant.k == 2e7 and p.plant.c == 200.0 and p.sensor == DeviceProfile().sensor


@pytest.mark.parametrize(
    "text, key",
    [("[plant]\nk = -1", "[plant] k"), ("[plant]\nkay = 1", "[plant] kay"), ("[sensor]\noptics_n = 100", "[sensor] optics_n"),
     ("[sensor]\nseed = 1.5", "[sensor] seed"), ("[nonsense]\na = 1", "[nonsense]"), ("[plant]\nmu = 'x'", "[plant] mu"),
     ("[faults]\nbeam_block_at_s = -1", "[faults] beam_block_at_s"), ("not toml [", "TOML")],
)
def test_malformed_profile_names_the_key(text, key):
    with pytest.raises(ProfileError) as e:
        parse_profile(text)
    assert key in str(e.value)


@pytest.mark.parametrize("text,msg", [
    ('[stage]\nkind = "planar"\n[effects.tilt]\nangle_deg = 0.5\n', "acts on the linear bench's slider"),
    ('[effects.planar_tilt]\nangle_deg = 0.5\n', "acts on the planar stage"),
    ('[camera]\nwidth = 256\n', "only for a planar stage"),
    ('[stage]\nkind = "spherical"\n', "[stage] kind: must be one of linear, planar"),
    ('[stage]\nkind = "planar"\n[planar]\nk = [1e7, 1e7]\n', "[planar] k"),
])
def test_stage_mismatches_are_refused_naming_the_table(text, msg):
    with pytest.raises(ProfileError) as err:
        parse_profile(text)
    assert msg in str(err.value)


def test_a_planar_profile_takes_planar_effects_and_drive_effects():
    prof = parse_profile('[stage]\nkind = "planar"\n[effects.planar_tilt]\nangle_deg = 0.5\n[effects.creep]\nrate = 0.02\n')
    params, force, moment = prof.effects.planar_plant(prof.planar)
    assert prof.is_planar and abs(force[0]) + abs(force[1]) > 0 and moment == 0.0
