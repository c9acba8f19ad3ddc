"""System identification (idmbench.ident, ``idmbench identify``): accuracy, thesis method, bad input.

Recordings come from the host model of the emulator (the same code the emulator runs) with
true parameters that differ from the defaults; the estimator gets only the recordings (and
the nominal model for M, m, g and the amplifier), never the profile that made them.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import run_cli
from idmbench.ident import IdentificationError, identify, load_model, load_recordings, write_model
from idmbench.ident.experiments import PLAN, record_on_model
from idmbench.ident.rig import simulate_rig
from idmbench.ident.stats import covariance
from idmbench.ident.thesis import backward_difference_bias, thesis_identify
from idmbench.model.drive import codes_to_volts, da_codes
from idmbench.model.params import PlantParams
from idmbench.model.plant import Plant, simulate
from idmbench.model.profile import DeviceProfile, SensorConfig, load_profile
from idmbench.model.sensor import LaserSensor, counts_to_m
from idmbench.recording import Recording, write_recording

FS = 20_000
NOMINAL = PlantParams()
BOUNDS = {"k": 0.01, "c": 0.03, "d": 0.01, "mu": 0.02}  # the proof bounds, relative

TRUE_SETS = [
    PlantParams(k=0.7e7, c=120.0, d=0.08e-6, mu=0.20),
    PlantParams(k=1.5e7, c=300.0, d=0.12e-6, mu=0.40),
    PlantParams(k=1.2e7, c=160.0, d=0.09e-6, mu=0.27),
    PlantParams(k=0.85e7, c=280.0, d=0.115e-6, mu=0.33),
]

_cache: dict = {}


def plan_recordings(true: PlantParams, seed: int = 1) -> list[Recording]:
    """The identification plan recorded on an emulated bench with plant ``true``, default sensor."""
    key = (true, seed)
    if key not in _cache:
        _cache[key] = record_on_model(DeviceProfile(plant=true, sensor=SensorConfig(noise_m=2e-9, seed=seed)))
    return _cache[key]


def _copy(r: Recording, **kw) -> Recording:
    d = dict(meta=dict(r.meta), t_s=r.t_s.copy(), drive_v=r.drive_v.copy(), x_m=r.x_m.copy(),
             extra={k: v.copy() for k, v in r.extra.items()}, name=r.name)
    d.update(kw)
    return Recording(**d)


def _rel(a: float, b: float) -> float:
    return abs(a / b - 1.0)


# ---------------------------------------------------------------------------------------
# the rig model used by the output-error fit is exact
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("true", [NOMINAL, TRUE_SETS[0], TRUE_SETS[1]])
def test_rig_state_space_matches_the_plant_piezo_setup(true):
    for ex in PLAN[:3]:
        v = codes_to_volts(da_codes(ex.spec))
        x_plant = simulate(true, v, "piezo")
        x_lin = simulate_rig(true.k, true.c, true.d, true.m, true.amp_cutoff_hz, FS, v)
        assert np.max(np.abs(x_plant - x_lin)) < 1e-12
        assert np.ptp(x_plant) > 5e-6  # and the comparison is not trivial


# ---------------------------------------------------------------------------------------
# accuracy on emulator recordings (the proof)
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("true", TRUE_SETS, ids=lambda p: f"k{p.k:.3g}-c{p.c:g}-d{p.d:.3g}-mu{p.mu:g}")
def test_identify_recovers_non_default_parameters(true):
    res = identify(plan_recordings(true))
    assert set(res.params) == {"k", "c", "d", "mu"}
    for name, bound in BOUNDS.items():
        t = getattr(true, name)
        assert t != getattr(NOMINAL, name)
        assert _rel(res.params[name], t) < bound, (name, res.params[name], t)
        # and the stderr describes the error (|z| < 5 for a calibrated stderr)
        assert abs(res.params[name] - t) < 5 * res.stderr[name], (name, res.params[name], t, res.stderr[name])
    # a correct model leaves only the measurement noise: 2 nm noise + quantisation ~ 2.45 nm
    assert res.fit_rms_m < 1.15 * res.noise_floor_m
    assert 2.2e-9 < res.noise_floor_m < 2.7e-9
    rig = res.modes["rig"]
    assert math.isclose(rig["omega_n_rad_s"], math.sqrt(true.k / true.m), rel_tol=1e-3)
    assert math.isclose(rig["zeta"], true.c / (2 * math.sqrt(true.k * true.m)), rel_tol=1e-3)
    idm = res.modes["idm"]
    assert math.isclose(idm["zeta"], true.c / 2 * math.sqrt((true.M + true.m) / (true.k * true.M * true.m)),
                        rel_tol=1e-3)
    assert not res.warnings


def test_thesis_method_lands_far_off_and_why():
    true = TRUE_SETS[2]
    res = identify(plan_recordings(true))
    th = res.thesis
    assert th["method"].startswith("eq. 2.17/2.18")
    # negative damping and a k several % high, as the backward-difference analysis predicts ...
    assert th["c"] < 0 and th["zeta_rig"] < 0
    assert th["k"] > 1.03 * true.k
    pred = backward_difference_bias(true.k, true.c, true.m, FS)
    assert pred["c"] < 0 and pred["k"] > true.k
    assert abs(th["c"] - pred["c"]) < 0.3 * abs(pred["c"])
    assert 0.6 < pred["omega_dt_rad"] < 0.9
    # ... while the refined fit on the same data is right
    assert _rel(res.params["c"], true.c) < 1e-3
    assert "omega_n*dt" in th["why"]


def test_thesis_regression_is_exact_on_data_that_obey_eq_2_17():
    """The bias is the model, not the code: data generated by eq. 2.17 itself are recovered."""
    m, k, c, d = 0.05, 1.1e7, 180.0, 1e-7
    dt = 1.0 / FS
    v = np.repeat([0.0, 60.0, 0.0, 90.0, 30.0, 0.0], 400)
    vin = np.concatenate([[v[0]], v[:-1]])  # the voltage acting up to t_i
    u = d * vin
    x = np.zeros(len(v))
    a_c, a_k = c * dt / m, k * dt * dt / m
    for i in range(2, len(v)):
        # (x_i - 2x_{i-1} + x_{i-2}) + a_c (x_i - x_{i-1} - u_i + u_{i-1}) + a_k (x_i - u_i) = 0
        x[i] = (2 * x[i - 1] - x[i - 2] + a_c * (x[i - 1] + u[i] - u[i - 1]) + a_k * u[i]) / (1 + a_c + a_k)
    th = thesis_identify([(x, v)], m, FS, settle=100)
    assert _rel(th.d, d) < 1e-6
    assert _rel(th.batch_k, k) < 1e-6 and _rel(th.batch_c, c) < 1e-6
    assert _rel(th.k, k) < 1e-4 and _rel(th.c, c) < 1e-4  # WRLS, forgetting 0.99


# ---------------------------------------------------------------------------------------
# recordings from another tool
# ---------------------------------------------------------------------------------------
def _foreign(true, setup, v, name, rest_v=0.0, optics=256, noise=1.5e-9, seed=11):
    """Recorded by 'another tool': its own DA resolution, optics, laser zero, no metadata but setup."""
    plant = Plant(true, setup)
    if rest_v:
        # reach rest at rest_v by its own slow linear ramp and a pause (not the estimator's ramp)
        plant.run(np.concatenate([np.linspace(0.0, rest_v, 1500), np.full(600, rest_v)]))
    x = plant.run(v)
    counts = LaserSensor(optics, noise, seed).counts(x)
    x_m = counts_to_m(counts, optics) - 1.7e-7  # its own laser zero (not a whole count)
    n = len(v)
    return Recording(meta={"setup": setup}, t_s=np.arange(n) / FS, drive_v=np.round(v, 4), x_m=x_m, name=name)


def test_foreign_recordings_with_any_drive_resolution(tmp_path):
    true = PlantParams(k=1.3e7, c=230.0, d=0.105e-6, mu=0.31)
    t = np.arange(6000) / FS
    steps = np.repeat([20.0, 55.5, 20.0, 80.25, 35.1, 20.0], 1000)  # 0.1 mV DAC, starts at rest at 20 V
    tri = 10 + 80 * np.abs(((t * 37.0) % 1.0) * 2 - 1)  # unquantised triangle, starts at 90 V
    ph = (np.arange(3000) * 310 / FS) % 1.0
    fwd = np.concatenate([np.where(ph < 0.93, 90 * ph / 0.93, 90 * (1 - ph) / 0.07), np.zeros(200)])
    bwd = np.concatenate([np.where(ph < 0.07, 90 * ph / 0.07, 90 * (1 - ph) / 0.93), np.zeros(200)])
    late = bwd[1500:]  # an IDM run that starts at rest at ~73 V, mid-ramp
    recs = [_foreign(true, "piezo", steps, "ext-steps", rest_v=20.0),
            _foreign(true, "piezo", tri, "ext-tri", rest_v=float(tri[0])),
            _foreign(true, "idm", fwd, "ext-fwd"),
            _foreign(true, "idm", bwd, "ext-bwd"),
            _foreign(true, "idm", late, "ext-late", rest_v=float(late[0]))]
    for r in recs:  # through the CSV format: the file is what another tool would hand over
        write_recording(tmp_path / f"{r.name}.csv", r)
    res = identify(load_recordings([tmp_path]))
    for name, bound in BOUNDS.items():
        assert _rel(res.params[name], getattr(true, name)) < bound, name
    by_name = {r["name"]: r for r in res.recordings}
    assert by_name["ext-steps"]["drive"] == "volts as given"
    assert abs(by_name["ext-steps"]["v_init_v"] - 20.0) < 0.5
    assert by_name["ext-late"]["initial_state"] == f"rest at {np.round(late[0], 4):g} V"
    assert by_name["ext-fwd"]["initial_state"] == "rest at 0 V"
    assert res.quantisation_rms_m is not None and math.isclose(res.quantisation_rms_m,
                                                               632.99135e-9 / 256 * 0.9997288 / math.sqrt(12))


def test_keys_only_for_what_the_recordings_determine():
    recs = plan_recordings(TRUE_SETS[0])
    piezo = [r for r in recs if r.setup == "piezo"]
    idm = [r for r in recs if r.setup == "idm"]
    rp = identify(piezo).as_json()
    assert set(rp["params"]) == set(rp["stderr"]) == {"k", "c", "d"}
    assert rp["thesis"] is not None and "mu" in rp["fixed"]
    ri = identify(idm, NOMINAL).as_json()
    assert set(ri["params"]) == set(ri["stderr"]) == {"mu"}
    assert ri["thesis"] is None
    assert ri["fixed"]["k"] == NOMINAL.k  # k, c, d from the model ...
    assert any("conditional" in w for w in ri["warnings"])
    # ... which are wrong here (true k, c, d differ): the fit cannot hide that
    assert any("does not explain" in w for w in ri["warnings"])
    for obj in (rp, ri):
        for key in ("params", "stderr", "stderr_white", "ci95", "method", "fit_rms_m", "noise_floor_m",
                    "quantisation_rms_m", "modes", "recordings", "warnings"):
            assert key in obj
        json.dumps(obj)


def test_hac_stderr_follows_correlated_residuals():
    rng = np.random.default_rng(3)
    n = 20000
    e = np.zeros(n)
    w = rng.standard_normal(n)
    for i in range(1, n):
        e[i] = 0.9 * e[i - 1] + w[i]  # AR(1): the variance of a mean is (1+rho)/(1-rho) = 19 x
    jac = np.ones((n, 1))
    white, hac = covariance(jac, e - e.mean(), [(0, n)], max_lag=50)
    ratio = math.sqrt(hac[0, 0] / white[0, 0])
    assert 3.0 < ratio < 4.6  # sqrt(19) = 4.36; Bartlett at lag 50 is a little below
    white, hac = covariance(jac, w - w.mean(), [(0, n)], max_lag=50)
    assert 0.8 < math.sqrt(hac[0, 0] / white[0, 0]) < 1.2


# ---------------------------------------------------------------------------------------
# bad input: "not identifiable: ..." instead of a wrong number
# ---------------------------------------------------------------------------------------
def _bad_cases():
    recs = plan_recordings(TRUE_SETS[2])
    step, tri = recs[0], recs[1]
    fwd = recs[3]
    n = 150
    short = _copy(step, t_s=step.t_s[:n], drive_v=step.drive_v[:n], x_m=step.x_m[:n],
                  extra={k: v[:n] for k, v in step.extra.items()})
    const = _copy(step, extra={})
    const.drive_v[:] = 40.0
    clip_v = _copy(tri, extra={})
    clip_v.drive_v = np.minimum(clip_v.drive_v, 80.0)
    clip_x = _copy(tri)
    clip_x.x_m = np.minimum(clip_x.x_m, 0.7 * clip_x.x_m.max())
    over = _copy(tri, extra={})
    over.drive_v = over.drive_v * 1.2
    other_fs = _copy(step)
    other_fs.meta["fs_hz"] = "10000"
    other_fs.t_s = np.arange(len(step)) / 1e4
    gap = _copy(step)
    gap.t_s[3000:] += 1.0 / FS
    noise = _copy(step)
    noise.x_m = np.random.default_rng(1).normal(0.0, 2e-9, len(step))
    reversed_ = _copy(step)
    reversed_.x_m = -reversed_.x_m
    stuck = _copy(fwd)
    stuck.x_m = np.rint(np.random.default_rng(2).normal(0.0, 2e-9, len(fwd)) / 4.94e-9) * 4.94e-9
    frozen = _copy(fwd)
    frozen.x_m[1500:] = frozen.x_m[1500]
    t = np.arange(8000) / FS
    smooth_v = 50 * (1 - np.cos(2 * np.pi * 5 * t))  # no steps, no edges: the resonance is not excited
    smooth_x = counts_to_m(LaserSensor(128, 2e-9, 1).counts(Plant(TRUE_SETS[2], "piezo").run(smooth_v)), 128)
    smooth = Recording(meta={"setup": "piezo"}, t_s=t, drive_v=smooth_v, x_m=smooth_x, name="smooth")
    return {
        "too short": ([short], "too short: 150 samples"),
        "no excitation": ([const], "no excitation: drive_v is constant"),
        "clipped drive": ([clip_v], "saturated: drive_v is flat at 80 V"),
        "clipped position": ([clip_x], "saturated: x_m"),
        "drive beyond the amplifier": ([over], "saturated: drive_v spans 0..120 V"),
        "mixed fs_hz": ([other_fs, tri], "inconsistent: mixed fs_hz"),
        "uneven t_s": ([gap], "inconsistent: t_s is not evenly spaced"),
        "position not responding": ([noise], "does not respond to the drive"),
        "position reversed": ([reversed_], "moves against the drive"),
        "slider never slips": ([stuck], "did not move"),
        "frozen sensor": ([frozen], "saturated: x_m stays exactly"),
        "resonance not excited": ([smooth], "do not excite the rig's resonance"),
    }


@pytest.mark.parametrize("case", [
    "too short", "no excitation", "clipped drive", "clipped position", "drive beyond the amplifier",
    "mixed fs_hz", "uneven t_s", "position not responding", "position reversed", "slider never slips",
    "frozen sensor", "resonance not excited"])
def test_bad_input_is_not_identifiable(case):
    recs, fragment = _bad_cases()[case]
    with pytest.raises(IdentificationError) as ei:
        identify(recs)
    msg = str(ei.value)
    assert msg.startswith("not identifiable: ")
    assert fragment in msg
    assert "\n" not in msg


def test_noise_free_sensor_is_not_mistaken_for_a_frozen_one():
    prof = DeviceProfile(plant=TRUE_SETS[2], sensor=SensorConfig(noise_m=0.0))
    res = identify(record_on_model(prof))
    for name, bound in BOUNDS.items():
        assert _rel(res.params[name], getattr(TRUE_SETS[2], name)) < bound
    assert not res.warnings  # the rms is compared with the quantisation, not the flat holds


# ---------------------------------------------------------------------------------------
# model files
# ---------------------------------------------------------------------------------------
def test_model_file_round_trip_and_device_profiles_as_models(tmp_path):
    res = identify(plan_recordings(TRUE_SETS[0]))
    path = write_model(tmp_path / "model.toml", res, ["a", "b"])
    back = load_model(path)
    assert back == res.model
    assert load_profile(path).plant == res.model  # a valid device profile too (sim --device)
    assert load_model("configs/devices/nominal.toml") == NOMINAL
    odd = tmp_path / "odd.toml"
    odd.write_text("[plant]\nM = 0.3\nm = 0.04\n")
    assert load_model(odd) == NOMINAL.with_(M=0.3, m=0.04)


# ---------------------------------------------------------------------------------------
# the command line
# ---------------------------------------------------------------------------------------
def test_cli_identify_folder_json_and_model_out(tmp_path):
    true = TRUE_SETS[3]
    folder = tmp_path / "recs"
    for r in plan_recordings(true):
        write_recording(folder / f"{r.name}.csv", r)
    out = tmp_path / "model.toml"
    p = run_cli("identify", folder, "--json", "--out", out)
    assert p.returncode == 0, p.stderr
    obj = json.loads(p.stdout)
    for name, bound in BOUNDS.items():
        assert _rel(obj["params"][name], getattr(true, name)) < bound
        assert obj["stderr"][name] > 0
    assert "output-error" in obj["method"] and obj["fit_rms_m"] < 3e-9
    assert obj["thesis"]["c"] < 0
    assert len(obj["recordings"]) == len(PLAN)
    assert load_model(out).k == pytest.approx(obj["params"]["k"])
    # the table for people, and the model file accepted back via --model
    p = run_cli("identify", *sorted(folder.glob("idm-*.csv")), "--model", out)
    assert p.returncode == 0, p.stderr
    assert "mu" in p.stdout and "identify" in p.stdout


def test_cli_bad_recording_one_line_exit_1(tmp_path):
    r = plan_recordings(TRUE_SETS[0])[0]
    n = 120
    short = _copy(r, t_s=r.t_s[:n], drive_v=r.drive_v[:n], x_m=r.x_m[:n], extra={})
    write_recording(tmp_path / "short.csv", short)
    p = run_cli("identify", tmp_path / "short.csv")
    assert p.returncode == 1
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "not identifiable: short: too short" in lines[0]
    assert "Traceback" not in p.stderr


def test_cli_runs_the_experiments_on_the_auto_spawned_emulator(tmp_path):
    true = PlantParams(k=1.4e7, c=130.0, d=0.085e-6, mu=0.36)
    dev = tmp_path / "bench.toml"
    dev.write_text("[plant]\nk = 1.4e7\nc = 130.0\nd = 0.085e-6\nmu = 0.36\n")
    saved = tmp_path / "runs"
    p = run_cli("identify", "--device", dev, "--save-dir", saved, "--json")
    assert p.returncode == 0, p.stderr
    obj = json.loads(p.stdout)
    for name, bound in BOUNDS.items():
        assert _rel(obj["params"][name], getattr(true, name)) < bound
    files = sorted(saved.glob("*.csv"))
    assert len(files) == len(PLAN) and obj["saved"] == str(saved)
    # what was saved is what was identified: the same result from the files alone
    again = identify(load_recordings([saved]))
    assert again.params["mu"] == pytest.approx(obj["params"]["mu"], rel=1e-9)


def test_cli_refuses_bench_options_with_recordings(tmp_path):
    p = run_cli("identify", tmp_path, "--port", "socket://127.0.0.1:1")
    assert p.returncode == 1 and "only apply when no recordings" in p.stderr


def test_blas_thread_limit_is_restored():
    from idmbench.ident._blas import _controls, single_threaded_blas

    if not _controls():
        pytest.skip("no OpenBLAS loaded")
    before = [get() for get, _ in _controls()]
    with single_threaded_blas():
        assert all(get() == 1 for get, _ in _controls())
    assert [get() for get, _ in _controls()] == before


def test_hac_meat_from_window_sums_equals_the_sum_over_lags():
    """stats._bartlett_meat (one product of window sums) is the Bartlett sum lag by lag, whatever
    the segment lengths (shorter than the bandwidth, a single row)."""
    from idmbench.ident.stats import _bartlett_meat

    rng = np.random.default_rng(1)
    g = np.cumsum(rng.normal(size=(3000, 4)), axis=0) * np.array([1e-3, 1.0, 30.0, 1e4])
    segments, lag = [(0, 1200), (1200, 1230), (1230, 1231), (1231, 3000)], 50
    ref = np.zeros((4, 4))
    for a, b in segments:
        gs = g[a:b]
        ref += gs.T @ gs
        for ell in range(1, min(lag, b - a - 1) + 1):
            cross = gs[ell:].T @ gs[:-ell]
            ref += (1.0 - ell / (lag + 1.0)) * (cross + cross.T)
    got = _bartlett_meat(g, segments, lag)
    scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
    assert np.max(np.abs(got - ref) / scale) < 1e-12
