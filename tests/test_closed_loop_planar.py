"""The planar goto's step choice (pure): NNLS against scipy, and the pairs it picks."""

import numpy as np
import pytest
from scipy.optimize import nnls as scipy_nnls

from idmbench.control.planar import STEP_KINDS, PlanarStepTable, choose_planar_step, nnls

# one cycle of each kind on the nominal planar model at 500 Hz, 100 V (dx um, dy um, dtheta urad)
MEASURED = np.array([[1.709, 0.924, 0.012], [-0.055, 1.941, 0.012], [-1.656, 1.018, 0.012], [-1.655, -1.018, 0.0],
                     [-0.055, -1.942, 0.012], [1.709, -0.925, 0.0], [-0.0007, -0.0002, -65.7], [-0.0005, -0.0005, 56.9]])
TABLE = PlanarStepTable(STEP_KINDS, MEASURED * np.array([1e-6, 1e-6, 1e-6]))


def test_nnls_matches_scipy_on_random_problems():
    rng = np.random.default_rng(3)
    for _ in range(200):
        m, n = rng.integers(2, 6), rng.integers(1, 9)
        a, b = rng.normal(size=(m, n)), rng.normal(size=m)
        x = nnls(a, b)
        ref, _ = scipy_nnls(a, b)
        assert np.all(x >= 0)
        assert np.linalg.norm(a @ x - b) == pytest.approx(np.linalg.norm(a @ ref - b), abs=1e-9)


@pytest.mark.parametrize("error, kind", [
    ((0, 10e-6, 0), "pair90"), ((0, -10e-6, 0), "pair270"), ((10e-6, 5.4e-6, 0), "pair30"),
    ((-10e-6, -6e-6, 0), "pair210"), ((0, 0, -300e-6), "rot_cw"), ((0, 0, 200e-6), "rot_ccw"),
])
def test_the_step_toward_an_error_is_the_pair_or_rotation_that_points_there(error, kind):
    got, cycles, plan = choose_planar_step(TABLE, np.array(error))
    assert got == kind and cycles > 1 and np.all(plan >= 0)


def test_pure_x_is_made_of_pairs_that_reach_it():
    _, _, plan = choose_planar_step(TABLE, np.array([10e-6, 0.0, 0.0]))
    used = {STEP_KINDS[i] for i in np.flatnonzero(plan > 0.01)}
    assert "pair30" in used and len(used) >= 2 and not used & {"pair150", "pair210"}  # no pair pointing back
    moved = TABLE.matrix().dot(plan)
    assert np.allclose(moved, [10e-6, 0, 0], atol=1e-9)


# ================================================================================ the planar goto
# (the host model runs the device's controller; one test runs `idmbench goto --stage planar`
# over the emulator and checks the host model gives exactly its recording)

import json  # noqa: E402
import math  # noqa: E402
from pathlib import Path  # noqa: E402

from conftest import run_cli  # noqa: E402
from idmbench.control.loop import MoveLoop  # noqa: E402
from idmbench.control.planar_controller import PlanarMoveConfig, PlanarMoveController  # noqa: E402
from idmbench.control.planar_stepmap import PlanarStepMap  # noqa: E402
from idmbench.control.planar_steps import planar_coarse_train, planar_single_step  # noqa: E402
from idmbench.control.stepmap import StepMapError  # noqa: E402
from idmbench.errors import ConfigError  # noqa: E402
from idmbench.model.planar_bench import PlanarBenchModel  # noqa: E402
from idmbench.model.planar_sensor import counts_to_pose  # noqa: E402
from idmbench.model.profile import parse_profile  # noqa: E402
from idmbench.model.sensor import decode_words  # noqa: E402
from idmbench.protocol import MoveFail, MoveState  # noqa: E402
from idmbench.recording import read_recording  # noqa: E402

PLANAR = parse_profile('[stage]\nkind = "planar"\n')
PLANAR_TOML = Path(__file__).resolve().parent.parent / "configs" / "devices" / "planar.toml"


@pytest.fixture(scope="module")
def planar_map():
    from idmbench.experiment.planar_goto import PlanarCalibrationPlan, calibrate_planar_on_model

    return calibrate_planar_on_model(PLANAR, PlanarCalibrationPlan(500.0))


def planar_config(target, **kw) -> PlanarMoveConfig:
    base = dict(target=target, tol_m=10e-9, tol_rad=2e-6, dwell_ticks=400, timeout_ticks=40_000, hold_ticks=0,
                geometry=PLANAR.planar_laser)
    return PlanarMoveConfig(**{**base, **kw})


def planar_run(profile, cfg, step_map, invalid_from=None, axis=None, chunk=10**7):
    bench = PlanarBenchModel(profile)
    ctl = PlanarMoveController(cfg, step_map.tables())
    loop = MoveLoop(ctl, bench.step, invalid_from, axis)
    parts = []
    while not ctl.finished:
        parts.append(loop.advance(chunk))
    words = np.concatenate([p[0] for p in parts])
    codes = np.concatenate([p[1] for p in parts])
    return ctl, words, codes


def test_planar_steps_have_their_fast_edges_together():
    s = planar_single_step("pair90", 200, 40, 40)  # actuator 2 forward, 3 backward, 1 off
    assert not s[:, 0].any() and s.shape[1] == 3 and not s[-40:].any()
    fall = int(np.argmax(np.diff(s[:, 1].astype(int)) < -50))  # the forward fast fall ...
    rise = int(np.argmax(np.diff(s[:, 2].astype(int)) > 50))  # ... and the backward fast rise
    assert fall == rise
    t = planar_coarse_train("pair30", 255, 40, 5, 40)
    assert t[0].max() < 20 and not t[-40:].any()  # ramped in from 0 V, at rest at its end
    assert np.abs(np.diff(t[:40].astype(int), axis=0)).max() < 20  # the ramp in is slow on every channel


def test_planar_step_table_points_each_kind_its_way_and_round_trips(planar_map, tmp_path):
    m = planar_map
    for i, kind in enumerate(STEP_KINDS[:6]):
        angle = math.degrees(math.atan2(m.coarse[i, 1], m.coarse[i, 0])) % 360
        assert abs(angle - int(kind[4:])) < 5, kind  # 30, 90, ... deg within a few degrees
        assert 1e-6 < math.hypot(*m.coarse[i, :2]) < 3e-6
    assert m.coarse[6, 2] < -20e-6 and m.coarse[7, 2] > 20e-6  # rot_cw clockwise, rot_ccw counter-clockwise
    assert m.single.shape == (8, 17, 3)
    path = m.write(tmp_path / "steps.csv")
    back = PlanarStepMap.read(path)
    assert back.amp_v == pytest.approx(m.amp_v) and np.allclose(back.single, m.single, rtol=1e-6, atol=1e-15)
    assert path.read_text().startswith("# idmbench planar step table")
    bad = tmp_path / "bad.csv"
    bad.write_text(path.read_text().replace("rot_ccw,cycle", "rot_xx,cycle"))
    with pytest.raises(StepMapError, match="unknown kind"):
        PlanarStepMap.read(bad)


def test_a_planar_move_settles_within_tolerance_after_the_dwell(planar_map):
    target = (30e-6, -20e-6, 300e-6)
    ctl, words, codes = planar_run(PLANAR, planar_config(target), planar_map)
    assert ctl.state == MoveState.SETTLED and ctl.reason == MoveFail.NONE
    states = dict(ctl.transitions)
    # settled only after the dwell: the readings inside the window began at least 400 ticks before
    assert ctl.settled_tick - ctl.window_tick >= 400 and ctl.window_tick < states["in_window"] < ctl.settled_tick
    counts, valid = decode_words(words)
    assert valid.all() and words.shape == codes.shape == (ctl.tick, 3)
    e = np.array(target) - counts_to_pose(counts[-32:].mean(axis=0)[None], PLANAR.planar_laser, 128)[0]
    assert math.hypot(e[0], e[1]) <= 10e-9 and abs(e[2]) <= 2e-6  # from the laser words themselves
    assert ctl.tick < 20_000  # a second of bench time at most
    # chunked any way, the same move (exact: segments' codes do not depend on what is read inside)
    ctl2, words2, _ = planar_run(PLANAR, planar_config(target), planar_map, chunk=37)
    assert np.array_equal(words, words2) and ctl2.transitions == ctl.transitions


def test_a_blocked_plate_fails_with_no_motion_not_an_endless_loop(planar_map):
    blocked = parse_profile('[stage]\nkind = "planar"\n[planar]\nmu = 50.0\n')
    ctl, words, _ = planar_run(blocked, planar_config((50e-6, 0.0, 0.0), timeout_ticks=10**7), planar_map)
    assert ctl.state == MoveState.FAILED and ctl.reason == MoveFail.NO_MOTION
    assert ctl.tick < 20_000 and not np.any(ctl.code())  # then 0 V
    counts, _ = decode_words(words)
    assert np.ptp(counts, axis=0).max() < 5
    from idmbench.experiment.planar_goto import PlanarCalibrationPlan, calibrate_planar_on_model

    with pytest.raises(StepMapError, match="is it blocked"):  # measured on the blocked plate: refused
        calibrate_planar_on_model(blocked, PlanarCalibrationPlan(500.0))


def test_planar_laser_fault_mid_move_stops_at_zero_volts(planar_map):
    ctl, words, codes = planar_run(PLANAR, planar_config((100e-6, 0.0, 0.0)), planar_map, invalid_from=700, axis=1)
    assert ctl.state == MoveState.FAILED and ctl.reason == MoveFail.LASER_FAULT
    assert ctl.finished and not np.any(ctl.code()) and len(ctl.pending()) == 0
    assert len(words) == 700 and codes[-60:].any()  # it was stepping; now 0 V
    assert np.all(words >> 31 == 1)  # every kept word is valid


REFUSALS = [
    (["20mm", "0um", "0urad"], "beyond the travel"),
    (["10um", "0um", "0.2rad"], "beyond +-100 mrad"),
    (["10um", "0um", "0urad", "--tol", "1nm"], "below one laser count"),
    (["10um", "0um", "0urad", "--tol-theta", "10nrad"], "below one theta count"),
    (["10um", "0um"], "needs X Y THETA"),
    (["10um", "0um", "5"], "give a unit"),
    (["--stage", "linear", "10um"], "use goto --stage planar"),
]


@pytest.mark.parametrize("args, msg", [REFUSALS[0], REFUSALS[3]])
def test_bad_planar_targets_are_refused_with_one_line(tmp_path, args, msg):
    r = run_cli("goto", "--stage", "planar", *args, "--device", PLANAR_TOML, "--model", "--out", tmp_path / "m.csv")
    assert r.returncode == 1 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not list(tmp_path.iterdir())  # nothing recorded: nothing moved


@pytest.mark.parametrize("args, msg", REFUSALS)
def test_every_bad_planar_target_is_refused_before_anything_moves(tmp_path, args, msg):
    from click.testing import CliRunner

    from idmbench.cli.main import cli

    stage = [] if "--stage" in args else ["--stage", "planar"]
    r = CliRunner().invoke(cli, ["goto", *stage, *args, "--device", str(PLANAR_TOML), "--model",
                                 "--out", str(tmp_path / "m.csv")])
    assert r.exit_code != 0 and isinstance(r.exception, ConfigError) and msg in str(r.exception), r.output
    assert "\n" not in str(r.exception)  # one line
    assert not list(tmp_path.iterdir())


def test_the_device_checks_planar_moves_again(planar_map):
    from firmware_sim.session import DeviceSession
    from idmbench.protocol import (Ack, ConfigureMove, ConfigurePlanarMove, ErrorCode, GetPlanarMoveStatus, Nak,
                                   Start, UploadPlanarStepMap)

    s = DeviceSession(parse_profile('[stage]\nkind = "planar"\n[device]\ntravel_m = 1e-4\n'))
    m = planar_map
    move = ConfigurePlanarMove(10e-6, -5e-6, 50e-6, 10e-9, 2e-6, 100, 20000, 0, 100.0, 500.0)
    assert isinstance(s.handle(move), Nak)  # no step table yet
    one_d = s.handle(ConfigureMove(100.0, 1.0, 100, 1000, 0, 100.0, 500.0))
    assert isinstance(one_d, Nak) and one_d.error == ErrorCode.BAD_STATE  # the 1-D move on a planar device
    up = UploadPlanarStepMap(m.freq_hz, m.settle_ticks, m.average_ticks, m.coarse_cycles, m.coarse_amp_v, m.amp_v,
                             tuple(m.coarse.ravel()), tuple(m.single.ravel()))
    assert isinstance(s.handle(up), Ack)
    far = s.handle(ConfigurePlanarMove(**{**move.__dict__, "target_y_m": 2e-4}))
    assert isinstance(far, Nak) and far.error == ErrorCode.OUT_OF_RANGE and "travel" in far.detail
    fine = s.handle(ConfigurePlanarMove(**{**move.__dict__, "tol_rad": 1e-8}))
    assert isinstance(fine, Nak) and "theta count" in fine.detail
    assert isinstance(s.handle(move), Ack) and isinstance(s.handle(Start()), Ack)
    while s.running:
        s.advance(2000)
    st = s.handle(GetPlanarMoveStatus())
    assert st.state == MoveState.SETTLED and st.settled and math.hypot(st.error_x_m, st.error_y_m) <= 10e-9
    assert abs(st.error_theta_rad) <= 2e-6


def test_planar_goto_over_the_emulator_equals_the_host_model(tmp_path, planar_map):
    from idmbench.cli.goto_cmd import planar_goto_request
    from idmbench.experiment.planar_goto import simulate_planar_goto

    table = planar_map.write(tmp_path / "steps.csv")
    dev, model = tmp_path / "dev.csv", tmp_path / "model.csv"
    args = ["15um", "-10um", "0.01deg", "--hold", "30ms", "--dwell", "20ms"]
    r = run_cli("goto", "--stage", "planar", *args, "--device", PLANAR_TOML, "--map", table, "--json", "--out", dev)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    req = planar_goto_request(dict(targets=tuple(args[:3]), tol=None, tol_theta="2urad", dwell="20ms", timeout="5s",
                                   hold="30ms", max_amp_v=100.0, freq_hz=None, map_file=str(table),
                                   device_file=str(PLANAR_TOML), out_file=str(model)))
    _, want = simulate_planar_goto(req)
    want = want.as_json()
    assert got["status"] == "settled" and got["final_error_m"] <= 10e-9 and abs(got["final_error_rad"]) <= 2e-6
    for key in ("final_error_m", "final_error_x_m", "final_error_y_m", "final_error_rad", "settle_time_s", "steps",
                "max_error_while_holding_m", "max_error_while_holding_rad", "samples"):
        assert got[key] == want[key], key
    rd, rm = read_recording(got["out"], stage="planar"), read_recording(want["out"], stage="planar")
    for col in ("word_x", "word_y1", "word_y2", "da1_code", "da2_code", "da3_code"):
        assert np.array_equal(rd.extra[col], rm.extra[col]), col
    assert rd.meta["mode"] == "goto" and rd.meta["stage"] == "planar" and rd.meta["status"] == "settled"


def test_planar_calibrate_and_goto_cli_on_the_model(tmp_path, planar_map):
    from click.testing import CliRunner

    from idmbench.cli.main import cli

    table = tmp_path / "steps.csv"
    r = CliRunner().invoke(cli, ["calibrate", "steps", "--stage", "planar", "--model", "--device", str(PLANAR_TOML),
                                 "--out", str(table), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["amplitudes"] == 17
    m = PlanarStepMap.read(table)
    assert m.coarse_cycles == 10 and m.meta["source"].startswith("idmbench calibrate steps --stage planar --model")
    assert np.allclose(m.single, planar_map.single, rtol=1e-5, atol=1e-14)  # the same stage, the same table
    r = CliRunner().invoke(cli, ["goto", "--stage", "planar", "-40um", "25um", "-0.02deg", "--model", "--device",
                                 str(PLANAR_TOML), "--map", str(table), "--json", "--out", str(tmp_path / "m.csv")])
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    assert res["status"] == "settled" and res["final_error_m"] <= 10e-9 and abs(res["final_error_rad"]) <= 2e-6
    assert res["transitions"][-1]["state"] == "settled"
    # a laser fault mid-move: one line, non-zero exit, the samples before it kept
    dev = tmp_path / "blocked.toml"
    dev.write_text(PLANAR_TOML.read_text() + '\n[faults]\nbeam_block_at_s = 0.02\nbeam_block_axis = "y2"\n')
    r = run_cli("goto", "--stage", "planar", "60um", "0um", "0urad", "--model", "--device", dev, "--map", table,
                "--out", tmp_path / "f.csv")
    assert r.returncode == 1 and "laser_fault" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    kept = read_recording(tmp_path / "f.csv.partial", stage="planar")
    assert len(kept) == 400 and kept.meta["complete"] == "false"


def test_a_session_planar_goto_step_is_validated_as_the_command_would(tmp_path):
    from idmbench.cli.session_cmd import _options, validate_step
    from idmbench.errors import ConfigError
    from idmbench.experiment import script

    def step(target):
        f = tmp_path / "s.toml"
        f.write_text(f'name = "p"\n[[step]]\nname = "to"\ndo = "goto"\nargs = {{ stage = "planar", target = {target}, '
                     f'device = "{PLANAR_TOML}", tol_theta = "2urad" }}\n')
        sess = script.load_session(f, _options)
        return sess, sess.steps[0]

    validate_step(*step('["10um", "-5um", "50urad"]'), tmp_path)
    with pytest.raises(ConfigError, match="beyond the travel"):
        validate_step(*step('["3cm", "0um", "0urad"]'), tmp_path)


def test_interrupt_during_a_planar_move_sets_zero_volts_and_keeps_the_recording(tmp_path, emulator, planar_map):
    from idmbench.client import BenchClient
    from idmbench.errors import Interrupted
    from idmbench.experiment.bench import Bench
    from idmbench.experiment.planar_goto import PlanarGotoRequest, planar_goto_on_bench
    from idmbench.protocol import DeviceState, FaultCode
    from idmbench.transport.serial_link import SerialTransport

    emu = emulator("--serial", "pty", "--stage", "planar")
    req = PlanarGotoRequest.from_options(target=(80e-6, 0.0, 0.0), hold_s=10.0, out=tmp_path / "i.csv", profile=PLANAR)
    req = PlanarGotoRequest(**{**req.__dict__, "step_map": planar_map})  # long: still running
    with SerialTransport(emu.url) as tr:
        client = BenchClient(tr)
        client.hello()

        def interrupt(done, total):
            if done > 1500:
                raise KeyboardInterrupt

        with pytest.raises(Interrupted, match="drive set to 0 V"):
            planar_goto_on_bench(Bench(client, emu.url), req, progress=interrupt)
        st, mv = client.status(), client.planar_move_status()
    assert st.state == DeviceState.DONE and st.fault == FaultCode.ABORTED and st.tick < 40_000
    assert mv.state == MoveState.FAILED and mv.reason == MoveFail.ABORTED
    kept = read_recording(tmp_path / "i.csv.partial", stage="planar")
    assert kept.meta["complete"] == "false" and kept.meta["mode"] == "goto" and 1500 < len(kept) <= st.tick
