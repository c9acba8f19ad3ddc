"""End to end: the emulator as a subprocess over pty and TCP, the real host client and CLI."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import DEVICES, run_cli
from idmbench.client import BenchClient
from idmbench.errors import DeviceRefused

from idmbench.experiment.runner import run_on_bench
from idmbench.experiment.simulate import simulate_run
from idmbench.model.drive import WaveSpec
from idmbench.model.profile import load_profile
from idmbench.model.sensor import decode_words
from idmbench.protocol import Configure, Setup, Wave
from idmbench.recording import read_recording
from idmbench.transport.serial_link import SerialTransport

SPEC = WaveSpec("sawtooth", 100, 300, 0.95, 12, hold_s=0.002)


@pytest.mark.parametrize("link", ["pty", "tcp:0"])
def test_run_over_link_matches_host_model_exactly(emulator, link):
    emu = emulator("--serial", link)
    assert emu.url.startswith("/dev/pts/" if link == "pty" else "socket://127.0.0.1:")
    with SerialTransport(emu.url) as tr:
        client = BenchClient(tr)
        info = client.hello()
        assert info.fs_hz == 20000 and info.optics_n == 128
        out = run_on_bench(client, SPEC, "idm")
    codes, counts = simulate_run(load_profile(None), SPEC, "idm")
    assert np.array_equal(out.codes, codes)
    assert np.array_equal(decode_words(out.words)[0], counts)  # device plant == host model, bit for bit
    assert out.faults == []


def test_long_run_streams_through_a_small_device_buffer(emulator, tmp_path):
    prof = tmp_path / "small.toml"
    prof.write_text("[device]\nbuffer_capacity = 512\n")
    emu = emulator("--serial", "pty", "--device", str(prof))
    spec = WaveSpec("sawtooth", 80, 500, 0.9, 50)  # 2000 ticks through a 512-sample buffer
    with SerialTransport(emu.url) as tr:
        out = run_on_bench(BenchClient(tr), spec, "idm")
    assert len(out.words) == spec.total_ticks()
    codes, counts = simulate_run(load_profile(prof), spec, "idm")
    assert np.array_equal(decode_words(out.words)[0], counts)


def test_device_refuses_out_of_range_configuration_with_nak(emulator):
    emu = emulator("--serial", "pty")
    with SerialTransport(emu.url) as tr:
        client = BenchClient(tr)
        client.hello()
        bad = Configure(wave=Wave.SAWTOOTH, amp_v=150.0, freq_hz=300.0, duty=0.95, cycles=1, hold_ticks=0, setup=Setup.IDM)
        with pytest.raises(DeviceRefused, match="limits"):
            client.request(bad)
        with pytest.raises(DeviceRefused, match="duty"):
            client.request(Configure(wave=Wave.SAWTOOTH, amp_v=10.0, freq_hz=300.0, duty=1.5, cycles=1, hold_ticks=0, setup=Setup.IDM))
        with pytest.raises(DeviceRefused, match="configure"):
            client.start()


def test_beam_block_stops_run_and_keeps_samples_before_it(tmp_path):
    out = tmp_path / "bb.csv"
    r = run_cli("run", "--device", DEVICES / "beam-block.toml", "--out", out, "--json")
    assert r.returncode == 1
    assert "tick 400" in r.stderr and "Traceback" not in r.stderr
    obj = json.loads(r.stdout)
    assert obj["faults"][0]["code"] == "laser_invalid" and obj["faults"][0]["tick"] == 400
    assert not out.exists()
    kept = read_recording(str(out) + ".partial")
    assert len(kept) == 400 and kept.meta["complete"] == "false"
    # the kept rows are the clean run's rows
    clean = tmp_path / "clean.csv"
    assert run_cli("sim", "--device", DEVICES / "beam-block.toml", "--out", clean).returncode == 0
    ref = read_recording(clean)
    assert np.array_equal(kept.x_m, ref.x_m[:400]) and np.array_equal(kept.drive_v, ref.drive_v[:400])


def test_cli_run_json_and_recording(tmp_path):
    out = tmp_path / "fwd.csv"
    plot = tmp_path / "fwd.png"
    r = run_cli("run", "--cycles", 30, "--out", out, "--plot", plot, "--json")
    assert r.returncode == 0, r.stderr
    obj = json.loads(r.stdout)
    assert obj["samples"] == round(30 * 20000 / 300) + 100
    assert 0.9e-6 < obj["mean_step_m"] < 1.4e-6  # design notes: ~1.1 um per cycle at 100 V, 300 Hz
    assert obj["net_travel_m"] == pytest.approx(obj["mean_step_m"] * 30)
    assert obj["faults"] == [] and obj["out"] == str(out)
    assert obj["link"]["framing_errors"] == 0  # a clean link garbles nothing
    rec = read_recording(out)
    assert rec.setup == "idm" and rec.meta["fs_hz"] == "20000" and rec.meta["optics_n"] == "128"
    assert rec.meta["complete"] == "true" and len(rec) == obj["samples"]
    assert plot.stat().st_size > 10_000
    back = run_cli("run", "--duty", 0.05, "--cycles", 10, "--out", tmp_path / "b.csv", "--json")
    assert json.loads(back.stdout)["mean_step_m"] < -0.5e-6


def test_sim_equals_run_and_replay_equals_both(tmp_path):
    run_csv, sim_csv, replay_csv = tmp_path / "run.csv", tmp_path / "sim.csv", tmp_path / "replay.csv"
    args = ("--wave", "sawtooth", "--amp", 70, "--freq", 450, "--duty", 0.9, "--cycles", 9, "--setup", "piezo")
    assert run_cli("run", *args, "--out", run_csv).returncode == 0
    assert run_cli("sim", *args, "--out", sim_csv).returncode == 0
    assert run_cli("sim", "--drive", run_csv, "--out", replay_csv).returncode == 0
    a, b, c = (read_recording(p) for p in (run_csv, sim_csv, replay_csv))
    assert a.setup == b.setup == c.setup == "piezo"
    assert np.array_equal(a.extra["word"], b.extra["word"]) and np.array_equal(a.extra["word"], c.extra["word"])
    assert open(run_csv).read().split("t_s,")[1] == open(sim_csv).read().split("t_s,")[1]  # same rows, byte for byte


@pytest.mark.parametrize(
    "args, msg",
    [(("--duty", "1.5"), "duty"), (("--duty", "0"), "duty"), (("--amp", "120"), "amplitude"), (("--freq", "6000"), "frequency"),
     (("--freq", "-1"), "frequency"), (("--cycles", "0"), "cycles"), (("--port", "/dev/does-not-exist"), "no such device"),
     (("--device", "nope.toml"), "cannot read"), (("--wave", "table"), "--table"), (("--plot", "x.txt"), "plot")],
)
def test_bad_input_is_one_line_nonzero_before_anything_runs(args, msg, tmp_path):
    r = run_cli("run", *args, "--out", tmp_path / "x.csv")
    assert r.returncode != 0
    assert msg in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())  # nothing recorded, nothing moved


def test_bad_wave_name_is_a_usage_error(tmp_path):
    r = run_cli("run", "--wave", "zigzag")
    assert r.returncode == 2 and "zigzag" in r.stderr and "Traceback" not in r.stderr


def test_malformed_profile_names_the_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[plant]\nk = -5\n")
    r = run_cli("run", "--device", p)
    assert r.returncode == 1 and "[plant] k" in r.stderr and "Traceback" not in r.stderr


def test_emulator_dies_with_its_parent(tmp_path):
    """PR_SET_PDEATHSIG: killing the host leaves no emulator behind."""
    code = (
        "from idmbench.transport.spawn import EmulatorProcess; import sys, time\n"
        "e = EmulatorProcess(['--serial', 'pty']); print(e.proc.pid, flush=True); time.sleep(60)\n"
    )
    host = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    child = int(host.stdout.readline())
    host.kill()
    host.wait()
    for _ in range(100):
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        os.kill(child, signal.SIGKILL)
        pytest.fail("emulator outlived its parent")


def test_plot_command(tmp_path):
    a = tmp_path / "a.csv"
    assert run_cli("sim", "--cycles", 5, "--out", a).returncode == 0
    r = run_cli("plot", a, a, "--out", tmp_path / "p.png")
    assert r.returncode == 0 and (tmp_path / "p.png").stat().st_size > 10_000
    r = run_cli("plot", tmp_path / "missing.csv", "--out", tmp_path / "q.png")
    assert r.returncode == 1 and "no such file" in r.stderr


def test_safety_limits_host_and_device_independently(tmp_path, emulator):
    r = run_cli("run", "--amp", 80, "--max-amp", 60, "--out", tmp_path / "a.csv")
    assert r.returncode == 1 and "host safety limit 60 V" in r.stderr
    r = run_cli("run", "--freq", 900, "--max-freq", 500, "--out", tmp_path / "b.csv")
    assert r.returncode == 1 and "host safety limit 500 Hz" in r.stderr
    dev = tmp_path / "lim.toml"
    dev.write_text("[device]\nmax_amp_v = 50\nmax_freq_hz = 1000\n")
    # the host learns the device's limits from HELLO and refuses before Configure
    r = run_cli("run", "--amp", 60, "--device", dev, "--out", tmp_path / "c.csv")
    assert r.returncode == 1 and "at most 50 V" in r.stderr and not list(tmp_path.glob("c.csv*"))
    # and the device refuses on its own, whatever a host sends
    emu = emulator("--serial", "pty", "--device", str(dev))
    with SerialTransport(emu.url) as tr:
        client = BenchClient(tr)
        assert client.hello().max_amp_v == 50
        with pytest.raises(DeviceRefused, match="limits"):
            client.request(Configure(wave=Wave.SAWTOOTH, amp_v=60.0, freq_hz=300.0, duty=0.95, cycles=1, hold_ticks=0, setup=Setup.IDM))
        with pytest.raises(DeviceRefused, match="limits"):
            client.request(Configure(wave=Wave.SAWTOOTH, amp_v=40.0, freq_hz=2000.0, duty=0.95, cycles=1, hold_ticks=0, setup=Setup.IDM))
