"""The planar stage end to end: emulator over pty and TCP, host model, CLI, faults, bad input."""

import json
import signal
import time

import numpy as np
import pytest

from conftest import DEVICES, popen_cli, run_cli
from idmbench.client import BenchClient
from idmbench.errors import DeviceRefused
from idmbench.experiment.runner import run_on_bench
from idmbench.experiment.simulate import simulate_planar_run
from idmbench.model.drive import WaveSpec
from idmbench.model.planar_drive import ChannelSpec, PlanarDriveSpec, pair_move, rotation
from idmbench.model.profile import load_profile
from idmbench.model.sensor import decode_words
from idmbench.protocol import Stage
from idmbench.recording import read_recording
from idmbench.transport.serial_link import SerialTransport

PLANAR = DEVICES / "planar.toml"
PAIR = pair_move("+y", cycles=6, hold_s=0.002)


@pytest.mark.parametrize("link", ["pty", "tcp:0"])
def test_planar_run_over_link_matches_host_model_exactly(emulator, link):
    emu = emulator("--serial", link, "--device", str(PLANAR))
    with SerialTransport(emu.url) as tr:
        client = BenchClient(tr)
        info = client.hello()
        assert info.stage == Stage.PLANAR and info.axes == 3 and info.channels == 3
        out = run_on_bench(client, PAIR, "planar", geometry=load_profile(PLANAR).planar_laser)
    codes, counts, pose = simulate_planar_run(load_profile(PLANAR), PAIR)
    assert out.codes.shape == (PAIR.total_ticks(), 3)
    assert np.array_equal(out.codes, codes)
    assert np.array_equal(decode_words(out.words)[0], counts)  # device plant == host model, bit for bit
    assert np.array_equal(out.pose, pose) and out.faults == []
    assert pose[-1, 1] > 3e-6  # it really moved along +y


def test_planar_and_linear_requests_are_refused_by_the_other_stage(emulator):
    lin = emulator("--serial", "pty")
    with SerialTransport(lin.url) as tr:
        client = BenchClient(tr)
        client.hello()
        with pytest.raises(DeviceRefused, match="linear device"):
            client.configure(PAIR, "planar", 20000)
    pl = emulator("--serial", "pty", "--stage", "planar")
    with SerialTransport(pl.url) as tr:
        client = BenchClient(tr)
        assert client.hello().stage == Stage.PLANAR
        with pytest.raises(DeviceRefused, match="planar device"):
            client.configure(WaveSpec(cycles=2), "idm", 20000)
        bad = PlanarDriveSpec((ChannelSpec("sawtooth", 100, 300, 0.95, 1.5), ChannelSpec("off"), ChannelSpec("off")), 2)
        with pytest.raises(DeviceRefused, match="phase"):
            client.configure(bad, "planar", 20000)


def test_run_sim_and_replay_give_identical_planar_recordings(tmp_path):
    run_csv, sim_csv, replay_csv = tmp_path / "run.csv", tmp_path / "sim.csv", tmp_path / "replay.csv"
    args = ["--stage", "planar", "--move", "cw", "--lag", "0.1", "--cycles", "5", "--json"]
    r = run_cli("run", *args, "--out", run_csv)
    assert r.returncode == 0, r.stderr
    obj = json.loads(r.stdout)
    assert obj["stage"] == "planar" and obj["per_cycle"]["mean"]["dtheta_rad"] < 0  # cw: clockwise
    assert obj["device"]["stage"] == "planar" and obj["complete"] is True
    r = run_cli("sim", *args, "--out", sim_csv)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["per_cycle"] == obj["per_cycle"]
    r = run_cli("sim", "--stage", "planar", "--drive", run_csv, "--out", replay_csv, "--json")
    assert r.returncode == 0, r.stderr
    a, b, c = (read_recording(p, stage="planar") for p in (run_csv, sim_csv, replay_csv))
    assert a.meta["stage"] == "planar" and a.meta["move"] == "cw"
    for key in ("word_x", "word_y1", "word_y2", "da1_code", "da2_code", "da3_code"):
        assert np.array_equal(a.extra[key], b.extra[key]) and np.array_equal(a.extra[key], c.extra[key]), key
    assert np.array_equal(a.pose, b.pose)


def test_planar_summary_of_a_pair_move(tmp_path):
    r = run_cli("sim", "--stage", "planar", "--move", "+y", "--cycles", "10", "--out", tmp_path / "p.csv", "--json",
                "--plot", tmp_path / "p.png")
    assert r.returncode == 0, r.stderr
    obj = json.loads(r.stdout)
    mean = obj["per_cycle"]["mean"]
    assert mean["dy_m"] > 0.3e-6 and abs(mean["dx_m"]) < 1e-3 * mean["dy_m"]
    # theta is read to one count over the 80 mm baseline (62 nrad): a mean per cycle under 1e-7 rad
    # is no measured rotation
    assert abs(obj["direction_deg"] - 90.0) < 0.1 and abs(mean["dtheta_rad"]) < 1e-7
    assert len(obj["pattern"]) == 3 and obj["first_cycle"]["dy_m"] > 0
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_beam_block_on_a_y_axis_stops_a_planar_run_and_keeps_samples(tmp_path):
    prof = tmp_path / "bb.toml"
    prof.write_text('[stage]\nkind = "planar"\n[faults]\nbeam_block_at_s = 0.01\nbeam_block_axis = "y2"\n')
    out = tmp_path / "bb.csv"
    r = run_cli("run", "--device", prof, "--move", "+y", "--cycles", "12", "--out", out, "--json")
    assert r.returncode == 1 and "tick 200" in r.stderr and "Traceback" not in r.stderr
    kept = read_recording(str(out) + ".partial", stage="planar")
    assert len(kept) == 200 and kept.meta["complete"] == "false"
    clean = tmp_path / "clean.csv"
    assert run_cli("sim", "--stage", "planar", "--move", "+y", "--cycles", "12", "--out", clean).returncode == 0
    assert np.array_equal(kept.extra["word_y2"], read_recording(clean, stage="planar").extra["word_y2"][:200])


def test_ctrl_c_during_a_planar_run_stops_and_keeps_data(tmp_path):
    out = tmp_path / "int.csv"
    p = popen_cli("run", "--stage", "planar", "--move", "+y", "--cycles", "6000", "--realtime", "--out", out)
    partial = tmp_path / "int.csv.partial"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and p.poll() is None and (not partial.exists() or partial.stat().st_size < 40_000):
        time.sleep(0.05)
    assert p.poll() is None, f"the run ended before the interrupt: {p.communicate()[1][-300:]}"
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "interrupted: drive set to 0 V" in err and "Traceback" not in err
    kept = read_recording(partial, stage="planar")
    assert 0 < len(kept) < 120_000 and kept.meta["complete"] == "false"
    clean = tmp_path / "c.csv"
    assert run_cli("sim", "--stage", "planar", "--move", "+y", "--cycles", "6000", "--out", clean).returncode == 0
    ref = read_recording(clean, stage="planar")
    for key in ("word_x", "word_y1", "word_y2"):
        assert np.array_equal(kept.extra[key], ref.extra[key][: len(kept)])


@pytest.mark.parametrize("args,msg", [
    (["--stage", "planar", "--ch", "4:sawtooth"], "unknown channel '4'"),
    (["--stage", "planar", "--ch", "1:sawtooth,phase=1.0"], "phase"),
    (["--stage", "planar", "--ch", "1:zigzag"], "unknown wave 'zigzag'"),
    (["--stage", "planar", "--move", "+x"], "pure x needs all three"),
    (["--stage", "planar"], "needs --move"),
    (["--move", "+y"], "planar option(s) for a linear bench"),
    (["--stage", "planar", "--device", str(DEVICES / "nominal.toml"), "--move", "+y"], "is a linear bench"),
    (["--stage", "planar", "--move", "+y", "--setup", "piezo"], "--setup and --table are for the linear bench"),
    (["--stage", "planar", "--move", "+y", "--amp", "120"], "amplitude"),
])
def test_bad_planar_input_is_refused_in_one_line(tmp_path, args, msg):
    out = tmp_path / "x.csv"
    r = run_cli("run", *args, "--out", out)
    assert r.returncode != 0 and msg in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists() and not (tmp_path / "x.csv.partial").exists()


def test_a_planar_run_on_a_linear_device_port_is_refused_before_anything_moves(emulator, tmp_path):
    emu = emulator("--serial", "pty")
    r = run_cli("run", "--port", emu.url, "--stage", "planar", "--move", "+y", "--out", tmp_path / "x.csv")
    assert r.returncode == 1 and "the device is a linear stage" in r.stderr and "nothing was started" in r.stderr
    with SerialTransport(emu.url) as tr:
        assert BenchClient(tr).status().tick == 0


def test_rotation_spec_phases():
    spec = rotation("ccw", 0.25, cycles=3)
    assert [c.phase for c in spec.channels] == [0.0, 0.75, 0.5] and all(c.duty == pytest.approx(0.05) for c in spec.channels)
