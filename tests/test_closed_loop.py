"""Closed-loop positioning: the controller's states, its exact chunking, the device and the CLI.

The controller is driven by the host model here (fast); one test runs ``idmbench goto`` over
the emulator (pty) and checks that the host model gives exactly the emulator's recording.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from conftest import run_cli
from idmbench.control import FailReason, MoveConfig, MoveController, MoveState
from idmbench.control.loop import MoveLoop
from idmbench.control.stepmap import StepMap, StepMapError
from idmbench.control.steps import backward_step, forward_step, single_step
from idmbench.errors import ConfigError
from idmbench.experiment.goto import CalibrationPlan, GotoRequest, calibrate_on_model, simulate_goto
from idmbench.model.bench import BenchModel
from idmbench.model.constants import count_m
from idmbench.model.profile import DeviceProfile, parse_profile
from idmbench.model.sensor import decode_words, encode_words
from idmbench.recording import read_recording
from idmbench.units import parse_duration, parse_length

ONE = count_m(128)


@pytest.fixture(scope="module")
def step_map() -> StepMap:
    return calibrate_on_model(DeviceProfile(), CalibrationPlan(500.0))


def config(target_m, **kw) -> MoveConfig:
    base = dict(target_counts=target_m / ONE, tol_counts=1.0, dwell_ticks=400, timeout_ticks=40_000, hold_ticks=0)
    return MoveConfig(**{**base, **kw})


def run(profile, cfg, step_map, step=None, invalid_from=None):
    cfg = dataclasses.replace(cfg, shaper_half_ticks=step_map.shaper_half_ticks)  # the map's steps, as move_config
    bench = BenchModel(profile, "idm")
    ctl = MoveController(cfg, step_map.tables(profile.sensor.optics_n))
    words, codes = MoveLoop(ctl, step or bench.step, invalid_from).advance(10**7)
    return ctl, words, codes


# ---------------------------------------------------------------------------------- steps and map


def test_single_steps_are_the_sawtooth_periods_with_rests(step_map):
    f = forward_step(200, 40)
    assert len(f) == 40 and f[0] == 0 and f.argmax() == 38 and f[-1] < 200  # slow rise, fast fall
    b = backward_step(200, 40, 40)
    assert b[0] == 0 and b[2] == 200 and np.all(b[2:43] == 200) and b[-1] <= 11  # fast rise, rest, slow fall
    s = single_step(200, 40, +1, 40)
    assert len(s) == 80 and not s[40:].any()
    # the map: forward steps positive, backward negative at useful amplitudes, growing with amplitude
    fwd, bwd = np.array(step_map.forward_m), np.array(step_map.backward_m)
    assert 1.5e-6 < fwd[-1] < 3e-6 and -2e-6 < bwd[-1] < -0.8e-6
    assert np.all(np.diff(fwd[16::16]) > 0) and np.all(np.diff(bwd[16::16]) < 0)  # jagged near the threshold only


def test_step_map_file_round_trip_and_refusals(tmp_path, step_map):
    p = step_map.write(tmp_path / "map.csv")
    text = p.read_text()
    assert text.startswith("# idmbench step-size map\n# freq_hz: 500\n") and "amp_v,forward_m,backward_m" in text
    back = StepMap.read(p)
    assert back.freq_hz == 500 and len(back.amp_v) == len(step_map.amp_v)
    assert np.allclose(back.forward_m, step_map.forward_m, rtol=1e-5, atol=1e-15)
    bad = tmp_path / "bad.csv"
    bad.write_text("# freq_hz: 500\namp_v,forward_m,backward_m\n2,1e-9,-1e-9\n1,2e-9,-2e-9\n")
    with pytest.raises(StepMapError, match="increase strictly"):
        StepMap.read(bad)
    bad.write_text("amp_v,forward_m,backward_m\n1,1e-9,-1e-9\n")
    with pytest.raises(StepMapError, match="freq_hz"):
        StepMap.read(bad)


def test_targets_from_a_file(tmp_path):
    from idmbench.experiment.goto import read_targets

    f = tmp_path / "t.txt"
    f.write_text("# targets\n12.5um\n-3um, 0.1mm  # two on a line\n\n")
    assert read_targets(f) == [12.5e-6, -3e-6, 0.1e-3]
    f.write_text("12.5\n")
    with pytest.raises(ConfigError, match="line 1: target '12.5': give a unit"):
        read_targets(f)


def test_units_on_the_command_line():
    assert parse_length("12.5um") == 12.5e-6 and parse_length("-3nm") == -3e-9 and parse_length("0.2mm") == 0.2e-3
    assert parse_duration("50ms") == 0.05 and parse_duration("1s") == 1.0
    for text, msg in (("5", "give a unit"), ("5 furlongs", "unknown unit"), ("fast", "expected a number")):
        with pytest.raises(ConfigError, match=msg):
            parse_length(text, "--tol")


# ---------------------------------------------------------------------------------- the state machine


def test_settled_only_after_the_dwell_and_chunking_is_exact(step_map):
    prof = DeviceProfile()
    cfg = config(3e-6, dwell_ticks=600)
    ctl, words, codes = run(prof, cfg, step_map)
    assert ctl.state == MoveState.SETTLED and ctl.finished and ctl.reason == FailReason.NONE
    states = [s for s, _ in ctl.transitions]
    assert states[0] == "moving" and states[-1] == "settled" and "in_window" in states
    t_window = max(t for s, t in ctl.transitions if s == "in_window")
    assert ctl.settled_tick - ctl.window_tick >= cfg.dwell_ticks and ctl.settled_tick >= t_window
    assert abs(ctl.last_error) <= cfg.tol_counts
    # the same move tick by tick, as the ISR runs it: read the word, output the code, update
    bench = BenchModel(prof, "idm")
    per_tick = MoveController(cfg, step_map.tables(128))
    w1, c1, seen = [], [], []
    while not per_tick.finished:
        code = per_tick.code()
        word = encode_words(bench.step(np.array([code], np.uint8)))[0]
        per_tick.update(word)
        w1.append(word), c1.append(code), seen.append(per_tick.state)
    assert np.array_equal(w1, words) and np.array_equal(c1, codes)
    assert per_tick.transitions == ctl.transitions
    first_settled = seen.index(MoveState.SETTLED) + 1
    assert first_settled == ctl.settled_tick and MoveState.SETTLED not in seen[: first_settled - 1]
    # a longer dwell settles exactly that much later (same motion, more readings inside)
    longer, _, _ = run(prof, config(3e-6, dwell_ticks=1600), step_map)
    assert longer.window_tick == ctl.window_tick and longer.settled_tick - longer.window_tick >= 1600
    for c, dwell in ((ctl, 600), (longer, 1600)):  # at the first reading that completes the dwell
        assert dwell <= c.settled_tick - c.window_tick < dwell + cfg.average_ticks


def test_a_blocked_slider_fails_with_no_motion_quickly(step_map):
    blocked = parse_profile("[plant]\nmu = 50.0\n")
    ctl, words, _ = run(blocked, config(50e-6, timeout_ticks=10**7), step_map)
    assert ctl.state == MoveState.FAILED and ctl.reason == FailReason.NO_MOTION
    assert ctl.tick < 5000 and ctl.code() == 0  # seconds of bench time at most, then 0 V
    counts, _ = decode_words(words)
    assert abs(counts.max() - counts.min()) < 5
    # measured on the blocked bench itself, the map is refused: no step to position with
    with pytest.raises(StepMapError, match="is it blocked"):
        calibrate_on_model(blocked, CalibrationPlan(500.0))


def test_timeout(step_map):
    ctl, _, _ = run(DeviceProfile(), config(150e-6, timeout_ticks=2000), step_map)
    assert ctl.state == MoveState.FAILED and ctl.reason == FailReason.TIMEOUT and 2000 <= ctl.tick < 2300


def test_laser_fault_mid_move_stops_at_zero_volts(step_map):
    ctl, words, codes = run(DeviceProfile(), config(100e-6), step_map, invalid_from=700)
    assert ctl.state == MoveState.FAILED and ctl.reason == FailReason.LASER_FAULT
    assert ctl.finished and ctl.code() == 0 and len(ctl.pending()) == 0
    assert len(words) == 700 and ctl.tick == 700 and codes[-1] > 0  # it was stepping; now 0 V
    assert np.all(words >> 31 == 1)  # every kept word is valid


def test_holding_corrects_a_disturbance_after_settling(step_map):
    bench = BenchModel(DeviceProfile(), "idm")
    state = {"t": 0}

    def bumped(codes):  # the slider is knocked 40 nm back 0.1 s after it settled (as the laser sees it)
        c = bench.step(codes)
        t = state["t"] + np.arange(len(codes))
        state["t"] += len(codes)
        return c - np.where(t >= bump_at, 8, 0)

    first, _, _ = run(DeviceProfile(), config(3e-6, hold_ticks=8000), step_map)
    bump_at = first.settled_tick + 2000
    ctl, _, _ = run(DeviceProfile(), config(3e-6, hold_ticks=8000), step_map, step=bumped)
    states = [s for s, _ in ctl.transitions]
    assert states[-3:] == ["settled", "holding", "settled"] and ctl.finished
    t_hold = [t for s, t in ctl.transitions if s == "holding"][0]
    assert bump_at < t_hold < bump_at + 200 and abs(ctl.last_error) <= 1.0
    assert ctl.max_hold_error > 4  # it saw the knock (the first reading after it straddles it: half of it)


# ---------------------------------------------------------------------------------- host: refusals


@pytest.mark.parametrize("args, msg", [
    (["20mm"], "beyond the travel"),
    (["10um", "--tol", "1nm"], "below one laser count"),
])
def test_bad_targets_are_refused_with_one_line_before_anything_moves(tmp_path, args, msg):
    out = tmp_path / "m.csv"
    r = run_cli("goto", *args, "--out", out)
    assert r.returncode == 1 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not list(tmp_path.iterdir())  # no recording started


def test_the_device_refuses_a_move_beyond_its_travel(step_map):
    from firmware_sim.session import DeviceSession
    from idmbench.protocol import ConfigureMove, ErrorCode, GetMoveStatus, MoveState as WireState, Nak, Start, \
        UploadStepMap

    s = DeviceSession(parse_profile("[device]\ntravel_m = 1e-4\n"))
    m = step_map
    move = ConfigureMove(target_counts=10e-6 / ONE, tol_counts=1.0, dwell_ticks=100, timeout_ticks=20000,
                         hold_ticks=0, max_amp_v=100.0, freq_hz=500.0)
    assert isinstance(s.handle(move), Nak)  # no step map yet
    assert s.handle(UploadStepMap(m.freq_hz, m.settle_ticks, m.average_ticks, m.amp_v, m.forward_m, m.backward_m)).__class__.__name__ == "Ack"
    far = s.handle(ConfigureMove(**{**move.__dict__, "target_counts": 2e-4 / ONE}))
    assert isinstance(far, Nak) and far.error == ErrorCode.OUT_OF_RANGE and "travel" in far.detail
    other = s.handle(ConfigureMove(**{**move.__dict__, "freq_hz": 300.0}))
    assert isinstance(other, Nak) and "500" in other.detail
    assert s.handle(move).__class__.__name__ == "Ack" and s.handle(Start()).__class__.__name__ == "Ack"
    while s.running:
        s.advance(2000)
    st = s.handle(GetMoveStatus())
    assert st.state == WireState.SETTLED and st.settled and abs(st.last_error_counts) <= 1.0


# ---------------------------------------------------------------------------------- end to end


def test_goto_over_the_emulator_equals_the_host_model(tmp_path):
    from idmbench.cli.goto_cmd import goto_request

    dev, model = tmp_path / "dev.csv", tmp_path / "model.csv"
    r = run_cli("goto", "12um", "-7.5um", "--hold", "100ms", "--dwell", "20ms", "--json", "--out", dev)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    # the host model of the same command (in process: what `idmbench goto --model` runs)
    req = goto_request(dict(targets=("12um", "-7.5um"), tol="5nm", dwell="20ms", timeout="5s", hold="100ms",
                            max_amp_v=100.0, freq_hz=None, map_file=None, device_file=None, out_file=str(model)))
    _, want = simulate_goto(req)
    for a, b in zip(got["moves"], [w.as_json() for w in want]):
        assert a["status"] == "settled" and abs(a["final_error_m"]) <= 5e-9
        for key in ("final_error_m", "settle_time_s", "steps", "overshoot_m", "max_error_while_holding_m", "samples"):
            assert a[key] == b[key], key
        rd, rm = read_recording(a["out"]), read_recording(b["out"])
        assert np.array_equal(rd.extra["word"], rm.extra["word"]) and np.array_equal(rd.drive_v, rm.drive_v)
        assert rd.meta["mode"] == "goto" and rd.meta["complete"] == "true" and rd.meta["status"] == "settled"
        # the final position, from the laser words themselves
        counts, valid = decode_words(rd.extra["word"].astype(np.uint32))
        assert valid.all()
        final = counts[-32:].mean() * ONE - float(rd.meta["target_m"])
        assert math.isclose(final, a["final_error_m"], rel_tol=1e-9, abs_tol=1e-15)


def test_interrupt_during_a_move_sets_zero_volts_and_keeps_the_recording(tmp_path, emulator, step_map):
    from idmbench.client import BenchClient
    from idmbench.errors import Interrupted
    from idmbench.experiment.bench import Bench
    from idmbench.experiment.goto import goto_on_bench
    from idmbench.protocol import DeviceState, FaultCode, MoveFail, MoveState as WireState
    from idmbench.transport.serial_link import SerialTransport

    emu = emulator("--serial", "pty")
    req = GotoRequest.from_options(targets_m=[150e-6], hold_s=10.0, out=tmp_path / "i.csv")  # long: still running
    req = GotoRequest(**{**req.__dict__, "step_map": step_map})
    with SerialTransport(emu.url) as tr:
        client = BenchClient(tr)
        client.hello()

        def interrupt(done, total):
            if done > 1500:
                raise KeyboardInterrupt

        with pytest.raises(Interrupted, match="drive set to 0 V"):
            goto_on_bench(Bench(client, emu.url), req, progress=interrupt)
        st, mv = client.status(), client.move_status()
    assert st.state == DeviceState.DONE and st.fault == FaultCode.ABORTED and st.tick < 40_000
    assert mv.state == WireState.FAILED and mv.reason == MoveFail.ABORTED
    kept = read_recording(tmp_path / "i.csv.partial")
    assert kept.meta["complete"] == "false" and 1500 < len(kept) <= st.tick


def test_laser_fault_through_the_cli_keeps_the_recording(tmp_path, step_map):
    dev = tmp_path / "block.toml"
    dev.write_text("[faults]\nbeam_block_at_s = 0.05\n")
    m = step_map.write(tmp_path / "map.csv")
    r = run_cli("goto", "100um", "--device", dev, "--map", m, "--out", tmp_path / "f.csv", "--json")
    assert r.returncode == 1 and "laser position word invalid" in r.stderr and "Traceback" not in r.stderr
    kept = read_recording(tmp_path / "f.csv.partial")
    assert kept.meta["complete"] == "false" and len(kept) == 1000
    assert json.loads(r.stdout)["status"] == "failed"


def test_session_goto_steps_are_validated_before_anything_runs(tmp_path):
    from idmbench.cli.session_cmd import _options, validate_step
    from idmbench.experiment import script

    good = tmp_path / "good.toml"
    good.write_text('name = "g"\n[[step]]\nname = "to"\ndo = "goto"\nargs = { target = "-12um", tol = "5nm", hold = "0.2s" }\n'
                    'expect = { status = "settled", final_error_m = [-5e-9, 5e-9] }\n')
    sess = script.load_session(good, _options)
    validate_step(sess, sess.steps[0], tmp_path)
    assert script.step_argv(sess, sess.steps[0], tmp_path, _options("goto"))[:3] == ["goto", "--target", "-12um"]
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\n[[step]]\nname = "far"\ndo = "goto"\nargs = { target = "3cm" }\n')
    r = run_cli("session", "run", bad, "--dry-run")
    assert r.returncode == 1 and "beyond the travel" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_calibrate_steps_on_the_model_writes_the_map(tmp_path, step_map):
    from click.testing import CliRunner

    from idmbench.cli.main import cli

    out = tmp_path / "steps.csv"
    r = CliRunner().invoke(cli, ["calibrate", "steps", "--model", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    obj = json.loads(r.output)
    assert obj["points"] == 128 and obj["freq_hz"] == 500 and 1.5e-6 < obj["largest_forward_m"] < 3e-6
    m = StepMap.read(out)
    assert m.meta["source"].startswith("idmbench calibrate steps --model")
    assert np.allclose(m.forward_m, step_map.forward_m, rtol=1e-5, atol=1e-14)  # the same bench, the same map


# -- shaped steps: the study of the cable's reach (docs/closed-loop.md "Shaped steps") ---------------

def test_zvd_shaper_and_shaped_steps_stay_within_the_da_range():
    from idmbench.control.steps import shaped_step, zvd_shaper

    taps = zvd_shaper(4)
    assert taps.sum() == pytest.approx(1.0) and list(np.flatnonzero(taps)) == [0, 4, 8]
    with pytest.raises(ValueError):
        zvd_shaper(0)
    for d in (1, -1):
        for code in (255, 100, 3):
            s = shaped_step(code, 40, d, 4)
            assert s[0] == 0 and s[-1] == 0 and 0.75 * code - 1 <= s.max() <= code  # rests at 0 V, never above the amplitude
    fwd = shaped_step(255, 40, 1, 4).astype(int)
    fall = np.diff(fwd)[np.diff(fwd) < -20]
    assert len(fall) == 3  # the fast edge is split in three parts (ZVD), not one jump


def test_estimate_ringing_recovers_a_damped_oscillation_and_refuses_none():
    from idmbench.control.calibrate import estimate_ringing, shaper_half_ticks

    t = np.arange(60) / 20000.0
    f, zeta = 2500.0, 0.15
    wd = 2 * np.pi * f * math.sqrt(1 - zeta**2)
    x = 300 + 200 * np.exp(-zeta * 2 * np.pi * f * t) * np.cos(wd * t) + np.random.default_rng(0).normal(0, 0.4, 60)
    fe, ze = estimate_ringing(np.concatenate([np.zeros(5), x]), 5, window_ticks=40)
    assert fe == pytest.approx(f * math.sqrt(1 - zeta**2), rel=0.05)
    assert ze == pytest.approx(zeta, abs=0.04)
    assert shaper_half_ticks(fe) == 4
    with pytest.raises(ValueError, match="no ringing"):
        estimate_ringing(np.full(50, 7.0), 0)


def test_shaped_steps_reach_further_against_a_cable():
    """At 200 um out on a 3000 N/m cable (0.6 N against 0.88 N of friction) a plain forward step
    barely gains and a plain backward one goes the wrong way; the shaped steps, with the shaper's
    half-period from the ringing the laser shows, still move the slider by about a micrometre."""
    from idmbench.control.calibrate import estimate_ringing, shaper_half_ticks
    from idmbench.control.steps import shaped_step

    seen = BenchModel(parse_profile("[sensor]\nnoise_m = 2e-9\n", "t"), "idm")
    plain = single_step(255, 40, 1, 40)
    counts = seen.step(np.concatenate([plain, np.zeros(40, np.uint8)]))
    h = shaper_half_ticks(estimate_ringing(counts, int(np.argmax(np.diff(plain.astype(int)) < -50)))[0])
    assert h == 4

    def gain(codes, offset_m):
        prof = parse_profile(f"[effects.cable_spring]\nk_n_per_m = 3000.0\nx0_m = {-offset_m!r}\n", "cable")
        x = BenchModel(prof, "idm", substeps=4).plant.run(np.concatenate([codes, np.zeros(80, np.uint8)]) * (100 / 255))
        return float(x[-1])

    assert gain(single_step(255, 40, 1, 40), 200e-6) < 0.1e-6
    assert gain(shaped_step(255, 40, 1, h), 200e-6) > 0.8e-6
    assert gain(single_step(255, 40, -1, 40), -200e-6) > 0  # the wrong way
    assert gain(shaped_step(255, 40, -1, h), -200e-6) < -0.5e-6


def test_shaped_map_file_and_device_message_keep_older_maps_plain(tmp_path, step_map):
    from firmware_sim.session import DeviceSession
    from idmbench.protocol import ErrorCode, Nak, SetStepShape, UploadStepMap

    assert step_map.shaper_half_ticks == 4 and float(step_map.meta["ringing_hz"]) == pytest.approx(2500, rel=0.1)
    text = step_map.to_csv()
    assert "# shaper_half_ticks: 4\n" in text and "amp_v,forward_m,backward_m,shaped_forward_m,shaped_backward_m\n" in text
    back = StepMap.parse(text)
    assert back.shaper_half_ticks == 4 and np.allclose(back.shaped_backward_m, step_map.shaped_backward_m, rtol=1e-5)
    assert back.tables(128).has_shaped and np.array_equal(back.tables(128).forward, StepMap.parse(text).tables(128).forward)
    # a map file from before shaped steps (three columns, no key): plain steps only, the same plain table
    old = "\n".join(",".join(line.split(",")[:3]) for line in text.splitlines() if "shaper_half_ticks" not in line)
    plain = StepMap.parse(old)
    assert plain.shaper_half_ticks == 0 and not plain.tables(128).has_shaped
    assert np.array_equal(plain.tables(128).backward, back.tables(128).backward)
    with pytest.raises(StepMapError, match="shaper_half_ticks"):
        StepMap.parse(text.replace("shaper_half_ticks: 4", "shaper_half_ticks: 65"))
    with pytest.raises(StepMapError, match="without shaper_half_ticks"):
        StepMap.parse(text.replace("# shaper_half_ticks: 4\n", ""))

    s = DeviceSession(DeviceProfile())
    m = step_map
    shape = SetStepShape(4, m.shaped_forward_m, m.shaped_backward_m)
    assert isinstance(s.handle(shape), Nak)  # no map yet
    s.handle(UploadStepMap(m.freq_hz, m.settle_ticks, m.average_ticks, m.amp_v, m.forward_m, m.backward_m))
    assert s.step_map.shaper_half_ticks == 0  # UploadStepMap alone: plain steps only
    for bad in (SetStepShape(65, m.shaped_forward_m, m.shaped_backward_m), SetStepShape(4, m.shaped_forward_m[:-1],
                                                                                        m.shaped_backward_m)):
        nak = s.handle(bad)
        assert isinstance(nak, Nak) and nak.error == ErrorCode.BAD_PARAMETER
    assert s.handle(shape).__class__.__name__ == "Ack" and s.step_map == m  # the device has the host's map
    s.handle(UploadStepMap(m.freq_hz, m.settle_ticks, m.average_ticks, m.amp_v, m.forward_m, m.backward_m))
    assert s.step_map.shaper_half_ticks == 0


def test_a_cable_near_its_reach_is_a_target_for_shaped_steps_not_for_plain_ones():
    """-190 um on a 3000 N/m cable is beyond the reach of plain steps (about -110 um): the move with
    a plain map ends in NO_MOTION; with both kinds (the shaper from the probe) the controller turns
    to the shaped steps where the plain ones fall short, and settles."""
    cable = parse_profile("[effects.cable_spring]\nk_n_per_m = 3000.0\n[sensor]\nnoise_m = 2e-9\n", "cable")
    for kind, want in (("both", MoveState.SETTLED), ("plain", MoveState.FAILED)):
        m = calibrate_on_model(cable, CalibrationPlan(500.0, steps=kind))
        assert m.shaper_half_ticks == (4 if kind == "both" else 0)
        ctl, _, _ = run(cable, config(-190e-6, timeout_ticks=40_000), m)
        assert ctl.state == want, (kind, ctl.transitions)
        if kind == "both":
            assert abs(ctl.last_error) <= 1.0 and ctl.shaped[-1]  # against the cable: shaped steps
        else:
            assert ctl.reason == FailReason.NO_MOTION


def test_on_the_nominal_bench_the_plain_steps_stay(step_map):
    """Where the plain steps do what the map says, the move is the one of a plain-only map, bit for bit."""
    plain = dataclasses.replace(step_map, shaper_half_ticks=0, shaped_forward_m=(), shaped_backward_m=())
    ctl, words, codes = run(DeviceProfile(), config(-60e-6), step_map)
    assert ctl.state == MoveState.SETTLED and ctl.shaped == {+1: False, -1: False}
    ctl0, words0, codes0 = run(DeviceProfile(), config(-60e-6), plain)
    assert np.array_equal(words, words0) and np.array_equal(codes, codes0)


def test_the_device_runs_the_shaped_steps_like_the_host_model():
    """UploadStepMap + SetStepShape, a move on a cable bench where the shaped steps take over: the
    device session's words and codes equal the host model's, tick for tick."""
    from firmware_sim.session import DeviceSession
    from idmbench.protocol import ConfigureMove, Read, SetStepShape, Start, UploadStepMap

    cable = parse_profile("[effects.cable_spring]\nk_n_per_m = 3000.0\n[sensor]\nnoise_m = 2e-9\n", "cable")
    m = calibrate_on_model(cable, CalibrationPlan(500.0))
    target = -150e-6
    ctl, words, codes = run(cable, config(target, dwell_ticks=400, timeout_ticks=40_000), m)
    assert ctl.state == MoveState.SETTLED and ctl.shaped[-1]
    s = DeviceSession(cable)
    s.handle(UploadStepMap(m.freq_hz, m.settle_ticks, m.average_ticks, m.amp_v, m.forward_m, m.backward_m))
    s.handle(SetStepShape(m.shaper_half_ticks, m.shaped_forward_m, m.shaped_backward_m))
    ack = s.handle(ConfigureMove(target_counts=target / ONE, tol_counts=1.0, dwell_ticks=400, timeout_ticks=40_000,
                                 hold_ticks=0, max_amp_v=100.0, freq_hz=500.0))
    assert ack.__class__.__name__ == "Ack" and s.handle(Start()).__class__.__name__ == "Ack"
    got_w, got_c = [], []
    while s.running or len(got_w) < len(words):
        s.advance(4000)
        data = s.handle(Read(len(got_w), 1600))
        got_w += list(data.words)
        got_c += list(data.codes)
        if not s.running and not data.words:
            break
    assert np.array_equal(np.asarray(got_w, np.uint32), words) and np.array_equal(np.frombuffer(bytes(got_c), np.uint8), codes)


def test_calibrate_steps_options_for_the_step_kinds(tmp_path, step_map):
    from click.testing import CliRunner

    from idmbench.cli.main import cli

    out = tmp_path / "given.csv"
    r = CliRunner().invoke(cli, ["calibrate", "steps", "--model", "--out", str(out), "--shaper-half-ticks", "4", "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["shaper_half_ticks"] == 4 and json.loads(r.output)["ringing_hz"] is None
    given = StepMap.read(out)  # the spacing given instead of probed: the same steps as the probe's choice
    assert np.allclose(given.shaped_forward_m, step_map.shaped_forward_m, rtol=1e-5, atol=1e-14)
    r = CliRunner().invoke(cli, ["calibrate", "steps", "--model", "--out", str(tmp_path / "p.csv"), "--steps", "plain"])
    assert r.exit_code == 0 and StepMap.read(tmp_path / "p.csv").shaper_half_ticks == 0
    r = CliRunner().invoke(cli, ["calibrate", "steps", "--model", "--out", str(tmp_path / "x.csv"), "--shaper-half-ticks", "0"])
    assert r.exit_code != 0 and "shaper half-period 0 ticks outside 1..64" in str(r.exception)
    assert not (tmp_path / "x.csv").exists()
