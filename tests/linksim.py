"""A simulated, seeded, faulty link between the host's BenchClient and a real firmware_sim
DeviceSession behind a DeviceConnection, in virtual time (no processes, no sleeping).

Each direction is a :class:`NoisyChannel`: per byte it flips (``corrupt``) or drops (``drop``);
per chunk it duplicates the chunk (``dup``), cuts it short (``truncate``) and adds a random
latency (``delay_s``; the link stays ordered, as docs/protocol.md section 1 assumes). The
device runs plant ticks as virtual time passes (20 kHz, as fast as its buffer allows).

Used by tests/test_link_stall.py, tests/test_protocol_fuzz.py and benchmarks/protocol_fuzz.py.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np

from idmbench.model.profile import DeviceProfile
from idmbench.protocol import DeviceConnection
from idmbench.transport.base import Transport

from firmware_sim.session import DeviceSession


class VirtualClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@dataclass
class Faults:
    """Fault rates of one direction: per byte (corrupt, drop), per chunk (dup, truncate)."""

    corrupt: float = 0.0
    drop: float = 0.0
    dup: float = 0.0
    truncate: float = 0.0
    delay_s: tuple[float, float] = (0.0005, 0.0005)  # latency range per chunk, s


@dataclass
class NoisyChannel:
    faults: Faults
    rng: np.random.Generator
    bytes_per_s: float = 1e6  # a long reply takes time to arrive (SLCAN-like links: ~1e5)
    chunk: int = 64  # bytes per delivery (a long frame arrives in pieces)
    _free_at: float = 0.0
    damaged: int = field(default=0)

    def transmit(self, data: bytes, t: float) -> list[tuple[float, bytes]]:
        """Deliveries (arrival time, bytes) of ``data`` sent at ``t``, in order."""
        f, rng = self.faults, self.rng
        buf = np.frombuffer(data, dtype=np.uint8).copy()
        if f.corrupt:
            flip = rng.random(len(buf)) < f.corrupt
            buf[flip] ^= rng.integers(1, 256, int(flip.sum()), dtype=np.uint8)
            self.damaged += int(flip.sum())
        if f.drop:
            keep = rng.random(len(buf)) >= f.drop
            self.damaged += int((~keep).sum())
            buf = buf[keep]
        out = buf.tobytes()
        if f.truncate and len(out) > 1 and rng.random() < f.truncate:
            out = out[: int(rng.integers(1, len(out)))]
            self.damaged += 1
        if f.dup and rng.random() < f.dup:
            out = out + out
        lo, hi = f.delay_s
        start = max(self._free_at, t + float(rng.uniform(lo, hi)))
        deliveries = []
        for i in range(0, len(out), self.chunk):
            piece = out[i : i + self.chunk]
            start += len(piece) / self.bytes_per_s
            deliveries.append((start, piece))
        self._free_at = start
        return deliveries


class SimDevice:
    """The emulator's request loop (firmware_sim/shell.py _answer) on a DeviceSession, logging
    every request it executes (``executed``: list of (seq, message, reply))."""

    def __init__(self, profile: DeviceProfile | None = None) -> None:
        self.session = DeviceSession(profile or DeviceProfile())
        self.conn = DeviceConnection()
        self.executed: list[tuple[int, object]] = []
        self._ticks_due = 0.0
        self._t = 0.0

    def run_until(self, t: float) -> None:
        """Let the DSP run (virtual time) up to ``t``."""
        if t <= self._t:
            return
        fs = self.session.core.fs_hz
        if self.session.running:
            self._ticks_due += (t - self._t) * fs
            n = int(self._ticks_due)
            if n > 0:
                self._ticks_due -= n
                while n > 0 and self.session.running and self.session.core.buffer.free > 0:
                    n -= max(1, self.session.advance(min(n, 20000)))
        else:
            self._ticks_due = 0.0
        self._t = t

    def receive(self, data: bytes) -> bytes:
        self.conn.receive_data(data)
        out = bytearray()
        while (ev := self.conn.next_event()) is not None:
            reply = self.session.handle(ev.message)
            self.executed.append((ev.seq, ev.message, reply))
            out += self.conn.send_reply(ev.seq, reply)
        out += self.conn.pending_output()
        return bytes(out)


class SimTransport(Transport):
    """The host's end of the simulated link (pass ``clock`` to BenchClient)."""

    description = "simulated link"

    def __init__(self, device: SimDevice, h2d: Faults, d2h: Faults, seed: int, bytes_per_s: float = 1e6,
                 clock: VirtualClock | None = None) -> None:
        rng = np.random.default_rng(seed)
        self.clock = clock or VirtualClock()
        self.device = device
        self.h2d = NoisyChannel(h2d, rng, bytes_per_s)
        self.d2h = NoisyChannel(d2h, rng, bytes_per_s)
        self._to_device: list[tuple[float, int, bytes]] = []
        self._to_host: list[tuple[float, int, bytes]] = []
        self._n = 0  # tie-breaker: keeps equal arrival times in sending order

    def _push(self, heap, deliveries) -> None:
        for t, data in deliveries:
            self._n += 1
            heapq.heappush(heap, (t, self._n, data))

    def write(self, data: bytes) -> None:
        self._push(self._to_device, self.h2d.transmit(data, self.clock.now))

    def _device_until(self, t: float) -> None:
        while self._to_device and self._to_device[0][0] <= t:
            ta, _, data = heapq.heappop(self._to_device)
            self.device.run_until(ta)
            reply = self.device.receive(data)
            if reply:
                self._push(self._to_host, self.d2h.transmit(reply, ta))
        self.device.run_until(t)

    def read_some(self, timeout_s: float) -> bytes:
        end = self.clock.now + max(0.0, timeout_s)
        while True:
            nxt_dev = self._to_device[0][0] if self._to_device else float("inf")
            nxt_host = self._to_host[0][0] if self._to_host else float("inf")
            if nxt_host <= end and nxt_host <= nxt_dev:
                t, _, data = heapq.heappop(self._to_host)
                self.clock.now = max(self.clock.now, t)
                self.device.run_until(self.clock.now)
                return data
            if nxt_dev <= end:
                self._device_until(nxt_dev)
                continue
            self.clock.now = end
            self.device.run_until(end)
            return b""

    def close(self) -> None:
        pass
