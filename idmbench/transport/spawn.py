"""Start the emulator (``python -m firmware_sim``) as a child process and stop it cleanly.

The child gets ``PR_SET_PDEATHSIG`` so it never outlives the host, prints one ``READY <url>``
line within a deadline, and is stopped with terminate -> wait -> kill.
"""

from __future__ import annotations

import ctypes
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from typing import Sequence

from idmbench.errors import LinkError

READY_TIMEOUT_S = 120.0
"""The first start on a fresh install compiles the numba kernels (the planar plant's and the
camera's take tens of seconds on a loaded 2-core machine); later starts load them from the cache."""


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


class EmulatorProcess:
    """A running ``firmware_sim``; ``url`` is what its READY line announced."""

    def __init__(self, args: Sequence[str], ready_timeout_s: float = READY_TIMEOUT_S):
        cmd = [sys.executable, "-m", "firmware_sim", *args]
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        # firmware_sim sits beside idmbench (installed, or a source tree used from another folder)
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env["PYTHONPATH"] = os.pathsep.join([root] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        # stderr to a file, not a pipe: a chatty child must never block on a full pipe
        self._stderr = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._stderr,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None, env=env,
        )
        self.url = self._wait_ready(ready_timeout_s)

    def _wait_ready(self, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        buf = b""
        fd = self.proc.stdout.fileno()
        while time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                break
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            buf += chunk
            if b"\n" in buf:
                line = buf.split(b"\n", 1)[0].decode("utf-8", "replace").strip()
                if line.startswith("READY "):
                    return line.split(" ", 1)[1]
                break
        if self.proc.poll() is None:
            time.sleep(0.05)
        err = self.stderr_tail()
        self.stop()
        raise LinkError(f"emulator did not become ready: {err or buf.decode('utf-8', 'replace').strip() or 'no output'}")

    def stderr_tail(self) -> str:
        """Last line the emulator wrote to stderr (for error messages)."""
        try:
            self._stderr.seek(0)
            lines = self._stderr.read().decode("utf-8", "replace").strip().splitlines()
            return lines[-1] if lines else ""
        except (OSError, ValueError):
            return ""

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 3.0) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout_s)
        if self.proc.stdout:
            self.proc.stdout.close()

    def __enter__(self) -> "EmulatorProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
