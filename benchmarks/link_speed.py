"""Samples/s read back from the emulator over each link: serial pty, TCP, CAN classic and CAN FD.

Run from the repository root::

    python benchmarks/link_speed.py            # 5 runs per link, median
    python benchmarks/link_speed.py --runs 9 --json

For every link a fresh emulator is started (``--serial pty``, ``--serial tcp:0``, ``--can
slcan-pty``); the CAN links use python-can's stock ``slcan`` interface, classic (8-byte frames,
500 kbit/s) and FD (64-byte frames, 500 kbit/s / 2 Mbit/s). Two figures per link, each the
median of ``--runs`` runs:

* read back: a 1 s run (20,000 samples, ~100 KB) is finished on the device first (its buffer is
  made large enough), then the samples are read with back-to-back Read requests. Pure link speed.
* run: ``run_on_bench`` for the same 1 s waveform with the default device buffer (the device
  computes while the host reads, as in ``idmbench run``).

The emulator does not model bus bit time (it passes frames as fast as the host takes them), so
the CAN figures are what the host side can take in: python-can's slcan client reads its serial
port one byte per call, and every CAN frame costs a full SLCAN text line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from idmbench.client import BenchClient  # noqa: E402
from idmbench.experiment.runner import run_on_bench  # noqa: E402
from idmbench.model.drive import WaveSpec  # noqa: E402
from idmbench.protocol import DeviceState  # noqa: E402
from idmbench.transport.serial_link import SerialTransport  # noqa: E402
from idmbench.transport.spawn import EmulatorProcess  # noqa: E402

ONE_SECOND = WaveSpec("sawtooth", 100, 300, 0.95, 300)  # 20,000 ticks at 20 kHz
LINKS = {
    "serial pty": (["--serial", "pty"], None),
    "TCP loopback": (["--serial", "tcp:0"], None),
    "CAN classic (slcan)": (["--can", "slcan-pty"], False),
    "CAN FD (slcan)": (["--can", "slcan-pty"], True),
}


def _connect(url: str, fd: bool | None):
    if fd is None:
        return SerialTransport(url)
    from idmbench.transport.can_link import CanTransport, resolve_settings

    return CanTransport.open(resolve_settings(channel=url, fd=fd))


def read_back_s(client: BenchClient) -> tuple[float, int]:
    """Finish a 1 s run on the device, then time reading all its samples back (s, samples)."""
    info = client.info or client.hello()
    client.configure(ONE_SECOND, "idm", float(info.fs_hz))
    client.start()
    while client.status().state == DeviceState.RUNNING:
        time.sleep(0.005)
    total = client.status().samples_stored
    t0 = time.perf_counter()
    got = 0
    while got < total:
        got += len(client.read(got, 1600).words)
    return time.perf_counter() - t0, got


def measure(args: list[str], fd: bool | None, runs: int, big_buffer: str) -> dict:
    reads, fulls, retx = [], [], 0
    with EmulatorProcess(args + ["--device", big_buffer]) as emu:
        tr = _connect(emu.url, fd)
        try:
            client = BenchClient(tr)
            client.hello()
            for _ in range(runs):
                t, n = read_back_s(client)
                reads.append(n / t)
        finally:
            tr.close()
    with EmulatorProcess(args) as emu:
        tr = _connect(emu.url, fd)
        try:
            client = BenchClient(tr)
            client.hello()
            for _ in range(runs):
                before = client.stats.retransmissions
                t0 = time.perf_counter()
                out = run_on_bench(client, ONE_SECOND, "idm")
                fulls.append(len(out.words) / (time.perf_counter() - t0))
                retx += client.stats.retransmissions - before
        finally:
            tr.close()
    read_sps, run_sps = statistics.median(reads), statistics.median(fulls)
    return {"read_back_samples_per_s": round(read_sps), "read_back_1s_s": round(20000 / read_sps, 3),
            "run_samples_per_s": round(run_sps), "run_1s_s": round(20000 / run_sps, 3),
            "retransmissions_per_run": retx / runs, "runs": runs}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5, help="runs per link (median reported)")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        big = Path(tmp) / "big-buffer.toml"
        big.write_text("[device]\nbuffer_capacity = 65536\n")
        results = {name: measure(args, fd, a.runs, str(big)) for name, (args, fd) in LINKS.items()}
    if a.json:
        print(json.dumps(results, indent=2))
        return
    print(f"1 s of bench time = 20,000 samples (~100 KB of Data replies); median of {a.runs} runs\n")
    print(f"| {'link':<20} | {'read back, samples/s':>20} | {'20,000 samples in':>17} | {'run_on_bench, samples/s':>23} | {'run in':>7} | {'retransm./run':>13} |")
    print(f"|{'-' * 22}|{'-' * 22}|{'-' * 19}|{'-' * 25}|{'-' * 9}|{'-' * 15}|")
    for name, r in results.items():
        print(f"| {name:<20} | {r['read_back_samples_per_s']:>20,} | {r['read_back_1s_s']:>15.3f} s | "
              f"{r['run_samples_per_s']:>23,} | {r['run_1s_s']:>5.2f} s | {r['retransmissions_per_run']:>13.1f} |")


if __name__ == "__main__":
    main()
