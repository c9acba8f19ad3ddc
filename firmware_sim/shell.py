"""The emulator's I/O shell: a raw pty or a loopback TCP socket, and the event loop.

The loop serves requests first and runs plant ticks in the gaps (virtual time: as fast as the
host reads, waiting when the run buffer is full), or paced to the wall clock with --realtime.
"""

from __future__ import annotations

import errno
import os
import select
import signal
import socket
import sys
import time
import tty

import numpy as np

from idmbench.model.bench import DEFAULT_SUBSTEPS, BenchModel
from idmbench.model.profile import DeviceProfile
from idmbench.protocol import DeviceConnection

from firmware_sim.faults import FaultyLink, ProcessFaults
from firmware_sim.session import DeviceSession

BATCH_TICKS = 2000  # ~1 ms of compute between looks at the link
HOST_TIMEOUT_S = 2.0  # running without a request for this long: the host is gone -> 0 V, idle
REALTIME_LAG_S = 0.002  # later than this behind the wall clock counts as an overrun


class ShellError(Exception):
    """The shell could not start (bad --serial, port in use)."""


class HostGone(Exception):
    pass


def _warm_up(profile: DeviceProfile, substeps: int | None) -> None:
    # compile (or load from cache) the numba kernels before READY, so the first request is fast
    if profile.is_planar:
        from idmbench.model.planar_bench import PlanarBenchModel

        PlanarBenchModel(profile, substeps).step(np.zeros((4, 3), dtype=np.uint8))
        return
    for setup in ("idm", "piezo"):
        BenchModel(profile, setup, substeps or DEFAULT_SUBSTEPS).step(np.zeros(4, dtype=np.uint8))


def _warm_up_camera(profile: DeviceProfile) -> None:
    # the camera's rendering kernels too, on a tiny frame of the profile's target
    import dataclasses

    from idmbench.model.camera import CameraConfig, render_frame

    config = dataclasses.replace(profile.camera or CameraConfig(), width=16, height=16, centre_px=None)
    render_frame(config, np.zeros((2, 3)), np.random.default_rng(0))


def serve(serial: str, profile: DeviceProfile, realtime: bool = False, substeps: int | None = None,
          can: str | None = None, camera_dir: str | None = None) -> None:
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    store = None
    if camera_dir is not None:
        from firmware_sim.camera_store import FrameStore

        store = FrameStore(camera_dir)
        _warm_up_camera(profile)
    session = DeviceSession(profile, substeps, store)
    if can is not None:
        from firmware_sim.slcan import open_slcan_pty  # the emulator as an SLCAN adapter (docs/can.md)

        link, path, tap = open_slcan_pty(can)
        _warm_up(profile, substeps)
        print(f"READY {path}\nTAP {tap}", flush=True)
        serve_link(link, session, realtime)
        return
    if serial == "pty":
        _warm_up(profile, substeps)
        master, slave = os.openpty()
        tty.setraw(slave)  # a fresh pty echoes and maps newlines: raw bytes only
        print(f"READY {os.ttyname(slave)}", flush=True)
        # keep the slave open ourselves, so the master never reads EIO between host connections
        serve_link(FdLink(master), session, realtime)
        return
    if serial.startswith("tcp:"):
        try:
            port = int(serial[4:])
        except ValueError:
            raise ShellError(f"--serial {serial}: expected tcp:PORT") from None
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            srv.bind(("127.0.0.1", port))  # loopback only, never beyond
        except OSError as exc:
            raise ShellError(f"cannot listen on 127.0.0.1:{port}: {exc.strerror}") from None
        srv.listen(1)
        _warm_up(profile, substeps)
        print(f"READY socket://127.0.0.1:{srv.getsockname()[1]}", flush=True)
        while True:
            client, _ = srv.accept()
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                serve_link(FdLink(client.fileno(), is_socket=True), session, realtime)
            finally:
                client.close()
        return
    raise ShellError(f"--serial {serial}: expected pty or tcp:PORT")


class FdLink:
    """The device's end of a byte link on a file descriptor (pty master or TCP socket).

    Other links (SLCAN, fault injection) wrap or replace this: the loop needs only
    ``fileno()``, ``recv()`` (protocol bytes, b"" for nothing yet, None when the host closed)
    and ``send(protocol bytes)``.
    """

    def __init__(self, fd: int, is_socket: bool = False):
        self.fd = fd
        self.is_socket = is_socket

    def fileno(self) -> int:
        return self.fd

    def recv(self) -> bytes | None:
        try:
            data = os.read(self.fd, 1 << 16)
        except OSError as exc:
            if exc.errno == errno.EIO:  # no host has the pty open (yet)
                time.sleep(0.01)
                return b""
            raise HostGone() from exc
        if not data:
            return None if self.is_socket else b""
        return data

    def send(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(self.fd, view)
            except BlockingIOError:
                select.select([], [self.fd], [], 1.0)
                continue
            except OSError as exc:
                raise HostGone() from exc
            view = view[n:]


def serve_link(link, session: DeviceSession, realtime: bool) -> None:
    """Serve one host on ``link`` until it disconnects (socket) or forever (pty)."""
    faults = session.profile.faults
    if faults.link_faulty:
        link = FaultyLink(link, faults)
    process_faults = ProcessFaults(faults, session.core.fs_hz)
    conn = DeviceConnection()
    pacer = _Pacer() if realtime else None
    last_rx = time.monotonic()
    while True:
        busy = session.running and session.core.buffer.free > 0
        timeout = 0.0 if busy else 0.05
        if pacer and busy:
            timeout = pacer.wait_s(session)
        readable, _, _ = select.select([link], [], [], timeout)
        if readable:
            try:
                data = link.recv()
                if data is None:
                    session.host_lost()
                    return
                if data:
                    last_rx = time.monotonic()
                    conn.receive_data(data)
                    _answer(conn, session, link)
            except HostGone:
                session.host_lost()
                return
        if session.running:
            tick = session.core.run.tick
            batch = process_faults.limit(tick, BATCH_TICKS)
            if batch == 0:
                process_faults.check(tick)
            if pacer:
                pacer.run(session, batch)
            else:
                session.advance(batch)
            # silent that long, and nothing waiting either: a long batch (camera frames rendered in
            # it) must not count the host's requests queued meanwhile as silence
            if time.monotonic() - last_rx > HOST_TIMEOUT_S and not select.select([link], [], [], 0)[0]:
                session.host_lost()
        elif pacer:
            pacer.report()


def _answer(conn: DeviceConnection, session: DeviceSession, link) -> None:
    out = bytearray()
    while (ev := conn.next_event()) is not None:
        out += conn.send_reply(ev.seq, session.handle(ev.message))
    out += conn.pending_output()
    if out:
        link.send(bytes(out))


class _Pacer:
    """--realtime: ticks no faster than the wall clock; counts overruns (late by > 2 ms)."""

    def __init__(self) -> None:
        self.t0: float | None = None
        self.run_id = None
        self.overruns = 0
        self.max_lag_s = 0.0
        self.reported = True

    def _due(self, session: DeviceSession) -> int:
        run = session.core.run
        if self.run_id is not run:
            self.run_id, self.t0, self.overruns, self.max_lag_s, self.reported = run, time.monotonic(), 0, 0.0, False
        return int((time.monotonic() - self.t0) * session.core.fs_hz) - run.tick

    def wait_s(self, session: DeviceSession) -> float:
        due = self._due(session)
        return 0.0 if due > 0 else 1.0 / session.core.fs_hz

    def run(self, session: DeviceSession, max_ticks: int = BATCH_TICKS) -> None:
        due = self._due(session)
        if due <= 0:
            return
        lag = due / session.core.fs_hz
        self.max_lag_s = max(self.max_lag_s, lag)
        if lag > REALTIME_LAG_S:
            self.overruns += 1
        session.advance(min(due, max_ticks))

    def report(self) -> None:
        if not self.reported and self.run_id is not None:
            print(f"firmware-sim: realtime run of {self.run_id.tick} ticks: max lag {self.max_lag_s * 1e3:.2f} ms, "
                  f"{self.overruns} overruns (> {REALTIME_LAG_S * 1e3:.0f} ms late)", file=sys.stderr, flush=True)
            self.reported = True
