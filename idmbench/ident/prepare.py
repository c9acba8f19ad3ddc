"""Recordings as the estimator sees them, and the checks that refuse what cannot be identified.

Everything here looks only at the recording itself (columns and the few metadata keys of
docs/recording-format.md that describe the measurement: ``setup``, ``fs_hz``, ``optics_n``).
Run parameters (``wave``, ``amp_v``, ...) are never needed: recordings from other tools may
not have them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from idmbench.errors import RecordingError
from idmbench.experiment.simulate import drive_to_codes
from idmbench.ident.errors import IdentificationError
from idmbench.model.constants import OPTICS_N, V_MAX, count_m
from idmbench.model.drive import codes_to_volts
from idmbench.model.params import SETUPS
from idmbench.model.sensor import decode_words
from idmbench.recording import Recording

MIN_SAMPLES = 200
"""Fewer rows than this (10 ms at 20 kHz, ~20 periods of the rig's ringing) are refused."""

FROZEN_SAMPLES = 200
"""A noisy sensor repeating one value this long while the drive moves is taken as frozen/clipped."""

SETTLE_S = 0.005
"""A hold counts as settled this long after the last drive change, s (the rig's ringing decays
with 1 / (zeta omega_n) ~ 0.5 ms; 5 ms leaves < 1e-4 of it)."""


@dataclass
class Prepared:
    """One recording ready for the estimator (SI units).

    Attributes
    ----------
    name : recording name (file stem)
    setup : ``piezo`` or ``idm``
    fs_hz : tick rate, Hz
    x : measured position at the start of each tick, m
    v : drive held over each tick, V, as simulated (exact 8-bit code voltages when the drive is
        recognised as 8-bit DA codes, else the volts as recorded)
    drive_kind : how ``v`` was obtained (``da_code column``, ``8-bit DA codes``, ``volts as given``)
    optics_n, count_m : interferometer factor and one count, m (None when not known)
    floor_m : rms of the measurement about its local trend in settled holds, m (None: no holds)
    p_same : fraction of consecutive equal samples in settled holds (None: no holds)
    hold_samples : settled hold samples used for the floor
    complete : False for a partial recording (``complete: false``)
    """

    name: str
    setup: str
    fs_hz: float
    x: np.ndarray
    v: np.ndarray
    drive_kind: str
    optics_n: int | None
    count_m: float | None
    floor_m: float | None
    p_same: float | None
    hold_samples: int
    complete: bool

    @property
    def settle(self) -> int:
        return max(1, int(round(SETTLE_S * self.fs_hz)))

    @property
    def quantisation_rms_m(self) -> float | None:
        return None if self.count_m is None else self.count_m / math.sqrt(12.0)


def _fail(name: str, why: str) -> IdentificationError:
    return IdentificationError(f"not identifiable: {name}: {why}")


def settled_mask(drive_v: np.ndarray, settle: int) -> np.ndarray:
    """True at rows i where the drive acting before t_i (drive_v[i-1]) and the one held from t_i
    have been constant for at least ``settle`` ticks: the plant is back at rest."""
    v = np.asarray(drive_v)
    n = len(v)
    changed = np.zeros(n, dtype=bool)
    changed[1:] = v[1:] != v[:-1]
    last = np.maximum.accumulate(np.where(changed, np.arange(n), 0))
    return (np.arange(n) - last) >= settle


def _runs(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(start, length) of the runs of equal consecutive values of ``a``."""
    n = len(a)
    if n == 0:
        return np.zeros(0, int), np.zeros(0, int)
    brk = np.flatnonzero(a[1:] != a[:-1]) + 1
    starts = np.concatenate([[0], brk])
    lengths = np.diff(np.concatenate([starts, [n]]))
    return starts, lengths


def hold_floor(x: np.ndarray, v: np.ndarray, settle: int, min_len: int = 20) -> tuple[float | None, float | None, int]:
    """Noise floor from the settled parts of holds: (rms m, fraction of equal neighbours, samples).

    From second differences, x_i - (x_{i-1} + x_{i+1}) / 2, whose variance is 1.5 sigma^2 for
    white noise: a drift within the hold (creep: logarithmic, not a straight line) cancels,
    so it is not mistaken for noise.
    """
    s = settled_mask(v, settle)
    starts, lengths = _runs(s)
    sse, dof, same, pairs, used = 0.0, 0, 0, 0, 0
    for a, n in zip(starts, lengths):
        if not s[a] or n < min_len:
            continue
        seg = x[a:a + n]
        d2 = seg[1:-1] - 0.5 * (seg[:-2] + seg[2:])
        sse += float(np.einsum("i,i->", d2, d2)) / 1.5
        dof += n - 2
        same += int(np.count_nonzero(seg[1:] == seg[:-1]))
        pairs += n - 1
        used += n
    if dof <= 0:
        return None, None, 0
    return math.sqrt(sse / dof), same / pairs, used


def _optics(rec: Recording) -> int | None:
    """optics_n from the metadata, else recognised from x_m being whole counts, else None."""
    n = rec.meta_float("optics_n")
    if n is not None and int(n) in OPTICS_N:
        return int(n)
    x = np.asarray(rec.x_m, dtype=np.float64)
    x = x - x[0]  # another tool's laser zero need not be a whole count
    if not np.any(x):
        return None
    for cand in OPTICS_N:
        q = x / count_m(cand)
        # our CSV keeps 7 significant digits (< 0.01 count below ~40 um of travel)
        if np.all(np.abs(q - np.rint(q)) < 0.02):
            return cand
    return None


def _check_time(rec: Recording, fs: float) -> None:
    t = np.asarray(rec.t_s)
    dt = np.diff(t)
    tol = max(0.02 / fs, 1.1e-5)  # t_s is written to 10 us
    bad = np.flatnonzero(np.abs(dt - 1.0 / fs) > tol)
    if bad.size:
        i = int(bad[0]) + 1
        raise _fail(rec.name, f"inconsistent: t_s is not evenly spaced at fs_hz {fs:g} Hz "
                              f"(row {i}: step {dt[bad[0]] * 1e6:.1f} us instead of {1e6 / fs:.1f} us)")


def _check_drive_clipping(name: str, v: np.ndarray) -> None:
    lo, hi = float(v.min()), float(v.max())
    span = hi - lo
    if hi > V_MAX + 1e-3 or lo < -1e-3:
        raise _fail(name, f"saturated: drive_v spans {lo:.4g}..{hi:.4g} V, outside the amplifier's "
                          f"0..{V_MAX:g} V (the piezo saw a clipped drive)")
    starts, lengths = _runs(v)
    vals = v[starts]
    for j in range(3, len(starts) - 3):
        if lengths[j] < 5 or not (vals[j] == hi or vals[j] == lo):
            continue
        before, after = vals[j - 3:j + 1], vals[j:j + 4]
        sgn = 1.0 if vals[j] == hi else -1.0
        # entered and left by small monotonic steps (a ramp), not by a jump (a step and hold)
        ramp_in = np.all(sgn * np.diff(before) > 0) and np.all(np.abs(np.diff(before)) < 0.1 * span)
        ramp_out = np.all(sgn * np.diff(after) < 0) and np.all(np.abs(np.diff(after)) < 0.1 * span)
        typical = max(np.mean(lengths[j - 3:j]), np.mean(lengths[j + 1:j + 4]))
        if ramp_in and ramp_out and lengths[j] >= 4 * typical:
            raise _fail(name, f"saturated: drive_v is flat at {vals[j]:.4g} V for {lengths[j]} samples "
                              f"from row {starts[j]} inside a ramp (clipped drive)")


def _check_position(p: Prepared) -> None:
    x, v = p.x, p.v
    span_v = float(v.max() - v.min())
    starts, lengths = _runs(x)
    xmax, xmin = float(x.max()), float(x.min())
    # frozen or clipped sensor: a noisy interferometer does not repeat one count for long. Its
    # noise shows as one-sample blips (x[i-1] == x[i+1] != x[i]) wherever the position rests;
    # real motion (ringing at ~9 ticks per period) almost never makes them, so a noise-free
    # sensor, which legitimately repeats a count while the slider sticks, is never flagged.
    moving = [(a, n) for a, n in zip(starts, lengths) if n >= FROZEN_SAMPLES
              and float(np.ptp(v[a:a + n - 1])) > 0.1 * span_v]  # drive acting between samples a, a+n-1
    if moving:
        a, n = max(moving, key=lambda r: r[1])
        blip = (x[:-2] == x[2:]) & (x[1:-1] != x[:-2])
        outside = np.ones(len(blip), dtype=bool)
        outside[max(0, a - 2):a + n] = False
        rate = float(blip[outside].mean()) if outside.any() else 0.0
        if rate >= 0.02:
            raise _fail(p.name, f"saturated: x_m stays exactly at {x[a]:.6g} m for {n} samples from row {a} "
                                f"while the drive changes, although the sensor's noise shows elsewhere "
                                f"(sensor clipped or frozen)")
    if p.setup == "piezo":
        # the rig follows the drive: a flat top while the drive moves is a clipped position
        for a, n in zip(starts, lengths):
            if n < 10 or x[a] not in (xmax, xmin):
                continue
            seg = v[a:a + n - 1]
            if float(seg.max() - seg.min()) > 0.1 * span_v:
                raise _fail(p.name, f"saturated: x_m is flat at {x[a]:.6g} m for {n} samples from row {a} "
                                    f"while the drive changes by {float(seg.max() - seg.min()):.3g} V")
        xc, vc = x - x.mean(), v - v.mean()
        den = math.sqrt(float(np.einsum("i,i->", xc, xc)) * float(np.einsum("i,i->", vc, vc)))
        corr = float(np.einsum("i,i->", xc, vc)) / den if den > 0 else 0.0
        if corr < -0.5:
            raise _fail(p.name, f"inconsistent: the position moves against the drive (correlation {corr:.2f}); "
                                f"is the laser direction reversed?")
        if corr < 0.5:
            raise _fail(p.name, f"inconsistent: the position does not respond to the drive "
                                f"(correlation {corr:.2f}); is this a piezo-rig recording?")
    else:
        unit = p.count_m or p.floor_m or 1e-9
        if xmax - xmin < 5 * unit:
            raise _fail(p.name, f"the slider did not move ({(xmax - xmin) * 1e9:.1f} nm range): no slip, "
                                f"so mu is only bounded from below")


def prepare(rec: Recording) -> Prepared:
    """Check one recording and return what the estimator needs; raises IdentificationError."""
    name = rec.name or "recording"
    setup = rec.setup
    if setup not in SETUPS:
        raise _fail(name, f"unknown setup {setup!r} (expected one of {', '.join(SETUPS)})")
    n = len(rec)
    if n < MIN_SAMPLES:
        raise _fail(name, f"too short: {n} samples (need at least {MIN_SAMPLES})")
    try:
        fs = rec.fs_hz
    except (RecordingError, ValueError):
        raise _fail(name, "inconsistent: fs_hz is not a number") from None
    if not (math.isfinite(fs) and fs > 0):
        raise _fail(name, f"inconsistent: fs_hz {fs!r}")
    _check_time(rec, fs)
    if "word" in rec.extra:
        w = np.asarray(rec.extra["word"])
        if np.all(np.isfinite(w)) and np.all(w >= 0):
            _, valid = decode_words(w.astype(np.uint64).astype(np.uint32))
            if not valid.all():
                i = int(np.flatnonzero(~valid)[0])
                raise _fail(name, f"laser position word invalid (MSB = 0) from row {i}")
    drive = np.asarray(rec.drive_v, dtype=np.float64)
    if float(drive.max() - drive.min()) <= 0.0:
        raise _fail(name, f"no excitation: drive_v is constant ({drive[0]:g} V)")
    da = rec.extra.get("da_code")
    if da is not None and not (np.all(np.isfinite(da)) and np.all((da >= 0) & (da <= 255))):
        da = None
    codes = drive_to_codes(drive, da)
    if codes is not None:
        v = codes_to_volts(codes)
        kind = "da_code column" if da is not None else "8-bit DA codes"
    else:
        v, kind = drive, "volts as given"
    _check_drive_clipping(name, v)
    optics = _optics(rec)
    x = np.asarray(rec.x_m, dtype=np.float64)
    settle = max(1, int(round(SETTLE_S * fs)))
    floor, p_same, used = hold_floor(x, v, settle)
    p = Prepared(name=name, setup=setup, fs_hz=float(fs), x=x, v=v, drive_kind=kind, optics_n=optics,
                 count_m=count_m(optics) if optics else None, floor_m=floor, p_same=p_same,
                 hold_samples=used, complete=rec.meta.get("complete", "true").strip().lower() != "false")
    _check_position(p)
    return p


def prepare_all(recs: list[Recording]) -> list[Prepared]:
    """Prepare every recording and check they belong together (one tick rate)."""
    if not recs:
        raise IdentificationError("not identifiable: no recordings")
    out = [prepare(r) for r in recs]
    rates = sorted({p.fs_hz for p in out})
    if len(rates) > 1:
        raise IdentificationError("not identifiable: inconsistent: mixed fs_hz "
                                  f"({', '.join(f'{r:g}' for r in rates)} Hz) across the recordings")
    return out
