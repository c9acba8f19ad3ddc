"""Emulated camera looking down at the plate of the planar stage: target, optics, sensor, trigger.

Pure numerics (numpy and numba; scipy lazily for the speckle texture): the emulator imports it.

Conventions (issue 10), object space, pixel units unless stated:

* pixel ``(col, row)`` has its centre at ``(col, row)``; the image centre is ``((W-1)/2, (H-1)/2)``;
* ``x`` to the right of the image, ``y`` up the image (against the row index), ``theta``
  counter-clockwise as seen in the image;
* a plate pose ``[x_m, y_m, theta_rad]`` is the displacement of the plate centre from where it sits
  at pose 0 (``centre_px``, default the image centre) and the rotation of the plate about it.
  A plate point at ``P`` (plate coordinates, y up) is seen at ``centre + (x, y) + R(theta) P``.

Rendering is analytic and anti-aliased: each pixel centre is transformed back into plate
coordinates for each pose sample of the exposure, and the target's intensity there is a closed form
of the exact signed distance to each printed line, already convolved with the optics' Gaussian
blur and the pixel footprint (the footprint taken as a Gaussian with the box's variance, 1/12 px^2).
A sub-pixel motion therefore changes the image exactly as the blurred pattern moves; no raster is
resampled. Then, in order: illumination gradient, Poisson shot noise (electrons from the full well),
saturation at the full well, Gaussian read noise, gain to DN, rounding and clipping to the bit
depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import lru_cache
from typing import Any

import numpy as np
from numba import njit

TARGETS = ("thesis", "speckle")
BIT_DEPTHS = (8, 12)


@dataclass(frozen=True)
class CameraConfig:
    """The ``[camera]`` profile table. SI units unless the name says px; levels are fractions of the full well.

    Sensor and optics: ``pixel_size_m`` (object-space pixel, 10 um), ``width`` x ``height`` (px),
    ``blur_sigma_px`` (optics' Gaussian blur), ``full_well_e``, ``read_noise_e`` (rms, e-),
    ``gain`` (DN per e-; None = full well to full scale), ``bit_depth`` (8 or 12), ``seed``.
    Trigger: ``exposure_s``; ``every_ticks`` (a frame every N DSP ticks, from tick 0) or
    ``trigger_ticks`` (listed ticks; then ``every_ticks`` must be left out); ``exposure_samples``
    (pose sub-samples the motion blur is averaged over).
    Target: ``target`` ("thesis": grid lines every ``grid_pitch_m`` and radial lines every
    ``radial_step_deg`` about the plate centre, ``line_width_m`` wide; "speckle": random speckle
    of diameter about ``speckle_size_m``), ``centre_px`` [col, row] where the plate centre sits at
    pose 0, ``white_level`` / ``black_level`` (paper and ink).
    Effects, off by default: ``distortion_k1`` (radial: a point at radius r from the image centre is
    seen at r (1 + k1 (r/R)^2), R the half-diagonal), ``illumination_gradient`` (relative change of
    illumination from the image centre to the right edge, linear in x), ``defocus_px`` (extra
    Gaussian blur sigma).
    """

    pixel_size_m: float = 10e-6
    width: int = 1024
    height: int = 1024
    blur_sigma_px: float = 1.0
    full_well_e: float = 20000.0
    read_noise_e: float = 10.0
    gain: float | None = None
    bit_depth: int = 12
    seed: int = 1
    exposure_s: float = 0.01
    every_ticks: int | None = 2000
    trigger_ticks: tuple[int, ...] = ()
    exposure_samples: int = 4
    target: str = "thesis"
    grid_pitch_m: float = 0.01
    radial_step_deg: float = 10.0
    line_width_m: float = 100e-6
    speckle_size_m: float = 40e-6
    centre_px: tuple[float, float] | None = None
    white_level: float = 0.8
    black_level: float = 0.1
    distortion_k1: float = 0.0
    illumination_gradient: float = 0.0
    defocus_px: float = 0.0

    def __post_init__(self) -> None:
        _validate(self)

    # -- derived ---------------------------------------------------------------------------
    @property
    def gain_dn_per_e(self) -> float:
        """Gain in DN per electron (the full well maps to full scale when ``gain`` is None)."""
        return self.gain if self.gain is not None else self.max_dn / self.full_well_e

    @property
    def max_dn(self) -> int:
        return (1 << self.bit_depth) - 1

    @property
    def centre(self) -> tuple[float, float]:
        """Plate centre at pose 0, pixel coordinates (col, row)."""
        if self.centre_px is not None:
            return self.centre_px
        return ((self.width - 1) / 2.0, (self.height - 1) / 2.0)

    @property
    def total_blur_px(self) -> float:
        """Gaussian sigma (px) of optics, defocus and pixel footprint together."""
        return math.sqrt(self.blur_sigma_px**2 + self.defocus_px**2 + 1.0 / 12.0)

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> "CameraConfig":
        """Build from a ``[camera]`` table; unknown keys and bad values raise ValueError naming the key."""
        if not isinstance(raw, dict):
            raise ValueError("[camera] must be a table")
        known = {f.name for f in fields(cls)}
        values: dict[str, Any] = {}
        for key, value in raw.items():
            if key not in known:
                raise ValueError(f"[camera] {key}: unknown key (known: {', '.join(sorted(known))})")
            values[key] = _coerce(key, value)
        if "trigger_ticks" in values and "every_ticks" not in values:
            values["every_ticks"] = None
        return cls(**values)


_INT_KEYS = {"width", "height", "bit_depth", "seed", "every_ticks", "exposure_samples"}
_STR_KEYS = {"target"}


def _coerce(key: str, value: Any) -> Any:
    def bad(what: str) -> ValueError:
        return ValueError(f"[camera] {key}: must be {what}, got {value!r}")

    if key in _STR_KEYS:
        if not isinstance(value, str):
            raise bad("a string")
        return value
    if key in _INT_KEYS:
        if not isinstance(value, int) or isinstance(value, bool):
            raise bad("an integer")
        return value
    if key == "trigger_ticks":
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            raise bad("a list of integer ticks")
        return tuple(value)
    if key == "centre_px":
        if not isinstance(value, (list, tuple)) or len(value) != 2 or not all(_is_number(v) for v in value):
            raise bad("[col, row] (two numbers)")
        return (float(value[0]), float(value[1]))
    if not _is_number(value) or not math.isfinite(value):
        raise bad("a finite number")
    return float(value)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _validate(c: CameraConfig) -> None:
    def need(ok: bool, key: str, what: str) -> None:
        if not ok:
            raise ValueError(f"[camera] {key}: must be {what}, got {getattr(c, key)!r}")

    need(c.pixel_size_m > 0, "pixel_size_m", "> 0")
    need(16 <= c.width <= 16384, "width", "in [16, 16384] px")
    need(16 <= c.height <= 16384, "height", "in [16, 16384] px")
    need(0 <= c.blur_sigma_px <= 50, "blur_sigma_px", "in [0, 50] px")
    need(c.full_well_e > 0, "full_well_e", "> 0")
    need(c.read_noise_e >= 0, "read_noise_e", ">= 0")
    need(c.gain is None or c.gain > 0, "gain", "> 0 DN per e-")
    need(c.bit_depth in BIT_DEPTHS, "bit_depth", f"one of {BIT_DEPTHS}")
    need(c.exposure_s >= 0, "exposure_s", ">= 0 s")
    need(c.every_ticks is None or c.every_ticks >= 1, "every_ticks", ">= 1")
    need(all(t >= 0 for t in c.trigger_ticks) and list(c.trigger_ticks) == sorted(set(c.trigger_ticks)),
         "trigger_ticks", "increasing ticks >= 0")
    if c.every_ticks is not None and c.trigger_ticks:
        raise ValueError("[camera] trigger_ticks: give either every_ticks or trigger_ticks, not both")
    if c.every_ticks is None and not c.trigger_ticks:
        raise ValueError("[camera] every_ticks: give every_ticks or trigger_ticks")
    need(1 <= c.exposure_samples <= 256, "exposure_samples", "in [1, 256]")
    need(c.target in TARGETS, "target", f"one of {TARGETS}")
    need(c.grid_pitch_m >= 0, "grid_pitch_m", ">= 0 (0 = no grid)")
    need(c.line_width_m > 0, "line_width_m", "> 0")
    need(c.radial_step_deg == 0 or (0 < c.radial_step_deg <= 90 and abs(180 / c.radial_step_deg - round(180 / c.radial_step_deg)) < 1e-9),
         "radial_step_deg", "0 (none) or a divisor of 180 deg")
    if c.grid_pitch_m > 0:
        cut = c.line_width_m / c.pixel_size_m + 12 * math.sqrt(c.blur_sigma_px**2 + c.defocus_px**2 + 1 / 12)
        need(c.grid_pitch_m / c.pixel_size_m > cut, "grid_pitch_m", "wider than the line width plus 12 blur sigma")
    need(c.speckle_size_m / c.pixel_size_m >= 1.0, "speckle_size_m", ">= one pixel")
    need(0 <= c.black_level < c.white_level <= 1, "white_level", "> black_level, both in [0, 1]")
    need(abs(c.distortion_k1) < 0.2, "distortion_k1", "in (-0.2, 0.2)")
    need(abs(c.illumination_gradient) < 1, "illumination_gradient", "in (-1, 1)")
    need(0 <= c.defocus_px <= 50, "defocus_px", "in [0, 50] px")


# ---------------------------------------------------------------------------------------------
# irradiance (expected electrons per pixel), analytic, averaged over the pose samples
# ---------------------------------------------------------------------------------------------

_SQRT2 = math.sqrt(2.0)


@njit(cache=True, inline="always")
def _band(d: float, half_w: float, inv: float) -> float:
    """Coverage of a line of half width half_w at signed distance d, blurred: erf difference."""
    return 0.5 * (math.erf((d + half_w) * inv) - math.erf((d - half_w) * inv))


@njit(cache=True, inline="always")
def _undistort(xd: float, yd: float, k1: float, inv_r2: float) -> tuple[float, float]:
    # seen at p_d = p_u (1 + k1 |p_u|^2 / R^2): fixed-point inverse, converges for |k1| < 0.2
    xu, yu = xd, yd
    for _ in range(6):
        s = 1.0 + k1 * (xu * xu + yu * yu) * inv_r2
        xu, yu = xd / s, yd / s
    return xu, yu


@njit(cache=True)
def _thesis_irradiance(out, poses_px, x0, y0, pitch, half_w, sigma, line_sin, line_cos, step, white, black,
                       k1, inv_r2, grad, half_width):
    """Mean irradiance over poses of the thesis target; out (H, W) float64 in fractions of the full well.

    poses_px (k, 3): [x_px, y_px, theta]; (x0, y0) plate centre at pose 0 relative to the image
    centre (px, y up); line_sin/cos: the radial lines' directions (through the plate centre).
    """
    h, w = out.shape
    k = poses_px.shape[0]
    inv = 1.0 / (_SQRT2 * sigma)
    cut = half_w + 7.0 * sigma
    n_lines = line_sin.shape[0]
    # inside this radius several radial lines are within reach: evaluate them all
    r_all = (cut / math.sin(step) + cut) if n_lines > 0 else 0.0
    cx = (w - 1) / 2.0
    cy = (h - 1) / 2.0
    cth = np.cos(poses_px[:, 2])
    sth = np.sin(poses_px[:, 2])
    for r in range(h):
        for c in range(w):
            xi = c - cx
            yi = cy - r
            if k1 != 0.0:
                xi, yi = _undistort(xi, yi, k1, inv_r2)
            acc = 0.0
            for j in range(k):
                dx = xi - x0 - poses_px[j, 0]
                dy = yi - y0 - poses_px[j, 1]
                px = cth[j] * dx + sth[j] * dy
                py = -sth[j] * dx + cth[j] * dy
                keep = 1.0  # product of (1 - coverage) over the lines: ink is their union
                if pitch > 0.0:
                    d = px - pitch * math.floor(px / pitch + 0.5)
                    if abs(d) < cut:
                        keep *= 1.0 - _band(d, half_w, inv)
                    d = py - pitch * math.floor(py / pitch + 0.5)
                    if abs(d) < cut:
                        keep *= 1.0 - _band(d, half_w, inv)
                if n_lines > 0:
                    rr = math.sqrt(px * px + py * py)
                    if rr < r_all:
                        for m in range(n_lines):
                            d = -px * line_sin[m] + py * line_cos[m]
                            if abs(d) < cut:
                                keep *= 1.0 - _band(d, half_w, inv)
                    else:
                        a = math.atan2(py, px)
                        i0 = int(math.floor(a / step + 0.5))
                        for m in range(i0 - 1, i0 + 2):
                            mm = m % n_lines
                            d = -px * line_sin[mm] + py * line_cos[mm]
                            if abs(d) < cut:
                                keep *= 1.0 - _band(d, half_w, inv)
                acc += black + (white - black) * keep
            v = acc / k
            if grad != 0.0:
                v *= 1.0 + grad * (c - cx) / half_width
            out[r, c] = v


@njit(cache=True)
def _speckle_irradiance(out, poses_px, x0, y0, coef, texel, white, black, k1, inv_r2, grad, half_width):
    """Mean irradiance over poses of the periodic speckle texture (cubic B-spline coefficients coef)."""
    h, w = out.shape
    k = poses_px.shape[0]
    n0, n1 = coef.shape
    cx = (w - 1) / 2.0
    cy = (h - 1) / 2.0
    cth = np.cos(poses_px[:, 2])
    sth = np.sin(poses_px[:, 2])
    inv_texel = 1.0 / texel
    wu = np.empty(4)
    wv = np.empty(4)
    for r in range(h):
        for c in range(w):
            xi = c - cx
            yi = cy - r
            if k1 != 0.0:
                xi, yi = _undistort(xi, yi, k1, inv_r2)
            acc = 0.0
            for j in range(k):
                dx = xi - x0 - poses_px[j, 0]
                dy = yi - y0 - poses_px[j, 1]
                # texture index: column along plate x, row along plate -y
                u = (cth[j] * dx + sth[j] * dy) * inv_texel
                v = -(-sth[j] * dx + cth[j] * dy) * inv_texel
                iu = int(math.floor(u))
                iv = int(math.floor(v))
                _bspline_weights(u - iu, wu)
                _bspline_weights(v - iv, wv)
                s = 0.0
                for a in range(4):
                    row = (iv - 1 + a) % n0
                    t = 0.0
                    for b in range(4):
                        t += wu[b] * coef[row, (iu - 1 + b) % n1]
                    s += wv[a] * t
                acc += black + (white - black) * s
            v = acc / k
            if grad != 0.0:
                v *= 1.0 + grad * (c - cx) / half_width
            out[r, c] = v


@njit(cache=True, inline="always")
def _bspline_weights(t: float, wts) -> None:
    # cubic B-spline weights for the samples at -1, 0, 1, 2 relative to floor(x); t in [0, 1)
    t2 = t * t
    t3 = t2 * t
    wts[0] = (1.0 - t) ** 3 / 6.0
    wts[1] = (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0
    wts[2] = (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) / 6.0
    wts[3] = t3 / 6.0


_SPECKLE_TEXEL_PX = 0.5  # texture sampling (px): the blurred speckle is band-limited well below it


@lru_cache(maxsize=2)
def _speckle_coefficients(size_px: float, blur_px: float, period_texels: int, seed: int) -> np.ndarray:
    """Periodic speckle coverage (blurred by blur_px), as cubic B-spline coefficients (float32).

    Random field: white noise low-passed to speckles of about size_px, passed through a soft
    threshold (black blobs on white) and then blurred in Fourier space, so it is smooth at the
    texel scale and the spline reproduces it to far below the noise.
    """
    from scipy import fft, ndimage

    rng = np.random.default_rng([seed, 0x5BEC])
    n = period_texels
    f = fft.rfftfreq(n).astype(np.float32)  # cycles per texel
    fy = fft.fftfreq(n).astype(np.float32)[:, None]
    f2 = f[None, :] ** 2 + fy**2
    s_field = 0.25 * size_px / _SPECKLE_TEXEL_PX
    noise = rng.standard_normal((n, n)).astype(np.float32)
    field = fft.irfft2(fft.rfft2(noise, workers=1) * np.exp(np.float32(-2 * math.pi**2 * s_field**2) * f2),
                       s=(n, n), workers=1)
    field /= field.std()
    cover = 0.5 * (1.0 + np.tanh(2.5 * (field - 0.3)))  # ~40 % ink
    s_blur = blur_px / _SPECKLE_TEXEL_PX
    cover = fft.irfft2(fft.rfft2(cover, workers=1) * np.exp(np.float32(-2 * math.pi**2 * s_blur**2) * f2),
                       s=(n, n), workers=1)
    # the irradiance is white - (white - black) * cover: store 1 - cover so the kernel reads "keep"
    coef = ndimage.spline_filter(1.0 - cover, order=3, mode="grid-wrap", output=np.float32)
    coef.setflags(write=False)
    return coef


def _poses_px(config: CameraConfig, poses: np.ndarray) -> np.ndarray:
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise ValueError(f"poses must be a (k, 3) array of [x_m, y_m, theta_rad], got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("poses must be finite")
    out = p.copy()
    out[:, :2] /= config.pixel_size_m
    return out


def irradiance(config: CameraConfig, poses: np.ndarray) -> np.ndarray:
    """Noise-free mean irradiance over the pose samples, in electrons, shape (height, width)."""
    pp = _poses_px(config, poses)
    out = np.empty((config.height, config.width), dtype=np.float64)
    cu, cv = config.centre
    x0 = cu - (config.width - 1) / 2.0
    y0 = (config.height - 1) / 2.0 - cv
    half_diag2 = ((config.width - 1) ** 2 + (config.height - 1) ** 2) / 4.0
    half_width = max((config.width - 1) / 2.0, 1.0)
    sigma = config.total_blur_px
    if config.target == "thesis":
        if config.radial_step_deg > 0:
            n = int(round(180.0 / config.radial_step_deg))
            ang = np.arange(n) * math.radians(config.radial_step_deg)
            ls, lc = np.sin(ang), np.cos(ang)
        else:
            ls = lc = np.zeros(0)
        _thesis_irradiance(out, pp, x0, y0, config.grid_pitch_m / config.pixel_size_m,
                           0.5 * config.line_width_m / config.pixel_size_m, sigma, ls, lc,
                           math.radians(config.radial_step_deg or 90.0), config.white_level, config.black_level,
                           config.distortion_k1, 1.0 / half_diag2, config.illumination_gradient, half_width)
    else:
        period_px = 2 * max(config.width, config.height)
        coef = _speckle_coefficients(config.speckle_size_m / config.pixel_size_m, sigma,
                                     int(round(period_px / _SPECKLE_TEXEL_PX)), config.seed)
        _speckle_irradiance(out, pp, x0, y0, coef, _SPECKLE_TEXEL_PX, config.white_level, config.black_level,
                            config.distortion_k1, 1.0 / half_diag2, config.illumination_gradient, half_width)
    out *= config.full_well_e
    return out


def expose(config: CameraConfig, electrons: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Sensor: shot noise, full-well clip, read noise, gain, quantisation; uint16 DN."""
    e = rng.poisson(np.maximum(electrons, 0.0)).astype(np.float64)
    np.minimum(e, config.full_well_e, out=e)
    if config.read_noise_e > 0:
        e += rng.normal(0.0, config.read_noise_e, size=e.shape)
    dn = np.rint(e * config.gain_dn_per_e)
    np.clip(dn, 0, config.max_dn, out=dn)
    return dn.astype(np.uint16)


def render_frame(config: CameraConfig, poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One frame (height, width) uint16 DN of the plate seen at the (k, 3) poses [x_m, y_m, theta_rad].

    The poses sample the exposure; the irradiance is averaged over them (motion blur).
    """
    return expose(config, irradiance(config, poses), rng)


# ---------------------------------------------------------------------------------------------
# trigger and exposure: fed by the emulator's tick loop
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraFrame:
    """One exposed frame and its metadata.

    ``trigger_tick`` is the DSP tick at which the exposure started; it covers ticks
    ``[trigger_tick, trigger_tick + exposure_ticks)``. ``true_pose`` is the emulator's mean plate
    pose over the exposure [x_m, y_m, theta_rad]: ground truth for tests and benchmarks, never part
    of what a host sees of a frame (:meth:`metadata`).
    """

    frame_id: int
    trigger_tick: int
    exposure_ticks: int
    exposure_s: float
    fs_hz: float
    image: np.ndarray
    true_pose: tuple[float, float, float]
    pixel_size_m: float
    gain_dn_per_e: float
    bit_depth: int

    @property
    def t_s(self) -> float:
        """Time of the trigger, s of bench time."""
        return self.trigger_tick / self.fs_hz

    def metadata(self) -> dict[str, Any]:
        """What the camera tells the host about this frame (no ground truth)."""
        return {"frame_id": self.frame_id, "tick": self.trigger_tick, "t_s": self.t_s,
                "exposure_s": self.exposure_s, "exposure_ticks": self.exposure_ticks,
                "pixel_size_m": self.pixel_size_m, "gain_dn_per_e": self.gain_dn_per_e,
                "bit_depth": self.bit_depth}


@dataclass(frozen=True)
class Exposure:
    """One exposure the trigger has completed, not yet rendered: the true poses (m, 3) of its ticks."""

    frame_id: int
    trigger_tick: int
    poses: np.ndarray


def render_exposure(config: CameraConfig, fs_hz: float, exposure_ticks: int, exposure: Exposure) -> CameraFrame:
    """The frame of one exposure (a pure function: an emulator may run it in another process)."""
    c = config
    k = min(c.exposure_samples, exposure.poses.shape[0])
    # the mean pose over each of k equal parts of the exposure stands for that part
    parts = np.array_split(exposure.poses, k)
    samples = np.array([p.mean(axis=0) for p in parts])
    rng = np.random.default_rng([c.seed, exposure.frame_id])
    image = render_frame(c, samples, rng)
    mean_pose = exposure.poses.mean(axis=0)
    return CameraFrame(frame_id=exposure.frame_id, trigger_tick=exposure.trigger_tick, exposure_ticks=exposure_ticks,
                       exposure_s=exposure_ticks / fs_hz, fs_hz=fs_hz, image=image,
                       true_pose=(float(mean_pose[0]), float(mean_pose[1]), float(mean_pose[2])),
                       pixel_size_m=c.pixel_size_m, gain_dn_per_e=c.gain_dn_per_e, bit_depth=c.bit_depth)


class FrameCollector:
    """The camera on the DSP's tick counter: feed it the plate poses tick by tick, chunk by chunk.

    ``feed(first_tick, poses)`` takes the poses (n, 3) [x_m, y_m, theta_rad] sampled at ticks
    ``first_tick .. first_tick + n - 1`` (contiguous with the previous call) and returns the frames
    whose exposure ended inside this chunk, in order. The result does not depend on how the ticks
    are split into chunks: each exposure's poses are kept whole and each frame's noise comes from
    its own generator seeded with (seed, frame_id).
    """

    def __init__(self, config: CameraConfig, fs_hz: float, max_frames: int | None = None, start_tick: int = 0):
        if not fs_hz > 0:
            raise ValueError(f"fs_hz must be > 0, got {fs_hz}")
        self.config = config
        self.fs_hz = float(fs_hz)
        self.exposure_ticks = max(1, int(round(config.exposure_s * fs_hz)))
        if config.every_ticks is not None and self.exposure_ticks > config.every_ticks:
            raise ValueError(f"[camera] exposure_s: {config.exposure_s} s ({self.exposure_ticks} ticks) is longer "
                             f"than the frame period every_ticks = {config.every_ticks}")
        tt = config.trigger_ticks
        if tt and any(b - a < self.exposure_ticks for a, b in zip(tt, tt[1:])):
            raise ValueError("[camera] trigger_ticks: two triggers closer than the exposure")
        self.max_frames = max_frames
        self._next_tick = int(start_tick)  # the tick the next feed must start at
        self._frame_id = 0
        self._open: list[tuple[int, int, list[np.ndarray]]] = []  # (frame_id, trigger tick, pose chunks)
        self._k = 0  # index of the next trigger in the schedule
        while (t := self._schedule(self._k)) is not None and t < start_tick:
            self._k += 1

    @property
    def frames_started(self) -> int:
        return self._frame_id

    @property
    def next_tick(self) -> int:
        """The first tick of the next chunk ``feed`` expects."""
        return self._next_tick

    def _schedule(self, k: int) -> int | None:
        c = self.config
        if c.every_ticks is not None:
            return k * c.every_ticks
        return c.trigger_ticks[k] if k < len(c.trigger_ticks) else None

    def feed(self, first_tick: int, poses: np.ndarray) -> list[CameraFrame]:
        return [self.render(e) for e in self.feed_exposures(first_tick, poses)]

    def render(self, exposure: Exposure) -> CameraFrame:
        return render_exposure(self.config, self.fs_hz, self.exposure_ticks, exposure)

    def feed_exposures(self, first_tick: int, poses: np.ndarray) -> list[Exposure]:
        """As :meth:`feed`, but the completed exposures are returned unrendered (see :func:`render_exposure`)."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"poses must be (n, 3), got shape {poses.shape}")
        if first_tick != self._next_tick:
            raise ValueError(f"feed expected tick {self._next_tick} next, got {first_tick}")
        n = poses.shape[0]
        end = first_tick + n
        self._next_tick = end
        # open the exposures triggered inside this chunk
        while self.max_frames is None or self._frame_id < self.max_frames:
            t = self._schedule(self._k)
            if t is None or t >= end:
                break
            self._open.append((self._frame_id, t, []))
            self._frame_id += 1
            self._k += 1
        done: list[Exposure] = []
        still: list[tuple[int, int, list[np.ndarray]]] = []
        for fid, t0, chunks in self._open:
            t1 = t0 + self.exposure_ticks
            a, b = max(t0, first_tick), min(t1, end)
            if b > a:
                chunks.append(poses[a - first_tick : b - first_tick].copy())
            if t1 <= end:
                done.append(Exposure(fid, t0, np.concatenate(chunks)))
            else:
                still.append((fid, t0, chunks))
        self._open = still
        return done
