"""Injected link and process faults ([faults] table of a device profile), for tests and demos."""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from idmbench.model.profile import FaultConfig


class FaultyLink:
    """Wraps a device link: flips and drops a fraction of the bytes, both ways (seeded)."""

    def __init__(self, inner, faults: FaultConfig):
        self.inner = inner
        self.corrupt_rate = faults.corrupt_rate
        self.drop_rate = faults.drop_rate
        self.rng = np.random.default_rng(faults.link_seed)
        self.flipped = 0
        self.dropped = 0

    def fileno(self) -> int:
        return self.inner.fileno()

    def _mangle(self, data: bytes) -> bytes:
        if not data:
            return data
        buf = np.frombuffer(data, dtype=np.uint8).copy()
        flip = self.rng.random(len(buf)) < self.corrupt_rate
        if flip.any():
            # xor with a non-zero mask: a flipped byte always differs
            buf[flip] ^= self.rng.integers(1, 256, int(flip.sum()), dtype=np.uint8)
            self.flipped += int(flip.sum())
        keep = self.rng.random(len(buf)) >= self.drop_rate
        self.dropped += int((~keep).sum())
        return buf[keep].tobytes()

    def recv(self) -> bytes | None:
        data = self.inner.recv()
        return None if data is None else self._mangle(data)

    def send(self, data: bytes) -> None:
        self.inner.send(self._mangle(data))


class ProcessFaults:
    """Crash or stall the emulator when the run reaches a given bench time."""

    def __init__(self, faults: FaultConfig, fs_hz: float):
        self.crash_tick = None if faults.crash_at_s is None else int(round(faults.crash_at_s * fs_hz))
        self.stall_tick = None if faults.stall_at_s is None else int(round(faults.stall_at_s * fs_hz))

    def limit(self, tick: int, n: int) -> int:
        """How many of the next ``n`` ticks may run before a fault is due."""
        for t in (self.crash_tick, self.stall_tick):
            if t is not None and t >= tick:
                n = min(n, t - tick)
        return n

    def check(self, tick: int) -> None:
        if self.crash_tick is not None and tick >= self.crash_tick:
            print(f"firmware-sim: injected crash at tick {tick}", file=sys.stderr, flush=True)
            os._exit(3)
        if self.stall_tick is not None and tick >= self.stall_tick:
            print(f"firmware-sim: injected stall at tick {tick}", file=sys.stderr, flush=True)
            while True:  # alive but deaf and mute, like a hung DSP
                time.sleep(3600)
