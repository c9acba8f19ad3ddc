"""Where a residual lives: which recordings, which part of the cycle, direction, amplitude,
frequency, part of the travel. Pure numerics on recordings and residuals (m)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from idmbench.ident.prepare import Prepared

SMOOTH_TICKS = 20  # 1 ms moving average: white sensor noise shrinks by sqrt(20), model error does not


@dataclass(frozen=True)
class RecordingTraits:
    """What a recording is, read from its drive (never from metadata it may not have)."""

    name: str
    setup: str
    amp_v: float
    freq_hz: float | None
    direction: str  # "forward" | "backward" | "-" (not a sawtooth) from the edge asymmetry
    travel_m: float

    def label(self) -> str:
        f = f", {self.freq_hz:.0f} Hz" if self.freq_hz else ""
        d = f" {self.direction}" if self.direction != "-" else ""
        return f"{self.setup}{d} {self.amp_v:.0f} V{f}"


def traits(p: Prepared) -> RecordingTraits:
    v = p.v
    dv = np.diff(v)
    amp = float(v.max() - v.min())
    rises, falls = dv[dv > 0], dv[dv < 0]
    freq = drive_frequency(v, p.fs_hz)
    direction = "-"
    if len(rises) and len(falls) and p.setup == "idm":
        fast_fall = -falls.min() > 3 * rises.max()
        fast_rise = rises.max() > 3 * -falls.min()
        direction = "forward" if fast_fall else "backward" if fast_rise else "-"
    return RecordingTraits(p.name, p.setup, amp, freq, direction, float(p.x[-1] - p.x[0]))


def drive_frequency(v: np.ndarray, fs_hz: float) -> float | None:
    """Fundamental of a periodic drive, Hz (None when the drive is not periodic)."""
    active = np.flatnonzero(v != v[-1])
    if len(active) < 40:
        return None
    seg = v[: active[-1] + 1] - np.mean(v[: active[-1] + 1])
    n = len(seg)
    spec = np.abs(np.fft.rfft(seg * np.hanning(n)))
    spec[0] = 0.0
    k = int(np.argmax(spec))
    if k < 2 or k >= len(spec) - 1:
        return None
    a, b, c = spec[k - 1], spec[k], spec[k + 1]
    den = a - 2 * b + c
    # the strongest line of a sawtooth, triangle, square or sine is its fundamental
    return (k + (0.5 * (a - c) / den if den else 0.0)) * fs_hz / n


def smooth(r: np.ndarray, n: int = SMOOTH_TICKS) -> np.ndarray:
    if len(r) < n:
        return r.copy()
    c = np.cumsum(np.concatenate([[0.0], r]))
    out = (c[n:] - c[:-n]) / n
    pad_l = (len(r) - len(out)) // 2
    return np.concatenate([np.full(pad_l, out[0]), out, np.full(len(r) - len(out) - pad_l, out[-1])])


def window(r: np.ndarray, threshold: float, fs_hz: float) -> tuple[float, float] | None:
    """(t_start, t_end) s of the span where the smoothed residual leaves +-threshold."""
    s = smooth(r)
    out = np.flatnonzero(np.abs(s) > threshold)
    if not len(out):
        return None
    return out[0] / fs_hz, (out[-1] + 1) / fs_hz


def phase_profile(p: Prepared, r: np.ndarray, freq_hz: float | None, bins: int = 20) -> np.ndarray | None:
    """Mean growth of the residual per tick in each phase bin of the drive cycle (m/tick)."""
    if not freq_hz:
        return None
    s = smooth(r, 5)
    growth = np.diff(s)
    n = len(growth)
    drive_ticks = np.flatnonzero(p.v[:-1] != p.v[-1])
    n = min(n, int(drive_ticks[-1]) + 1) if len(drive_ticks) else n
    if n < bins:
        return None
    phase = np.mod(np.arange(n) * freq_hz / p.fs_hz, 1.0)
    idx = np.minimum((phase * bins).astype(int), bins - 1)
    sums = np.bincount(idx, weights=growth[:n], minlength=bins)
    counts = np.maximum(np.bincount(idx, minlength=bins), 1)
    return sums / counts


def cycle_part(p: Prepared, r: np.ndarray, t: RecordingTraits) -> str:
    """In words: in which part of the drive cycle the model and the recording drift apart."""
    prof = phase_profile(p, r, t.freq_hz)
    if prof is None or not np.any(prof):
        return ""
    v = p.v
    n = len(v)
    period = p.fs_hz / t.freq_hz
    k = np.arange(min(n, int(period) + 1))
    dv = np.abs(np.diff(v[: len(k) + 1]))
    phase_of_edge = float(np.argmax(dv)) / period if len(dv) else 0.0
    top = int(np.argmax(np.abs(prof)))
    share = float(np.abs(prof[top]) / np.abs(prof).sum())
    centre = (top + 0.5) / len(prof)
    d = min(abs(centre - phase_of_edge), 1 - abs(centre - phase_of_edge))
    where = "at and just after the fast edge" if d < 0.15 else "during the slow ramp"
    return f"the error builds up {where} of each cycle ({share:.0%} of it in the phase bin at {centre:.2f})"


def travel_trend(p: Prepared, r: np.ndarray, t: RecordingTraits) -> str:
    """Does the per-cycle step error grow with position (a position-dependent force)?"""
    if p.setup != "idm" or not t.freq_hz or abs(t.travel_m) < 20e-6:
        return ""
    period = p.fs_hz / t.freq_hz
    starts = np.rint(np.arange(0, len(p.x) / period) * period).astype(int)
    starts = starts[starts < len(p.x)]
    if len(starts) < 12:
        return ""
    err = np.diff(smooth(r)[starts])
    pos = p.x[starts[1:]]
    half = len(err) // 2
    first, last = float(np.mean(err[:half])), float(np.mean(err[half:]))
    step = abs(t.travel_m) / len(err)
    if abs(last - first) > 0.02 * step and abs(last) > abs(first):
        return (f"the step error grows with travel: {first * 1e9:+.1f} nm/cycle over the first half, "
                f"{last * 1e9:+.1f} nm/cycle over the second (positions {pos[0] * 1e6:.0f}..{pos[-1] * 1e6:.0f} um)")
    return ""


def describe(p: Prepared, r: np.ndarray, floor: float) -> dict | None:
    """A location entry for one recording whose residual is above the floor, else None."""
    t = traits(p)
    rms = float(np.sqrt(np.mean(r * r)))
    thr = max(3 * floor / math.sqrt(SMOOTH_TICKS), 0.5 * rms)
    span = window(r, thr, p.fs_hz)
    if span is None:
        return None
    parts = [f"{t.label()}: model misses by {rms * 1e9:.3g} nm rms ({rms / floor:.1f}x the noise floor)"]
    if p.setup == "idm" and t.freq_hz:
        cycles = max(1.0, (len(p.x) / p.fs_hz) * t.freq_hz)
        drift = float(smooth(r)[-1] - smooth(r)[0])
        parts.append(f"the recorded steps are {drift / cycles * 1e9:+.2f} nm/cycle off the model's "
                     f"({drift / t.travel_m:+.2%} of the travel)" if t.travel_m else "")
    for extra in (cycle_part(p, r, t), travel_trend(p, r, t), foreign_rhythm(p, r, t)):
        if extra:
            parts.append(extra)
    if p.setup == "piezo":
        parts.append(_piezo_where(p, r))
    return {"recording": p.name, "t_start_s": span[0], "t_end_s": span[1], "what": "; ".join(x for x in parts if x)}


PEAK_MIN_CYCLES = 8
"""A line needs at least this many periods inside the recording: fewer cannot be told from a trend
(a drift after a voltage change, or the rise and fall of a forward-then-back run, leaves a few
broad humps that a quadratic detrend does not remove)."""
PEAK_FALSE_ALARM = 1e-3
"""Chance that noise alone puts one bin of the whole spectrum above the detection threshold."""
PEAK_MIN_SHARE = 0.05
"""... and the line must carry at least this share of the (detrended) residual's power."""


def spectral_peak(r: np.ndarray, fs_hz: float) -> tuple[float, float, float] | None:
    """The strongest line of the residual that stands out of its local spectral floor.

    The residual is detrended first (a quadratic over the whole recording: a slow drift is a
    trend, not a frequency). The periodogram (Hann window) of noise is exponentially
    distributed about the local mean level, which the median of the neighbouring bins on
    either side estimates robustly (median = mean ln 2; the higher side counts: on a red
    spectrum, the tail of a trend, the lower-frequency side is higher and a bump is no line);
    a bin is a line when it exceeds that level by ln(bins / false alarm), so noise alone passes
    with probability PEAK_FALSE_ALARM over the whole spectrum. Returns (frequency Hz, ratio to
    the local floor, share of the power) or None.
    """
    n = len(r)
    if n < 400:
        return None
    t = np.linspace(-1.0, 1.0, n)
    detr = r - np.polyval(np.polyfit(t, r, 2), t)
    spec = np.abs(np.fft.rfft(detr * np.hanning(n))) ** 2
    nb = len(spec)
    if nb < PEAK_MIN_CYCLES + 50:
        return None
    k = PEAK_MIN_CYCLES + int(np.argmax(spec[PEAK_MIN_CYCLES:]))  # lower bins: trends
    if k >= nb - 1 or spec[k] <= 0.0:
        return None
    left, right = spec[max(2, k - 40):k - 2], spec[k + 3:k + 43]
    if len(left) < 3 or len(right) < 3:
        return None
    level = max(float(np.median(left)), float(np.median(right))) / math.log(2.0)
    ratio = float(spec[k] / level) if level > 0 else math.inf
    share = float(spec[k - 2:k + 3].sum() / spec.sum())
    if ratio < math.log(nb / PEAK_FALSE_ALARM) or share < PEAK_MIN_SHARE:
        return None
    a, b, c = spec[k - 1], spec[k], spec[k + 1]
    shift = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) != 0 else 0.0
    return (k + shift) * fs_hz / n, ratio, share


def foreign_rhythm(p: Prepared, r: np.ndarray, t: RecordingTraits) -> str:
    """A residual that oscillates at a frequency of its own (not a harmonic of the drive), only
    where the residual spectrum has a real line (:func:`spectral_peak`)."""
    peak = spectral_peak(r, p.fs_hz)
    if peak is None:
        return ""
    f, ratio, share = peak
    if t.freq_hz:
        h = f / t.freq_hz
        if abs(h - round(h)) < 0.1 and round(h) >= 1:
            return f"the residual repeats at {f:.1f} Hz, harmonic {round(h)} of the drive"
    return (f"the residual oscillates at {f:.1f} Hz ({ratio:.0f}x the local spectral floor, {share:.0%} of its "
            f"power), which is not a harmonic of the drive: a disturbance from outside the drive chain "
            f"(vibration, pickup, air)")


def _piezo_where(p: Prepared, r: np.ndarray) -> str:
    """Rig: is the error on rising or falling voltage, in holds, or right after edges?"""
    v = p.v
    dv = np.diff(v, prepend=v[0])
    s = smooth(r, 5)
    changed = np.flatnonzero(dv != 0)
    since = np.full(len(v), 10**9)
    last = -10**9
    for i in range(len(v)):
        if dv[i] != 0:
            last = i
        since[i] = i - last
    masks = {"right after voltage changes (< 1 ms)": since < 20, "in holds (> 5 ms after a change)": since > 100}
    # rising / falling branches of ramps: the sign of the recent trend of v
    trend = np.sign(np.convolve(dv, np.ones(40), mode="same"))
    masks["on rising voltage"] = (trend > 0) & (since < 20)
    masks["on falling voltage"] = (trend < 0) & (since < 20)
    scores = {k: float(np.sqrt(np.mean(s[m] ** 2))) for k, m in masks.items() if m.sum() > 20}
    if not scores or not len(changed):
        return ""
    best = max(scores, key=scores.get)
    return f"largest {best} ({scores[best] * 1e9:.3g} nm rms there)"


def summarize_pattern(preps: list[Prepared], resid: list[np.ndarray]) -> list[str]:
    """Across recordings: direction, amplitude and frequency dependence of the misfit."""
    rows = [(traits(p), float(np.sqrt(np.mean(r * r))), r) for p, r in zip(preps, resid)]
    out = []
    idm = [(t, rms, r) for t, rms, r in rows if t.setup == "idm" and t.freq_hz]
    fwd = [x for x in idm if x[0].direction == "forward"]
    bwd = [x for x in idm if x[0].direction == "backward"]
    if fwd and bwd:
        def rel(x):
            t, _, r = x
            return float(smooth(r)[-1] - smooth(r)[0]) / t.travel_m if t.travel_m else 0.0

        f, b = np.mean([rel(x) for x in fwd]), np.mean([rel(x) for x in bwd])
        out.append(f"direction: forward runs travel {f:+.2%} and backward runs {b:+.2%} of the model's travel"
                   + (" (opposite signs: a direction-dependent force)" if f * b < 0 and min(abs(f), abs(b)) > 0.002 else ""))
    for key, label in (("amp_v", "amplitude"), ("freq_hz", "frequency")):
        pts = [(getattr(t, key), rms / max(1e-12, abs(t.travel_m) or 1e-9)) for t, rms, _ in fwd if getattr(t, key)]
        if len(pts) >= 3:
            xs, ys = np.array(pts).T
            if np.ptp(xs) > 0:
                rho = float(np.corrcoef(xs, ys)[0, 1]) if np.ptp(ys) > 0 else 0.0
                if abs(rho) > 0.6:
                    out.append(f"{label}: the relative misfit of forward runs {'grows' if rho > 0 else 'shrinks'} with {label} (r = {rho:+.2f})")
    rig = [(t, rms) for t, rms, _ in rows if t.setup == "piezo"]
    if rig and idm:
        out.append(f"setups: piezo rig {np.mean([x[1] for x in rig]) * 1e9:.3g} nm rms, IDM {np.mean([x[1] for x in idm]) * 1e9:.3g} nm rms")
    return out


HELD_STEP_M = 0.05e-9
"""The model's slider counts as held where it moves less than this per tick (m): the exact
engine's slider chatters by picometres on the DA steps of a slow ramp without slipping."""
HELD_MARGIN = 5
"""Ticks on either side of a held stretch where the model's slider must be held too (a slip's
timing may differ between the model and the bench by a tick or two)."""
HELD_MIN = 10
"""Shortest held stretch scored, ticks."""


def held_motion(x_measured: np.ndarray, x_model: np.ndarray) -> tuple[float, int]:
    """How much the recorded slider moves where the model holds it at rest: (sum of squares of
    the measured position about its mean over each held stretch, m^2; ticks scored).

    A held stretch is where the model's slider moves less than HELD_STEP_M per tick for
    HELD_MARGIN ticks either side. A bench with true sticking is as still there as in a hold
    (its rms is the noise floor, whatever else the model misses: a force, the drive, creep
    change how far a slip goes, not that the slider rests between slips); a contact that yields
    before it slips (pre-sliding friction) moves there with the force on it."""
    moving = np.abs(np.diff(np.asarray(x_model, dtype=np.float64))) > HELD_STEP_M
    if not moving.size:
        return 0.0, 0
    w = 2 * HELD_MARGIN + 1
    # moving within HELD_MARGIN ticks of i: a dilation of the moving ticks
    near = np.convolve(moving.astype(np.float64), np.ones(w), mode="same") > 0.5
    held = ~near
    r = np.asarray(x_measured, dtype=np.float64)[1:]
    edges = np.flatnonzero(np.diff(np.r_[0, held.astype(np.int8), 0]))
    sse, n = 0.0, 0
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a >= HELD_MIN:
            seg = r[a:b] - r[a:b].mean()
            sse += float(seg @ seg)
            n += b - a
    return sse, n
