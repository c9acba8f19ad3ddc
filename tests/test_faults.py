"""Faults lose no data: every kept row is checked against a clean run of the host model."""

import json
import os
import signal
import time

import numpy as np
import pytest

from conftest import popen_cli, run_cli
from idmbench.client import BenchClient
from idmbench.model.drive import WaveSpec
from idmbench.protocol import DeviceState, FaultCode
from idmbench.recording import read_recording
from idmbench.transport.serial_link import SerialTransport

RUN = ("--wave", "sawtooth", "--amp", 90, "--freq", 400, "--duty", 0.9, "--cycles", 100, "--hold", 0)  # 5000 ticks


def profile(tmp_path, name, text):
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p


def clean_rows(tmp_path, device=None):
    out = tmp_path / "clean.csv"
    args = ["sim", *RUN, "--out", out] + (["--device", device] if device else [])
    assert run_cli(*args).returncode == 0
    return read_recording(out)


def assert_prefix_of_clean(kept, clean):
    n = len(kept)
    assert n > 0
    assert np.array_equal(kept.extra["word"], clean.extra["word"][:n])
    assert np.array_equal(kept.drive_v, clean.drive_v[:n])
    assert np.array_equal(kept.x_m, clean.x_m[:n])


# 1 % corruption (the stall of issue 13) is also reproduced in virtual time by tests/test_link_stall.py
# and measured on 20 link seeds by benchmarks/fault_recovery.py
@pytest.mark.parametrize("fault", ["corrupt_rate = 0.002", "drop_rate = 0.002",
                                   pytest.param("corrupt_rate = 0.01", marks=pytest.mark.long)])
def test_corrupted_or_dropped_bytes_are_recovered_exactly(tmp_path, fault):
    dev = profile(tmp_path, "noisy", f"[faults]\n{fault}\nlink_seed = 5\n")
    out = tmp_path / "noisy.csv"
    r = run_cli("run", *RUN, "--device", dev, "--out", out, "--json")
    assert r.returncode == 0, r.stderr
    link = json.loads(r.stdout)["link"]
    assert link["retransmissions"] > 0 and link["framing_errors"] > 0  # the faults really hit
    got, clean = read_recording(out), clean_rows(tmp_path, dev)
    assert len(got) == len(clean) == 5000
    assert_prefix_of_clean(got, clean)


def test_emulator_crash_is_one_line_nonzero_and_keeps_partial(tmp_path):
    # a 512-sample device buffer: the device runs at most 512 ticks ahead of what the host has
    dev = profile(tmp_path, "crash", "[device]\nbuffer_capacity = 512\n[faults]\ncrash_at_s = 0.1\n")
    out = tmp_path / "crash.csv"
    t0 = time.monotonic()
    r = run_cli("run", *RUN, "--device", dev, "--out", out)
    assert time.monotonic() - t0 < 15
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "kept" in r.stderr
    kept = read_recording(str(out) + ".partial")
    assert kept.meta["complete"] == "false" and 2000 - 512 <= len(kept) <= 2000
    assert_prefix_of_clean(kept, clean_rows(tmp_path))


def test_emulator_stall_is_noticed_within_a_second(tmp_path, emulator):
    dev = profile(tmp_path, "stall", "[faults]\nstall_at_s = 0.05\n")
    emu = emulator("--serial", "pty", "--device", str(dev))
    with SerialTransport(emu.url) as tr:
        client = BenchClient(tr)
        client.hello()
        client.configure(WaveSpec("sawtooth", 90, 400, 0.9, 100), "idm", 20000)
        client.start()
        got = 0
        from idmbench.errors import LinkTimeout

        with pytest.raises(LinkTimeout, match="no answer"):
            while True:
                t_req = time.monotonic()
                d = client.read(got, 1600)
                got += len(d.words)
        waited = time.monotonic() - t_req
    assert 0.9 <= waited < 1.5
    assert got <= 1000  # nothing after the stall (what the device made but we had not read yet is lost)


def test_stall_through_the_cli_keeps_data(tmp_path):
    dev = profile(tmp_path, "stall", "[device]\nbuffer_capacity = 512\n[faults]\nstall_at_s = 0.05\n")
    out = tmp_path / "stall.csv"
    r = run_cli("run", *RUN, "--device", dev, "--out", out)
    assert r.returncode == 1 and "no answer" in r.stderr and "Traceback" not in r.stderr
    kept = read_recording(str(out) + ".partial")
    assert 1000 - 512 <= len(kept) <= 1000
    assert_prefix_of_clean(kept, clean_rows(tmp_path))


def test_ctrl_c_stops_the_drive_and_keeps_data(tmp_path):
    out = tmp_path / "int.csv"
    # --realtime: 20 s of bench time takes 20 s, so the interrupt lands mid-run
    p = popen_cli("run", "--freq", 400, "--cycles", 8000, "--realtime", "--out", out)
    partial = tmp_path / "int.csv.partial"
    # a cold numba cache on a loaded machine can take a minute before the first sample
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and p.poll() is None and (not partial.exists() or partial.stat().st_size < 20_000):
        time.sleep(0.05)
    assert p.poll() is None, f"the run ended before the interrupt: {p.communicate()[1][-300:]}"
    if not partial.exists() or partial.stat().st_size < 20_000:
        p.kill()
        pytest.fail("no samples recorded within 180 s")
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)  # a loaded CI machine: stop, abandon, emulator teardown
    assert p.returncode == 130 and "interrupted: drive set to 0 V" in err and "kept in" in err and "Traceback" not in err
    kept = read_recording(partial)
    assert 0 < len(kept) < 100_000 and kept.meta["complete"] == "false"
    clean = tmp_path / "c.csv"
    assert run_cli("sim", "--freq", 400, "--cycles", 8000, "--out", clean).returncode == 0
    ref = read_recording(clean)
    assert np.array_equal(kept.extra["word"], ref.extra["word"][: len(kept)])


def test_host_that_vanishes_leaves_device_idle_at_zero_volts(emulator):
    emu = emulator("--serial", "tcp:0")
    tr = SerialTransport(emu.url)
    client = BenchClient(tr)
    client.hello()
    client.configure(WaveSpec("sawtooth", 90, 400, 0.9, 100000), "idm", 20000)  # 250 s of bench time
    client.start()
    assert client.status().state == DeviceState.RUNNING
    tr.close()  # gone without Stop
    time.sleep(0.3)
    with SerialTransport(emu.url) as tr2:
        st = BenchClient(tr2).status()
    assert st.state == DeviceState.IDLE and st.fault == FaultCode.HOST_LOST


def test_pty_host_silent_mid_run_trips_the_watchdog(emulator):
    emu = emulator("--serial", "pty")
    tr = SerialTransport(emu.url)
    client = BenchClient(tr)
    client.hello()
    client.configure(WaveSpec("sawtooth", 90, 400, 0.9, 100000), "idm", 20000)
    client.start()
    tr.close()
    time.sleep(2.6)  # HOST_WATCHDOG_MS = 2000
    with SerialTransport(emu.url) as tr2:
        st = BenchClient(tr2).status()
    assert st.state == DeviceState.IDLE and st.fault == FaultCode.HOST_LOST


def test_soak_hundreds_of_short_runs_on_one_emulator(emulator):
    from idmbench.experiment.runner import run_on_bench

    emu = emulator("--serial", "pty")
    pid = emu.proc.pid

    def rss_kb():
        with open(f"/proc/{pid}/status") as f:
            return int(next(line for line in f if line.startswith("VmRSS")).split()[1])

    spec = WaveSpec("sawtooth", 80, 2000, 0.9, 4)  # 40 ticks
    with SerialTransport(emu.url) as tr:
        client = BenchClient(tr)
        first = run_on_bench(client, spec, "idm")
        for _ in range(20):
            run_on_bench(client, spec, "idm")
        rss0, fds0 = rss_kb(), len(os.listdir(f"/proc/{pid}/fd"))
        t0 = time.monotonic()
        for _ in range(300):
            out = run_on_bench(client, spec, "idm")
            assert np.array_equal(out.words, first.words)
        elapsed = time.monotonic() - t0
        assert rss_kb() - rss0 < 5_000  # kB: no leak per run
        assert len(os.listdir(f"/proc/{pid}/fd")) == fds0
    assert elapsed < 60


def test_interrupt_mid_run_sends_stop_so_device_is_at_zero_volts(emulator):
    from idmbench.experiment.runner import run_on_bench

    emu = emulator("--serial", "pty")
    with SerialTransport(emu.url) as tr:
        client = BenchClient(tr)

        def interrupt(done, total):
            if done > 2000:
                raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            run_on_bench(client, WaveSpec("sawtooth", 90, 400, 0.9, 100000), "idm", progress=interrupt)
        st = client.status()
    # Stop reached the device: the run ended at once (DONE, 0 V) with fault ABORTED, long before its end
    assert st.state == DeviceState.DONE and st.fault == FaultCode.ABORTED and st.tick < st.total_ticks
