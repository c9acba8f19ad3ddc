"""End to end over CAN: python-can's stock ``slcan`` client against the emulator as an SLCAN adapter.

The emulator runs as a subprocess (``--can slcan-pty``); faults are injected with its test-only
FIRMWARE_SIM_TEST_CAN_* environment variables (firmware_sim/slcan.py, docs/can.md).
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time

import can
import cantools
import numpy as np
import pytest

from conftest import ROOT, run_cli
from idmbench.client import BenchClient
from idmbench.errors import ConfigError, DeviceGone, LinkError
from idmbench.experiment.runner import run_on_bench
from idmbench.experiment.simulate import simulate_run
from idmbench.model.drive import WaveSpec
from idmbench.model.profile import load_profile
from idmbench.model.sensor import decode_words
from idmbench.recording import read_recording
from idmbench.transport.can_link import CanTransport, decode_capture, resolve_settings

SPEC = WaveSpec("sawtooth", 100, 300, 0.95, 12, hold_s=0.002)
TABLE = bytes(int(127.5 + 127.5 * np.sin(2 * np.pi * k / 97)) for k in range(6000))  # 2 UploadTable chunks


@pytest.fixture(autouse=True)
def no_can_config(monkeypatch):
    """Tests must not pick up a developer's CAN_* variables or ~/.canrc."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])


def connect(url: str, fd: bool = False) -> tuple[CanTransport, BenchClient]:
    tr = CanTransport.open(resolve_settings(channel=url, fd=fd))
    return tr, BenchClient(tr)


def expected(spec: WaveSpec):
    codes, counts = simulate_run(load_profile(None), spec, "idm")
    return codes, counts


@pytest.mark.parametrize("fd", [False, True], ids=["classic", "fd"])
def test_run_over_can_matches_host_model_exactly(emulator, fd):
    emu = emulator("--can", "slcan-pty")
    assert emu.url.startswith("/dev/pts/")
    tr, client = connect(emu.url, fd)
    try:
        info = client.hello()
        assert info.fs_hz == 20000
        out = run_on_bench(client, SPEC, "idm")
    finally:
        tr.close()
    codes, counts = expected(SPEC)
    assert np.array_equal(out.codes, codes) and np.array_equal(decode_words(out.words)[0], counts)
    st = tr.stats
    assert st["gaps"] == 0 and st["peer_reports"] == 0 and st["garbled"] == 0 and st["segments"] > (70 if fd else 500)


def test_one_second_of_samples_over_fd_and_a_table_over_classic(emulator):
    """Segmentation both ways: 20,000 samples (Data replies of ~8 KB = 128 FD frames each) and a
    6,000-code table (UploadTable requests of ~4 KB = ~590 classic frames each, counters wrap)."""
    emu = emulator("--can", "slcan-pty")
    second = WaveSpec("sawtooth", 100, 300, 0.95, 300)  # 1 s of bench time
    tr, client = connect(emu.url, fd=True)
    try:
        client.hello()
        t0 = time.monotonic()
        out = run_on_bench(client, second, "idm")
        elapsed = time.monotonic() - t0
    finally:
        tr.close()
    assert len(out.words) == 20000 and np.array_equal(decode_words(out.words)[0], expected(second)[1])
    assert elapsed < 6.0, f"1 s of samples took {elapsed:.2f} s over SLCAN FD (target 3 s)"  # 2x margin for a busy CI
    table = WaveSpec("table", cycles=1, table=TABLE)
    tr, client = connect(emu.url, fd=False)
    try:
        client.hello()
        out = run_on_bench(client, table, "idm")
    finally:
        tr.close()
    assert tr.stats["segments_sent"] > 850 and tr.stats["gaps"] == 0
    codes, counts = expected(table)
    assert np.array_equal(out.codes, codes) and np.array_equal(decode_words(out.words)[0], counts)


def test_lost_and_corrupted_frames_are_detected_recovered_and_data_identical(emulator, monkeypatch):
    # device -> host: segment 2000 lost (inside the 2nd Data reply), 3500 with a flipped bit;
    # host -> device: segment 300 lost (inside the first UploadTable request)
    monkeypatch.setenv("FIRMWARE_SIM_TEST_CAN_DROP_TX", "2000")
    monkeypatch.setenv("FIRMWARE_SIM_TEST_CAN_CORRUPT_TX", "3500")
    monkeypatch.setenv("FIRMWARE_SIM_TEST_CAN_DROP_RX", "300")
    emu = emulator("--can", "slcan-pty")
    spec = WaveSpec("table", cycles=1, table=TABLE)
    tr, client = connect(emu.url)
    try:
        client.hello()
        out = run_on_bench(client, spec, "idm")
    finally:
        tr.close()
    codes, counts = expected(spec)
    assert np.array_equal(out.codes, codes) and np.array_equal(decode_words(out.words)[0], counts)
    st, proto = tr.stats, client.conn.stats
    assert st["gaps"] == 1  # the lost device frame, seen by its counter
    assert st["peer_reports"] == 1 and tr.last_peer_report.code.name == "SEGMENT_GAP"  # the lost host frame
    assert proto["cobs_errors"] >= 1 and proto["crc_errors"] >= 1  # both damaged replies dropped, not delivered
    assert client.stats.retransmissions >= 3


def test_emulator_killed_mid_transfer_is_noticed_within_a_second(emulator):
    emu = emulator("--can", "slcan-pty")
    tr, client = connect(emu.url)
    killed: list[float] = []

    def kill_once(done, total):
        if not killed and done >= 3200:
            os.kill(emu.proc.pid, signal.SIGKILL)
            killed.append(time.monotonic())

    try:
        client.hello()
        with pytest.raises(LinkError) as err:
            run_on_bench(client, WaveSpec("sawtooth", 100, 300, 0.95, 600), "idm", progress=kill_once)
        noticed = time.monotonic() - killed[0]
    finally:
        tr.close()
    assert noticed < 1.0
    assert isinstance(err.value, DeviceGone) and "gone" in str(err.value) and "\n" not in str(err.value)


def test_cli_emulator_killed_mid_run_one_line_error_no_hang(emulator, tmp_path):
    emu = emulator("--can", "slcan-pty")
    out = tmp_path / "long.csv"
    cli = subprocess.Popen([sys.executable, "-m", "idmbench", "run", "--link", "can", "--channel", emu.url,
                            "--cycles", "3000", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        while not (tmp_path / "long.csv.partial").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)  # mid-transfer
        os.kill(emu.proc.pid, signal.SIGKILL)
        t_kill = time.monotonic()
        _, stderr = cli.communicate(timeout=10)
        took = time.monotonic() - t_kill
    finally:
        if cli.poll() is None:
            cli.kill()
            cli.wait()
    assert cli.returncode == 1 and took < 3.0  # ~1 s of it is the CLI's own exit (python, numba)
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1
    assert "gone" in stderr and "kept in" in stderr
    assert read_recording(str(out) + ".partial").meta["complete"] == "false"


def _emulator_pids() -> set[int]:
    pids = set()
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                cmd = open(f"/proc/{d}/cmdline", "rb").read().split(b"\0")
            except OSError:
                continue
            if b"firmware_sim" in cmd and b"--can" in cmd:
                pids.add(int(d))
    return pids


def test_cli_recordings_over_can_classic_fd_and_serial_are_byte_identical(tmp_path):
    before = _emulator_pids()
    files = {}
    for name, args in (("can", ["--link", "can"]), ("fd", ["--link", "can", "--fd"]), ("serial", [])):
        files[name] = tmp_path / f"{name}.csv"
        r = run_cli("run", *args, "--cycles", 30, "--duty", 0.9, "--out", files[name], "--json")
        assert r.returncode == 0, r.stderr
        link = json.loads(r.stdout)["link"]
        assert link["url"].startswith("CAN slcan:/dev/pts/") == (name != "serial")
    data = {k: p.read_bytes() for k, p in files.items()}
    assert data["can"] == data["serial"] and data["fd"] == data["serial"]  # header and rows, byte for byte
    r = run_cli("info", "--link", "can", "--bitrate", 1000000, "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["port"].startswith("CAN slcan:") and "(1000k)" in json.loads(r.stdout)["port"]
    time.sleep(0.2)
    assert not (_emulator_pids() - before), "an emulator outlived the CLI"


@pytest.mark.parametrize("args, msg", [
    (("--channel", "/dev/pts/0"), "need --link can"),
    (("--link", "can", "--port", "/dev/pts/0"), "--port is for --link serial"),
    (("--link", "can", "--can-interface", "socketcan"), "needs --channel"),
    (("--link", "can", "--can-interface", "nosuchbus"), "not known to python-can"),
    (("--link", "can", "--channel", "/dev/does-not-exist"), "cannot open CAN slcan:/dev/does-not-exist"),
])
def test_cli_bad_can_options_are_one_line_errors(args, msg, tmp_path):
    r = run_cli("run", *args, "--out", tmp_path / "x.csv")
    assert r.returncode == 1 and msg in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not list(tmp_path.iterdir())


def test_settings_come_from_python_can_configuration(monkeypatch, tmp_path):
    s = resolve_settings()
    assert (s.interface, s.channel, s.bitrate, s.fd, s.data_bitrate) == ("slcan", None, 500000, False, 2000000)
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "can0")
    monkeypatch.setenv("CAN_BITRATE", "250000")
    s = resolve_settings()
    assert (s.interface, s.channel, s.bitrate) == ("socketcan", "can0", 250000)
    assert resolve_settings(channel="can1", bitrate=1000000).channel == "can1"  # the command line wins
    monkeypatch.delenv("CAN_INTERFACE")
    ini = tmp_path / "can.ini"
    ini.write_text("[default]\ninterface = pcan\nfd = True\ndata_bitrate = 5000000\nsleep_after_open = 0.5\n")
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(ini)])
    s = resolve_settings()
    assert (s.interface, s.fd, s.data_bitrate, s.extra) == ("pcan", True, 5000000, {"sleep_after_open": 0.5})
    monkeypatch.setenv("CAN_BITRATE", "fast")
    with pytest.raises(ConfigError, match="CAN settings"):
        resolve_settings()


def _spawn_with_tap():
    """The emulator started by hand, as a user watching the bus does: READY and TAP lines."""
    proc = subprocess.Popen([sys.executable, "-m", "firmware_sim", "--can", "slcan-pty"], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, cwd=ROOT)
    buf, deadline = b"", time.monotonic() + 30
    while buf.count(b"\n") < 2 and time.monotonic() < deadline:
        if select.select([proc.stdout], [], [], 1.0)[0]:
            buf += os.read(proc.stdout.fileno(), 4096)
    lines = dict(line.split(" ", 1) for line in buf.decode().strip().splitlines())
    return proc, lines["READY"], lines["TAP"]


def test_tap_sees_both_directions_decodable_with_the_dbc(tmp_path):
    proc, adapter, tap = _spawn_with_tap()
    try:
        # what `python -m can.logger -i slcan -c TAP --bus-kwargs sleep_after_open=0` does
        monitor = can.Bus(interface="slcan", channel=tap, bitrate=500000, sleep_after_open=0, listen_only=True)
        captured: list[can.Message] = []
        stop = threading.Event()

        def listen():
            while not stop.is_set():
                m = monitor.recv(0.05)
                if m is not None:
                    captured.append(m)

        t = threading.Thread(target=listen)
        t.start()
        try:
            tr, client = connect(adapter)
            try:
                assert tr.bus.get_version(1.0) == (10, 13) and tr.bus.get_serial_number(1.0) == "IDMB"  # CANable-like
                client.hello()
                run_on_bench(client, WaveSpec("sawtooth", 50, 500, 0.9, 3), "idm")
                transmissions = client.stats.requests + client.stats.retransmissions  # a retransmission is on the bus too
            finally:
                tr.close()
            time.sleep(0.3)
        finally:
            stop.set()
            t.join()
            monitor.shutdown()
    finally:
        proc.terminate()
        proc.wait(5)
    db = cantools.database.load_file(str(ROOT / "configs" / "idmbench.dbc"))
    assert all(db.decode_message(m.arbitration_id, m.data, allow_truncated=True)["SegCounter"] >= 0 for m in captured)
    log = tmp_path / "run.asc"
    with can.Logger(str(log)) as writer:  # the file `python -m can.logger -f run.asc` writes
        for m in captured:
            writer(m)
    seen = [(d, type(msg).__name__) for _, d, msg in decode_capture(can.LogReader(str(log)))]
    sent = [n for d, n in seen if d == "host->device"]
    answers = [n for d, n in seen if d == "device->host"]
    assert sent[:3] == ["Hello", "GetStatus", "Configure"] and len(sent) == transmissions
    assert answers[:3] == ["HelloReply", "Status", "Ack"] and "Data" in answers and len(answers) == transmissions


def test_emulated_adapter_answers_slcan_commands_like_a_canable():
    from firmware_sim.slcan import CanFrame, SlcanPort, format_frame, parse_frame

    r, w = os.pipe()
    try:
        port = SlcanPort(w)

        def say(cmds: bytes):
            frames = port.feed(cmds)
            port.flush()
            return os.read(r, 4096), [f for f, _ in frames]

        assert say(b"t1202AABB\r") == (b"\a", [])  # closed: not transmitted
        assert say(b"C\rS6\r\rY2\rO\r") == (b"\r" * 5, [])  # what python-can sends for 500k / 2M
        assert (port.is_open, port.bitrate, port.data_bitrate) == (True, 500_000, 2_000_000)
        assert say(b"S4\rV\rN\rF\r") == (b"\aV1013\rNIDMB\rF00\r", [])  # no bit rate change while open
        out, frames = say(b"t1202AABB\rb1209" + b"11" * 12 + b"\rR123456783\rt12\rt1203AA\rX\r")
        assert out == b"\r\r\r\a\a\a"
        assert frames == [CanFrame(0x120, b"\xaa\xbb", dlc=2), CanFrame(0x120, b"\x11" * 12, fd=True, brs=True, dlc=9),
                          CanFrame(0x12345678, extended=True, remote=True, dlc=3)]
        for f in frames:
            assert parse_frame(format_frame(f)[:-1]) == f
        assert say(b"L\rt1200\r") == (b"\r\a", [])  # listen-only: delivers, never transmits
    finally:
        os.close(r)
        os.close(w)


def test_a_planar_run_over_can_is_identical_to_the_host_model(tmp_path):
    out, ref = tmp_path / "can.csv", tmp_path / "sim.csv"
    args = ["--stage", "planar", "--move", "+y", "--cycles", "12"]
    r = run_cli("run", *args, "--link", "can", "--fd", "--out", out)
    assert r.returncode == 0, r.stderr
    assert run_cli("sim", *args, "--out", ref).returncode == 0
    a, b = read_recording(out, stage="planar"), read_recording(ref, stage="planar")
    for key in ("word_x", "word_y1", "word_y2", "da1_code", "da2_code", "da3_code"):
        assert np.array_equal(a.extra[key], b.extra[key]), key
