"""Sub-pixel tracking of a rigid plate (x, y, theta) through a sequence of camera frames.

Method, per frame (pixel units; x right, y up the image, theta counter-clockwise as seen):

1. prediction from the previous frames (constant velocity);
2. coarse translation by phase correlation (scikit-image ``phase_cross_correlation`` with
   ``normalization=None``, upsampled) of 4x-binned, windowed images, the anchor rotated by the
   predicted angle first; its shift is only known modulo the image and is unwrapped to the copy
   nearest the prediction;
3. Euclidean refinement by inverse-compositional Gauss-Newton (the DIC standard, IC-GN) on the
   zero-normalised sum of squared differences (ZNSSD: insensitive to exposure and offset changes),
   over the anchor's pixels with a usable gradient, first on the binned images, then at full
   resolution; the current frame is sampled with Keys' cubic convolution, which on an optically
   blurred image keeps the bias toward whole pixels ("pixel locking") far below the noise;
4. standard errors from the residual and the Gauss-Newton Hessian: ``sigma_r^2 H^-1``;
5. a frame is ``ok`` only when the refinement converged, the aligned images correlate (ZNCC), enough
   of the anchor still overlaps and the standard errors are small. A failed frame keeps NaN pose and
   a reason; it never reports a guess.

Frames are tracked against an anchor (the first frame) as long as enough of it overlaps; then the
last good frame becomes the anchor and its pose is composed with the relative one, so drift only
grows at re-anchoring, not frame by frame.

The pose reported is that of the point that sat at ``centre_px`` in the first frame (default the
centre pixel ``((W-1)/2, (H-1)/2)``): its displacement and the rotation about it.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import Iterable, Iterator

import numpy as np
from numba import njit

from idmbench.errors import TrackingError

ZNCC_MIN = 0.5          # aligned frames correlating less than this are failed frames
OVERLAP_REANCHOR = 0.6  # re-anchor once less than this fraction of the anchor's pixels is in view
OVERLAP_MIN = 0.15      # below this the pose is not trusted
SE_MAX_PX = 0.5         # a "pose" this uncertain is no measurement
SMOOTH_PX = 1.5         # Gaussian pre-filter sigma of template and frames
MAX_ITER = 40
TOL_PX = 1e-4           # convergence: the update moves no pixel by more than this
SYSTEMATIC_PX = 6e-4    # residual pixel-locking bias of the interpolation (worst over the sub-pixel
                        # phases at 1 px optics blur, benchmarks/camera_accuracy.py), added to x/y SE
BIN = 4                 # binning of the coarse Gauss-Newton level
PC_BIN = 8              # binning of the phase correlation


@dataclass(frozen=True)
class FramePose:
    """Pose of the plate in one frame relative to the first frame (pixels, radians).

    ``x_px``/``y_px``: displacement of the tracked point (x right, y up), ``theta_rad`` rotation
    about it (counter-clockwise), with standard errors. ``ok`` False means no measurement: the
    pose fields are NaN and ``reason`` says why.
    """

    frame: int
    x_px: float
    y_px: float
    theta_rad: float
    x_se_px: float
    y_se_px: float
    theta_se_rad: float
    ok: bool
    zncc: float = float("nan")
    iterations: int = 0
    anchor: int = 0
    reason: str = ""


@dataclass
class _Template:
    """The anchor frame's usable pixels, prepared for IC-GN at one resolution level."""

    X: np.ndarray   # (n,) pixel x relative to the centre (right)
    Y: np.ndarray   # (n,) pixel y relative to the centre (up)
    f: np.ndarray   # (n,) intensities
    sd: np.ndarray  # (n, 3) steepest-descent images dT/d(tx, ty, theta)
    cu: float       # centre column in this level's pixel coordinates
    cv: float       # centre row
    r_max: float    # largest lever arm (px), for the convergence test


@dataclass(frozen=True)
class _Fit:
    tx: float
    ty: float
    theta: float
    cov: np.ndarray
    zncc: float
    overlap: float
    iterations: int
    converged: bool


# ------------------------------------------------------------------------------------------
# numerics
# ------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _k1(d: float) -> float:
    return ((4.0 / 3.0) * d - 7.0 / 3.0) * d * d + 1.0        # |s| in [0, 1)


@njit(cache=True, inline="always")
def _k2(d: float) -> float:
    return ((-7.0 / 12.0 * d + 3.0) * d - 59.0 / 12.0) * d + 2.5  # |s| in [1, 2)


@njit(cache=True, inline="always")
def _k3(d: float) -> float:
    return ((1.0 / 12.0 * d - 2.0 / 3.0) * d + 1.75) * d - 1.5   # |s| in [2, 3)


@njit(cache=True, inline="always")
def _keys6_weights(t: float, w) -> None:
    """Keys (1981) 6-point cubic convolution (4th-order accurate; the common 4-point one is 3rd)
    for the samples at offsets -2..3 from floor(x), t = x - floor(x) in [0, 1)."""
    w[0] = _k3(t + 2.0)
    w[1] = _k2(t + 1.0)
    w[2] = _k1(t)
    w[3] = _k1(1.0 - t)
    w[4] = _k2(2.0 - t)
    w[5] = _k3(3.0 - t)


@njit(cache=True, fastmath=True)
def _accumulate(img, X, Y, f, sd, cu, cv, tx, ty, c, s, out):
    """One IC-GN pass: sample img at the warped template points (x' = R(theta) x + t, y up) with
    Keys' 6-point cubic convolution, and accumulate over the points inside the frame the sums the
    ZNSSD normal equations need. Returns the number of points used.

    out[0:5] = sum f, g, f^2, g^2, f g; out[5:8] = sum sd; out[8:11] = sum sd f; out[11:14] = sum sd g;
    out[14:20] = H = sum sd sd^T (00, 01, 02, 11, 12, 22).
    """
    h, w = img.shape
    n = X.shape[0]
    out[:] = 0.0
    cnt = 0
    wu = np.empty(6)
    wv = np.empty(6)
    for i in range(n):
        xp = c * X[i] - s * Y[i] + tx
        yp = s * X[i] + c * Y[i] + ty
        u = cu + xp
        v = cv - yp
        if u < 2.0 or v < 2.0 or u >= w - 3.0 or v >= h - 3.0:
            continue
        iu = int(math.floor(u))
        iv = int(math.floor(v))
        fu = u - iu
        fv = v - iv
        _keys6_weights(fu, wu)
        _keys6_weights(fv, wv)
        g = 0.0
        for a in range(6):
            row = iv - 2 + a
            t = 0.0
            for b in range(6):
                t += wu[b] * img[row, iu - 2 + b]
            g += wv[a] * t
        fi = f[i]
        s0, s1, s2 = sd[i, 0], sd[i, 1], sd[i, 2]
        out[0] += fi
        out[1] += g
        out[2] += fi * fi
        out[3] += g * g
        out[4] += fi * g
        out[5] += s0
        out[6] += s1
        out[7] += s2
        out[8] += s0 * fi
        out[9] += s1 * fi
        out[10] += s2 * fi
        out[11] += s0 * g
        out[12] += s1 * g
        out[13] += s2 * g
        out[14] += s0 * s0
        out[15] += s0 * s1
        out[16] += s0 * s2
        out[17] += s1 * s1
        out[18] += s1 * s2
        out[19] += s2 * s2
        cnt += 1
    return cnt


def _normal_equations(acc: np.ndarray, cnt: int):
    """From the sums: H, b = sd^T e, sum e^2 and ZNCC, e = (|f~|/|g~|) g~ - f~ (ZNSSD residual)."""
    sf, sg, sff, sgg, sfg = acc[0:5]
    fbar, gbar = sf / cnt, sg / cnt
    vf = sff - cnt * fbar * fbar   # |f~|^2
    vg = sgg - cnt * gbar * gbar   # |g~|^2
    cfg = sfg - cnt * fbar * gbar  # f~ . g~
    if vf <= 0 or vg <= 0:
        return None
    alpha = math.sqrt(vf / vg)
    ssd, ssdf, ssdg = acc[5:8], acc[8:11], acc[11:14]
    b = alpha * (ssdg - gbar * ssd) - (ssdf - fbar * ssd)
    h00, h01, h02, h11, h12, h22 = acc[14:20]
    H = np.array([[h00, h01, h02], [h01, h11, h12], [h02, h12, h22]])
    sse = max(alpha * alpha * vg - 2 * alpha * cfg + vf, 0.0)
    return H, b, sse, cfg / math.sqrt(vf * vg)


def _gradient(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d/dcol, d/drow by the 5-point central difference (exact to 4th order on smooth images)."""
    gu = np.zeros_like(img)
    gv = np.zeros_like(img)
    gu[:, 2:-2] = (img[:, :-4] - 8 * img[:, 1:-3] + 8 * img[:, 3:-1] - img[:, 4:]) / 12.0
    gv[2:-2, :] = (img[:-4, :] - 8 * img[1:-3, :] + 8 * img[3:-1, :] - img[4:, :]) / 12.0
    return gu, gv


def noise_sigma(img: np.ndarray) -> float:
    """Robust pixel noise estimate (DN): median of Immerkaer's Laplacian difference (it cancels
    linear structure; the median ignores the edges), at least the quantisation noise."""
    a = np.asarray(img, dtype=np.float32)
    step = max(1, a.shape[0] // 256)
    rows = np.arange(1, a.shape[0] - 1, step)
    m = (a[rows - 1, :-2] - 2 * a[rows - 1, 1:-1] + a[rows - 1, 2:]
         - 2 * (a[rows, :-2] - 2 * a[rows, 1:-1] + a[rows, 2:])
         + a[rows + 1, :-2] - 2 * a[rows + 1, 1:-1] + a[rows + 1, 2:])
    return max(1.4826 * float(np.median(np.abs(m))) / 6.0, 0.29)


def target_contrast(img: np.ndarray) -> float:
    """Structure in the frame relative to its noise: std of the frame smoothed by 1 px over the noise.

    Pure noise gives about 0.3; a visible target (lines or speckle) tens to hundreds.
    """
    import cv2

    a = np.ascontiguousarray(img, dtype=np.float32)
    sm = cv2.GaussianBlur(a, (0, 0), 1.0, 1.0, borderType=cv2.BORDER_REPLICATE)
    return float(sm[::2, ::2].std() / noise_sigma(a))


CONTRAST_MIN = 2.0


def _bin(img: np.ndarray, b: int) -> np.ndarray:
    """Mean over b x b blocks (float32; a ragged edge is dropped)."""
    import cv2

    h, w = (img.shape[0] // b) * b, (img.shape[1] // b) * b
    a = np.ascontiguousarray(img[:h, :w], dtype=np.float32)
    return cv2.resize(a, (w // b, h // b), interpolation=cv2.INTER_AREA)


def _make_template(img: np.ndarray, cu: float, cv: float, max_points: int) -> _Template | None:
    gu, gv = _gradient(img)
    g2 = gu * gu + gv * gv
    h, w = img.shape
    margin = 4
    inner = np.zeros(img.shape, dtype=bool)
    inner[margin:h - margin, margin:w - margin] = True
    # pixels whose gradient stands clear of the noise's (central difference of noise: ~0.93 sigma)
    # and of a small fraction of the strong gradients
    sig = noise_sigma(img)
    strong = float(np.percentile(g2[::4, ::4], 99.5))
    sel = inner & (g2 > max((3.0 * sig) ** 2, 1e-3 * strong))
    n = int(sel.sum())
    if n < 50:
        return None
    if n > max_points:  # keep the strongest gradients
        thr = np.partition(g2[sel], n - max_points)[n - max_points]
        sel &= g2 >= thr
    rows, cols = np.nonzero(sel)
    X = cols - cu
    Y = cv - rows
    tX = gu[rows, cols]
    tY = -gv[rows, cols]
    sd = np.column_stack([tX, tY, -Y * tX + X * tY])
    return _Template(X=X.astype(np.float64), Y=Y.astype(np.float64), f=img[rows, cols].astype(np.float64), sd=sd,
                     cu=cu, cv=cv, r_max=float(np.sqrt(X * X + Y * Y).max()))


def _icgn(tpl: _Template, img: np.ndarray, tx: float, ty: float, theta: float, max_iter: int = MAX_ITER,
          tol_px: float = TOL_PX) -> _Fit:
    """Inverse-compositional Gauss-Newton, ZNSSD criterion. Returns the fit (converged or not)."""
    n = tpl.X.shape[0]
    acc = np.empty(20)
    nan3 = np.full((3, 3), np.nan)
    converged = False
    it = 0
    for it in range(1, max_iter + 2):
        cnt = _accumulate(img, tpl.X, tpl.Y, tpl.f, tpl.sd, tpl.cu, tpl.cv, tx, ty, math.cos(theta),
                          math.sin(theta), acc)
        ne = _normal_equations(acc, cnt) if cnt >= max(30, 0.02 * n) else None
        if ne is None:
            return _Fit(tx, ty, theta, nan3, float("nan"), cnt / n, it, False)
        H, b, sse, zncc = ne
        if it > max_iter:
            break
        try:
            dtx, dty, dth = (float(v) for v in np.linalg.solve(H, b))
        except np.linalg.LinAlgError:
            return _Fit(tx, ty, theta, nan3, zncc, cnt / n, it, False)
        # p <- p o dp^-1:  theta - dtheta,  t - R(theta - dtheta) dt
        theta = theta - dth
        c, s = math.cos(theta), math.sin(theta)
        tx, ty = tx - (c * dtx - s * dty), ty - (s * dtx + c * dty)
        # converged: the statistics of this pass stand for the final parameters (they moved < tol)
        converged = math.hypot(dtx, dty) + abs(dth) * tpl.r_max < tol_px
        if converged:
            break
    try:
        cov = sse / max(cnt - 5, 1) * np.linalg.inv(H)  # 3 pose + gain and offset of the normalisation
    except np.linalg.LinAlgError:
        cov = nan3
    return _Fit(tx, ty, theta, cov, zncc, cnt / n, it, converged)


def _rotate_about(img: np.ndarray, cu: float, cv: float, theta: float) -> np.ndarray:
    """img rotated counter-clockwise (as seen) by theta about pixel (cu, cv)."""
    import cv2

    # cv2's angle is counter-clockwise as displayed for positive degrees, with rows down
    m = cv2.getRotationMatrix2D((cu, cv), math.degrees(theta), 1.0)
    return cv2.warpAffine(img, m, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)


@lru_cache(maxsize=4)
def _hann(shape: tuple[int, int]) -> np.ndarray:
    from skimage.filters import window

    w = window("hann", shape)
    w.setflags(write=False)
    return w


def coarse_translation(ref: np.ndarray, img: np.ndarray, cu: float, cv: float, theta: float = 0.0,
                       predicted: tuple[float, float] = (0.0, 0.0), upsample: int = 10) -> tuple[float, float, float]:
    """Translation (x right, y up, px) of the point (cu, cv) of ref in img, ref rotated by theta first.

    Phase correlation with ``normalization=None`` (plain cross-correlation of windowed, mean-free
    images: the default phase normalisation whitens the noise too and loses the peak on noisy
    frames). The shift is found modulo the image size; the copy nearest ``predicted`` is returned.
    Third value: scikit-image's registration error (0 = perfect).
    """
    from skimage.registration import phase_cross_correlation

    if theta != 0.0:
        ref = _rotate_about(ref.astype(np.float32), cu, cv, theta)
    win = _hann(ref.shape)
    a = (ref - ref.mean()) * win
    b = (img - img.mean()) * win
    with warnings.catch_warnings():  # a blank frame: skimage warns, the refinement then fails cleanly
        warnings.simplefilter("ignore", UserWarning)
        shift, error, _ = phase_cross_correlation(a, b, upsample_factor=upsample, normalization=None)
    # skimage: the shift (rows, cols) that moves img onto ref, i.e. minus the content's motion
    du, dv = -float(shift[1]), -float(shift[0])
    h, w = ref.shape
    tx, ty = du, -dv
    # unwrap modulo the image toward the prediction
    tx += w * round((predicted[0] - tx) / w)
    ty += h * round((predicted[1] - ty) / h)
    return tx, ty, float(error)


# ------------------------------------------------------------------------------------------
# the tracker
# ------------------------------------------------------------------------------------------


@dataclass
class _Anchor:
    index: int
    pose: tuple[float, float, float]   # of the tracked point, relative to frame 0
    cov: np.ndarray                    # of that pose
    coarse: np.ndarray                 # anchor binned by BIN
    pc: np.ndarray                     # anchor binned by PC_BIN
    tpl_coarse: _Template | None
    tpl_fine: _Template


class Tracker:
    """Track frames one by one against an anchor: ``Tracker(first).track(image) -> FramePose``.

    ``centre_px`` (col, row) of the tracked point in the first frame; default the centre pixel.
    ``max_points`` caps the pixels used at full resolution (strongest gradients kept).
    """

    def __init__(self, first: np.ndarray, centre_px: tuple[float, float] | None = None, max_points: int = 60_000,
                 zncc_min: float = ZNCC_MIN, smooth_px: float = SMOOTH_PX):
        img = _smooth(_as_float(first), smooth_px)
        if img.ndim != 2 or min(img.shape) < 32:
            raise TrackingError(f"frames must be 2-D images of at least 32 x 32 px, got shape {first.shape}")
        self.shape = img.shape
        h, w = img.shape
        self.centre = centre_px if centre_px is not None else ((w - 1) / 2.0, (h - 1) / 2.0)
        self.max_points = max_points
        self.zncc_min = zncc_min
        self.smooth_px = smooth_px
        self._history: list[tuple[float, float, float]] = []  # ok poses of the last frames
        self._count = 0
        anchor = self._make_anchor(0, img, (0.0, 0.0, 0.0), np.zeros((3, 3)))
        if anchor is None or target_contrast(first) < CONTRAST_MIN:
            raise TrackingError("frame 0: no target visible (too little image structure to track)")
        self._anchor = anchor
        self._last_ok_image: np.ndarray | None = img
        self._last_ok_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._last_ok_cov = np.zeros((3, 3))
        self._last_ok_index = 0

    def _make_anchor(self, index: int, img: np.ndarray, pose, cov) -> _Anchor | None:
        cu0, cv0 = self.centre
        # the tracked point in this frame's pixels
        cu, cv = cu0 + pose[0], cv0 - pose[1]
        fine = _make_template(img, cu, cv, self.max_points)
        if fine is None:
            return None
        coarse_img = _bin(img, BIN)
        ccu, ccv = (cu - (BIN - 1) / 2.0) / BIN, (cv - (BIN - 1) / 2.0) / BIN
        tpl_c = _make_template(coarse_img, ccu, ccv, self.max_points // 8)
        return _Anchor(index=index, pose=tuple(pose), cov=cov, coarse=coarse_img, pc=_bin(coarse_img, PC_BIN // BIN),
                       tpl_coarse=tpl_c, tpl_fine=fine)

    # relative pose of the current frame to the anchor, predicted from the last good frames
    def _predict(self) -> tuple[float, float, float]:
        a = self._anchor.pose
        if not self._history:
            return (0.0, 0.0, 0.0)
        last = self._history[-1]
        if len(self._history) >= 2:
            prev = self._history[-2]
            last = tuple(2 * l - p for l, p in zip(last, prev))
        return (last[0] - a[0], last[1] - a[1], last[2] - a[2])

    def _refine(self, img: np.ndarray, coarse_img: np.ndarray, seed: tuple[float, float, float]) -> _Fit:
        an = self._anchor
        tx, ty, th = seed
        if an.tpl_coarse is not None:
            fc = _icgn(an.tpl_coarse, coarse_img, tx / BIN, ty / BIN, th, tol_px=1e-3)
            if not (fc.converged and fc.zncc >= self.zncc_min):
                return fc
            tx, ty, th = fc.tx * BIN, fc.ty * BIN, fc.theta
        return _icgn(an.tpl_fine, img, tx, ty, th)

    def _good(self, fit: _Fit) -> str:
        if not fit.converged:
            return "refinement did not converge"
        if not fit.zncc >= self.zncc_min:
            return f"aligned frames do not correlate (ZNCC {fit.zncc:.2f} < {self.zncc_min})"
        if fit.overlap < OVERLAP_MIN:
            return f"too little overlap with the anchor frame ({fit.overlap:.0%})"
        se = np.sqrt(np.diag(fit.cov))
        if not np.all(np.isfinite(se)) or max(se[0], se[1]) > SE_MAX_PX or se[2] * self._anchor.tpl_fine.r_max > SE_MAX_PX:
            return "pose not determined by the image (standard error too large)"
        return ""

    def track(self, image: np.ndarray) -> FramePose:
        """Pose of the next frame relative to the first (the first call may pass the first frame again)."""
        index = self._count
        self._count += 1
        img = _smooth(_as_float(image), self.smooth_px)
        if img.shape != self.shape:
            return self._failed(index, f"frame size {img.shape[::-1]} differs from the first frame's {self.shape[::-1]}")
        if index == 0:
            self._history.append((0.0, 0.0, 0.0))
            return FramePose(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, True, 1.0, 0, 0)
        fit, reason = self._measure(img)
        if reason and self._anchor.index != self._last_ok_index:
            # the anchor may have drifted out of reach: re-anchor on the last good frame and retry
            new = self._make_anchor(self._last_ok_index, self._last_ok_image, self._last_ok_pose, self._last_ok_cov)
            if new is not None:
                self._anchor = new
                fit, reason = self._measure(img)
        if reason:
            if target_contrast(image) < CONTRAST_MIN:
                reason = "no target visible"
            return self._failed(index, reason)
        an = self._anchor
        pose = (an.pose[0] + fit.tx, an.pose[1] + fit.ty, an.pose[2] + fit.theta)
        # the pre-filter correlates the noise over about 4 pi sigma^2 pixels: the residual-based
        # covariance, which assumes independent pixels, is too small by that factor
        cov = an.cov + fit.cov * max(1.0, 4 * math.pi * self.smooth_px**2)
        cov = cov + np.diag([SYSTEMATIC_PX**2, SYSTEMATIC_PX**2, 0.0])
        se = np.sqrt(np.diag(cov))
        self._history = (self._history + [pose])[-2:]
        self._last_ok_image, self._last_ok_pose, self._last_ok_cov, self._last_ok_index = img, pose, cov, index
        result = FramePose(index, pose[0], pose[1], pose[2], float(se[0]), float(se[1]), float(se[2]), True,
                           fit.zncc, fit.iterations, an.index)
        if fit.overlap < OVERLAP_REANCHOR:
            new = self._make_anchor(index, img, pose, cov)
            if new is not None:
                self._anchor = new
        return result

    def _measure(self, img: np.ndarray) -> tuple[_Fit, str]:
        an = self._anchor
        coarse_img = _bin(img, BIN)
        pc_img = _bin(coarse_img, PC_BIN // BIN)
        pred = self._predict()
        pcu, pcv = (an.tpl_fine.cu - (PC_BIN - 1) / 2.0) / PC_BIN, (an.tpl_fine.cv - (PC_BIN - 1) / 2.0) / PC_BIN

        def from_phase_correlation(theta: float) -> tuple[float, float, float]:
            tx, ty, _ = coarse_translation(an.pc, pc_img, pcu, pcv, theta, (pred[0] / PC_BIN, pred[1] / PC_BIN))
            return tx * PC_BIN, ty * PC_BIN, theta

        # 1. coarse translation by phase correlation, the anchor turned by the predicted angle
        fit = self._refine(img, coarse_img, from_phase_correlation(pred[2]))
        reason = self._good(fit)
        if not reason:
            return fit, ""
        # 2. from the prediction itself, then 3. a search over angles about it
        fit2 = self._refine(img, coarse_img, pred)
        if not self._good(fit2):
            return fit2, ""
        for k in (j * sign for j in range(1, 13) for sign in (1, -1)):
            f3 = self._refine(img, coarse_img, from_phase_correlation(pred[2] + math.radians(k)))
            if not self._good(f3):
                return f3, ""
        return fit, reason

    def _failed(self, index: int, reason: str) -> FramePose:
        nan = float("nan")
        return FramePose(index, nan, nan, nan, nan, nan, nan, False, nan, 0, self._anchor.index, reason)


def _as_float(image: np.ndarray) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] in (3, 4):  # colour: luminance
        a = a[..., :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    return np.ascontiguousarray(a, dtype=np.float32)


def _smooth(img: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian pre-filter of template and frame alike: it commutes with any rigid motion, and it
    damps the frequencies near Nyquist where cubic interpolation errs (the pixel-locking bias)."""
    if sigma <= 0:
        return img
    import cv2

    cv2.setNumThreads(1)  # one core: the bench's other processes share the machine
    return cv2.GaussianBlur(img, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REPLICATE)


def track_frames(frames: Iterable[np.ndarray], centre_px: tuple[float, float] | None = None,
                 **options) -> Iterator[FramePose]:
    """Track a sequence of frames; yields one FramePose per frame (the first is the zero pose)."""
    it = iter(frames)
    try:
        first = next(it)
    except StopIteration:
        raise TrackingError("no frames to track") from None
    tracker = Tracker(first, centre_px=centre_px, **options)
    yield tracker.track(first)
    for img in it:
        yield tracker.track(img)
