"""What one step of each planar kind is on the three DA channels (codes, shape (n, 3)).

The eight kinds (:data:`idmbench.control.planar.STEP_KINDS`): the six actuator pairs (one actuator
forward, one backward: directions 30, 90, ..., 330 deg, :data:`idmbench.model.planar_drive.PAIR_DIRECTIONS`)
and the two rotations (all three forward: clockwise; all three backward: counter-clockwise).

* **Single step** of a kind at DA code ``c``: each actuator makes the 1-D single step of its
  direction (:mod:`idmbench.control.steps`: forward = the slow rise and fast fall; backward = the
  fast rise, ``settle_ticks`` at the peak, the slow fall), placed so that **all fast edges fall on
  the same ticks** (a pair's forward fall and backward rise together: the rotations they cause
  cancel), then ``settle_ticks`` at 0 V before the result is read.
* **Coarse train** of ``n`` cycles of a kind at full amplitude: the ordinary planar drive
  (:func:`~idmbench.model.planar_drive.pair_move` / :func:`~idmbench.model.planar_drive.rotation`
  with edge alignment, so a backward channel is the exact mirror of the forward one), entered and
  left by one slow ramp per channel (a backward channel idles at the amplitude: without the ramps
  its first and last ticks would be fast edges that slip the plate), then ``settle_ticks`` at 0 V.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from idmbench.control.planar import STEP_KINDS  # noqa: F401 - the kinds' order, one definition
from idmbench.control.steps import backward_step, code_volts, forward_step
from idmbench.model.constants import FS_HZ
from idmbench.model.planar_drive import PAIR_DIRECTIONS, pair_move, planar_da_codes, rotation



def kind_directions(kind: str) -> tuple[int, int, int]:
    """Per actuator (1, 2, 3): +1 forward, -1 backward, 0 off."""
    if kind == "rot_cw":
        return (1, 1, 1)
    if kind == "rot_ccw":
        return (-1, -1, -1)
    if not kind.startswith("pair") or int(kind[4:]) not in PAIR_DIRECTIONS:
        raise ValueError(f"unknown planar step kind {kind!r}")
    fwd, bwd = PAIR_DIRECTIONS[int(kind[4:])]
    return tuple(1 if i == fwd else -1 if i == bwd else 0 for i in (1, 2, 3))  # type: ignore[return-value]


def _last_max(c: np.ndarray) -> int:
    return len(c) - 1 - int(np.argmax(c[::-1]))


@lru_cache(maxsize=4096)
def _single(kind: str, code: int, period: int, settle_ticks: int) -> bytes:
    dirs = kind_directions(kind)
    fwd = forward_step(code, period)
    bwd = backward_step(code, period, settle_ticks)
    # the forward fast fall starts after its last peak tick, the backward fast rise at its first
    # non-zero tick: shift the backward step so that both edges coincide
    edge_f = _last_max(fwd) + 1
    edge_b = int(np.argmax(bwd > 0)) if np.any(bwd > 0) else 0
    off_f, off_b = (0, edge_f - edge_b) if 1 in dirs else (0, 0)
    n = max(off_f + len(fwd) if 1 in dirs else 0, off_b + len(bwd) if -1 in dirs else 0) + int(settle_ticks)
    out = np.zeros((n, 3), np.uint8)
    for ch, d in enumerate(dirs):
        if d > 0:
            out[off_f:off_f + len(fwd), ch] = fwd
        elif d < 0:
            out[off_b:off_b + len(bwd), ch] = bwd
    return out.tobytes()


def planar_single_step(kind: str, code: int, period: int, settle_ticks: int) -> np.ndarray:
    """DA codes (n, 3) of one single step of ``kind`` at ``code`` and its settling wait at 0 V."""
    return np.frombuffer(_single(kind, int(code), int(period), int(settle_ticks)), np.uint8).reshape(-1, 3)


def _ramp(frm: np.ndarray, to: np.ndarray, ticks: int) -> np.ndarray:
    """``ticks`` rows going linearly from codes ``frm`` (exclusive) to ``to`` (inclusive)."""
    f = (np.arange(1, ticks + 1) / ticks)[:, None]
    return np.rint(frm[None, :] * (1 - f) + to[None, :] * f).astype(np.uint8)


@lru_cache(maxsize=1024)
def _train(kind: str, code: int, period: int, cycles: int, settle_ticks: int) -> bytes:
    amp, freq = code_volts(code), FS_HZ / period
    if kind.startswith("pair"):
        spec = pair_move(int(kind[4:]), amp_v=amp, freq_hz=freq, cycles=cycles)
    else:
        spec = rotation("cw" if kind == "rot_cw" else "ccw", amp_v=amp, freq_hz=freq, cycles=cycles)
    body = planar_da_codes(spec, 0, cycles * period, FS_HZ)
    zero = np.zeros(3)
    ramp_in = _ramp(zero, body[0].astype(float), period)[:-1]  # ends one tick short of the body's first
    ramp_out = _ramp(body[-1].astype(float), zero, period)
    rest = np.zeros((int(settle_ticks), 3), np.uint8)
    return np.concatenate([ramp_in, body, ramp_out, rest]).tobytes()


def planar_coarse_train(kind: str, code: int, period: int, cycles: int, settle_ticks: int) -> np.ndarray:
    """DA codes (n, 3) of ``cycles`` coarse cycles of ``kind`` at ``code``, ramped in and out, then
    ``settle_ticks`` at 0 V."""
    if cycles < 1:
        raise ValueError("a coarse train needs at least one cycle")
    return np.frombuffer(_train(kind, int(code), int(period), int(cycles), int(settle_ticks)), np.uint8).reshape(-1, 3)
